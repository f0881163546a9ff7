"""Diaphragm motor kinematics: machine limits and trapezoidal velocity profiles.

The aperture is ``phi = k * D`` (paper eq. 1) with ``D`` the motor position in steps and
``k`` the gear ratio in mm/step.  A move is a rest-to-rest trapezoidal velocity
profile in steps: accelerate at ``accel`` to ``v_cruise``, cruise, decelerate at
``decel`` to rest (triangular when the cruise phase is empty).  A motor program is a
chain of such moves, position-continuous at the joints.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike

from .validation import as_float_array, check_increasing, check_scalar

#: Relative slack allowed when comparing against limits (floating-point round-off).
LIMIT_RTOL = 1e-9


# --------------------------------------------------------------------------- trapezoid kinematics
# The one implementation of trapezoidal kinematics in the package: the optimiser, the
# G-code planner model, the calibration fit and the conventional stage all call these.
# Units are generic: a length unit L (motor steps or mm), speeds in L/s, accelerations
# in L/s^2, times in s.  Every function broadcasts numpy arrays.


# The position law is compiled (numba) into numpy ufuncs: the line optimiser evaluates it
# on small arrays tens of thousands of times, where a dozen numpy temporaries per call cost
# more than the arithmetic.  Scalar code, the same operations in the same order as the
# array formulas in the docstrings, no fast-math: bit for bit what numpy computes.
_JIT = {"cache": True, "nogil": True, "fastmath": False}
_UFUNC = {"cache": True, "fastmath": False}
_F8 = numba.float64


@numba.njit(**_JIT)
def scalar_phases(D, v_peak, a, d):
    """:func:`trapezoid_phases` of one move of ``D >= 0`` (compiled; callable from numba code)."""
    # v = min(v_peak, sqrt(2 D a d / (a + d))); ta = v/a; td = v/d; tc = (D - v (ta+td)/2)/v
    if D == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    v = min(v_peak, math.sqrt(2.0 * D * a * d / (a + d)))
    ta = v / a
    td = v / d
    # LLVM evaluates both sides of the D == 0 branch; a divisor of 1 where v is 0 keeps the
    # discarded side from raising numpy's "invalid value" flag (the value is unchanged).
    tc = max(0.0, (D - 0.5 * v * (ta + td)) / (v if v > 0.0 else 1.0))
    return v, ta, tc, td


@numba.njit(**_JIT)
def scalar_travel(u, D, v, ta, tc, td, a, d):
    """:func:`trapezoid_distance` at one time from the phases: the one position law (compiled;
    callable from numba)."""
    ua = min(max(u, 0.0), ta)
    uc = min(max(u - ta, 0.0), tc)
    ud = min(max(u - ta - tc, 0.0), td)
    s = 0.5 * a * ua * ua + v * uc + v * ud - 0.5 * d * ud * ud
    return min(s, D)


@numba.guvectorize(
    [(_F8, _F8, _F8, _F8, _F8[:], _F8[:], _F8[:], _F8[:])],
    "(),(),(),()->(),(),(),()",
    **_UFUNC,
)
def _phases_ufunc(D, v_peak, a, d, v, ta, tc, td):  # pragma: no cover - compiled
    v[0], ta[0], tc[0], td[0] = scalar_phases(abs(D), v_peak, a, d)


@numba.vectorize([_F8(_F8, _F8, _F8, _F8, _F8)], **_UFUNC)
def _travel_ufunc(u, distance, v_peak, a, d):  # pragma: no cover - compiled
    D = abs(distance)
    v, ta, tc, td = scalar_phases(D, v_peak, a, d)
    return scalar_travel(u, D, v, ta, tc, td, a, d)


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
        Reached peak speed (L/s) and the durations of the three phases (s),
        ``t_accel = v/accel``, ``t_decel = v/decel``,
        ``t_cruise = max(0, (|D| - v (t_accel + t_decel)/2) / v)``; all zero for a zero
        distance.
    """
    a = np.asarray(accel, dtype=float)
    d = a if decel is None else np.asarray(decel, dtype=float)
    return tuple(
        np.asarray(x)
        for x in _phases_ufunc(
            np.asarray(distance, dtype=float), np.asarray(v_peak, dtype=float), a, d
        )
    )  # type: ignore[return-value]


def trapezoid_duration_s(
    distance: ArrayLike, v_peak: ArrayLike, accel: ArrayLike, decel: ArrayLike | None = None
) -> np.ndarray:
    """Duration (s) of a rest-to-rest trapezoid (see :func:`trapezoid_phases`)."""
    _, ta, tc, td = trapezoid_phases(distance, v_peak, accel, decel)
    return ta + tc + td


