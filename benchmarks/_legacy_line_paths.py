"""FROZEN REFERENCE: the line optimiser's paths as they were at 72cfb87, before the fast paths.

Kept only so that ``benchmarks/bench_line_paths.py`` can time today's fast paths against
the code they replaced, in the same process, and check that the numbers are the same bits.
Not part of the package; never edit it.  :func:`install` swaps these into the package's
modules and returns a function that puts today's back:

* ``LineProblem.moves`` as array formulas (a compiled projection only);
* every line model memoised (``least_squares`` included), its box and scale packed at
  every Jacobian;
* chain positions computed for every chain of a batch (no copy of unchanged moves);
* the target spline from ``scipy.interpolate.make_smoothing_spline`` every time;
* every line job optimised, repeated ones included.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.interpolate import make_smoothing_spline

from vsibf.core import motion
from vsibf.core.motion import max_rest_to_rest_distance, scalar_phases, scalar_travel
from vsibf.line import problem, scurve, solve
from vsibf.pipeline import linejobs

_REACH_FRACTION = 1.0 - 1e-9


def moves(self, x):
    lim = self.limits
    x = np.asarray(x, dtype=float)
    pat = self.pattern
    t = np.broadcast_to(
        np.abs(self.division_center_mm - self.start_mm) / self.v_scan_mm_s,
        x.shape[:-1] + (self.n_moves + 1,),
    ).copy()
    if pat.shifts:
        t[..., 1:-1] += x[..., pat.shift_slice]
    tau = np.diff(t, axis=-1)
    reach = (
        _REACH_FRACTION
        * max_rest_to_rest_distance(tau, lim.v_max_steps_s, lim.a_max_steps_s2)
        * lim.mm_per_step
    )
    A = np.ascontiguousarray(np.clip(x[..., pat.aperture_slice], lim.phi_min_mm, lim.phi_max_mm))
    problem._project_steps_legacy(
        A.reshape(-1, A.shape[-1]), np.ascontiguousarray(reach).reshape(-1, reach.shape[-1])
    )
    v, acc, dec = motion.shaped_trapezoid(
        np.diff(A, axis=-1) / lim.mm_per_step,
        tau,
        x[..., pat.sigma_slice],
        x[..., pat.omega_slice],
        lim.v_max_steps_s,
        lim.a_max_steps_s2,
    )
    return problem.LineMoves(A, t, v, acc, dec)


@numba.njit(cache=True, nogil=True)
def _project_steps(A, reach):  # pragma: no cover - compiled
    for b in range(A.shape[0]):
        for i in range(reach.shape[1]):
            step = A[b, i + 1] - A[b, i]
            if step > reach[b, i]:
                A[b, i + 1] = A[b, i] + reach[b, i]
            elif step < -reach[b, i]:
                A[b, i + 1] = A[b, i] - reach[b, i]


@numba.njit(cache=True, nogil=True)
def chain_kernel(t, td, xd, v, a, d, out):  # pragma: no cover - compiled
    n_b, m = v.shape
    ph = np.empty((m, 4))
    for b in range(n_b):
        for i in range(m):
            ph[i, 0], ph[i, 1], ph[i, 2], ph[i, 3] = scalar_phases(
                abs(xd[b, i + 1] - xd[b, i]), v[b, i], a[b, i], d[b, i]
            )
        for j in range(t.size):
            i = np.searchsorted(td[b, 1:m], t[j], side="right")
            tt = min(max(t[j], td[b, 0]), td[b, m])
            dist = xd[b, i + 1] - xd[b, i]
            sgn = 1.0 if dist > 0 else (-1.0 if dist < 0 else 0.0)
            travelled = scalar_travel(
                tt - td[b, i], abs(dist), ph[i, 0], ph[i, 1], ph[i, 2], ph[i, 3], a[b, i], d[b, i]
            )
            out[b, j] = xd[b, i] + sgn * travelled


def target_spline(s_mm, target_s, smoothing=None):
    return make_smoothing_spline(
        np.asarray(s_mm, float), np.asarray(target_s, float), lam=smoothing
    )


def _same_lines(jobs):
    return [[j] for j in jobs]


class _MemoisedModel(problem.LineModel):
    def __init__(self, p, cache_size: int = 20_000):
        super().__init__(p, 20_000)

    def jacobian(self, x, step=1e-6):
        # The box and the scale were packed anew at every Jacobian.
        self._upper = self.problem.pattern.bounds()[1]
        self._scale = self.problem.pattern.scale()
        return super().jacobian(x, step)


def install():
    """Swap the reference paths in; returns a function that restores today's."""
    saved = [
        (problem.LineProblem, "moves", problem.LineProblem.moves),
        (problem, "_project_steps_legacy", None),
        (problem, "target_spline", problem.target_spline),
        (scurve, "target_spline", scurve.target_spline),
        (solve, "LineModel", solve.LineModel),
        (motion, "chain_kernel", motion.chain_kernel),
        (linejobs, "_same_lines", linejobs._same_lines),
    ]
    problem.LineProblem.moves = moves
    problem._project_steps_legacy = _project_steps
    problem.target_spline = scurve.target_spline = target_spline
    solve.LineModel = _MemoisedModel
    motion.chain_kernel = chain_kernel
    linejobs._same_lines = _same_lines

    def restore():
        for obj, name, value in saved:
            if value is None:
                delattr(obj, name)
            else:
                setattr(obj, name, value)

    return restore
