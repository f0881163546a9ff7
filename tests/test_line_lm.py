"""The compiled Levenberg-Marquardt line solver (method ``"lm"``, :mod:`vsibf.line.lm`).

Its residual and Jacobian are the model's, bit for bit (the same kernels, called from
compiled code); its iteration keeps the box, never raises the objective, reaches a target
that a pattern makes, stops by the shared rules, and runs the same whether Python looks at
every iteration (a callback) or not.
"""

import dataclasses
import warnings

import numpy as np
import pytest

from vsibf.core import TABLE1
from vsibf.line import fig5_demo_target
from vsibf.line.lm import ALL_HELD, NO_DECREASE, STEP_TAKEN, CompiledLine
from vsibf.line.problem import DivisionOptions, LineModel, UnreachableTargetWarning, line_problem
from vsibf.line.solve import DEFAULT_METHOD, METHOD_OPTIONS, solve

S = np.arange(0.0, 300.5, 1.0)


@pytest.fixture(scope="module", params=[True, False], ids=["shifts", "no-shifts"])
def problem(request):
    div = None if request.param else DivisionOptions(shift_divisions=False)
    return line_problem(S, fig5_demo_target(S), phi2_mm=36.0, division=div)


def _inside(problem, seed):
    lo, hi = problem.pattern.bounds()
    return lo + np.random.default_rng(seed).uniform(0.2, 0.8, lo.size) * (hi - lo)


def test_lm_is_the_default_method():
    assert DEFAULT_METHOD == "lm"


@pytest.mark.parametrize("writable", [True, False])
def test_compiled_residual_and_jacobian_are_the_models_bit_for_bit(problem, writable):
    p = problem
    if not writable:  # a case's lines come with a read-only grid (numba compiles it apart)
        p = line_problem(S, fig5_demo_target(S), phi2_mm=36.0, division=None)
        p.s_mm.flags.writeable = False
    model = LineModel(p, cache_size=0)
    line = CompiledLine(model, METHOD_OPTIONS["lm"]["fd_step"])
    lo, hi = p.pattern.bounds()
    # Inside the box, and on its upper bound (the difference step turns into the box).
    for x in (_inside(p, 0), _inside(p, 1), hi.copy()):
        assert np.array_equal(line.residual(x), model.residual(x))
        assert np.array_equal(line.jacobian(x), model.jacobian(x, METHOD_OPTIONS["lm"]["fd_step"]))


def test_lm_reaches_a_target_a_pattern_makes_and_keeps_the_box(problem):
    # The target is the etching time of a pattern inside the box: RMSD 0 is reachable.
    x_star = _inside(problem, 2)
    target = LineModel(problem).etching_time(x_star)
    p = dataclasses.replace(problem, target_s=target)  # the same divisions, speed, box
    sol = solve(p, "lm")
    lo, hi = p.pattern.bounds()
    # every iterate stays bound_margin (scale units) inside the box
    pad = METHOD_OPTIONS["lm"]["bound_margin"] * p.pattern.scale()
    tol = 1e-12 * (hi - lo)
    assert np.all(sol.x >= np.minimum(lo + pad, hi) - tol)
    assert np.all(sol.x <= np.maximum(hi - pad, lo) + tol)
    # Measured: 1.9-2.0 % of the start's RMSD when the stall rule stops it (trf: 1.7-1.9 %);
    # 5 % is the bar.
    assert sol.fun < 0.05 * sol.initial_fun
    # The objective never rises (the best point is kept; the history is per iteration).
    h = np.asarray(sol.history["fun"])
    assert np.all(np.diff(h) <= 0)
    assert sol.trajectory.rmsd_s == pytest.approx(sol.fun, rel=1e-3)


def test_lm_is_no_worse_than_trf_on_the_fig5_target(problem):
    # Measured: lm 0.98x trf's RMSD over 40 lines of a member (0.62-1.39x line by line);
    # on this target lm/trf is 1.001-1.007; 10 % is the bar.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnreachableTargetWarning)
        lm, trf = solve(problem, "lm"), solve(problem, "trf")
    assert lm.fun <= 1.10 * trf.fun
    assert lm.fun < lm.initial_fun


