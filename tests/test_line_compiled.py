"""The line optimiser's compiled paths give the bits of the array formulas they replace.

Each fast path (the compiled moves of a pattern, the memo-free etching time, the chain
positions that copy unchanged moves, the target spline built from a kept system, the
optimisation of repeated line jobs once) is compared with the slow reference it replaced,
with ``np.array_equal``: a last-bit change would move the optimiser's path and every
number downstream.
"""

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from vsibf.core import TABLE1, motion
from vsibf.line import fig5_demo_target
from vsibf.line.problem import _REACH_FRACTION, LineModel, LineMoves, line_problem
from vsibf.line.scurve import target_spline
from vsibf.pipeline.linejobs import InlineExecutor, LineJob, optimize_lines

LIM = TABLE1.limits
S = np.arange(0.0, 300.5, 1.0)


@pytest.fixture(scope="module", params=[True, False], ids=["shifts", "no-shifts"])
def problem(request):
    from vsibf.line.problem import DivisionOptions

    div = None if request.param else DivisionOptions(shift_divisions=False)
    p = line_problem(S, fig5_demo_target(S), phi2_mm=36.0, division=div)
    assert p.pattern.shifts is request.param
    return p


def _patterns(problem, n=200, seed=3):
    """Random patterns around the box (some outside it: the clip and the projection act)."""
    lo, hi = problem.pattern.bounds()
    rng = np.random.default_rng(seed)
    span = hi - lo
    return lo - 0.1 * span + rng.uniform(size=(n, lo.size)) * 1.2 * span


def _moves_reference(p, x) -> LineMoves:
    """LineProblem.moves as array formulas (the code the compiled kernel replaced)."""
    lim, pat = p.limits, p.pattern
    t = np.broadcast_to(p.division_t_s, x.shape[:-1] + (pat.n_moves + 1,)).copy()
    if pat.shifts:
        t[..., 1:-1] += x[..., pat.shift_slice]
    tau = np.diff(t, axis=-1)
    v_max, a_max = lim.v_max_steps_s, lim.a_max_steps_s2
    longest = np.where(
        tau <= 2 * v_max / a_max, a_max * tau * tau / 4, v_max * (tau - v_max / a_max)
    )
    reach = _REACH_FRACTION * longest * lim.mm_per_step
    A = np.clip(x[..., pat.aperture_slice], lim.phi_min_mm, lim.phi_max_mm).copy()
    for i in range(pat.n_moves):  # in scan order, each step into its move's reach
        step = A[..., i + 1] - A[..., i]
        A[..., i + 1] = np.where(
            step > reach[..., i],
            A[..., i] + reach[..., i],
            np.where(step < -reach[..., i], A[..., i] - reach[..., i], A[..., i + 1]),
        )
    v, acc, dec = motion.shaped_trapezoid(
        np.diff(A, axis=-1) / lim.mm_per_step,
        tau,
        x[..., pat.sigma_slice],
        x[..., pat.omega_slice],
        lim.v_max_steps_s,
        lim.a_max_steps_s2,
    )
    return LineMoves(A, t, v, acc, dec)


def test_compiled_moves_are_the_array_formulas(problem):
    X = _patterns(problem)
    for x in (X[0], X, X.reshape(4, 50, -1)):  # one pattern, a batch, a 2-D batch
        got, want = problem.moves(x), _moves_reference(problem, x)
        for name in ("aperture_mm", "t_s", "v_steps_s", "accel_steps_s2", "decel_steps_s2"):
            a, b = getattr(got, name), getattr(want, name)
            assert a.shape == b.shape, name
            assert np.array_equal(a, b), name
    # The reach binds on some of these patterns (else the projection went untested).
    A = problem.moves(X).aperture_mm
    clipped = np.clip(X[:, problem.pattern.aperture_slice], LIM.phi_min_mm, LIM.phi_max_mm)
    assert np.any(A != clipped)


def test_uncached_etching_time_is_the_memoised_sum(problem):
    cached, direct = LineModel(problem), LineModel(problem, cache_size=0)
    X = _patterns(problem, n=40)
    # Holds (equal apertures) take the hold branch of both paths.
    X[:5, 1] = X[:5, 0] = LIM.phi_max_mm
    for x in X:
        assert np.array_equal(direct.etching_time(x), cached.etching_time(x))
    assert direct.n_evals == cached.n_evals == len(X)
    assert len(direct._cache) == 0


def test_chain_positions_copy_only_moves_equal_to_the_first_chain(problem):
    # A Jacobian-like batch: row 0 and rows that perturb one coordinate each (a shift moves
    # division times, so nodes change move).  Every row must equal its own chain evaluated
    # alone (a batch of one copies nothing).
    x = _patterns(problem, n=1)[0]
    h = 1e-6 * problem.pattern.scale()
    mv = problem.moves(x[None, :] + np.vstack([0 * h, np.diag(h)]))
    model = LineModel(problem)
    together = model.node_apertures(mv)
    for b in range(together.shape[0]):
        one = LineMoves(*(getattr(mv, f)[b : b + 1] for f in LineMoves.__dataclass_fields__))
        assert np.array_equal(together[b], model.node_apertures(one)[0]), b