def trapezoid_distance(
    u_s: ArrayLike,
    distance: ArrayLike,
    v_peak: ArrayLike,
    accel: ArrayLike,
    decel: ArrayLike | None = None,
) -> np.ndarray:
    """Unsigned distance travelled (L) at local time ``u_s`` (s from the start) of a trapezoid.

    With the phases of :func:`trapezoid_phases` and ``u_a = clip(u, 0, t_a)``,
    ``u_c = clip(u - t_a, 0, t_c)``, ``u_d = clip(u - t_a - t_c, 0, t_d)``:
    ``min(|D|, a u_a^2/2 + v u_c + v u_d - d u_d^2/2)``.  Times before the start give 0 and
    after the end ``|distance|``; arguments broadcast.
    """
    a = np.asarray(accel, dtype=float)
    d = a if decel is None else np.asarray(decel, dtype=float)
    return np.asarray(
        _travel_ufunc(np.asarray(u_s, dtype=float), np.asarray(distance, dtype=float), v_peak, a, d)
    )


def trapezoid_velocity(
    u_s: ArrayLike,
    distance: ArrayLike,
    v_peak: ArrayLike,
    accel: ArrayLike,
    decel: ArrayLike | None = None,
) -> np.ndarray:
    """Unsigned speed (L/s) at local time ``u_s`` (s) of a rest-to-rest trapezoid."""
    a = np.asarray(accel, dtype=float)
    d = a if decel is None else np.asarray(decel, dtype=float)
    v, ta, tc, td = trapezoid_phases(distance, v_peak, a, d)
    u = np.asarray(u_s, dtype=float)
    up = np.where(u < ta, a * np.maximum(u, 0.0), v)
    down = v - d * np.clip(u - ta - tc, 0.0, td)
    return np.where((u < 0) | (u >= ta + tc + td), 0.0, np.minimum(up, down))


def trapezoid_time_s(
    travelled: ArrayLike,
    distance: ArrayLike,
    v_peak: ArrayLike,
    accel: ArrayLike,
    decel: ArrayLike | None = None,
) -> np.ndarray:
    """Local time (s) at which a trapezoid has travelled ``travelled`` (L): the inverse law.

    ``travelled`` is clipped to ``[0, |distance|]``.
    """
    a = np.asarray(accel, dtype=float)
    d = a if decel is None else np.asarray(decel, dtype=float)
    v, ta, tc, td = trapezoid_phases(distance, v_peak, a, d)
    D = np.abs(np.asarray(distance, dtype=float))
    s = np.clip(np.asarray(travelled, dtype=float), 0.0, D)
    sa = 0.5 * v * ta
    sc = sa + v * tc
    with np.errstate(divide="ignore", invalid="ignore"):
        u_acc = np.sqrt(2.0 * np.minimum(s, sa) / a)
        u_cru = ta + (np.clip(s, sa, sc) - sa) / v
        sd = np.maximum(s - sc, 0.0)
        u_dec = ta + tc + (v - np.sqrt(np.maximum(v * v - 2.0 * d * sd, 0.0))) / d
    out = np.where(s <= sa, u_acc, np.where(s <= sc, u_cru, u_dec))
    return np.where(D == 0, 0.0, out)


@numba.njit(**_JIT)
def scalar_max_rest_to_rest(T, v_max, a_max):
    """:func:`max_rest_to_rest_distance` of one duration (compiled; callable from numba)."""
    if T <= 2 * v_max / a_max:
        return a_max * T * T / 4
    return v_max * (T - v_max / a_max)


_max_rest_to_rest = numba.vectorize([_F8(_F8, _F8, _F8)], **_UFUNC)(scalar_max_rest_to_rest.py_func)


def max_rest_to_rest_distance(duration_s: ArrayLike, v_max: float, a_max: float) -> np.ndarray:
    """Longest rest-to-rest move (L) that fits in ``duration_s`` at ``v_max`` (L/s), ``a_max``:
    ``a_max T^2 / 4`` while ``T <= 2 v_max / a_max``, else ``v_max (T - v_max / a_max)``."""
    return np.asarray(_max_rest_to_rest(np.asarray(duration_s, dtype=float), v_max, a_max))