def test_lm_at_an_exact_solution_takes_no_step():
    # Residual exactly zero at the start: no trial decreases it.
    p0 = line_problem(S, fig5_demo_target(S), phi2_mm=36.0)
    x_star = _inside(p0, 4)
    p = dataclasses.replace(p0, target_s=LineModel(p0).etching_time(x_star))
    line = CompiledLine(LineModel(p, cache_size=0), 1e-6)
    r = line.residual(x_star)
    assert not np.any(r)
    lo, hi = p.pattern.bounds()
    sc = p.pattern.scale()
    z = np.zeros(x_star.size)
    state = np.array([0.0, 1.0, 0.0])
    code = line.iterate(z, r, state, x_star, sc, (lo - x_star) / sc, (hi - x_star) / sc, 1e-8, 10)
    assert code == NO_DECREASE and not np.any(z)
    # solve stops after its first iteration (the RMSD is below any rmsd_tol) with RMSD 0.
    sol = solve(p, "lm", x0=x_star, options={"bound_margin": 1e-12})
    assert sol.nit == 1 and sol.fun == 0.0 and sol.status == 0


def test_compiled_iteration_status_codes(problem):
    model = LineModel(problem, cache_size=0)
    line = CompiledLine(model, 1e-6)
    x = _inside(problem, 5)
    sc = problem.pattern.scale()
    z = np.zeros(x.size)
    r = line.residual(x)
    # A box of zero width: every coordinate is held by its gradient.
    state = np.array([float(r @ r), 1.0, 0.0])
    assert line.iterate(z, r.copy(), state, x, sc, z, z, 1e-8, 10) == ALL_HELD
    # In the box: a step is taken, the cost falls, z stays in the box.
    lo, hi = problem.pattern.bounds()
    lz, uz = (lo - x) / sc, (hi - x) / sc
    cost0 = float(r @ r)
    state = np.array([cost0, 1.0, 0.0])
    n0 = model.n_evals
    assert line.iterate(z, r, state, x, sc, lz, uz, 1e-8, 10) == STEP_TAKEN
    assert state[0] < cost0 and np.all(z >= lz) and np.all(z <= uz)
    assert state[0] == pytest.approx(float(r @ r), rel=1e-12)
    assert model.n_evals - n0 == x.size + int(state[2])  # Jacobian columns plus trials


def test_lm_with_a_callback_gives_the_same_bits(problem):
    seen = []

    def watch(it, x, f):
        seen.append((it, f))

    a = solve(problem, "lm")
    b = solve(problem, "lm", callback=watch)
    assert np.array_equal(a.x, b.x) and a.nit == b.nit == len(seen)
    assert [f for _, f in seen] == list(a.history["fun"][1 : len(seen) + 1])


def test_lm_stops_on_callback_max_iter_and_max_evals(problem):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnreachableTargetWarning)
        stopped = solve(problem, "lm", callback=lambda it, x, f: it >= 3)
        assert stopped.status == 2 and stopped.nit == 3
        two = solve(problem, "lm", options={"max_iter": 2})
        assert two.nit == 2 and two.message == "reached max_iter=2"
        budget = solve(problem, "lm", options={"max_evals": 100})
        assert budget.message == "reached max_evals=100" and budget.nfev >= 100
        none = solve(problem, "lm", options={"max_iter": 0})
        assert none.nit == 0 and none.fun == none.initial_fun


@pytest.mark.parametrize(
    ("option", "value", "match"),
    [
        ("max_trials", 0, "max_trials"),
        ("ridge", -1.0, "ridge"),
        ("stall_iter", 0, "stall_iter"),
        ("snap", 0.1, "not an option of method='lm'"),
    ],
)
def test_lm_refuses_bad_options_before_solving(problem, option, value, match):
    with pytest.raises(ValueError, match=match):
        solve(problem, "lm", options={option: value})


def test_lm_keeps_the_motor_limits():
    lim = TABLE1.limits
    p = line_problem(S, fig5_demo_target(S), phi2_mm=36.0)
    traj = solve(p, "lm").trajectory
    assert traj.program.violations(lim) == []
    assert traj.phi1_mm.min() >= lim.phi_min_mm and traj.phi1_mm.max() <= lim.phi_max_mm
