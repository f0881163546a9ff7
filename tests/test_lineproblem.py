"""The line problem, its pattern and forward model, and the methods of ``solve``."""

import numpy as np
import pytest

from vsibf.core import TABLE1, etching_time, plateau_etching_time, shaped_trapezoid, trapezoid_shape
from vsibf.core.motion import timed_move
from vsibf.line import UnreachableTargetWarning, fig5_demo_target, optimize_line
from vsibf.line.problem import LineModel, line_problem
from vsibf.line.solve import METHODS, refine_start, solve

LIM = TABLE1.limits
S = np.arange(0.0, 300.5, 1.0)


@pytest.fixture(scope="module")
def problem():
    return line_problem(S, fig5_demo_target(S), phi2_mm=36.0)


def test_pattern_round_trip_and_bounds(problem):
    pat = problem.pattern
    m = pat.n_moves
    assert pat.size == 3 * m + 1 + (m - 1)  # apertures, two shapes per move, interior shifts
    A, sg, om, sh = np.linspace(5, 30, m + 1), np.full(m, 0.3), np.full(m, 0.7), np.ones(m - 1)
    parts = pat.unpack(pat.pack(A, sg, om, sh))
    for got, want in zip(
        (parts.aperture_mm, parts.sigma, parts.omega, parts.shift_s), (A, sg, om, sh)
    ):
        np.testing.assert_array_equal(got, want)
    lo, hi = pat.bounds()
    assert np.all(lo[pat.aperture_slice] == LIM.phi_min_mm)
    assert np.all(hi[pat.aperture_slice] == LIM.phi_max_mm)
    np.testing.assert_allclose(hi[pat.shift_slice], -lo[pat.shift_slice])
    with pytest.raises(ValueError, match="shape"):
        pat.unpack(np.zeros(pat.size + 1))


def test_every_pattern_in_the_box_is_a_feasible_trajectory(problem):
    rng = np.random.default_rng(5)
    lo, hi = problem.pattern.bounds()
    for _ in range(40):
        x = rng.uniform(lo, hi)
        prog = problem.program(x)
        assert prog.violations(LIM) == []
        mv = problem.moves(x)
        np.testing.assert_allclose(prog.moves[-1].t1_s, problem.duration_s, rtol=1e-12)
        np.testing.assert_allclose([m.duration_s for m in prog.moves], np.diff(mv.t_s), rtol=1e-9)
    # the corners too: slowest and fastest ramps, extreme shifts, apertures at the limits
    for x in (lo, hi, np.where(np.arange(lo.size) % 2, lo, hi)):
        assert problem.program(x).violations(LIM) == []


def test_shaped_trapezoid_is_feasible_timed_and_invertible():
    rng = np.random.default_rng(1)
    for _ in range(200):
        T = rng.uniform(5, 200)
        dmax = min(30 * T * T / 4, 600 * (T - 600 / 30)) if T > 40 else 30 * T * T / 4
        D = rng.uniform(0, min(0.999 * dmax, 33000.0))  # steps, within the aperture range
        sg, om = rng.uniform(0, 1, 2)
        v, a, d = shaped_trapezoid(D, T, sg, om, 600.0, 30.0)
        mv = timed_move(0.0, 3000.0, D, T, a, d)
        assert mv.duration_s == pytest.approx(T, rel=1e-9)
        assert mv.violations(LIM) == []
        assert float(v) == pytest.approx(mv.v_cruise_steps_s, rel=1e-9)
        if sg > 1e-3:
            s2, o2 = trapezoid_shape(D, T, a, d, 600.0, 30.0)
            assert (float(s2), float(o2)) == pytest.approx((sg, om), abs=1e-6)


def test_forward_model_is_pure_and_matches_the_etching_time(problem):
    lo, hi = problem.pattern.bounds()
    rng = np.random.default_rng(2)
    x1, x2 = rng.uniform(lo, hi), rng.uniform(lo, hi)
    m = LineModel(problem)
    a = m.etching_time(x1)
    m.etching_time(x2)
    np.testing.assert_array_equal(m.etching_time(x1), a)  # no state moved by x2
    np.testing.assert_array_equal(LineModel(problem).etching_time(x1), a)
    # the model's quadrature agrees with the independent one on the sampled program
    t = np.linspace(0, problem.duration_s, 6001)
    phi = problem.program(x1).sample(t)[0] * LIM.mm_per_step
    ref = etching_time(S, t, problem.center_mm(t), phi, phi2=36.0, phi0=36.0)
    np.testing.assert_allclose(a, ref, rtol=2e-5, atol=1e-6)


