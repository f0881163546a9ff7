"""1-D variable-spot trajectory optimisation (paper sec. 4.2, figs 5 and 6).

The beam scans a line at constant speed while the diaphragm motor runs one rest-to-rest
trapezoid per S-curve of the target etching-time spline (the S-curve transformation).
:func:`vsibf.line.problem.line_problem` describes the line (target, spline, division
points, limits, speed, ends) and the pattern; :func:`solve` minimises the RMSD (s)
between the computed and the target etching time over the pattern with one of
:data:`METHODS`:

``"lm"`` (default)
    A bounded Levenberg-Marquardt iteration compiled whole (:mod:`vsibf.line.lm`): the
    same residual vector, Jacobian, ridge, start and stopping rules as ``"trf"``, its
    step from the eigendecomposition of the normal matrix within a trust region.  It
    starts from the analytic start (the plateau inversion
    ``T ~ 1.0645 phi1^2 phi2 / (phi0^2 v)`` along the path, refined at the division
    points: :func:`refine_start`) and stops when the RMSD falls by less than
    ``stall_tol`` over ``stall_iter`` iterations.  Chosen by measurement (issue 19):
    ``benchmarks/bench_member.py`` prints a robustness member 1.6x cheaper than with
    ``"trf"``, its rows 0.97-0.99x trf's centre RMS; ``benchmarks/bench_line.py`` prints
    every method on the 1-D targets.
``"trf"``
    :func:`scipy.optimize.least_squares` (trust-region reflective, bounded) on the
    residual vector (the default until issue 19).  Its Jacobian is the chain rule
    through the apertures at the quadrature nodes: analytic in the Gaussian, a forward
    difference of the kinematics alone for all coordinates at once
    (:meth:`vsibf.line.problem.LineModel.jacobian`), so one costs about two
    evaluations.  About ten times faster than the pattern search before issue 9, at a
    lower RMSD on every 1-D target; about half of its time is scipy's own iteration (an
    SVD and Python per step), which ``"lm"`` compiles away.
``"gps"``
    The paper's generalized pattern search (:mod:`vsibf.line.patternsearch`), Table 1's
    ``N_iter,max = 240`` iterations.
``"powell"``, ``"nelder-mead"``
    :func:`scipy.optimize.minimize` on the RMSD with the pattern's bounds (peers for the
    benchmark).

Every pattern in the box is a feasible trajectory (see :mod:`vsibf.line.problem`), so
each method only needs the bounds; the returned program is checked against the limits,
and the reported ``etching_time_s`` is recomputed with :func:`vsibf.core.etching.etching_time`
from the returned, finely sampled trajectory.  :func:`optimize_line` is :func:`solve` with
the method's keywords spelled out, returning the trajectory (the form used throughout the
compendium): ``optimize_line(line_problem(s_mm, target_s, phi2_mm=...), max_iter=...)``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import OptimizeResult

from ..core.etching import etching_time
from ..core.motion import MachineLimits, MotorProgram
from ..core.parameters import TABLE1
from ..core.validation import as_float_array, check_choice, check_int, check_scalar
from .lm import ALL_HELD, NO_DECREASE, CompiledLine
from .patternsearch import pattern_search
from .problem import (
    MAX_LINE_SAMPLES,
    DivisionOptions,
    LineModel,
    LineProblem,
    UnreachableTargetWarning,
    aperture_guess_mm,
    line_problem,
)

#: Optimisation methods of :func:`solve`.
METHODS = ("trf", "lm", "gps", "powell", "nelder-mead")
#: The default method (chosen by measurement, see ``benchmarks/bench_line.py``).
DEFAULT_METHOD = "lm"

#: The options ``"trf"`` and ``"lm"`` share (the same problem, start and stopping rules).
_LEAST_SQUARES_OPTIONS: dict = {
    "max_iter": TABLE1.n_iter_max,
    "max_evals": None,
    "fd_step": 1e-6,
    "bound_margin": 0.01,
    "stall_iter": 5,
    "stall_tol": 1e-2,
    "rmsd_tol": 1e-3,
    "ridge": 1e-4,
}

#: Options of each method and their defaults (``max_iter``: Table 1's ``N_iter,max``).
METHOD_OPTIONS: dict[str, dict] = {
    "trf": {
        **_LEAST_SQUARES_OPTIONS,
        "ftol": 1e-6,
        "xtol": 1e-6,
        "gtol": 1e-8,
        "x_scale": 1.0,
        "snap": 0.05,
        "max_rounds": 1,
        "jacobian": "model",
    },
    "lm": {**_LEAST_SQUARES_OPTIONS, "max_trials": 10},
    "gps": {
        "max_iter": TABLE1.n_iter_max,
        "max_evals": None,
        "search": "sweep",
        "poll_basis": "2n",
        "mesh_tol": 1e-3,
        "mesh_size": 1.0,
        "max_mesh_size": 2.0,
    },
    "powell": {"max_iter": TABLE1.n_iter_max, "max_evals": None, "xtol": 1e-4, "ftol": 1e-6},
    "nelder-mead": {"max_iter": None, "max_evals": None, "xatol": 1e-4, "fatol": 1e-6},
}

__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "METHOD_OPTIONS",
    "DivisionOptions",
    "LineProblem",
    "LineSolution",
    "LineTrajectory",
    "UnreachableTargetWarning",
    "aperture_guess_mm",
    "line_problem",
    "optimize_line",
    "solve",
]


@dataclass
class LineTrajectory:
    """The diaphragm trajectory of one scan line (result of :func:`solve`).

    Attributes
    ----------
    s_mm, target_etching_time_s : numpy.ndarray
        Target grid (mm) and target etching time (s).
    etching_time_s : numpy.ndarray
        Etching time (s) on ``s_mm`` computed from exactly ``(t_s, center_mm, phi1_mm)``.
    rmsd_s : float
        RMSD of ``etching_time_s`` against the target, s.
    t_s, center_mm, phi1_mm : numpy.ndarray
        The trajectory sampled every ``dt_out_s`` (s, mm, mm).
    v_scan_mm_s : float
        Constant scan speed, mm/s.
    phi2_mm, phi0_mm : float
        Fixed transverse aperture and largest aperture, mm.
    limits : MachineLimits
        The limits it respects.
    program : MotorProgram
        The chain of trapezoids in steps, steps/s, steps/s^2 (what a controller runs).
    division_center_mm, division_t_s, division_phi1_mm : numpy.ndarray
        Division points (ends included): beam position (mm), time (s), aperture (mm).
    start_mm, end_mm : float
        Where the beam centre starts and ends, mm.
    direction : int
        +1 (towards increasing s) or -1.
    history : numpy.ndarray
        Objective (RMSD, s) per iteration, index 0 = start.
    search : scipy.optimize.OptimizeResult
        The optimiser's record (:class:`LineSolution` without the trajectory): ``x``,
        ``fun``, ``nit``/``n_iter``, ``nfev``/``n_evals``, ``message``, ``history``...
    initial_rmsd_s : float
        RMSD of the starting pattern (forward model), s.
    stationary_s_mm : numpy.ndarray
        The target spline's division points (extrema, shoulders) that defined the S-curves,
        mm.
    cutoff_fwhm : float
        The Gaussian cutoff (apertures) ``etching_time_s`` was computed with (NaN: unknown).
    """

    s_mm: np.ndarray
    target_etching_time_s: np.ndarray
    etching_time_s: np.ndarray
    rmsd_s: float
    t_s: np.ndarray
    center_mm: np.ndarray
    phi1_mm: np.ndarray
    v_scan_mm_s: float
    phi2_mm: float
    phi0_mm: float
    limits: MachineLimits
    program: MotorProgram
    division_center_mm: np.ndarray
    division_t_s: np.ndarray
    division_phi1_mm: np.ndarray
    start_mm: float
    end_mm: float
    direction: int
    history: np.ndarray
    search: OptimizeResult = field(repr=False)
    initial_rmsd_s: float = float("nan")
    stationary_s_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cutoff_fwhm: float = float("nan")

    @property
    def path_length_mm(self) -> float:
        """Length of the scan path, mm."""
        return abs(self.end_mm - self.start_mm)

    @property
    def duration_s(self) -> float:
        """Scan time of the line, s."""
        return self.path_length_mm / self.v_scan_mm_s

    @property
    def residual_s(self) -> np.ndarray:
        """Target minus computed etching time on ``s_mm``, s."""
        return self.target_etching_time_s - self.etching_time_s

    @property
    def relative_rmsd(self) -> float:
        """RMSD as a fraction of the target's range; of its level for a flat target."""
        return self.rmsd_s / _target_span(self.target_etching_time_s)