@pytest.mark.parametrize("n", [5, 57, 301])
def test_target_spline_is_scipys_smoothing_spline_bit_for_bit(n):
    rng = np.random.default_rng(n)
    x = np.sort(rng.uniform(-150.0, 150.0, n)) if n != 301 else np.linspace(-150, 150, n)
    for lam in (0.0, 2.03, 1e4):
        y = rng.normal(size=n)
        want = make_smoothing_spline(x, y, lam=lam)
        for _ in range(2):  # built, then from the kept system
            got = target_spline(x, y, lam)
            assert np.array_equal(got.t, want.t) and np.array_equal(got.c, want.c)
            assert got.k == want.k == 3


def _counting_optimizer(calls):
    def opt(s_mm, target, **kw):
        calls.append(kw["start_mm"])
        return float(np.sum(target)) + kw["start_mm"]

    return opt


def test_repeated_line_jobs_are_optimised_once_and_share_the_result():
    s = np.arange(10.0)
    base = dict(phi2_mm=24.0, v_scan_mm_s=2.0, end_mm=10.0, direction=1)
    jobs = [
        LineJob((0, 0), s, np.ones(10), start_mm=0.0, **base),
        LineJob((0, 1), s, np.ones(10) * 2, start_mm=0.0, **base),
        LineJob((0, 2), s.copy(), np.ones(10), start_mm=0.0, **base),  # = line 0
        LineJob((0, 3), s, np.ones(10), start_mm=1.0, **base),  # another scan
    ]
    calls: list = []
    out = optimize_lines(
        jobs, optimizer=_counting_optimizer(calls), executor=InlineExecutor(), progress=False
    )
    assert len(calls) == 3
    assert out == {(0, 0): 10.0, (0, 1): 20.0, (0, 2): 10.0, (0, 3): 11.0}


def test_target_spline_keeps_a_bounded_number_of_systems_and_is_thread_safe():
    import concurrent.futures as cf

    from vsibf.line import scurve

    rng = np.random.default_rng(7)
    grids = [np.linspace(0.0, 100.0 + k, 40 + k) for k in range(scurve.SPLINE_SYSTEMS_KEPT + 9)]
    ys = [rng.normal(size=g.size) for g in grids]
    want = [make_smoothing_spline(g, y, lam=3.0).c for g, y in zip(grids, ys)]
    with cf.ThreadPoolExecutor(4) as ex:  # more grids than are kept, on threads, twice
        got = list(
            ex.map(lambda gy: target_spline(gy[0], gy[1], 3.0).c, zip(grids + grids, ys + ys))
        )
    assert all(np.array_equal(a, b) for a, b in zip(got, want + want))
    assert len(scurve._SYSTEMS) <= scurve.SPLINE_SYSTEMS_KEPT


def test_chain_positions_copy_nothing_across_moved_division_times():
    # Row 1 moves the first interior division time only: its moves have the first row's
    # positions and ramps, but other times (the first move, still under way at 10 s, goes on
    # to 12 s), so nodes change move and must be recomputed; row 2 moves the chain's end.
    t = np.linspace(-1.0, 31.0, 641)
    td = np.array([[0.0, 10.0, 20.0, 30.0], [0.0, 12.0, 20.0, 30.0], [0.0, 10.0, 20.0, 31.0]])
    xd = np.array([100.0, 400.0, 400.0, 50.0])
    v, acc, dec = (
        np.array([28.0, 0.0, 40.0]),
        np.array([30.0, 30.0, 20.0]),
        np.array([15.0, 30.0, 20.0]),
    )
    together = motion.chain_positions(t, td, xd, v, acc, dec)
    for b in range(td.shape[0]):
        assert np.array_equal(together[b], motion.chain_positions(t, td[b], xd, v, acc, dec)), b
    assert not np.array_equal(together[1], together[0])


def _late_first_warns(s_mm, target, **kw):
    # The first line finishes last; each line warns with its target level.
    import time
    import warnings

    level = float(target[0])
    time.sleep(0.6 if level == 1.0 else 0.0)
    warnings.warn(f"line at level {level:g}", UserWarning, stacklevel=1)
    return level


def test_line_warnings_are_shown_in_job_order_whatever_finishes_first():
    import concurrent.futures as cf
    import multiprocessing
    import warnings

    s = np.arange(10.0)
    base = dict(phi2_mm=24.0, v_scan_mm_s=2.0, end_mm=10.0, direction=1, start_mm=0.0)
    jobs = [LineJob((0, i), s, np.full(10, float(i + 1)), **base) for i in range(3)]
    ctx = multiprocessing.get_context("fork")
    with cf.ProcessPoolExecutor(2, mp_context=ctx) as ex, warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out = optimize_lines(jobs, optimizer=_late_first_warns, executor=ex, progress=False)
    assert out == {(0, 0): 1.0, (0, 1): 2.0, (0, 2): 3.0}
    shown = [str(x.message) for x in w if x.category is UserWarning]
    assert shown == ["line at level 1", "line at level 2", "line at level 3"]
