import numpy as np
import pytest
from scurve_reference import shoulders_one_by_one

from vsibf.core import (
    TABLE1,  # noqa: E402
    etching_time,
)
from vsibf.core.motion import finite_difference_kinematics
from vsibf.line import (
    DivisionOptions,
    UnreachableTargetWarning,
    division_points,
    fig5_demo_target,
    line_problem,
    optimize_line,
    planted_target,
    target_spline,
)
from vsibf.line.targets import planted_program

LIM = TABLE1.limits
S = np.arange(0.0, 300.5, 1.0)


@pytest.fixture(scope="module")
def demo():
    T = fig5_demo_target(S)
    return T, optimize_line(line_problem(S, T, phi2_mm=36.0))


def test_demo_quality_and_speed(demo):
    T, tr = demo
    assert tr.v_scan_mm_s == pytest.approx(1.10, abs=1e-3)  # eq. 6 with Table 1's r = 0.9
    assert tr.relative_rmsd < 0.03
    assert tr.rmsd_s < tr.initial_rmsd_s
    assert tr.stationary_s_mm.size == 4  # 5 S-curves between the ends, as in the fig. 5 caption


def test_reported_etching_time_is_recomputable(demo):
    T, tr = demo
    again = etching_time(
        tr.s_mm, tr.t_s, tr.center_mm, tr.phi1_mm, phi2=tr.phi2_mm, phi0=tr.phi0_mm
    )
    np.testing.assert_allclose(tr.etching_time_s, again, rtol=1e-12)
    # independent of the output sampling: resample the motor program 4x finer
    tf = np.linspace(tr.t_s[0], tr.t_s[-1], 4 * tr.t_s.size)
    pos, _, _ = tr.program.sample(tf)
    fine = etching_time(
        tr.s_mm,
        tf,
        tr.start_mm + tr.direction * tr.v_scan_mm_s * tf,
        pos * LIM.mm_per_step,
        phi2=tr.phi2_mm,
        phi0=tr.phi0_mm,
    )
    np.testing.assert_allclose(tr.etching_time_s, fine, rtol=1e-5, atol=1e-6)
    assert tr.rmsd_s == pytest.approx(np.sqrt(np.mean((fine - T) ** 2)), rel=1e-4)
    assert tr.search.fun == pytest.approx(tr.rmsd_s, rel=1e-4)  # optimiser's model = reported


def test_limits_respected(demo):
    _, tr = demo
    assert tr.program.violations(LIM) == []
    tm, v, a = finite_difference_kinematics(tr.t_s, tr.phi1_mm)
    assert np.max(np.abs(v)) <= LIM.v_max_mm_s * (1 + 1e-9)
    assert np.max(np.abs(a)) <= LIM.a_max_mm_s2 * (1 + 1e-6)
    assert tr.phi1_mm.min() >= LIM.phi_min_mm and tr.phi1_mm.max() <= LIM.phi_max_mm
    np.testing.assert_allclose(
        np.diff(tr.center_mm) / np.diff(tr.t_s), tr.v_scan_mm_s
    )  # constant speed
    assert tr.t_s.size == tr.center_mm.size == tr.phi1_mm.size


def test_history_is_monotone(demo):
    _, tr = demo
    assert tr.history.size == tr.search.n_iter + 1
    assert np.all(np.diff(tr.history) <= 1e-15)
    assert tr.search.n_iter <= TABLE1.n_iter_max
    assert tr.history[0] == tr.initial_rmsd_s and tr.history[-1] == tr.search.fun


def test_planted_solution_is_recovered():
    T, start, end = planted_target(S)
    tr = optimize_line(
        line_problem(S, T, phi2_mm=36.0, v_scan_mm_s=1.1, start_mm=start, end_mm=end)
    )
    assert tr.relative_rmsd < 0.002
    # the recovered aperture follows the planted one over the part
    t, planted = planted_aperture()
    inside = (tr.center_mm > 20) & (tr.center_mm < 280)
    err = tr.phi1_mm[inside] - np.interp(tr.t_s, t, planted)[inside]
    assert np.sqrt(np.mean(err**2)) < 0.5  # mm