def _target_span(T: np.ndarray) -> float:
    """The target's range, or its (positive) level when it is flat, s."""
    span = float(np.ptp(T))
    return span if span > 0 else float(np.max(T))


class LineSolution(OptimizeResult):
    """Result of :func:`solve`: scipy's ``OptimizeResult`` fields plus the trajectory.

    Keys (also attributes): ``x`` (pattern), ``fun`` (RMSD of the forward model, s),
    ``nit``, ``nfev`` (trajectories evaluated, Jacobian columns included), ``success``,
    ``status`` (0 converged, 1 iteration or evaluation limit, 2 stopped by the
    callback), ``message``, ``method``, ``history`` (dict of per-iteration arrays:
    ``fun`` and ``n_evals``; GPS adds ``mesh_size``), ``initial_fun`` (s), ``n_iter``,
    ``n_evals`` and ``converged`` (aliases of ``nit``, ``nfev`` and ``success``, the names
    of :class:`vsibf.line.patternsearch.PatternSearchResult`; GPS also gives the final
    ``mesh_size`` and ``n_cache_hits``), and ``trajectory`` (:class:`LineTrajectory`,
    checked against the limits).
    """


# --------------------------------------------------------------------------- start


def refine_start(model: LineModel, x0: np.ndarray, n_iter: int) -> np.ndarray:
    """Fixed-point correction of the starting division apertures.

    ``T ~ phi^2`` locally, so ``A <- A * sqrt(T_target / T_computed)`` at the division
    points undoes most of the blur of the plateau guess; each step is made feasible
    (:meth:`LineProblem.moves`) and kept only if the RMSD falls.
    """
    p = model.problem
    lim = p.limits
    # Divisions outside the target (run-in/run-out ends) follow the nearest target end.
    probe = np.clip(p.division_center_mm, p.s_mm[0], p.s_mm[-1])
    tgt = np.interp(probe, p.s_mm, p.target_s)
    best_x, best_f = x0, model.rmsd(x0)
    for _ in range(n_iter):
        got = np.interp(probe, p.s_mm, model.etching_time(best_x))
        ratio = np.sqrt(np.clip(tgt / np.maximum(got, 1e-12), 0.25, 4.0))
        A = np.clip(p.moves(best_x).aperture_mm * ratio, lim.phi_min_mm, lim.phi_max_mm)
        x = p.with_apertures(best_x, p.moves(p.with_apertures(best_x, A)).aperture_mm)
        f = model.rmsd(x)
        if not f < best_f:
            break
        best_x, best_f = x, f
    return best_x


