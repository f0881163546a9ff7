"""A compiled, bounded Levenberg-Marquardt iteration for one line (method ``"lm"``).

The same problem as ``"trf"`` (:func:`scipy.optimize.least_squares` on the residual of
:class:`vsibf.line.problem.LineModel`, with a faint ridge on the offset from the start,
in units of the pattern's scale), solved by a projected trust-region Levenberg-Marquardt
method whose whole iteration runs in one compiled call: the Jacobian (the kinematics of
the pattern and its perturbations, the nodes' apertures, the analytic Gaussian
derivatives), the normal equations, the trust-region step and its trial evaluations.

Why by hand: scipy's trf spends about half of a line solve in its own Python and in an
SVD of the ``(n_s + n_x) x n_x`` Jacobian per iteration (``benchmarks/bench_member.py``
measured 52 % of the line time); the problems are small (tens of coordinates, hundreds of
residuals), so the eigendecomposition of the ``n_x x n_x`` normal matrix is cheap and no
library offers a bounded least-squares iteration over compiled callbacks.

One iteration (``z``: the offset in scale units, box ``lz <= z <= uz``):

1. ``J`` (scaled by the pattern's scale), ``g = J^T r + ridge^2 z``,
   ``H = J^T J + ridge^2 I``;
2. coordinates on a bound whose gradient points out of the box are held (the active
   set); on the others, ``H = V diag(w) V^T``;
3. the step ``d = -V (w + lambda)^-1 V^T g`` with ``lambda >= 0`` chosen so that
   ``|d| <= Delta`` (the trust radius; Newton on ``1/|d| - 1/Delta``, More and Sorensen),
   projected onto the box;
4. the trial's actual against predicted decrease of ``(|r|^2 + ridge^2 |z|^2) / 2``:
   below 1/4 the radius shrinks to a quarter of the step; above 3/4 with the step at the
   radius it doubles; a trial with a decrease is taken, else another (smaller) trial, at
   most ``max_trials``.

The stopping rules (``stall_iter``/``stall_tol``, ``rmsd_tol``, ``max_iter``,
``max_evals``, a callback) are the trf method's and live in Python
(:func:`vsibf.line.solve.solve`), one compiled call per iteration.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..core.kernels import gaussian_aperture_jacobian
from ..core.motion import chain_kernel
from ..core.removal import FOUR_LN2
from .problem import LineModel, moves_etching_time, moves_kernel

#: Newton steps on the trust-region equation (each costs an O(n_x) sum).
_NEWTON_STEPS = 30
#: The trust-region equation is solved to this fraction of the radius.
_RADIUS_RTOL = 0.05
#: A coordinate closer than this (scale units) to a bound counts as on it.
_ON_BOUND = 1e-10

# Status codes of one compiled iteration.
STEP_TAKEN, NO_DECREASE, ALL_HELD = 0, 1, 2


# The line's constants travel as two arrays: ``ints`` = (shift0, sigma0, omega0, k_first),
# ``reals`` = (phi_min, phi_max, mm_per_step, v_max, a_max, cutoff, h_mm); named indices.
_K_FIRST = 3
_MM_PER_STEP, _CUTOFF, _H_MM = 2, 5, 6


@numba.njit(cache=True, nogil=True)
def _feasible(xb, t_nom, ints, reals):  # pragma: no cover - compiled
    """The feasible moves of a batch of patterns (:meth:`LineProblem.moves`)."""
    nb, m = xb.shape[0], t_nom.size - 1
    A, t = np.empty((nb, m + 1)), np.empty((nb, m + 1))
    v, acc, dec = np.empty((nb, m)), np.empty((nb, m)), np.empty((nb, m))
    moves_kernel(
        xb, t_nom, ints[0], ints[1], ints[2], reals[0], reals[1], reals[2], reals[3], reals[4],
        A, t, v, acc, dec,
    )  # fmt: skip
    return A, t, v, acc, dec


@numba.njit(cache=True, nogil=True)
def _residual(
    x, s, t_nodes, c_nodes, w_amp, target, t_nom, ints, reals
):  # pragma: no cover - compiled
    """Computed minus target etching time (s) of pattern ``x``, as ``LineModel.residual``."""
    xb = np.empty((1, x.size))
    xb[0] = x
    A, t, v, acc, dec = _feasible(xb, t_nom, ints, reals)
    T = np.zeros(s.size)
    moves_etching_time(
        s, t_nodes, c_nodes, w_amp, A[0], t[0], v[0], acc[0], dec[0],
        reals[_MM_PER_STEP], reals[_CUTOFF], FOUR_LN2, reals[_H_MM], T,
    )  # fmt: skip
    return T - target


@numba.njit(cache=True, nogil=True)
def _jacobian(
    x, s, t_nodes, c_nodes, w_amp, t_nom, ints, reals, upper, h0
):  # pragma: no cover - compiled
    """Jacobian of :func:`_residual`, transposed ``(n_x, n_s)``, as ``LineModel.jacobian``."""
    k_first, k = ints[_K_FIRST], reals[_MM_PER_STEP]
    nx = x.size
    h = np.empty(nx)
    xb = np.empty((nx + 1, nx))
    xb[0] = x
    for i in range(nx):
        # Step into the box at an upper bound.
        h[i] = h0[i] if x[i] + h0[i] <= upper[i] else -h0[i]
        xb[i + 1] = x
        xb[i + 1, i] = x[i] + h[i]
    A, t, v, acc, dec = _feasible(xb, t_nom, ints, reals)
    pos = np.empty((nx + 1, t_nodes.size))
    chain_kernel(t_nodes, t, A / k, v, acc, dec, pos)
    n = t_nodes.size - k_first
    phi = np.empty(n)
    dphi = np.empty((nx, n))
    for q in range(n):
        phi[q] = k * pos[0, k_first + q]
    for i in range(nx):
        for q in range(n):
            dphi[i, q] = (k * pos[i + 1, k_first + q] - phi[q]) / h[i]
    Jt = np.zeros((nx, s.size))
    gaussian_aperture_jacobian(
        s,
        np.ascontiguousarray(c_nodes[k_first:]),
        phi,
        np.ascontiguousarray(w_amp[k_first:]),
        dphi,
        reals[_CUTOFF],
        FOUR_LN2,
        reals[_H_MM],
        Jt,
    )
    return Jt


@numba.njit(cache=True, nogil=True)
def _iteration(
    z,
    r,
    state,
    base,
    scale,
    lz,
    uz,
    ridge2,
    max_trials,
    s,
    t_nodes,
    c_nodes,
    w_amp,
    target,
    t_nom,
    ints,
    reals,
    upper,
    h0,
):  # pragma: no cover - compiled
    """One iteration from ``z`` (updated in place with ``r``; ``state``: ``[cost, radius,
    trials]``, ``cost = |r|^2``).  Returns the status (:data:`STEP_TAKEN`...)."""
    nx, ns = z.size, r.size
    x = base + z * scale
    Jt = _jacobian(x, s, t_nodes, c_nodes, w_amp, t_nom, ints, reals, upper, h0)
    for i in range(nx):
        for j in range(ns):
            Jt[i, j] *= scale[i]
    H = Jt @ Jt.T
    g = Jt @ r
    for i in range(nx):
        H[i, i] += ridge2
        g[i] += ridge2 * z[i]
    free = np.empty(nx, dtype=np.int64)
    nf = 0
    for i in range(nx):
        held = (z[i] <= lz[i] + _ON_BOUND and g[i] > 0) or (z[i] >= uz[i] - _ON_BOUND and g[i] < 0)
        if not held:
            free[nf] = i
            nf += 1
    if nf == 0:
        return ALL_HELD
    HF = np.empty((nf, nf))
    gF = np.empty(nf)
    for a in range(nf):
        gF[a] = g[free[a]]
        for b in range(nf):
            HF[a, b] = H[free[a], free[b]]
    w, V = np.linalg.eigh(HF)
    for a in range(nf):
        w[a] = max(w[a], 0.0)
    coef = V.T @ gF
    gnorm = math.sqrt(float(np.dot(gF, gF)))
    if gnorm == 0.0:  # a stationary point of the model (an exact fit): no step lowers it
        return NO_DECREASE
    cost = state[0]
    zz = float(np.dot(z, z))
    for _ in range(max_trials):
        state[2] += 1
        radius = state[1]
        lam = 0.0
        if not (w[0] > 1e-14 * max(w[nf - 1], 1e-300) and _norm_at(coef, w, 0.0) <= radius):
            lam = max(gnorm / radius - w[0], 1e-12)
            for _k in range(_NEWTON_STEPS):
                nd = _norm_at(coef, w, lam)
                if nd == 0.0 or abs(nd - radius) < _RADIUS_RTOL * radius:
                    break
                dq = 0.0
                for a in range(nf):
                    dq -= coef[a] * coef[a] / (w[a] + lam) ** 3
                lam = max(lam - (1.0 / nd - 1.0 / radius) / (-dq / nd**3), 1e-14)
        dF = np.empty(nf)
        for a in range(nf):
            dF[a] = -coef[a] / (w[a] + lam)
        dF = V @ dF
        d = np.zeros(nx)
        zt = z.copy()
        for a in range(nf):
            i = free[a]
            zt[i] = min(max(z[i] + dF[a], lz[i]), uz[i])
            d[i] = zt[i] - z[i]
        pred = -(float(np.dot(g, d)) + 0.5 * float(np.dot(d, H @ d)))
        rt = _residual(base + zt * scale, s, t_nodes, c_nodes, w_amp, target, t_nom, ints, reals)
        ct = float(np.dot(rt, rt))
        actual = 0.5 * (cost + ridge2 * zz) - 0.5 * (ct + ridge2 * float(np.dot(zt, zt)))
        rho = actual / pred if pred > 0 else -1.0
        dn = math.sqrt(float(np.dot(d, d)))
        if rho < 0.25:
            state[1] = 0.25 * dn
        elif rho > 0.75 and dn >= 0.95 * radius:
            state[1] = 2.0 * radius
        if rho > 0:
            z[:] = zt
            r[:] = rt
            state[0] = ct
            return STEP_TAKEN
        if state[1] < 1e-10:
            break
    return NO_DECREASE


@numba.njit(cache=True, nogil=True)
def _norm_at(coef, w, lam):  # pragma: no cover - compiled
    out = 0.0
    for a in range(coef.size):
        q = coef[a] / (w[a] + lam)
        out += q * q
    return math.sqrt(out)


class CompiledLine:
    """The arrays of one line's model, laid out for the compiled iteration.

    Parameters
    ----------
    model : LineModel
        The line's forward model (its quadrature nodes, grid and limits).
    fd_step : float
        Kinematics difference step, in units of the pattern's scale (as ``jacobian``).
    """

    def __init__(self, model: LineModel, fd_step: float):
        p = model.problem
        pat, lim = p.pattern, p.limits
        self.model = model
        # Writable copies of the grid and the target (a case's lines come with read-only
        # ones): numba compiles each kind of array apart, and the iteration is its largest
        # compile, so it is compiled for one kind only.
        self.args = (
            np.array(model.s, dtype=float),
            model.t_nodes,
            model.c_nodes,
            model.w_amp,
            np.array(model.target, dtype=float),
            np.array(p.division_t_s, dtype=float),
            np.array(
                [
                    pat.shift_slice.start if pat.shifts else -1,
                    pat.sigma_slice.start,
                    pat.omega_slice.start,
                    model._k_first,
                ],
                dtype=np.int64,
            ),
            np.array(
                [
                    lim.phi_min_mm,
                    lim.phi_max_mm,
                    lim.mm_per_step,
                    lim.v_max_steps_s,
                    lim.a_max_steps_s2,
                    p.cutoff_fwhm,
                    model.h_mm,
                ],
                dtype=float,
            ),
            np.asarray(model._upper, dtype=float),
            fd_step * np.asarray(model._scale, dtype=float),
        )

    def residual(self, x: np.ndarray) -> np.ndarray:
        """Computed minus target etching time (s) of pattern ``x`` (``LineModel.residual``)."""
        a = self.args
        self.model.n_evals += 1
        return _residual(np.ascontiguousarray(x, dtype=float), *a[:8])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`residual`, shape ``(n_s, n_x)`` (``LineModel.jacobian``)."""
        a = self.args
        self.model.n_evals += x.size
        s, t_nodes, c_nodes, w_amp, _, t_nom, ints, reals, upper, h0 = a
        x = np.ascontiguousarray(x, dtype=float)
        return _jacobian(x, s, t_nodes, c_nodes, w_amp, t_nom, ints, reals, upper, h0).T

    def iterate(self, z, r, state, base, scale, lz, uz, ridge2, max_trials) -> int:
        """One compiled iteration (see :func:`_iteration`); counts its evaluations."""
        trials = state[2]
        code = _iteration(z, r, state, base, scale, lz, uz, ridge2, max_trials, *self.args)
        self.model.n_evals += z.size + int(state[2] - trials)
        return int(code)


__all__ = ["ALL_HELD", "CompiledLine", "NO_DECREASE", "STEP_TAKEN"]