def planted_aperture():
    """The aperture (mm) over time (s) that :func:`planted_target` was made with."""
    prog = planted_program()
    t = np.linspace(0, prog.t_end_s, 3661)
    return t, LIM.steps_to_mm(prog.sample(t)[0])


def test_constant_target_gives_constant_aperture():
    v = 1.5
    phi = 20.0
    T = np.full(S.size, phi * 24 / 36**2 * 1.0645 * phi / v)
    tr = optimize_line(line_problem(S, T, phi2_mm=24.0, v_scan_mm_s=v, margin_mm=60.0))
    inside = (tr.center_mm > 40) & (tr.center_mm < 260)
    np.testing.assert_allclose(tr.phi1_mm[inside], phi, rtol=2e-3)
    # A flat target has no range: the relative RMSD is taken against its level.
    assert tr.relative_rmsd == pytest.approx(tr.rmsd_s / T[0])
    assert tr.relative_rmsd < 2e-3


def test_reverse_direction_mirrors():
    T = fig5_demo_target(S)
    fwd = optimize_line(line_problem(S, T, phi2_mm=36.0), max_iter=60)
    rev = optimize_line(line_problem(S, T[::-1].copy(), phi2_mm=36.0, direction=-1), max_iter=60)
    assert rev.center_mm[0] > rev.center_mm[-1]
    # The search is not exactly mirror-symmetric (poll order), but reaches the same quality.
    assert rev.relative_rmsd == pytest.approx(fwd.relative_rmsd, rel=0.5)
    assert rev.relative_rmsd < 0.03
    assert rev.path_length_mm == pytest.approx(fwd.path_length_mm)
    assert rev.duration_s == pytest.approx(fwd.path_length_mm / fwd.v_scan_mm_s)