# --------------------------------------------------------------------------- methods


class _Tracker:
    """Best pattern seen and the per-iteration history (shared by the scipy methods)."""

    def __init__(self, model: LineModel, x0: np.ndarray, f0: float, callback):
        self.model, self.callback = model, callback
        self.best_x, self.best_f = x0.copy(), f0
        self.fun, self.n_evals = [f0], [model.n_evals]

    def objective(self, x: np.ndarray) -> float:
        f = self.model.rmsd(x)
        if f < self.best_f:
            self.best_x, self.best_f = np.array(x, dtype=float), f
        return f

    def end_iteration(self) -> bool:
        self.fun.append(self.best_f)
        self.n_evals.append(self.model.n_evals)
        it = len(self.fun) - 1
        return bool(self.callback is not None and self.callback(it, self.best_x, self.best_f))

    def history(self) -> dict:
        return {"fun": np.asarray(self.fun), "n_evals": np.asarray(self.n_evals)}


def _nothing_asked(model, opts) -> bool:
    """No iteration is allowed (``max_iter=0``, or ``max_evals`` already spent)."""
    max_evals = opts["max_evals"]
    return opts["max_iter"] == 0 or (max_evals is not None and model.n_evals >= max_evals)


def _status(why: str) -> int:
    """Status of a stop: 0 converged, 1 a limit reached, 2 stopped by the callback."""
    return 2 if why == "stopped by callback" else (0 if why.startswith("converged") else 1)


def _stop_reason(tr, model, opts, round_start=0):
    """Why the trf or lm iteration should stop after this iteration (None: go on), and
    whether it stalled (the shared rules of :func:`_run_trf` and :func:`_run_lm`)."""
    it = len(tr.fun) - 1
    since = len(tr.fun) - round_start
    max_evals, max_iter = opts["max_evals"], opts["max_iter"]
    stall_iter, stall_tol = opts["stall_iter"], opts["stall_tol"]
    if tr.end_iteration():
        return "stopped by callback", False
    if max_iter is not None and it + 1 >= max_iter:
        return f"reached max_iter={max_iter}", False
    if max_evals is not None and model.n_evals >= max_evals:
        return f"reached max_evals={max_evals}", False
    if tr.best_f <= opts["rmsd_tol"] * _target_span(model.target):
        return f"converged: RMSD below rmsd_tol={opts['rmsd_tol']:g} of the target's range", False
    if since > stall_iter and tr.fun[-1] > (1 - stall_tol) * tr.fun[-1 - stall_iter]:
        return (
            f"converged: RMSD fell by less than {100 * stall_tol:g} % over {stall_iter} iterations"
        ), True
    return None, False