def test_jacobian_matches_central_differences(problem):
    m = LineModel(problem)
    x = refine_start(m, problem.initial_pattern(), 4)
    lo, hi = problem.pattern.bounds()
    x = np.clip(x, lo + 0.01, hi - 0.01)
    J = m.jacobian(x)
    sc = problem.pattern.scale()
    for j in range(x.size):
        h = 1e-4 * sc[j]
        y1, y2 = x.copy(), x.copy()
        y1[j] += h
        y2[j] -= h
        fd = (m.residual(y1) - m.residual(y2)) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-3, atol=1e-4 * np.abs(fd).max() + 1e-9)


def test_solve_result_has_scipy_fields_and_a_checked_trajectory(problem):
    sol = solve(problem)
    for key in ("x", "fun", "nit", "nfev", "success", "status", "message"):
        assert key in sol
    assert sol.success and sol.status == 0 and sol.nit == sol.n_iter and sol.nfev == sol.n_evals
    tr = sol.trajectory
    assert tr.program.violations(LIM) == []
    again = etching_time(tr.s_mm, tr.t_s, tr.center_mm, tr.phi1_mm, phi2=36.0, phi0=36.0)
    np.testing.assert_array_equal(tr.etching_time_s, again)
    assert tr.search.fun == pytest.approx(tr.rmsd_s, rel=1e-3)
    np.testing.assert_array_equal(tr.search.x, sol.x)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_improves_the_start_within_its_budget(problem, method):
    sol = solve(problem, method, options={"max_evals": 400})
    assert sol.fun < sol.initial_fun
    assert sol.trajectory.program.violations(LIM) == []
    assert np.all(np.diff(sol.history["fun"]) <= 1e-15)
    assert sol.method == method


def test_paper_pattern_search_reproduces_fig5_and_the_default_needs_a_fifth_of_it(problem):
    gps = solve(problem, "gps")  # Table 1: 240 iterations
    assert gps.trajectory.relative_rmsd < 0.02  # fig. 5 quality (committed table: 1.63 %)
    assert "mesh_size" in gps.history and gps.nit <= TABLE1.n_iter_max
    default = solve(problem)
    assert default.trajectory.rmsd_s <= gps.trajectory.rmsd_s
    assert default.nfev * 5 <= gps.nfev


def test_options_are_checked(problem):
    with pytest.raises(ValueError, match="method must be one of"):
        solve(problem, "bfgs")
    with pytest.raises(ValueError, match=r"options\['mesh_tol'\] is not an option of method='trf'"):
        solve(problem, "trf", options={"mesh_tol": 1e-3})
    with pytest.raises(ValueError, match="search=None applies to method='gps' only"):
        optimize_line(problem, search=None, method="trf")
    # a call written for the pattern search still gets it
    tr = optimize_line(problem, poll_basis="n+1", max_iter=3)
    assert tr.search.method == "gps" and "mesh_size" in tr.search.history
    with pytest.raises(ValueError, match="max_evals"):
        solve(problem, options={"max_evals": 0})


def test_floor_is_checked_like_the_ceiling():
    v, phi2 = 1.0, 24.0
    floor = plateau_etching_time(LIM.phi_min_mm, phi2, 36.0, v)
    # issue 10: a flat target below the smallest aperture's reach was over-etched 68x
    with pytest.raises(ValueError, match="shallower everywhere than the smallest aperture"):
        line_problem(np.arange(76.0), np.full(76, 0.00255), v_scan_mm_s=v, phi2_mm=phi2)
    T = np.full(S.size, 4 * floor)
    T[100:110] = 0.5 * floor
    with pytest.warns(UnreachableTargetWarning, match="over-etched"):
        line_problem(S, T, v_scan_mm_s=v, phi2_mm=phi2)


def test_a_flat_unreachable_target_warns_against_its_level():
    # Range 0 used to skip the warning: a flat target at 1.5x the floor with a huge margin
    # is fine, but one the run-out cannot reach flatly is reported.
    v, phi2 = 1.0, 24.0
    T = np.full(S.size, 1.02 * plateau_etching_time(LIM.phi_min_mm, phi2, 36.0, v))
    line = line_problem(S, T, phi2_mm=phi2, v_scan_mm_s=v, margin_mm=2.0)
    tr = optimize_line(line, max_iter=3)
    assert np.isfinite(tr.relative_rmsd)
    with pytest.warns(UnreachableTargetWarning, match="of the target's level"):
        optimize_line(line, max_iter=3, warn_relative_rmsd=0.0)


def test_absurd_sizes_are_refused_before_optimising(problem):
    T = fig5_demo_target(S)
    with pytest.raises(ValueError, match="dt_out_s=1e-07 .* output samples"):
        optimize_line(problem, dt_out_s=1e-7)
    with pytest.raises(ValueError, match="node_spacing_mm=1e-05 .* quadrature nodes"):
        line_problem(S, T, phi2_mm=36.0, node_spacing_mm=1e-5)