def fraction_trapezoid(
    distance: ArrayLike, duration_s: ArrayLike, p: ArrayLike, q: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trapezoid of a rest-to-rest move given its shape fractions: ``(v, accel, decel)``.

    The acceleration lasts ``t_a = p * duration`` and the deceleration
    ``t_d = q * (1 - p) * duration`` (so ``t_a + t_d <= duration`` for ``p, q`` in
    ``(0, 1]``); the cruise speed follows from the distance,
    ``v = |D| / (duration - (t_a + t_d) / 2)``, and ``accel = v / t_a``, ``decel = v / t_d``.
    For a given move ``(p, q)`` and ``(accel, decel)`` are one-to-one; the fractions keep
    the ramp shape independent of the move's length.  Units: L, s, L/s, L/s^2.
    """
    D = np.abs(np.asarray(distance, dtype=float))
    T = np.asarray(duration_s, dtype=float)
    ta = np.asarray(p, dtype=float) * T
    td = np.asarray(q, dtype=float) * (1.0 - np.asarray(p, dtype=float)) * T
    v = D / (T - 0.5 * (ta + td))
    return v, v / ta, v / td


def ramp_sum_range(
    distance: ArrayLike, duration_s: ArrayLike, v_max: float, a_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """Range ``(S_min, S_max)`` of ``S = 1/accel + 1/decel`` (s^2/L) of feasible timed moves.

    A rest-to-rest move of ``|distance|`` (L) lasting exactly ``duration_s`` (s) with ramps
    ``accel``, ``decel`` cruises at the small root of ``|D| = v T - v^2 S / 2``
    (:func:`cruise_speed_for_duration`), which grows with ``S``.  It respects the limits
    when both ramps are at most ``a_max`` (``S >= S_min = 2 / a_max``), the root exists
    (``S <= T^2 / (2 |D|)``, a triangle filling the whole duration) and the cruise speed is
    at most ``v_max`` (``S <= 2 (v_max T - |D|) / v_max^2`` once ``2 |D| / T > v_max``).
    The range is empty (``S_max < S_min``) exactly when ``|D|`` exceeds
    :func:`max_rest_to_rest_distance`; ``S_max`` is ``inf`` for a zero distance.
    """
    D = np.abs(np.asarray(distance, dtype=float))
    T = np.asarray(duration_s, dtype=float)
    s_max = np.where(D > 0, _ramp_sum_max(D, T, v_max), np.inf)
    return np.full(s_max.shape, 2.0 / a_max), s_max


@numba.njit(**_JIT)
def _ramp_sum_max_scalar(D, T, v_max):
    if 2.0 * D <= v_max * T:
        return T * T / (2.0 * max(D, 1e-12))
    return 2.0 * (v_max * T - D) / v_max**2


@numba.njit(**_JIT)
def _cruise_small_root_scalar(D, T, S):
    return 2.0 * D / (T + math.sqrt(max(T * T - 2.0 * S * D, 0.0)))


#: ``S_max`` of :func:`ramp_sum_range` for ``|D| > 0`` (huge, finite, for ``D = 0``):
#: ``T^2 / (2 |D|)`` while ``2 |D| <= v_max T``, else ``2 (v_max T - |D|) / v_max^2``.
_ramp_sum_max = numba.vectorize([_F8(_F8, _F8, _F8)], **_UFUNC)(_ramp_sum_max_scalar.py_func)
#: Small root of ``|D| = v T - v^2 S / 2`` (the cruise speed), stable form
#: ``2 |D| / (T + sqrt(max(T^2 - 2 S |D|, 0)))``; no checks.
_cruise_small_root = numba.vectorize([_F8(_F8, _F8, _F8)], **_UFUNC)(
    _cruise_small_root_scalar.py_func
)


@numba.njit(**_JIT)
def scalar_shaped_trapezoid(distance, T, sigma, omega, v_max, a_max):
    """:func:`shaped_trapezoid` of one move: ``(v, accel, decel)`` (compiled; callable from numba).

    The scalar core of the ufunc, also called by the line problem's compiled moves.
    """
    D = abs(distance)
    sg = min(max(sigma, 0.0), 1.0)
    om = min(max(omega, 0.0), 1.0)
    s_min = 2.0 / a_max
    # A hair inside the range, so that the cruise speed's discriminant stays >= 0 after
    # round-off (timed_move recomputes it from the ramps).
    s_max = max(_ramp_sum_max_scalar(D, T, v_max) * (1 - 1e-9), s_min)
    S = s_min + sg * (s_max - s_min)
    inv_acc = 0.5 * s_min + om * (S - s_min)
    if D == 0.0:
        return 0.0, a_max, a_max
    return (
        min(_cruise_small_root_scalar(D, T, S), v_max),
        min(1.0 / inv_acc, a_max),
        min(1.0 / (S - inv_acc), a_max),
    )


@numba.guvectorize(
    [(_F8, _F8, _F8, _F8, _F8, _F8, _F8[:], _F8[:], _F8[:])],
    "(),(),(),(),(),()->(),(),()",
    **_UFUNC,
)
def _shaped_ufunc(distance, T, sigma, omega, v_max, a_max, v, acc, dec):  # pragma: no cover
    v[0], acc[0], dec[0] = scalar_shaped_trapezoid(distance, T, sigma, omega, v_max, a_max)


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
    out = _shaped_ufunc(
        np.asarray(distance, dtype=float),
        np.asarray(duration_s, dtype=float),
        np.asarray(sigma, dtype=float),
        np.asarray(omega, dtype=float),
        float(v_max),
        float(a_max),
    )
    return tuple(np.asarray(z) for z in out)  # type: ignore[return-value]


def trapezoid_shape(
    distance: ArrayLike,
    duration_s: ArrayLike,
    accel: ArrayLike,
    decel: ArrayLike,
    v_max: float,
    a_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`shaped_trapezoid`: ``(sigma, omega)`` of given ramps, clipped to [0, 1]."""
    D = np.abs(np.asarray(distance, dtype=float))
    s_min, s_max = ramp_sum_range(D, duration_s, v_max, a_max)
    ia, idc = 1.0 / np.asarray(accel, dtype=float), 1.0 / np.asarray(decel, dtype=float)
    S = ia + idc
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.where(s_max > s_min, (S - s_min) / (s_max - s_min), 0.0)
        omega = np.where(S > s_min, (ia - 0.5 * s_min) / (S - s_min), 0.5)
    return np.clip(np.nan_to_num(sigma), 0.0, 1.0), np.clip(np.nan_to_num(omega, nan=0.5), 0.0, 1.0)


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
    v, a, d = (
        np.ascontiguousarray(np.broadcast_to(z, batch + z.shape[-1:]).reshape(-1, z.shape[-1]))
        for z in (v, a, d)
    )
    td, xd = np.ascontiguousarray(td), np.ascontiguousarray(xd)
    out = np.empty((td.shape[0], t.size))
    chain_kernel(t.ravel(), td, xd, v, a, d, out)
    return out.reshape(batch + t.shape)


@numba.njit(**_JIT)
def chain_kernel(t, td, xd, v, a, d, out):  # pragma: no cover - compiled
    # Per chain: the phases of its moves, then at each time the move it is in (the number
    # of interior division times at or before it; they increase) and the position law.
    # A move of a later chain that equals the first chain's (the same division times,
    # positions and ramps) gives the first chain's positions bit
    # for bit, so they are copied: a Jacobian's perturbed chains differ in a move or two.
    n_b, m = v.shape
    ph = np.empty((m, 4))
    same = np.zeros(m, dtype=np.bool_)
    for b in range(n_b):
        for i in range(m):
            ph[i, 0], ph[i, 1], ph[i, 2], ph[i, 3] = scalar_phases(
                abs(xd[b, i + 1] - xd[b, i]), v[b, i], a[b, i], d[b, i]
            )
            same[i] = (
                b > 0
                and td[b, i] == td[0, i]
                and td[b, i + 1] == td[0, i + 1]
                and xd[b, i] == xd[0, i]
                and xd[b, i + 1] == xd[0, i + 1]
                and v[b, i] == v[0, i]
                and a[b, i] == a[0, i]
                and d[b, i] == d[0, i]
            )
        for j in range(t.size):
            i = np.searchsorted(td[b, 1:m], t[j], side="right")
            # (Clamping to the chain's ends uses td[b, 0] or td[b, m] only in the first or
            # the last move, whose sameness includes them.)
            if same[i]:
                out[b, j] = out[0, j]
                continue
            tt = min(max(t[j], td[b, 0]), td[b, m])
            dist = xd[b, i + 1] - xd[b, i]
            sgn = 1.0 if dist > 0 else (-1.0 if dist < 0 else 0.0)
            travelled = scalar_travel(
                tt - td[b, i], abs(dist), ph[i, 0], ph[i, 1], ph[i, 2], ph[i, 3], a[b, i], d[b, i]
            )
            out[b, j] = xd[b, i] + sgn * travelled


def block_duration_s(
    length: ArrayLike,
    v_entry: ArrayLike,
    v_exit: ArrayLike,
    v_nominal: ArrayLike,
    accel: ArrayLike,
) -> np.ndarray:
    """Duration (s) of a block of ``length`` (L) entered at ``v_entry`` and left at ``v_exit``.

    The block ramps at ``accel`` (L/s^2) towards its nominal speed ``v_nominal`` (L/s),
    cruises if it reaches it, and ramps to ``v_exit``; entry and exit speeds above the
    nominal one are lowered to it (a planner never joins blocks faster than their nominal
    speeds).  The entry/exit speeds must be reachable within the length (a planner's
    forward and backward passes guarantee it).  This is GRBL's per-block profile and, with
    zero end speeds, the rest-to-rest trapezoid.
    """
    L = np.asarray(length, dtype=float)
    c = np.asarray(v_nominal, dtype=float)
    a = np.asarray(accel, dtype=float)
    e = np.minimum(np.asarray(v_entry, dtype=float), c)
    x = np.minimum(np.asarray(v_exit, dtype=float), c)
    vp = np.minimum(c, np.sqrt((2.0 * a * L + e * e + x * x) / 2.0))
    cruise = np.maximum(L - (vp * vp - e * e) / (2 * a) - (vp * vp - x * x) / (2 * a), 0.0)
    return (vp - e) / a + (vp - x) / a + cruise / np.maximum(vp, 1e-300)


def block_speed_for_duration(
    length: float,
    duration_s: float,
    v_entry: float,
    v_exit: float,
    accel: float,
    v_max: float = math.inf,
) -> float:
    """Nominal speed (L/s) that makes a block last ``duration_s`` (s); see :func:`block_duration_s`.

    The duration falls monotonically with the nominal speed, so the root is bracketed and
    found with :func:`scipy.optimize.brentq`.  Where even ``v_max`` (or, without a speed
    limit, the acceleration-limited peak) is too slow, the fastest speed is returned.
    """
    from scipy.optimize import brentq

    L, dt, a = float(length), float(duration_s), float(accel)
    if L <= 0:
        return 0.0
    if not dt > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")

    def excess(c: float) -> float:
        return float(block_duration_s(L, v_entry, v_exit, c, a)) - dt

    # Above the acceleration-limited peak a higher nominal speed changes nothing.
    peak = math.sqrt((2.0 * a * L + v_entry**2 + v_exit**2) / 2.0)
    hi = min(float(v_max), max(peak, v_entry, v_exit))
    if excess(hi) >= 0:
        return hi
    lo = min(hi, 1e-3 * L / dt)  # lasts >= 1000 dt: the root lies above
    return float(brentq(excess, lo, hi, xtol=1e-12 * hi, rtol=1e-12, maxiter=200))


@dataclass(frozen=True)
class MachineLimits:
    """Limits of the variable diaphragm's motor (defaults: paper Table 1).

    Parameters
    ----------
    v_max_steps_s : float
        Upper velocity limit ``v_u``, steps/s (600).
    a_max_steps_s2 : float
        Upper acceleration limit ``a_u``, steps/s^2 (30).
    mm_per_step : float
        Gear ratio ``k``, mm of aperture per motor step (1/1000).
    phi_min_mm : float
        Smallest aperture, mm.  The paper leaves it open; 3 mm (``phi0/12``) is our
        default: a diaphragm closed much further passes a beam too weak and too
        distorted for the Gaussian model, and 3 mm still lets the etching time fall
        to 0.7 % of the largest aperture's.
    phi_max_mm : float
        Largest aperture ``phi0``, mm (36).
    """

    v_max_steps_s: float = 600.0
    a_max_steps_s2: float = 30.0
    mm_per_step: float = 1.0 / 1000.0
    phi_min_mm: float = 3.0
    phi_max_mm: float = 36.0

    def __post_init__(self) -> None:
        for name in ("v_max_steps_s", "a_max_steps_s2", "mm_per_step", "phi_min_mm", "phi_max_mm"):
            check_scalar(name, getattr(self, name), lo=0, lo_open=True)
        if self.phi_min_mm >= self.phi_max_mm:
            raise ValueError(
                f"phi_min_mm must be < phi_max_mm={self.phi_max_mm!r}, got {self.phi_min_mm!r}"
            )

    @property
    def v_max_mm_s(self) -> float:
        """Largest aperture speed, mm/s."""
        return self.v_max_steps_s * self.mm_per_step

    @property
    def a_max_mm_s2(self) -> float:
        """Largest aperture acceleration, mm/s^2."""
        return self.a_max_steps_s2 * self.mm_per_step

    def mm_to_steps(self, phi_mm: ArrayLike) -> np.ndarray:
        """Aperture (mm) to motor position (steps), ``D = phi / k``."""
        return np.asarray(phi_mm, dtype=float) / self.mm_per_step

    def steps_to_mm(self, steps: ArrayLike) -> np.ndarray:
        """Motor position (steps) to aperture (mm), ``phi = k D``."""
        return np.asarray(steps, dtype=float) * self.mm_per_step


@dataclass(frozen=True)
class TrapezoidalMove:
    """One rest-to-rest trapezoidal move of the motor, in steps and seconds.

    Parameters
    ----------
    t0_s : float
        Start time, s.
    x0_steps : float
        Start position, steps.
    distance_steps : float
        Signed travel, steps.
    v_cruise_steps_s : float
        Cruise (peak) speed, steps/s, > 0 unless the move is a hold.
    accel_steps_s2, decel_steps_s2 : float
        Acceleration and deceleration magnitudes, steps/s^2.
    hold_s : float
        Rest time appended after the move, s (the whole segment is a hold when
        ``distance_steps == 0``).
    """

    t0_s: float
    x0_steps: float
    distance_steps: float
    v_cruise_steps_s: float
    accel_steps_s2: float
    decel_steps_s2: float
    hold_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("t0_s", "x0_steps", "distance_steps"):
            check_scalar(name, getattr(self, name))
        check_scalar("v_cruise_steps_s", self.v_cruise_steps_s, lo=0)
        check_scalar("hold_s", self.hold_s, lo=0)
        for name in ("accel_steps_s2", "decel_steps_s2"):
            check_scalar(name, getattr(self, name), lo=0, lo_open=True)
        if self.distance_steps != 0 and self.v_cruise_steps_s <= 0:
            raise ValueError(
                f"v_cruise_steps_s must be > 0 for a move of distance_steps="
                f"{self.distance_steps!r}, got {self.v_cruise_steps_s!r}"
            )

    def _phases(self) -> tuple[np.ndarray, ...]:
        return trapezoid_phases(
            self.distance_steps, self.v_cruise_steps_s, self.accel_steps_s2, self.decel_steps_s2
        )

    @property
    def t_accel_s(self) -> float:
        return float(self._phases()[1])

    @property
    def t_decel_s(self) -> float:
        return float(self._phases()[3])

    @property
    def t_cruise_s(self) -> float:
        return float(self._phases()[2])

    def travelled_steps(self, t_s: ArrayLike) -> np.ndarray:
        """Unsigned distance (steps) travelled at absolute times ``t_s`` (s)."""
        return trapezoid_distance(
            np.asarray(t_s, dtype=float) - self.t0_s,
            self.distance_steps,
            self.v_cruise_steps_s,
            self.accel_steps_s2,
            self.decel_steps_s2,
        )

    def time_at_s(self, travelled_steps: ArrayLike) -> np.ndarray:
        """Absolute time (s) at which the move has travelled ``travelled_steps`` (unsigned)."""
        return self.t0_s + trapezoid_time_s(
            travelled_steps,
            self.distance_steps,
            self.v_cruise_steps_s,
            self.accel_steps_s2,
            self.decel_steps_s2,
        )

    @property
    def move_time_s(self) -> float:
        """Duration of the motion itself (without the hold), s."""
        return self.t_accel_s + self.t_cruise_s + self.t_decel_s

    @property
    def duration_s(self) -> float:
        """Total segment duration including the hold, s."""
        return self.move_time_s + self.hold_s

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s

    @property
    def x1_steps(self) -> float:
        return self.x0_steps + self.distance_steps

    def violations(self, limits: MachineLimits) -> list[str]:
        """Human-readable list of limit violations (empty if feasible)."""
        out = []
        tol = 1 + LIMIT_RTOL
        if self.distance_steps != 0:
            if self.v_cruise_steps_s > limits.v_max_steps_s * tol:
                out.append(
                    f"v_cruise {self.v_cruise_steps_s:.6g} > v_max {limits.v_max_steps_s:g} steps/s"
                )
            if self.accel_steps_s2 > limits.a_max_steps_s2 * tol:
                out.append(
                    f"accel {self.accel_steps_s2:.6g} > a_max {limits.a_max_steps_s2:g} steps/s^2"
                )
            if self.decel_steps_s2 > limits.a_max_steps_s2 * tol:
                out.append(
                    f"decel {self.decel_steps_s2:.6g} > a_max {limits.a_max_steps_s2:g} steps/s^2"
                )
        lo = limits.mm_to_steps(limits.phi_min_mm) / tol
        hi = limits.mm_to_steps(limits.phi_max_mm) * tol
        for name, x in (("start", self.x0_steps), ("end", self.x1_steps)):
            if not lo <= x <= hi:
                out.append(f"{name} position {x:.6g} steps outside [{lo:.6g}, {hi:.6g}]")
        return out


def fastest_move(
    t0_s: float, x0_steps: float, distance_steps: float, limits: MachineLimits
) -> TrapezoidalMove:
    """Minimum-time rest-to-rest move at the machine limits (triangular when short).

    A move shorter than ``v_max**2 / a_max`` steps never reaches ``v_max``.
    """
    if not isinstance(limits, MachineLimits):
        raise ValueError(f"limits must be a MachineLimits, got {type(limits).__name__}")
    a = limits.a_max_steps_s2
    dist = abs(check_scalar("distance_steps", distance_steps))
    check_scalar("t0_s", t0_s)
    check_scalar("x0_steps", x0_steps)
    v_peak = min(limits.v_max_steps_s, math.sqrt(a * dist))
    return TrapezoidalMove(t0_s, x0_steps, float(distance_steps), v_peak if dist else 0.0, a, a)


def min_move_time_s(distance_steps: ArrayLike, limits: MachineLimits) -> np.ndarray:
    """Shortest possible duration (s) of rest-to-rest moves of the given lengths (steps)."""
    dist = np.abs(np.asarray(distance_steps, dtype=float))
    a, v = limits.a_max_steps_s2, limits.v_max_steps_s
    tri = 2 * np.sqrt(dist / a)
    trap = dist / v + v / a
    return np.where(dist <= v * v / a, tri, trap)


def cruise_speed_for_duration(
    distance_steps: ArrayLike, duration_s: ArrayLike, accel: ArrayLike, decel: ArrayLike
) -> np.ndarray:
    """Cruise speed (steps/s) that completes a rest-to-rest move in exactly ``duration_s``.

    Solves ``|D| = v*T - v^2/(2a) - v^2/(2d)`` for the smaller root; ``NaN`` where no
    real root exists (the move cannot be made in that time at those accelerations).
    """
    D = np.abs(np.asarray(distance_steps, dtype=float))
    T = np.asarray(duration_s, dtype=float)
    S = 1.0 / np.asarray(accel, dtype=float) + 1.0 / np.asarray(decel, dtype=float)
    # Numerically stable form of the small root, (T - sqrt(disc)) / S.
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(T * T - 2.0 * S * D >= 0, _cruise_small_root(D, T, S), np.nan)
    return np.where(D == 0, 0.0, v)


def timed_move(
    t0_s: float,
    x0_steps: float,
    distance_steps: float,
    duration_s: float,
    accel_steps_s2: float,
    decel_steps_s2: float,
) -> TrapezoidalMove:
    """Rest-to-rest move that lasts exactly ``duration_s`` with the given ramps.

    Raises
    ------
    ValueError
        If the move cannot be completed in ``duration_s`` with these accelerations.
    """
    v = float(cruise_speed_for_duration(distance_steps, duration_s, accel_steps_s2, decel_steps_s2))
    if not np.isfinite(v):
        need = 2 * math.sqrt((0.5 / accel_steps_s2 + 0.5 / decel_steps_s2) * abs(distance_steps))
        raise ValueError(
            f"duration_s={duration_s!r} is too short for distance_steps={distance_steps!r} with "
            f"accel={accel_steps_s2!r}, decel={decel_steps_s2!r} steps/s^2 (needs >= {need:.6g} s)"
        )
    if distance_steps == 0:
        return TrapezoidalMove(
            t0_s, x0_steps, 0.0, 0.0, accel_steps_s2, decel_steps_s2, hold_s=duration_s
        )
    return TrapezoidalMove(t0_s, x0_steps, float(distance_steps), v, accel_steps_s2, decel_steps_s2)


@dataclass(frozen=True)
class MotorProgram:
    """A chain of trapezoidal moves executed back to back (what a controller runs).

    Attributes
    ----------
    moves : tuple of TrapezoidalMove
        Consecutive moves; each starts where and when the previous one ends.
    """

    moves: tuple[TrapezoidalMove, ...]

    def __post_init__(self) -> None:
        if not self.moves:
            raise ValueError("moves must hold at least one TrapezoidalMove, got none")
        bad = [i for i, m in enumerate(self.moves) if not isinstance(m, TrapezoidalMove)]
        if bad:
            raise ValueError(
                f"moves must be TrapezoidalMove objects; moves[{bad[0]}] is "
                f"{type(self.moves[bad[0]]).__name__}"
            )
        for i in range(1, len(self.moves)):
            a, b = self.moves[i - 1], self.moves[i]
            if not math.isclose(a.t1_s, b.t0_s, rel_tol=1e-9, abs_tol=1e-9):
                raise ValueError(
                    f"moves[{i}] starts at t={b.t0_s!r} s, previous ends at {a.t1_s!r} s"
                )
            if not math.isclose(a.x1_steps, b.x0_steps, rel_tol=1e-12, abs_tol=1e-6):
                raise ValueError(
                    f"moves[{i}] starts at {b.x0_steps!r} steps, previous ends at {a.x1_steps!r} "
                    "steps"
                )

    @property
    def t_start_s(self) -> float:
        return self.moves[0].t0_s

    @property
    def t_end_s(self) -> float:
        return self.moves[-1].t1_s

    def violations(self, limits: MachineLimits) -> list[str]:
        """All limit violations, prefixed by the move index (empty if feasible)."""
        return [f"move {i}: {v}" for i, m in enumerate(self.moves) for v in m.violations(limits)]

    def is_feasible(self, limits: MachineLimits) -> bool:
        return not self.violations(limits)

    def sample(self, t_s: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (steps), velocity (steps/s) and acceleration (steps/s^2) at ``t_s``.

        Times outside the program are clamped to its ends (the motor rests there).
        """
        return sample_moves(self.moves, t_s)

    def as_table(self) -> list[dict]:
        """One dict per move (times in s, positions in steps, rates in steps/s, steps/s^2)."""
        return [
            {
                "t0_s": m.t0_s,
                "duration_s": m.duration_s,
                "x0_steps": m.x0_steps,
                "distance_steps": m.distance_steps,
                "v_cruise_steps_s": m.v_cruise_steps_s,
                "accel_steps_s2": m.accel_steps_s2,
                "decel_steps_s2": m.decel_steps_s2,
                "t_accel_s": m.t_accel_s,
                "t_cruise_s": m.t_cruise_s,
                "t_decel_s": m.t_decel_s,
                "hold_s": m.hold_s,
            }
            for m in self.moves
        ]


def sample_moves(
    moves: Sequence[TrapezoidalMove], t_s: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised sampling of consecutive moves; see :meth:`MotorProgram.sample`."""
    t = as_float_array("t_s", t_s)
    if not moves:
        raise ValueError("moves must contain at least one move")
    t0 = np.array([m.t0_s for m in moves])
    x0 = np.array([m.x0_steps for m in moves])
    dist = np.array([m.distance_steps for m in moves])
    vc = np.array([m.v_cruise_steps_s for m in moves])
    a = np.array([m.accel_steps_s2 for m in moves])
    d = np.array([m.decel_steps_s2 for m in moves])
    tt = np.clip(t, t0[0], moves[-1].t1_s)
    i = np.clip(np.searchsorted(t0, tt, side="right") - 1, 0, len(moves) - 1)
    u = tt - t0[i]
    sign = np.sign(dist[i])
    pos = x0[i] + sign * trapezoid_distance(u, dist[i], vc[i], a[i], d[i])
    vel = sign * trapezoid_velocity(u, dist[i], vc[i], a[i], d[i])
    _, ta, tc, td = trapezoid_phases(dist[i], vc[i], a[i], d[i])
    acc = sign * np.where(
        u < ta, a[i], np.where(u < ta + tc, 0.0, np.where(u < ta + tc + td, -d[i], 0.0))
    )
    return pos, vel, acc


def finite_difference_kinematics(
    t_s: ArrayLike, x: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity and acceleration of a sampled position by central differences.

    Returns ``(t_mid, v, a)`` where ``v`` is on the interval midpoints ``t_mid`` and
    ``a`` on the interior samples; units follow ``x`` (per s, per s^2).
    """
    t = as_float_array("t_s", t_s, ndim=1)
    xx = as_float_array("x", x, ndim=1)
    check_increasing("t_s", t)
    v = np.diff(xx) / np.diff(t)
    tm = 0.5 * (t[1:] + t[:-1])
    a = np.diff(v) / np.diff(tm)
    return tm, v, a


#: Waypoints closer than this (steps) are one position: the move between them is a hold
#: (a millionth of a step; :class:`MotorProgram` joins moves to 1e-6 steps).
HOLD_STEPS = 1e-6


def program_from_waypoints(
    times_s: Iterable[float],
    positions_steps: Iterable[float],
    accel_steps_s2: Iterable[float],
    decel_steps_s2: Iterable[float],
) -> MotorProgram:
    """Chain of timed rest-to-rest moves through ``positions_steps`` at ``times_s``.

    Move ``i`` goes from waypoint ``i`` to ``i+1`` in exactly
    ``times_s[i+1] - times_s[i]`` with ramps ``accel[i]``, ``decel[i]``; waypoints less than
    :data:`HOLD_STEPS` apart are joined by a hold.
    """
    t = np.asarray(list(times_s), dtype=float)
    x = np.asarray(list(positions_steps), dtype=float)
    acc = np.asarray(list(accel_steps_s2), dtype=float)
    dec = np.asarray(list(decel_steps_s2), dtype=float)
    if t.size < 2 or x.size != t.size or acc.size != t.size - 1 or dec.size != t.size - 1:
        raise ValueError(
            f"need n waypoints and n-1 ramps: got {t.size} times, {x.size} positions, "
            f"{acc.size} accelerations, {dec.size} decelerations"
        )
    check_increasing("times_s", t)
    d = np.diff(x)
    # A step shorter than HOLD_STEPS between two waypoints is a hold: the waypoints are two
    # equal apertures up to round-off (mm -> steps), and ramps shaped for one rounding of
    # the distance can be infeasible for another (7.3e-11 steps with ramps of 1.7e-11 and
    # 1.7e-14 steps/s^2 needed 91.9 s of a 90.9 s move; found with the compiled line solver).
    d[np.abs(d) < HOLD_STEPS] = 0.0
    moves = [
        timed_move(t[i], x[i], d[i], t[i + 1] - t[i], acc[i], dec[i]) for i in range(t.size - 1)
    ]
    return MotorProgram(tuple(moves))