def _run_trf(model, x0, lower, upper, scale, opts, callback):
    """Bounded least squares (trf), in one or more rounds.

    A round ends when the RMSD stalls (``stall_tol`` over ``stall_iter`` iterations) or
    scipy's tolerances are met.  trf approaches an optimum that lies on a bound (a ramp
    as slow as the limits allow, an aperture at phi_max) only geometrically, each step a
    fraction of the remaining distance; with ``max_rounds > 1`` (default 1: measured on
    21 lines of case 2, four rounds cost 1.5 x the time for 2 % lower line RMSD)
    coordinates within ``snap`` of a bound whose gradient points out of the box are put
    on it and frozen, and the next round optimises the others.
    """
    from scipy.optimize import least_squares

    tr = _Tracker(model, x0, model.rmsd(x0), callback)
    # Start a hair inside the box: trf's scaling shrinks the steps of coordinates that
    # sit on a bound to nothing, and it would stop at once (an aperture at phi_max, a
    # shape number at 0 or 1 are common starts).
    pad = opts["bound_margin"] * scale
    x = np.clip(x0, np.minimum(lower + pad, upper), np.maximum(upper - pad, lower))
    n = model.target.size
    state = {"why": None, "round_start": 0}
    ridge = opts["ridge"]

    def on_iteration(intermediate_result):
        # least_squares stops on StopIteration (a returned True is ignored).
        why, stalled = _stop_reason(tr, model, opts, state["round_start"])
        if stalled:
            state["stalled"] = why
            raise StopIteration  # this round has stalled; snap to the bounds and go on
        if why is not None:
            state["why"] = why
            raise StopIteration

    if _nothing_asked(model, opts):
        return tr, 1, "no iterations asked for (max_iter=0)"
    free = np.ones(x.size, dtype=bool)
    message = "converged"
    for _ in range(opts["max_rounds"]):
        idx = np.flatnonzero(free)
        if idx.size == 0:
            break
        base, sc = x.copy(), scale[idx]
        state["round_start"] = len(tr.fun)

        # The offset from the round's start in units of the pattern's scale: trf's first
        # trust region is then one unit (1 mm of aperture), not the size of x, so it
        # refines the start instead of jumping to another basin.
        def to_x(z, base=base, idx=idx, sc=sc):
            y = base.copy()
            y[idx] += z * sc
            return y

        # A faint ridge on the offset (``ridge * z`` appended to the residuals): a
        # coordinate that cannot change the trajectory (the shape of a hold, whose
        # apertures are equal, e.g. both at phi_max) would give an exactly zero Jacobian
        # column, which slows LAPACK's SVD a hundredfold and leaves it adrift; the ridge
        # keeps it where it is.  Its share of the cost is ~1e-6.
        def residual(z, to_x=to_x):
            y = to_x(z)
            r = model.residual(y)
            f = math.sqrt(float(np.dot(r, r)) / n)
            if f < tr.best_f:
                tr.best_x, tr.best_f = y, f
            return np.concatenate([r, ridge * z])

        def jac(z, to_x=to_x, idx=idx, sc=sc):
            J = model.jacobian(to_x(z), opts["fd_step"])[:, idx] * sc
            return np.vstack([J, ridge * np.eye(z.size)])

        res = least_squares(
            residual,
            np.zeros(idx.size),
            jac=jac if opts["jacobian"] == "model" else "2-point",
            bounds=((lower[idx] - base[idx]) / sc, (upper[idx] - base[idx]) / sc),
            method="trf",
            x_scale=opts["x_scale"],
            ftol=opts["ftol"],
            xtol=opts["xtol"],
            gtol=opts["gtol"],
            callback=on_iteration,
        )
        x = tr.best_x
        message = str(res.message) if res.status > 0 else state.get("stalled", str(res.message))
        if state["why"] is not None:
            break
        # Active set: free coordinates next to a bound that the gradient pushes against.
        g = model.jacobian(x, opts["fd_step"]).T @ model.residual(x)
        near_lo = free & (x - lower <= opts["snap"] * scale) & (g > 0)
        near_hi = free & (upper - x <= opts["snap"] * scale) & (g < 0)
        if not np.any(near_lo | near_hi):
            break
        y = np.where(near_lo, lower, np.where(near_hi, upper, x))
        fy = model.rmsd(y)
        if fy <= tr.best_f:
            tr.best_x, tr.best_f = y, fy
        x = tr.best_x
        free &= ~(near_lo | near_hi)
    why = state["why"]
    if why is not None:
        return tr, _status(why), why
    return tr, 0, message