def test_unreachable_shape_warns():
    T = np.where((S > 100) & (S < 140), 30.0, 5.0)  # a sharp 40 mm step the dynamics cannot follow
    with pytest.warns(UnreachableTargetWarning, match="RMSD") as record:
        optimize_line(line_problem(S, T, phi2_mm=36.0), max_iter=20)
    # The warning points at the line that called optimize_line (not into vsibf or beyond).
    assert [w.filename for w in record if w.category is UnreachableTargetWarning] == [__file__]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(target=-np.ones(301)), "target_etching_time_s must be >= 0"),
        (dict(target=np.zeros(301)), "positive maximum"),
        (dict(v_scan_mm_s=5.0), "deeper than the largest aperture"),
        (dict(s=S[::-1].copy()), "s_mm must be strictly increasing"),
        (dict(target=np.ones(300)), "mismatched"),
        (dict(phi2_mm=0.0), "phi2_mm"),
        (dict(phi2_mm=40.0), "phi2_mm"),
        (dict(direction=0), "direction"),
        (dict(max_iter=-1), "max_iter"),
        (dict(r=1.5), "r must"),
        (dict(start_mm=10.0), "cover s_mm"),
        (dict(target=np.r_[np.nan, np.ones(300)]), "finite"),
    ],
)
def test_bad_input(kwargs, match):
    s = kwargs.pop("s", S)
    T = kwargs.pop("target", fig5_demo_target(S))
    # max_iter belongs to the solve, the rest to the line problem.
    solve_kw = {k: kwargs.pop(k) for k in ("max_iter",) if k in kwargs}
    args = dict(phi2_mm=36.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        optimize_line(line_problem(s, T, **args), **solve_kw)


def test_optimize_line_takes_a_line_problem_only():
    T = fig5_demo_target(S)
    with pytest.raises(ValueError, match="problem must be a LineProblem.*got ndarray"):
        optimize_line(S)
    # No shim for the old keywords: the line is described by line_problem alone.
    with pytest.raises(TypeError, match="phi2_mm"):
        optimize_line(line_problem(S, T, phi2_mm=36.0), phi2_mm=36.0)


def test_division_points_of_a_cosine():
    T = 20 + 5 * np.cos(2 * np.pi * (S - 60) / 120)
    sp = target_spline(S, T)
    dp = division_points(sp, 0, 300, min_segment_mm=15.0)
    np.testing.assert_allclose(dp.s_mm, [60, 120, 180, 240], atol=0.5)
    np.testing.assert_array_equal(dp.kind, [1, -1, 1, -1])


def test_division_points_ignore_small_wiggles():
    rng = np.random.default_rng(0)
    T = 20 + 5 * np.cos(2 * np.pi * (S - 60) / 120) + 0.02 * rng.standard_normal(S.size)
    sp = target_spline(S, T, 2.0)
    dp = division_points(sp, 0, 300, min_segment_mm=15.0, min_prominence=0.02)
    assert dp.s_mm.size == 4
    # two extrema 2 mm apart merge away
    T2 = 20 + np.interp(S, [0, 100, 101, 103, 104, 200, 300], [0, 5, 4.99, 5.01, 5, 0, 5])
    dp2 = division_points(target_spline(S, T2, 0.0), 0, 300, min_segment_mm=15.0)
    assert np.all(np.diff(dp2.s_mm) >= 15.0)


def test_shared_derivatives_are_scipys_bit_for_bit():
    # division_points builds each derivative once, as the derivative of the one before;
    # that must be the very spline scipy's derivative(j) gives (the same splder step).
    from vsibf.line.scurve import _derivatives

    rng = np.random.default_rng(1)
    sp = target_spline(S, 20 + np.cumsum(rng.standard_normal(S.size)) / 10)
    for j, d in enumerate(_derivatives(sp, 3), start=1):
        ref = sp.derivative(j)
        assert d.k == ref.k == sp.k - j
        np.testing.assert_array_equal(d.t, ref.t)
        np.testing.assert_array_equal(d.c, ref.c)


@pytest.mark.parametrize("ratio", [0.5, 1.0, 2.0])
def test_shoulder_search_equals_the_rule_point_by_point(ratio):
    # division_points evaluates the shoulder rule on arrays (one spline call per quantity);
    # it must accept exactly the points the rule accepts one by one, on targets with
    # several ramps and shoulders (random steps of tanh, smoothed).
    rng = np.random.default_rng(7)
    n_shoulders = 0
    for _ in range(12):
        c = np.sort(rng.uniform(20, 280, 4))
        h = rng.uniform(1, 5, 4) * rng.choice([-1, 1], 4)
        T = 20 + sum(hi * np.tanh((S - ci) / rng.uniform(8, 25)) for hi, ci in zip(h, c))
        sp = target_spline(S, T, 2.0)
        paper = division_points(sp, 0, 300, min_segment_mm=15.0)
        ours = division_points(sp, 0, 300, min_segment_mm=15.0, shoulder_slope_ratio=ratio)
        ref = shoulders_one_by_one(sp, 0.0, 300.0, paper.s_mm, 15.0, ratio)
        np.testing.assert_array_equal(ours.s_mm[ours.kind == 0], ref)
        np.testing.assert_array_equal(ours.s_mm[ours.kind != 0], paper.s_mm)
        n_shoulders += len(ref)
    assert n_shoulders >= 3  # the targets exercise the rule, not just its empty case


def test_shoulder_becomes_a_division_point():
    # A monotone rise with a near-flat shoulder at s = 150 mm: no extremum there, but a
    # shoulder division point (kind 0) when asked for, and none with the paper's rule.
    T = 10 + 5 * np.tanh((S - 80) / 20) + 5 * np.tanh((S - 220) / 20)
    sp = target_spline(S, T, 2.0)
    paper = division_points(sp, 0, 300, min_segment_mm=15.0)
    ours = division_points(sp, 0, 300, min_segment_mm=15.0, shoulder_slope_ratio=1.0)
    assert paper.s_mm.size == 0
    assert ours.s_mm.size == 1 and ours.kind[0] == 0
    assert ours.s_mm[0] == pytest.approx(150, abs=3)
    # and the optimiser does better with it than with the extrema alone
    v = 1.1
    T = 0.8 * (T + 4) / (T.max() + 4) * 1.0645 * 36 / v  # a piston keeps it above the floor
    with_sh = optimize_line(line_problem(S, T, phi2_mm=36.0, v_scan_mm_s=v))
    paper_rule = DivisionOptions(shoulder_slope_ratio=0.0)
    without = optimize_line(line_problem(S, T, phi2_mm=36.0, v_scan_mm_s=v, division=paper_rule))
    assert with_sh.rmsd_s < without.rmsd_s
