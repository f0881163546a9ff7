"""FROZEN REFERENCE: the line model's numpy kernels as they were before the compiled ones (fa29521).

Kept only so that ``benchmarks/bench_kernels.py`` can time today's compiled kernels
(:mod:`vsibf.core.kernels`, the numba ufuncs of :mod:`vsibf.core.motion`) against the
numpy code they replaced, in the same process, and compare the numbers.  Not part of the
package; never edit it.  :func:`install` swaps these functions into the package's modules
and returns a function that puts today's back.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
from numpy.typing import ArrayLike

from vsibf.core.motion import max_rest_to_rest_distance
from vsibf.core.removal import FOUR_LN2
from vsibf.line.problem import LineMoves

_REACH_FRACTION = 1.0 - 1e-9
#: Most (node, position) pairs evaluated at once by :func:`gaussian_track_sum`.
MAX_BLOCK_PAIRS = 4_000_000


def trapezoid_phases(
    distance: ArrayLike, v_peak: ArrayLike, accel: ArrayLike, decel: ArrayLike | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Phases of a rest-to-rest trapezoid: ``(v, t_accel_s, t_cruise_s, t_decel_s)``.

    Parameters
    ----------
    distance : array_like
        Travel (its magnitude is used), L.
    v_peak : array_like
        Cruise speed asked for, L/s (> 0).  A move too short to reach it is triangular:
        its peak is ``sqrt(2 |D| a d / (a + d))``, which ``v`` returns.
    accel, decel : array_like
        Ramp magnitudes, L/s^2 (``decel`` defaults to ``accel``).

    Returns
    -------
    tuple of numpy.ndarray
        Reached peak speed (L/s) and the durations of the three phases (s); all zero
        for a zero distance.
    """
    D = np.abs(np.asarray(distance, dtype=float))
    a = np.asarray(accel, dtype=float)
    d = a if decel is None else np.asarray(decel, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.minimum(np.asarray(v_peak, dtype=float), np.sqrt(2.0 * D * a * d / (a + d)))
        ta, td = v / a, v / d
        tc = np.maximum(0.0, (D - 0.5 * v * (ta + td)) / v)
    zero = D == 0
    return tuple(np.where(zero, 0.0, x) for x in (v, ta, tc, td))  # type: ignore[return-value]


def trapezoid_distance(
    u_s: ArrayLike,
    distance: ArrayLike,
    v_peak: ArrayLike,
    accel: ArrayLike,
    decel: ArrayLike | None = None,
) -> np.ndarray:
    """Unsigned distance travelled (L) at local time ``u_s`` (s from the start) of a trapezoid.

    Times before the start give 0 and after the end ``|distance|``; arguments broadcast.
    """
    a = np.asarray(accel, dtype=float)
    d = a if decel is None else np.asarray(decel, dtype=float)
    v, ta, tc, td = trapezoid_phases(distance, v_peak, a, d)
    return _distance_in_phases(u_s, np.abs(np.asarray(distance, dtype=float)), v, ta, tc, td, a, d)


def _distance_in_phases(u_s, D, v, ta, tc, td, a, d) -> np.ndarray:
    """Distance travelled at local time ``u_s`` given the phases (the one position law)."""
    u = np.asarray(u_s, dtype=float)
    ua = np.clip(u, 0.0, ta)
    uc = np.clip(u - ta, 0.0, tc)
    ud = np.clip(u - ta - tc, 0.0, td)
    s = 0.5 * a * ua * ua + v * uc + v * ud - 0.5 * d * ud * ud
    return np.minimum(s, D)


def _ramp_sum_max(D: np.ndarray, T: np.ndarray, v_max: float) -> np.ndarray:
    """``S_max`` of :func:`ramp_sum_range` for ``|D| > 0`` (huge, finite, for ``D = 0``)."""
    triangle = T * T / (2.0 * np.maximum(D, 1e-12))
    return np.where(2.0 * D <= v_max * T, triangle, 2.0 * (v_max * T - D) / v_max**2)


def _cruise_small_root(D: np.ndarray, T: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Small root of ``|D| = v T - v^2 S / 2`` (the cruise speed), stable form; no checks."""
    return 2.0 * D / (T + np.sqrt(np.maximum(T * T - 2.0 * S * D, 0.0)))


def shaped_trapezoid(
    distance: ArrayLike,
    duration_s: ArrayLike,
    sigma: ArrayLike,
    omega: ArrayLike,
    v_max: float,
    a_max: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feasible timed trapezoid from two shape numbers in ``[0, 1]``: ``(v, accel, decel)``.

    ``sigma`` places ``S = 1/accel + 1/decel`` in its feasible range
    (:func:`ramp_sum_range`; 0: both ramps at ``a_max``, 1: the slowest ramps the limits
    allow), ``omega`` splits it (``1/accel = 1/a_max + omega (S - 2/a_max)``; 0.5:
    symmetric).  Every ``(sigma, omega)`` in the unit square gives a move of ``|distance|``
    (L) lasting exactly ``duration_s`` (s) within ``v_max`` (L/s) and ``a_max`` (L/s^2),
    provided the distance fits (``<= max_rest_to_rest_distance``; larger distances are
    treated as that maximum, a bang-bang move).  The map is continuous and, for
    ``0 < sigma``, one-to-one, so a bounded optimiser needs no barrier for the limits.
    For a zero distance the move is a hold; ``(0, a_max, a_max)`` is returned.
    """
    D = np.abs(np.asarray(distance, dtype=float))
    T = np.asarray(duration_s, dtype=float)
    sg = np.clip(sigma, 0.0, 1.0)
    om = np.clip(omega, 0.0, 1.0)
    s_min = 2.0 / a_max
    # A hair inside the range, so that the cruise speed's discriminant stays >= 0 after
    # round-off (timed_move recomputes it from the ramps).
    s_max = np.maximum(_ramp_sum_max(D, T, v_max) * (1 - 1e-9), s_min)
    S = s_min + sg * (s_max - s_min)
    inv_acc = 0.5 * s_min + om * (S - s_min)
    acc, dec = 1.0 / inv_acc, 1.0 / (S - inv_acc)
    hold = D == 0
    v = np.where(hold, 0.0, np.minimum(_cruise_small_root(D, T, S), v_max))
    return (
        v,
        np.where(hold, a_max, np.minimum(acc, a_max)),
        np.where(hold, a_max, np.minimum(dec, a_max)),
    )


def chain_positions(
    t_s: ArrayLike,
    t_div_s: ArrayLike,
    x_div: ArrayLike,
    v_cruise: ArrayLike,
    accel: ArrayLike,
    decel: ArrayLike,
) -> np.ndarray:
    """Positions (L) at times ``t_s`` of a chain of timed rest-to-rest trapezoids.

    Move ``i`` goes from ``x_div[..., i]`` at ``t_div_s[..., i]`` to ``x_div[..., i+1]`` at
    ``t_div_s[..., i+1]`` with cruise speed ``v_cruise[..., i]`` and ramps ``accel``,
    ``decel`` (L/s, L/s^2), as :func:`timed_move` makes it.  Leading dimensions are a
    batch of chains (e.g. the perturbed patterns of a finite-difference Jacobian); the
    result has shape ``batch + t_s.shape`` for a 1-D ``t_s``.  Times outside the chain
    are clamped to its ends.
    """
    t = np.asarray(t_s, dtype=float)
    td = np.asarray(t_div_s, dtype=float)
    xd = np.asarray(x_div, dtype=float)
    v = np.asarray(v_cruise, dtype=float)
    a = np.asarray(accel, dtype=float)
    d = np.asarray(decel, dtype=float)
    batch = np.broadcast_shapes(td.shape[:-1], xd.shape[:-1], v.shape[:-1])
    td = np.broadcast_to(td, batch + td.shape[-1:]).reshape(-1, td.shape[-1])
    xd = np.broadcast_to(xd, batch + xd.shape[-1:]).reshape(-1, xd.shape[-1])
    v, a, d = (np.broadcast_to(z, batch + z.shape[-1:]).reshape(-1, z.shape[-1]) for z in (v, a, d))
    # Move of every time: the number of interior division times at or before it.
    idx = (t[None, None, :] >= td[:, 1:-1, None]).sum(axis=1)
    n_b, m = v.shape
    dist = np.diff(xd, axis=-1)
    # Phases per move, then gathered per time in one take (cheaper than per time).
    vp, ta, tc, tdec = trapezoid_phases(dist, v, a, d)
    per_move = np.stack(
        [td[:, :-1], xd[:, :-1], np.sign(dist), np.abs(dist), vp, ta, tc, tdec, a, d], axis=-1
    )
    g = per_move.reshape(n_b * m, -1)[np.arange(n_b)[:, None] * m + idx]
    tt = np.clip(t[None, :], td[:, :1], td[:, -1:])
    travelled = _distance_in_phases(tt - g[..., 0], *(g[..., k] for k in range(3, 10)))
    return (g[..., 1] + g[..., 2] * travelled).reshape(batch + t.shape)


def gaussian_track_sum(
    s_sorted: np.ndarray,
    centers: np.ndarray,
    fwhm: np.ndarray,
    weights: np.ndarray,
    cutoff_fwhm: float = 3.0,
    block: int = 128,
) -> np.ndarray:
    """``sum_k weights[k] * exp(-4 ln2 ((s - centers[k])/fwhm[k])**2)`` on sorted ``s``.

    Banded: nodes are sorted by centre and taken ``block`` at a time; each block is
    evaluated densely (one ``exp`` and one matrix-vector product) on the positions
    within ``cutoff_fwhm`` FWHMs of any of its nodes.  Contiguous blocks keep the
    truncation's saving without the overhead of scattering single (node, position)
    pairs.  This is the kernel of every etching-time evaluation (1-D lines, 2-D maps).
    """
    out = np.zeros(s_sorted.size)
    if centers.size == 0 or s_sorted.size == 0:
        return out
    order = np.argsort(centers, kind="stable")
    c, w, p = centers[order], weights[order], fwhm[order]
    coef = -FOUR_LN2 / p**2
    reach = cutoff_fwhm * p
    for k0 in range(0, c.size, block):
        k1 = min(k0 + block, c.size)
        j0 = int(np.searchsorted(s_sorted, np.min(c[k0:k1] - reach[k0:k1]), side="left"))
        j1 = int(np.searchsorted(s_sorted, np.max(c[k0:k1] + reach[k0:k1]), side="right"))
        if j1 <= j0:
            continue
        # Dense positions: fewer nodes at a time, so a block never exceeds MAX_BLOCK_PAIRS.
        step = max(1, MAX_BLOCK_PAIRS // (j1 - j0))
        for a in range(k0, k1, step):
            b = min(a + step, k1)
            d = s_sorted[None, j0:j1] - c[a:b, None]
            out[j0:j1] += w[a:b] @ np.exp(coef[a:b, None] * (d * d))
    return out


class LegacyModel:
    """The old ``LineModel`` methods (bound onto today's class by :func:`install`)."""

    BLOCK = 32

    def moves(self, x: ArrayLike) -> LineMoves:
        """The feasible trajectory of pattern ``x`` (see "Feasibility by construction").

        Apertures are clipped to the range and then, in scan order, each one is moved
        so that the step from the previous one fits in its move's time.  ``x`` may be a
        batch of patterns (leading dimensions).
        """
        lim = self.limits
        x = np.asarray(x, dtype=float)
        pat = self.pattern
        if x.shape[-1:] != (pat.size,):
            raise ValueError(f"x must have {pat.size} entries in its last axis, got {x.shape}")
        t = self.division_times(x)
        tau = np.diff(t, axis=-1)
        reach = (
            _REACH_FRACTION
            * max_rest_to_rest_distance(tau, lim.v_max_steps_s, lim.a_max_steps_s2)
            * lim.mm_per_step
        )
        A = np.clip(x[..., pat.aperture_slice], lim.phi_min_mm, lim.phi_max_mm)
        # In scan order; touch only what must move: A[i] + (A[i+1] - A[i]) is not always
        # A[i+1].  (Python floats for one pattern: numpy's per-call cost dominates there.)
        if A.ndim == 1:
            a_l, r_l = A.tolist(), reach.tolist()
            for i, rch in enumerate(r_l):
                if a_l[i + 1] - a_l[i] > rch:
                    a_l[i + 1] = a_l[i] + rch
                elif a_l[i + 1] - a_l[i] < -rch:
                    a_l[i + 1] = a_l[i] - rch
            A = np.array(a_l)
        else:
            for i in range(self.n_moves):
                a, b, rch = A[..., i], A[..., i + 1], reach[..., i]
                A[..., i + 1] = np.where(b - a > rch, a + rch, np.where(b - a < -rch, a - rch, b))
        v, acc, dec = shaped_trapezoid(
            np.diff(A, axis=-1) / lim.mm_per_step,
            tau,
            x[..., pat.sigma_slice],
            x[..., pat.omega_slice],
            lim.v_max_steps_s,
            lim.a_max_steps_s2,
        )
        return LineMoves(A, t, v, acc, dec)

    def _blocks(self, k0: int, k1: int, phi: np.ndarray) -> list[tuple]:
        """Gaussians of nodes ``k0:k1`` with apertures ``phi`` (mm), in blocks of nodes.

        Each block of :attr:`BLOCK` consecutive nodes covers the positions within
        ``cutoff_fwhm`` of its largest aperture; returns ``(k0, k1, j0, j1, q, E)`` per block
        with ``q = 4 ln2 (s_j - c_k)^2 / phi_k^2`` and ``E = exp(-q)``.
        """
        out = []
        cut = self.problem.cutoff_fwhm
        for b0 in range(k0, k1, self.BLOCK):
            b1 = min(b0 + self.BLOCK, k1)
            ph = phi[b0 - k0 : b1 - k0]
            reach = cut * float(ph.max())
            c0, c1 = self.c_nodes[b0], self.c_nodes[b1 - 1]
            j0 = int(np.searchsorted(self.s, min(c0, c1) - reach, side="left"))
            j1 = int(np.searchsorted(self.s, max(c0, c1) + reach, side="right"))
            if j1 <= j0:
                continue
            # q = 4 ln2 (s - c)^2 / phi^2, built in place (this is the model's inner loop).
            q = np.subtract.outer(self.c_nodes[b0:b1], self.s[j0:j1])
            np.square(q, out=q)
            q *= (FOUR_LN2 / (ph * ph))[:, None]
            # Beyond cutoff_fwhm of a node's own aperture its Gaussian is held at its value
            # there (~1e-11): negligible, and it never underflows to subnormal numbers,
            # which would slow every later product (and the least-squares SVD) a hundredfold.
            np.minimum(q, self._q_cut, out=q)
            E = np.negative(q)
            np.exp(E, out=E)
            out.append((b0, b1, j0, j1, q, E))
        return out

    def _nodes_of(self, i: int, t_a: float, t_b: float) -> tuple[int, int]:
        """Nodes ``t_a <= t < t_b`` of move ``i`` (the last move keeps the end node)."""
        k0 = int(np.searchsorted(self.t_nodes, t_a, side="left"))
        k1 = (
            self.t_nodes.size
            if i == self.m - 1
            else int(np.searchsorted(self.t_nodes, t_b, side="left"))
        )
        return k0, k1

    def part(self, key: tuple) -> tuple[int, int, np.ndarray]:
        """Contribution ``(j0, j1, values)`` of one move to ``T[j0:j1]`` (s)."""
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        i, A_a, A_b, v, acc, dec, t_a, t_b = key
        k0, k1 = self._nodes_of(i, t_a, t_b)
        part = (0, 0, np.zeros(0))
        if k1 > k0:
            dist = (A_b - A_a) / self.k
            if dist == 0:
                phi = np.full(k1 - k0, A_a)
            else:
                travelled = trapezoid_distance(self.t_nodes[k0:k1] - t_a, dist, v, acc, dec)
                phi = A_a + math.copysign(self.k, dist) * travelled
            blocks = self._blocks(k0, k1, phi)
            if blocks:
                j0, j1 = min(b[2] for b in blocks), max(b[3] for b in blocks)
                vals = np.zeros(j1 - j0)
                for b0, b1, c0, c1, _, E in blocks:
                    vals[c0 - j0 : c1 - j0] += (
                        self.w_nodes[b0:b1] * phi[b0 - k0 : b1 - k0] * self.amp
                    ) @ E
                part = (j0, j1, vals)
                # Kept for the Jacobian at this pattern (the step trf accepts next).
                self._gauss[key] = blocks
                if len(self._gauss) > 4 * self.m:
                    self._gauss.popitem(last=False)
        self.n_move_evals += 1
        self._cache[key] = part
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return part

    def jacobian(self, x: ArrayLike, step: float = 1e-6) -> np.ndarray:
        """Jacobian of :meth:`residual` (s per unit of each coordinate), shape ``(n_s, n_x)``.

        Chain rule through the apertures at the nodes: ``dT_j/dphi_k`` is analytic,
        ``w_k (phi2/phi0^2) E_kj (1 + 8 ln2 d_kj^2 / phi_k^2)`` with the Gaussian ``E`` of
        the node (one exponential per node and position, as one evaluation), and
        ``dphi_k/dx`` is a forward difference of the kinematics alone (steps
        ``step * scale``, into the box at an upper bound), for all coordinates at once.
        """
        x = np.asarray(x, dtype=float)
        pat = self.problem.pattern
        hi = pat.bounds()[1]
        h = step * pat.scale()
        h = np.where(x + h <= hi, h, -h)
        mv = self.problem.moves(x)
        # The pattern and its perturbations in one batch (row 0 is x itself).
        phi = self.node_apertures(self.problem.moves(x[None, :] + np.vstack([0 * h, np.diag(h)])))
        dphi = (phi[1:] - phi[:1]) / h[:, None]
        self.n_evals += x.size
        J = np.zeros((self.s.size, x.size))
        for key in self.keys(mv):
            blocks = self._gauss.get(key)
            if blocks is None:  # not computed lately: compute it (and the part) now
                self._cache.pop(key, None)
                self.part(key)
                blocks = self._gauss.get(key, [])
            for k0, k1, j0, j1, q, E in blocks:
                # sum_k w_k amp E_kj (1 + 2 q_kj) dphi_k: two products, no (k, j) temporaries
                # but q * E (this loop is half the cost of a trf iteration).
                D = (self.w_nodes[k0:k1] * self.amp)[:, None] * dphi[:, k0:k1].T
                J[j0:j1] += E.T @ D + 2.0 * ((q * E).T @ D)
        return J


def _init_extra(model) -> None:
    model._q_cut = FOUR_LN2 * model.problem.cutoff_fwhm**2
    model._gauss = OrderedDict()


def install():
    """Swap the numpy kernels into vsibf; returns a function that restores today's."""
    from vsibf.core import etching, motion
    from vsibf.line import problem

    saved = []

    def put(mod, name, value):
        saved.append((mod, name, getattr(mod, name, None)))
        setattr(mod, name, value)

    for name in (
        "trapezoid_phases",
        "trapezoid_distance",
        "_distance_in_phases",
        "_ramp_sum_max",
        "_cruise_small_root",
        "shaped_trapezoid",
        "chain_positions",
    ):
        put(motion, name, globals()[name])
    for name in ("trapezoid_distance", "shaped_trapezoid", "chain_positions"):
        put(problem, name, globals()[name])
    put(etching, "gaussian_track_sum", gaussian_track_sum)
    init = problem.LineModel.__init__

    def legacy_init(self, *a, **k):
        init(self, *a, **k)
        _init_extra(self)

    put(problem.LineModel, "__init__", legacy_init)
    for name in ("BLOCK", "_blocks", "_nodes_of", "part", "jacobian"):
        put(problem.LineModel, name, getattr(LegacyModel, name))
    put(problem.LineProblem, "moves", LegacyModel.moves)

    def restore():
        for mod, name, value in reversed(saved):
            if value is None:
                delattr(mod, name)
            else:
                setattr(mod, name, value)

    return restore