def _run_lm(model, x0, lower, upper, scale, opts, callback):
    """Bounded Levenberg-Marquardt, one compiled call per iteration (:mod:`vsibf.line.lm`).

    The trf method's problem (offset from a start a hair inside the box, in units of the
    pattern's scale, with the faint ridge) and stopping rules; the iteration is
    :func:`vsibf.line.lm._iteration`, its first trust radius one unit (1 mm of aperture).
    Its box is the pattern's shrunk by ``bound_margin`` (scale units) on every side, as
    trf's strictly feasible iterates never reach a bound either; a projected step would
    otherwise put coordinates exactly on one (a ramp at ``a_max``, a move without cruise).
    """
    line = CompiledLine(model, opts["fd_step"])
    tr = _Tracker(model, x0, model.rmsd(x0), callback)
    if _nothing_asked(model, opts):
        return tr, 1, "no iterations asked for (max_iter=0)"
    pad = opts["bound_margin"] * scale
    lo_in, hi_in = np.minimum(lower + pad, upper), np.maximum(upper - pad, lower)
    base = np.clip(x0, lo_in, hi_in)
    lz, uz = (lo_in - base) / scale, (hi_in - base) / scale
    z = np.zeros(base.size)
    r = line.residual(base)
    n = r.size
    state = np.array([float(np.dot(r, r)), 1.0, 0.0])
    if math.sqrt(state[0] / n) < tr.best_f:
        tr.best_x, tr.best_f = base.copy(), math.sqrt(state[0] / n)
    ridge2 = float(opts["ridge"]) ** 2
    while True:
        code = line.iterate(z, r, state, base, scale, lz, uz, ridge2, opts["max_trials"])
        f = math.sqrt(state[0] / n)
        if f < tr.best_f:
            tr.best_x, tr.best_f = base + z * scale, f
        why, _ = _stop_reason(tr, model, opts)
        if why is None and code == NO_DECREASE:
            why = "converged: no trial step decreased the residual"
        elif why is None and code == ALL_HELD:
            why = "converged: every coordinate held at a bound by its gradient"
        if why is not None:
            return tr, _status(why), why


def _run_minimize(model, x0, lower, upper, scale, opts, callback, method):
    from scipy.optimize import Bounds, minimize

    # Optimise in units of the pattern's scale so that one step size fits all coordinates.
    tr = _Tracker(model, x0, model.rmsd(x0), callback)
    stop = {"why": None}
    max_evals = opts["max_evals"]

    def fun(z):
        if max_evals is not None and model.n_evals >= max_evals:
            stop["why"] = f"reached max_evals={max_evals}"
            raise StopIteration
        return tr.objective(z * scale)

    def on_iteration(intermediate_result):
        if tr.end_iteration():
            stop["why"] = "stopped by callback"
            raise StopIteration

    if method == "powell":
        options = {"xtol": opts["xtol"], "ftol": opts["ftol"]}
    else:
        options = {"xatol": opts["xatol"], "fatol": opts["fatol"], "adaptive": True}
    if opts["max_iter"] is not None:
        options["maxiter"] = opts["max_iter"]
    if max_evals is not None:
        options["maxfev"] = max_evals
    try:
        res = minimize(
            fun,
            x0 / scale,
            method="Powell" if method == "powell" else "Nelder-Mead",
            bounds=Bounds(lower / scale, upper / scale),
            options=options,
            callback=on_iteration,
        )
        message, status = str(res.message), (0 if res.success else 1)
    except StopIteration:
        message, status = stop["why"], 1
    if stop["why"] == "stopped by callback":
        status, message = 2, stop["why"]
    return tr, status, message


def _run_gps(model, x0, lower, upper, scale, opts, callback):
    def cb(it, x, fx, delta):
        return callback(it, x, fx) if callback is not None else None

    res = pattern_search(
        model.rmsd,
        x0,
        lower=lower,
        upper=upper,
        scale=scale,
        mesh_size=opts["mesh_size"],
        max_mesh_size=opts["max_mesh_size"],
        mesh_tol=opts["mesh_tol"],
        max_iter=opts["max_iter"],
        max_evals=opts["max_evals"],
        poll_basis=opts["poll_basis"],
        search=opts["search"],
        callback=cb if callback is not None else None,
    )
    status = 0 if res.converged else (2 if res.message == "stopped by callback" else 1)
    return res, status, res.message


# --------------------------------------------------------------------------- solve


