"""Generalized pattern search (GPS), after Audet & Dennis (SIAM J. Optim. 13(3), 2002).

scipy has no pattern search, so this is a small, reusable, derivative-free optimiser
written for the trajectory optimisation (paper sec. 4.2.3) but usable on any
objective ``f: R^n -> R``.

Each iteration works on the mesh ``M_k = {x_k + Delta_k * diag(scale) * D z}`` where
``D`` is a positive spanning set (``"2n"``: the +-coordinate directions; ``"n+1"``:
the coordinate directions and minus their sum) and ``z`` has integer entries:

1. SEARCH (optional): evaluate a finite set of mesh points.  ``"sweep"`` tries
   ``+-Delta`` on each coordinate in turn and keeps every improvement (a
   Gauss-Seidel sweep: a finite, adaptively chosen set of mesh points, so GPS theory
   holds); a callable may propose any points, which are snapped to the mesh.
2. POLL (if the search failed): evaluate the neighbours ``x_k +- Delta_k d``,
   opportunistically (stop at the first improvement, starting from the last
   successful direction) or completely (best of all).
3. UPDATE: on success move to the better point and expand ``Delta`` (x2 by default,
   up to ``max_mesh_size``); on failure contract it (x0.5).

Stops at ``max_iter`` iterations, ``max_evals`` evaluations, or ``Delta < mesh_tol``
(at a mesh-local optimum with ``Delta`` below the tolerance; Audet & Dennis show
that the limit points of the unsuccessful iterates are Clarke-stationary for locally
Lipschitz ``f``).  Bounds are handled by the extreme barrier (points outside get
``+inf`` without being evaluated; the objective may also return ``+inf`` for other
infeasible points) or by projection onto the box.  Every evaluated point is cached,
and the history records the objective, mesh size and evaluation count per iteration.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.parameters import TABLE1
from ..core.validation import as_float_array, check_choice, check_int, check_scalar

Objective = Callable[[np.ndarray], float]
SearchFn = Callable[[np.ndarray, float, float], Iterable[np.ndarray]]


@dataclass
class PatternSearchResult:
    """Outcome of :func:`pattern_search`.

    Attributes
    ----------
    x : numpy.ndarray
        Best point found.
    fun : float
        Objective at ``x``.
    n_iter : int
        Iterations performed.
    n_evals : int
        Objective evaluations (cache hits and barrier rejections excluded).
    n_cache_hits : int
        Points requested again and answered from the cache.
    mesh_size : float
        Final mesh size ``Delta``.
    converged : bool
        True when stopped by ``mesh_tol``.
    message : str
        Why it stopped.
    history : dict of numpy.ndarray
        Per iteration (index 0 is the start): ``fun``, ``mesh_size``, ``n_evals``,
        ``success`` (bool) and ``step`` (0 none, 1 search, 2 poll).
    """

    x: np.ndarray
    fun: float
    n_iter: int
    n_evals: int
    n_cache_hits: int
    mesh_size: float
    converged: bool
    message: str
    history: dict = field(default_factory=dict)


def positive_spanning_set(n: int, kind: str = "2n") -> np.ndarray:
    """Columns of a positive spanning set of R^n: ``"2n"`` (+-e_i) or ``"n+1"`` (e_i, -sum e_i)."""
    n = check_int("n", n, lo=1)
    check_choice("poll_basis", kind, ("2n", "n+1"))
    eye = np.eye(n)
    if kind == "2n":
        return np.hstack([eye, -eye])
    return np.hstack([eye, -np.ones((n, 1))])


class _Evaluator:
    """Objective wrapper: bounds barrier/projection, cache, counters."""

    def __init__(self, fun, x0, lower, upper, scale, key_unit, barrier, max_evals):
        self.fun, self.x0, self.lower, self.upper = fun, x0, lower, upper
        self.scale, self.key_unit, self.barrier = scale, key_unit, barrier
        self.max_evals = max_evals
        self.cache: dict[bytes, float] = {}
        self.n_evals = 0
        self.n_hits = 0

    def prepare(self, x: np.ndarray) -> np.ndarray | None:
        if self.barrier == "project":
            return np.clip(x, self.lower, self.upper)
        if ((x < self.lower) | (x > self.upper)).any():
            return None
        return x

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        xp = self.prepare(x)
        if xp is None:
            return np.inf, x
        key = np.round((xp - self.x0) / (self.scale * self.key_unit)).astype(np.int64).tobytes()
        hit = self.cache.get(key)
        if hit is not None:
            self.n_hits += 1
            return hit, xp
        val = float(self.fun(xp))
        if np.isnan(val):
            val = np.inf  # treat NaN as infeasible (extreme barrier)
        self.cache[key] = val
        self.n_evals += 1
        return val, xp

    @property
    def exhausted(self) -> bool:
        return self.max_evals is not None and self.n_evals >= self.max_evals


def pattern_search(
    fun: Objective,
    x0: Sequence[float] | np.ndarray,
    *,
    lower: Sequence[float] | np.ndarray | None = None,
    upper: Sequence[float] | np.ndarray | None = None,
    scale: Sequence[float] | np.ndarray | float | None = None,
    mesh_size: float = 1.0,
    mesh_tol: float = 1e-6,
    max_mesh_size: float | None = None,
    max_iter: int = TABLE1.n_iter_max,
    max_evals: int | None = None,
    expansion: float = 2.0,
    contraction: float = 0.5,
    poll_basis: str = "2n",
    complete_poll: bool = False,
    search: str | SearchFn | None = None,
    barrier: str = "extreme",
    callback: Callable[[int, np.ndarray, float, float], bool | None] | None = None,
) -> PatternSearchResult:
    """Minimise ``fun`` by generalized pattern search (see the module docstring).

    Parameters
    ----------
    fun : callable
        ``fun(x) -> float``; ``inf`` (or NaN) marks an infeasible point.
    x0 : array_like
        Feasible starting point (``fun(x0)`` must be finite).
    lower, upper : array_like, optional
        Box bounds (default unbounded).
    scale : array_like or float, optional
        Per-variable unit of the mesh: the poll step of variable ``i`` is
        ``Delta * scale[i]`` (default 1).
    mesh_size : float
        Initial ``Delta``.
    mesh_tol : float
        Stop once ``Delta < mesh_tol``.
    max_mesh_size : float, optional
        Cap on ``Delta`` after expansions (default ``mesh_size``).
    max_iter : int
        Iteration limit (default: the paper's ``N_iter,max``, ``TABLE1.n_iter_max``).
    max_evals : int, optional
        Evaluation limit.
    expansion, contraction : float
        Mesh update factors (``>= 1`` and in ``(0, 1)``).
    poll_basis : {"2n", "n+1"}
        Positive spanning set.
    complete_poll : bool
        Evaluate every poll point and take the best (default: opportunistic).
    search : {"sweep"} or callable, optional
        Search step; a callable ``search(x, fx, delta) -> iterable of points``.
    barrier : {"extreme", "project"}
        Bound handling.
    callback : callable, optional
        ``callback(iteration, x, fx, delta)``; returning True stops the search.

    Returns
    -------
    PatternSearchResult
    """
    x = as_float_array("x0", x0, ndim=1).copy()
    n = x.size
    if n == 0:
        raise ValueError("x0 must have at least one variable")
    lo = (
        np.full(n, -np.inf)
        if lower is None
        else np.broadcast_to(np.asarray(lower, float), (n,)).copy()
    )
    hi = (
        np.full(n, np.inf)
        if upper is None
        else np.broadcast_to(np.asarray(upper, float), (n,)).copy()
    )
    if np.any(lo > hi):
        i = int(np.flatnonzero(lo > hi)[0])
        raise ValueError(
            f"lower must not exceed upper; lower[{i}]={lo[i]!r} > upper[{i}]={hi[i]!r}"
        )
    sc = np.ones(n) if scale is None else np.broadcast_to(np.asarray(scale, float), (n,)).copy()
    if np.any(~np.isfinite(sc)) or np.any(sc <= 0):
        raise ValueError(f"scale must be finite and > 0, got {sc!r}")
    mesh_size = check_scalar("mesh_size", mesh_size, lo=0, lo_open=True)
    mesh_tol = check_scalar("mesh_tol", mesh_tol, lo=0, lo_open=True)
    max_mesh = (
        mesh_size
        if max_mesh_size is None
        else check_scalar("max_mesh_size", max_mesh_size, lo=mesh_size)
    )
    max_iter = check_int("max_iter", max_iter, lo=0)
    if max_evals is not None:
        max_evals = check_int("max_evals", max_evals, lo=1)
    expansion = check_scalar("expansion", expansion, lo=1.0)
    contraction = check_scalar("contraction", contraction, lo=0, hi=1, lo_open=True, hi_open=True)
    check_choice("barrier", barrier, ("extreme", "project"))
    if not (search is None or search == "sweep" or callable(search)):
        raise ValueError(f"search must be None, 'sweep' or a callable, got {search!r}")
    if barrier == "project":
        x = np.clip(x, lo, hi)
    elif np.any(x < lo) or np.any(x > hi):
        raise ValueError("x0 must lie within [lower, upper] with barrier='extreme'")
    D = positive_spanning_set(n, poll_basis)

    # Cache keys: lattice coordinates in units finer than any mesh the run can reach.
    ev = _Evaluator(fun, x.copy(), lo, hi, sc, mesh_tol * contraction / 4, barrier, max_evals)
    fx, x = ev(x)
    if not np.isfinite(fx):
        raise ValueError("fun(x0) must be finite: the starting point must be feasible")

    delta = mesh_size
    hist = {
        "fun": [fx],
        "mesh_size": [delta],
        "n_evals": [ev.n_evals],
        "success": [False],
        "step": [0],
    }
    last_dir = 0
    message, converged = f"reached max_iter={max_iter}", False
    it = 0
    for it in range(1, max_iter + 1):
        success, step = False, 0
        # SEARCH --------------------------------------------------------------
        if search == "sweep":
            for i in range(n):
                for sgn in (1.0, -1.0):
                    cand = x.copy()
                    cand[i] += sgn * delta * sc[i]
                    fc, cp = ev(cand)
                    if fc < fx:
                        x, fx, success, step = cp, fc, True, 1
                        break
                if ev.exhausted:
                    break
        elif callable(search):
            for p in search(x.copy(), fx, delta):
                p = as_float_array("search point", p, ndim=1)
                snapped = x + delta * sc * np.round((p - x) / (delta * sc))
                fc, cp = ev(snapped)
                if fc < fx:
                    x, fx, success, step = cp, fc, True, 1
                    break
                if ev.exhausted:
                    break
        # POLL ----------------------------------------------------------------
        if not success and not ev.exhausted:
            m = D.shape[1]
            order = [(last_dir + j) % m for j in range(m)]
            best = (fx, None, None)
            for j in order:
                fc, cp = ev(x + delta * sc * D[:, j])
                if fc < best[0]:
                    best = (fc, cp, j)
                    if not complete_poll:
                        break
                if ev.exhausted:
                    break
            if best[1] is not None:
                fx, x, last_dir = best[0], best[1], best[2]
                success, step = True, 2
        # UPDATE --------------------------------------------------------------
        delta = min(delta * expansion, max_mesh) if success else delta * contraction
        hist["fun"].append(fx)
        hist["mesh_size"].append(delta)
        hist["n_evals"].append(ev.n_evals)
        hist["success"].append(success)
        hist["step"].append(step)
        if callback is not None and callback(it, x.copy(), fx, delta):
            message = "stopped by callback"
            break
        if delta < mesh_tol:
            message, converged = f"mesh size {delta:.3g} < mesh_tol={mesh_tol:g}", True
            break
        if ev.exhausted:
            message = f"reached max_evals={max_evals}"
            break
    history = {k: np.asarray(v) for k, v in hist.items()}
    return PatternSearchResult(
        x=x,
        fun=fx,
        n_iter=len(hist["fun"]) - 1,
        n_evals=ev.n_evals,
        n_cache_hits=ev.n_hits,
        mesh_size=delta,
        converged=converged,
        message=message,
        history=history,
    )