def _method_options(method: str, options: dict | None) -> dict:
    check_choice("method", method, METHODS)
    opts = dict(METHOD_OPTIONS[method])
    for k, v in (options or {}).items():
        if k not in opts:
            raise ValueError(
                f"options[{k!r}] is not an option of method={method!r}; known: {sorted(opts)}"
            )
        opts[k] = v
    if opts["max_iter"] is not None:
        opts["max_iter"] = check_int("max_iter", opts["max_iter"], lo=0)
    if opts["max_evals"] is not None:
        opts["max_evals"] = check_int("max_evals", opts["max_evals"], lo=1)
    if "stall_iter" in opts:
        opts["stall_iter"] = check_int("stall_iter", opts["stall_iter"], lo=1)
        opts["stall_tol"] = check_scalar("stall_tol", opts["stall_tol"], lo=0, hi=1)
    if "max_rounds" in opts:
        opts["max_rounds"] = check_int("max_rounds", opts["max_rounds"], lo=1)
    if "max_trials" in opts:
        opts["max_trials"] = check_int("max_trials", opts["max_trials"], lo=1)
    if "ridge" in opts:
        opts["ridge"] = check_scalar("ridge", opts["ridge"], lo=0)
    for k in (
        "ftol",
        "xtol",
        "gtol",
        "fd_step",
        "mesh_tol",
        "xatol",
        "fatol",
        "bound_margin",
        "rmsd_tol",
    ):
        if k in opts:
            opts[k] = check_scalar(k, opts[k], lo=0, lo_open=True)
    if method == "trf":
        check_choice("jacobian", opts["jacobian"], ("model", "2-point"))
    if method == "gps":
        check_choice("search", opts["search"], ("sweep", None))
        check_choice("poll_basis", opts["poll_basis"], ("2n", "n+1"))
    return opts


def solve(
    problem: LineProblem,
    method: str = DEFAULT_METHOD,
    *,
    options: dict | None = None,
    x0: ArrayLike | None = None,
    init_iterations: int = 8,
    dt_out_s: float = 0.1,
    warn_relative_rmsd: float = 0.03,
    callback: Callable[[int, np.ndarray, float], bool | None] | None = None,
) -> LineSolution:
    """Optimise the trajectory of one line (paper sec. 4.2).

    Parameters
    ----------
    problem : LineProblem
        The line (:func:`vsibf.line.problem.line_problem`).
    method : str
        One of :data:`METHODS` (default :data:`DEFAULT_METHOD`).
    options : dict, optional
        Method options, as scipy groups them (defaults in :data:`METHOD_OPTIONS`).  All
        methods take ``max_iter`` and ``max_evals`` (trajectories evaluated, Jacobian
        columns included).  ``"lm"`` and ``"trf"``: ``stall_iter``, ``stall_tol`` (stop
        when the RMSD falls by less than this fraction over that many iterations);
        ``rmsd_tol`` (stop below this fraction of the target's range); ``fd_step``
        (kinematics difference step, in units of the pattern's scale); ``bound_margin``
        (start this far inside the box; ``"lm"`` stays this far inside); ``ridge``
        (weight of the offset kept in the residuals, so that coordinates without effect
        stay put).  ``"lm"`` only:
        ``max_trials`` (trial steps per iteration).  ``"trf"`` only: ``max_rounds`` and
        ``snap`` (rounds that fix coordinates pressing on a bound: slower, a little
        better), ``jacobian`` (``"model"`` or scipy's ``"2-point"``), scipy's ``ftol``,
        ``xtol``, ``gtol``, ``x_scale``.  ``"gps"``: ``search``, ``poll_basis``,
        ``mesh_tol``, ``mesh_size``, ``max_mesh_size``.  ``"powell"``: ``xtol``,
        ``ftol``.  ``"nelder-mead"``: ``xatol``, ``fatol``.
    x0 : array_like, optional
        Starting pattern (e.g. a neighbouring line's solution on the same layout);
        default: the plateau start (:meth:`LineProblem.initial_pattern`) refined by
        ``init_iterations`` fixed-point corrections.  It is clipped to the bounds.
    init_iterations : int
        Fixed-point corrections of the starting apertures (0 disables; see
        :func:`refine_start`).
    dt_out_s : float
        Sampling interval of the returned trajectory, s.
    warn_relative_rmsd : float
        Warn (:class:`UnreachableTargetWarning`) when the final RMSD exceeds this fraction
        of the target's range (of its level, for a flat target).
    callback : callable, optional
        ``callback(iteration, x, fun)`` after each iteration; returning True stops.

    Returns
    -------
    LineSolution
    """
    return _solve(
        problem, method, options, x0, init_iterations, dt_out_s, warn_relative_rmsd, callback, 3
    )


_THREADPOOLS: list = []


def _solve(*args) -> LineSolution:
    # One BLAS thread: the matrices are small (hundreds x tens), and threads that wait
    # for a busy core (two lines on two cores, or other work) make an SVD of 0.4 ms take
    # up to 100 ms.  Parallelism comes from running lines side by side (vsibf.pipeline.linejobs).
    # The controller is made once per process: inspecting the libraries costs 0.5 ms.
    if not _THREADPOOLS:
        from threadpoolctl import ThreadpoolController

        _THREADPOOLS.append(ThreadpoolController())
    with _THREADPOOLS[0].limit(limits=1, user_api="blas"):
        return _solve_here(*args[:-1], args[-1] + 1)


def _solve_here(
    problem,
    method,
    options,
    x0,
    init_iterations,
    dt_out_s,
    warn_relative_rmsd,
    callback,
    stacklevel,
) -> LineSolution:
    if not isinstance(problem, LineProblem):
        raise ValueError(f"problem must be a LineProblem, got {type(problem).__name__}")
    opts = _method_options(method, options)
    init_iterations = check_int("init_iterations", init_iterations, lo=0)
    dt_out_s = check_scalar("dt_out_s", dt_out_s, lo=0, lo_open=True)
    warn_relative_rmsd = check_scalar("warn_relative_rmsd", warn_relative_rmsd, lo=0)
    n_out = problem.duration_s / dt_out_s
    if n_out > MAX_LINE_SAMPLES:
        raise ValueError(
            f"dt_out_s={dt_out_s!r} over a {problem.duration_s:.6g} s line asks for "
            f"{n_out:.3g} output samples (at most {MAX_LINE_SAMPLES:.0e}); use a larger dt_out_s"
        )
    pat = problem.pattern
    lower, upper = pat.bounds()
    scale = pat.scale()
    # trf moves every coordinate at each step, so a memo of the moves' parts would never be
    # hit: its model sums them in one compiled call instead (the same bits).
    model = LineModel(problem, cache_size=0) if method in ("trf", "lm") else LineModel(problem)
    if x0 is None:
        start = refine_start(model, problem.initial_pattern(), init_iterations)
    else:
        start = as_float_array("x0", x0, ndim=1)
        if start.shape != (pat.size,):
            raise ValueError(f"x0 must have shape ({pat.size},), got {start.shape}")
        start = np.clip(start, lower, upper)
    f0 = model.rmsd(start)

    if method == "gps":
        res, status, message = _run_gps(model, start, lower, upper, scale, opts, callback)
        x, fun = res.x, float(res.fun)
        history = dict(res.history)
        nit = res.n_iter
    else:
        if method == "trf":
            tr, status, message = _run_trf(model, start, lower, upper, scale, opts, callback)
        elif method == "lm":
            tr, status, message = _run_lm(model, start, lower, upper, scale, opts, callback)
        else:
            tr, status, message = _run_minimize(
                model, start, lower, upper, scale, opts, callback, method
            )
        if tr.fun[-1] != tr.best_f:  # the best point came from the last trial step
            tr.fun.append(tr.best_f)
            tr.n_evals.append(model.n_evals)
        x, fun, history = tr.best_x, float(tr.best_f), tr.history()
        nit = len(tr.fun) - 1
    record = LineSolution(
        x=np.asarray(x, dtype=float),
        fun=fun,
        nit=int(nit),
        nfev=int(model.n_evals),
        success=status == 0,
        status=int(status),
        message=message,
        method=method,
        history=history,
        initial_fun=float(f0),
    )
    record["n_iter"], record["n_evals"] = record.nit, record.nfev
    record["converged"] = status == 0  # PatternSearchResult's name for success
    if method == "gps":
        record["mesh_size"], record["n_cache_hits"] = float(res.mesh_size), int(res.n_cache_hits)
    traj = _trajectory(problem, record, dt_out_s)
    span = _target_span(problem.target_s)
    if traj.rmsd_s > warn_relative_rmsd * span:
        warnings.warn(
            f"target not reached: RMSD {traj.rmsd_s:.4g} s = {100 * traj.rmsd_s / span:.2f} % "
            f"of the target's {'range' if np.ptp(problem.target_s) > 0 else 'level'} after "
            f"{record.nit} iterations of {method!r} (the motor limits or the smallest aperture "
            f"{problem.limits.phi_min_mm:g} mm cannot follow this shape at "
            f"v_scan={problem.v_scan_mm_s:.4g} mm/s)",
            UnreachableTargetWarning,
            stacklevel=stacklevel,
        )
    out = LineSolution(record)
    out["trajectory"] = traj
    return out


def _trajectory(problem: LineProblem, record: LineSolution, dt_out_s: float) -> LineTrajectory:
    """The trajectory of the solution, sampled every ``dt_out_s`` and checked."""
    p, lim = problem, problem.limits
    mv = p.moves(record.x)
    program = p.program(record.x)
    bad = program.violations(lim)
    if bad:  # pragma: no cover - the pattern's box is feasible by construction
        raise RuntimeError(f"internal error: optimised program violates the limits: {bad[:3]}")
    t_end = mv.t_s[-1]
    n_out = max(2, int(math.ceil(t_end / dt_out_s)) + 1)
    t_out = np.linspace(0.0, t_end, n_out)
    pos, _, _ = program.sample(t_out)
    phi1 = np.clip(pos * lim.mm_per_step, lim.phi_min_mm, lim.phi_max_mm)
    center = p.center_mm(t_out)
    T_out = etching_time(
        p.s_mm, t_out, center, phi1, phi2=p.phi2_mm, phi0=p.phi0_mm, cutoff_fwhm=p.cutoff_fwhm
    )
    return LineTrajectory(
        s_mm=p.s_mm,
        target_etching_time_s=p.target_s,
        etching_time_s=T_out,
        rmsd_s=float(np.sqrt(np.mean((T_out - p.target_s) ** 2))),
        t_s=t_out,
        center_mm=center,
        phi1_mm=phi1,
        v_scan_mm_s=p.v_scan_mm_s,
        phi2_mm=p.phi2_mm,
        phi0_mm=p.phi0_mm,
        limits=lim,
        program=program,
        division_center_mm=p.center_mm(mv.t_s),
        division_t_s=mv.t_s,
        division_phi1_mm=mv.aperture_mm,
        start_mm=p.start_mm,
        end_mm=p.end_mm,
        direction=p.direction,
        history=np.asarray(record.history["fun"]),
        search=record,
        initial_rmsd_s=record.initial_fun,
        stationary_s_mm=p.stationary_s_mm,
        cutoff_fwhm=p.cutoff_fwhm,
    )


# --------------------------------------------------------------------------- one call

#: Pattern-search options of :func:`optimize_line` and their defaults.
_GPS_KWARGS = {"search": "sweep", "poll_basis": "2n", "mesh_tol": 1e-3}


def optimize_line(
    problem: LineProblem,
    *,
    method: str | None = None,
    max_iter: int = TABLE1.n_iter_max,
    options: dict | None = None,
    search: str | None = "sweep",
    poll_basis: str = "2n",
    mesh_tol: float = 1e-3,
    init_iterations: int = 8,
    dt_out_s: float = 0.1,
    warn_relative_rmsd: float = 0.03,
) -> LineTrajectory:
    """Optimise the diaphragm trajectory of one scan line (paper sec. 4.2).

    The line is described once by :func:`vsibf.line.problem.line_problem` (target,
    apertures, limits, speed, path ends and the :class:`DivisionOptions`); this is
    :func:`solve` on it with the method's keywords spelled out, returning the trajectory::

        problem = line_problem(s_mm, target_s, phi2_mm=36.0, division=DivisionOptions())
        trajectory = optimize_line(problem, max_iter=240)

    Parameters
    ----------
    problem : LineProblem
        The line (:func:`vsibf.line.problem.line_problem`).
    method : str, optional
        Optimiser (:data:`METHODS`).  Default :data:`DEFAULT_METHOD`, or ``"gps"`` when a
        pattern-search option below is set to another value than its default (so calls
        written for the pattern search keep getting it).
    max_iter : int
        Iteration limit (Table 1: ``N_iter,max`` = 240).
    options : dict, optional
        Further method options (see :func:`solve`); they override ``max_iter`` and the
        pattern-search options.
    search, poll_basis, mesh_tol
        Pattern-search options (``method="gps"`` only; a non-default value with another
        method named explicitly is an error).
    init_iterations : int
        Fixed-point corrections of the starting apertures (see :func:`solve`).
    dt_out_s : float
        Sampling interval of the returned trajectory, s.
    warn_relative_rmsd : float
        Warn (:class:`UnreachableTargetWarning`) when the final RMSD exceeds this fraction
        of the target's range.

    Returns
    -------
    LineTrajectory

    Raises
    ------
    ValueError
        ``problem`` not a :class:`LineProblem`, or a malformed option, before optimising.
        (A malformed line or a target no feasible trajectory can reach is refused by
        :func:`vsibf.line.problem.line_problem`.)
    """
    if not isinstance(problem, LineProblem):
        raise ValueError(
            f"problem must be a LineProblem (build it with line_problem), got "
            f"{type(problem).__name__}"
        )
    opts = {"max_iter": check_int("max_iter", max_iter, lo=0)}
    gps = {"search": search, "poll_basis": poll_basis, "mesh_tol": mesh_tol}
    if method is None:
        method = "gps" if any(v != _GPS_KWARGS[k] for k, v in gps.items()) else DEFAULT_METHOD
    check_choice("method", method, METHODS)
    if method == "gps":
        opts.update(gps)
    else:
        for k, v in gps.items():
            if v != _GPS_KWARGS[k]:
                raise ValueError(f"{k}={v!r} applies to method='gps' only, got method={method!r}")
    opts.update(options or {})
    sol = _solve(
        problem, method, opts, None, init_iterations, dt_out_s, warn_relative_rmsd, None, 3
    )
    return sol.trajectory
