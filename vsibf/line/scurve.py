"""Target spline, division points and the S-curve decomposition (paper sec. 4.2.2).

A target etching-time profile is represented by a smoothing B-spline (scipy's
``make_smoothing_spline``; its smoothing parameter is chosen by generalized
cross-validation unless given).  Its stationary points (roots of the derivative)
split it into monotone pieces, the "S-curves"; each S-curve is matched by one
rest-to-rest trapezoidal move of the diaphragm motor (the S-curve transformation).
Division points are found automatically: extrema closer together than
``min_segment_mm`` or shallower than ``min_prominence`` (relative to the profile's
range) are removed in pairs, smallest first, so that the remaining ones alternate
between maxima and minima.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import BSpline, PPoly, make_smoothing_spline
from scipy.linalg import solve_banded

from ..core.validation import as_float_array, check_increasing, check_same_length, check_scalar

#: Target grids whose natural-spline system :func:`target_spline` keeps (see there).
SPLINE_SYSTEMS_KEPT = 16
_SYSTEMS: OrderedDict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()
_SYSTEMS_LOCK = threading.Lock()  # lines may be optimised on threads (a dask worker's, say)


def target_spline(s_mm: ArrayLike, target_s: ArrayLike, smoothing: float | None = None) -> BSpline:
    """Smoothing cubic B-spline of a target etching-time profile (s over mm).

    ``smoothing`` is scipy's ``lam`` (``None``: generalized cross-validation).
    """
    s = as_float_array("s_mm", s_mm, ndim=1)
    T = as_float_array("target_etching_time_s", target_s, ndim=1)
    check_same_length(s_mm=s, target_etching_time_s=T)
    check_increasing("s_mm", s)
    if s.size < 5:
        raise ValueError(f"s_mm must hold at least 5 points for a cubic spline, got {s.size}")
    if smoothing is None:
        return make_smoothing_spline(s, T)
    smoothing = check_scalar("smoothing", smoothing, lo=0)
    # With lam given, scipy's make_smoothing_spline solves (X + lam W^-1 E) c = y, where the
    # banded X and E depend on the grid alone; building them (a Python loop over the grid)
    # is most of its cost, and every line of a part shares one grid.  So they are built
    # once per grid, by scipy's own steps (_natural_spline_system), and the rest is
    # scipy's: the same operations in the same order, the same spline bit for bit
    # (tests/test_line_compiled.py compares it with make_smoothing_spline).
    X, wE, t = _natural_spline_system(s)
    c = solve_banded((2, 2), X + smoothing * wE, T)
    # Back from the natural-spline basis to the B-spline basis (scipy's eq. 2.2.10).
    c_ = np.r_[
        c[0:1] * (t[5] + t[4] - 2 * t[3]) + c[1:2],
        c[0:1] * (t[5] - t[3]) + c[1:2],
        c[1:-1],
        c[-1:-2:-1] * (t[-4] - t[-6]) + c[-2:-3:-1],
        c[-1:-2:-1] * (2 * t[-4] - t[-5] - t[-6]) + c[-2:-3:-1],
    ]
    return BSpline.construct_fast(t, c_, 3)


def _coeff_of_divided_diff(x: np.ndarray) -> np.ndarray:
    # Coefficients of the divided difference on x, in scipy's order of operations.
    n = x.shape[0]
    res = np.zeros(n)
    for i in range(n):
        pp = 1.0
        for k in range(n):
            if k != i:
                pp *= x[i] - x[k]
        res[i] = 1.0 / pp
    return res


def _natural_spline_system(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(X, 6 E, knots)`` of scipy's make_smoothing_spline on grid ``x`` (unit weights), kept.

    The banded design matrix in the basis of natural cubic splines and the penalty
    matrix, as ``scipy.interpolate.make_smoothing_spline`` builds them (scipy 1.17,
    BSD-3-Clause: its refs. [4], eqs. 2.1.7); kept for the last
    :data:`SPLINE_SYSTEMS_KEPT` grids (read-only arrays).
    """
    key = x.tobytes()
    with _SYSTEMS_LOCK:
        hit = _SYSTEMS.get(key)
        if hit is not None:
            _SYSTEMS.move_to_end(key)
            return hit
    n = x.shape[0]
    t = np.r_[[x[0]] * 3, x, [x[-1]] * 3]
    X_bspl = BSpline.design_matrix(x, t, 3)
    X = np.zeros((5, n))
    for i in range(1, 4):
        X[i, 2:-2] = X_bspl[i : i - 4, 3:-3][np.diag_indices(n - 4)]
    X[1, 1] = X_bspl[0, 0]
    X[2, :2] = ((x[2] + x[1] - 2 * x[0]) * X_bspl[0, 0], X_bspl[1, 1] + X_bspl[1, 2])
    X[3, :2] = ((x[2] - x[0]) * X_bspl[1, 1], X_bspl[2, 2])
    X[1, -2:] = (X_bspl[-3, -3], (x[-1] - x[-3]) * X_bspl[-2, -2])
    X[2, -2:] = (X_bspl[-2, -3] + X_bspl[-2, -2], (2 * x[-1] - x[-2] - x[-3]) * X_bspl[-1, -1])
    X[3, -2] = X_bspl[-1, -1]
    # Unit weights: scipy divides by them, which changes no bit.
    wE = np.zeros((5, n))
    wE[2:, 0] = _coeff_of_divided_diff(x[:3])
    wE[1:, 1] = _coeff_of_divided_diff(x[:4])
    for j in range(2, n - 2):
        wE[:, j] = (x[j + 2] - x[j - 2]) * _coeff_of_divided_diff(x[j - 2 : j + 3])
    wE[:-1, -2] = -_coeff_of_divided_diff(x[-4:])
    wE[:-2, -1] = _coeff_of_divided_diff(x[-3:])
    wE *= 6
    for a in (X, wE, t):
        a.setflags(write=False)
    with _SYSTEMS_LOCK:
        _SYSTEMS[key] = (X, wE, t)
        if len(_SYSTEMS) > SPLINE_SYSTEMS_KEPT:
            _SYSTEMS.popitem(last=False)
    return X, wE, t


@dataclass(frozen=True)
class DivisionPoints:
    """Stationary points of the target spline that divide it into S-curves.

    Attributes
    ----------
    s_mm : numpy.ndarray
        Positions of the interior division points, increasing, mm.
    value_s : numpy.ndarray
        Spline value there, s.
    kind : numpy.ndarray
        +1 for a maximum, -1 for a minimum, 0 for a shoulder.
    """

    s_mm: np.ndarray
    value_s: np.ndarray
    kind: np.ndarray


def _derivatives(spline: BSpline, n: int) -> list[BSpline]:
    """The first ``n`` derivatives of ``spline``, each the derivative of the one before.

    The same splines as ``spline.derivative(j)`` (scipy's ``splder`` applies the same step
    ``j`` times), built once per line and shared: building them cost more than using them.
    """
    out = [spline.derivative()]
    for _ in range(n - 1):
        out.append(out[-1].derivative())
    return out


def stationary_points(spline: BSpline, s_lo: float, s_hi: float) -> DivisionPoints:
    """All interior extrema of ``spline`` on ``(s_lo, s_hi)`` (no simplification)."""
    return _stationary_points(spline, *_derivatives(spline, 2), s_lo, s_hi)


def _stationary_points(spline, d1, d2, s_lo, s_hi) -> DivisionPoints:
    roots = PPoly.from_spline(d1).roots(extrapolate=False)
    roots = np.unique(roots[np.isfinite(roots) & (roots > s_lo) & (roots < s_hi)])
    d2 = d2(roots) if roots.size else np.array([])
    keep = d2 != 0  # inflection-type double roots are not extrema
    roots, d2 = roots[keep], d2[keep]
    kind = -np.sign(d2).astype(int)
    # Merge runs of the same kind (numerical double roots): keep the most extreme.
    out_s, out_k = [], []
    for r, k in zip(roots, kind):
        if out_k and out_k[-1] == k:
            if (k > 0 and spline(r) > spline(out_s[-1])) or (
                k < 0 and spline(r) < spline(out_s[-1])
            ):
                out_s[-1] = r
            continue
        out_s.append(r)
        out_k.append(k)
    s = np.asarray(out_s, dtype=float)
    return DivisionPoints(s, spline(s) if s.size else np.array([]), np.asarray(out_k, dtype=int))


def division_points(
    spline: BSpline,
    s_lo: float,
    s_hi: float,
    *,
    min_segment_mm: float,
    min_prominence: float = 0.01,
    shoulder_slope_ratio: float = 0.0,
) -> DivisionPoints:
    """Interior division points: the spline's extrema after removing insignificant ones.

    Parameters
    ----------
    spline : scipy.interpolate.BSpline
        Target spline (see :func:`target_spline`).
    s_lo, s_hi : float
        Ends of the target, mm.
    min_segment_mm : float
        Adjacent extrema closer than this (mm) are removed as a pair; an extremum
        closer than half of it to an end is dropped.  No default: it scales with the beam
        (:func:`vsibf.line.problem.default_min_segment_mm`, the paper's 15 mm at 36 mm).
    min_prominence : float
        Adjacent extrema whose values differ by less than this fraction of the
        spline's range on ``[s_lo, s_hi]`` are removed as a pair.
    shoulder_slope_ratio : float
        If > 0, also divide monotone stretches at shoulders whose slope is below this
        fraction of the stretch's mean slope (beyond the paper; ``kind`` 0).
    """
    min_segment_mm = check_scalar("min_segment_mm", min_segment_mm, lo=0)
    min_prominence = check_scalar("min_prominence", min_prominence, lo=0, hi=1)
    derivs = _derivatives(spline, 3 if shoulder_slope_ratio > 0 else 2)
    dp = _stationary_points(spline, derivs[0], derivs[1], s_lo, s_hi)
    s, v, k = list(dp.s_mm), list(dp.value_s), list(dp.kind)
    grid = np.linspace(s_lo, s_hi, 2001)
    vals = spline(grid)
    span = float(np.ptp(vals)) or 1.0
    tol_v = min_prominence * span
    while len(s) >= 2:
        dv = np.abs(np.diff(v))
        ds = np.diff(s)
        bad = (dv < tol_v) | (ds < min_segment_mm)
        if not np.any(bad):
            break
        # Remove the least significant offending pair first.
        i = int(np.argmin(np.where(bad, dv, np.inf)))
        del s[i : i + 2], v[i : i + 2], k[i : i + 2]
    # Extrema hugging an end carry no S-curve of their own.
    while s and (s[0] - s_lo) < 0.5 * min_segment_mm:
        del s[0], v[0], k[0]
    while s and (s_hi - s[-1]) < 0.5 * min_segment_mm:
        del s[-1], v[-1], k[-1]
    if shoulder_slope_ratio > 0:
        s, v, k = _add_shoulders(
            spline, derivs, s_lo, s_hi, s, v, k, min_segment_mm, shoulder_slope_ratio
        )
    return DivisionPoints(np.asarray(s, float), np.asarray(v, float), np.asarray(k, int))


def _add_shoulders(spline, derivs, s_lo, s_hi, s, v, k, min_segment_mm, ratio):
    """Split monotone stretches at shoulders (kind 0).

    A shoulder is a local minimum of ``|T'|`` (an inflection point where the slope
    nearly vanishes) whose slope is below ``ratio`` times the mean slope of the
    stretch it lies in, and clearly below the steepest slope on either side of it
    (a dip of at least a quarter of the mean slope, so a straight ramp has none).
    The diaphragm nearly stops there, so it is a natural rest point, and one
    trapezoid per stretch could not form the shoulder.  Flattest shoulders are taken
    first, each at least ``min_segment_mm`` from every other division point.
    """
    d1, d2, d3 = derivs  # the first three derivatives (:func:`_derivatives`)
    infl = PPoly.from_spline(d2).roots(extrapolate=False)
    infl = np.unique(infl[np.isfinite(infl) & (infl > s_lo) & (infl < s_hi)])
    # local minima of |T'|: d/ds |T'| = sign(T') T'' crosses zero upwards.  The splines
    # are evaluated on arrays (one call per quantity, not per candidate: the calls'
    # overhead was most of this function's cost); the values are the same point by point.
    slope_at = d1(infl)
    is_cand = np.sign(slope_at) * d3(infl) > 0
    cand, slope_c = infl[is_cand], np.abs(slope_at[is_cand])
    extrema = [s_lo] + list(s) + [s_hi]
    ends = np.asarray(extrema, dtype=float)
    at_ends = spline(ends)
    i_c = np.searchsorted(ends, cand)
    a_c, b_c = ends[i_c - 1], ends[i_c]
    mean_c = np.abs(at_ends[i_c] - at_ends[i_c - 1]) / (b_c - a_c)
    left_c = np.max(np.abs(d1(np.linspace(a_c, cand, 64, axis=1))), axis=1)
    right_c = np.max(np.abs(d1(np.linspace(cand, b_c, 64, axis=1))), axis=1)
    accepted = []
    for j in np.argsort(slope_c, kind="stable"):  # flattest first
        x, slope, mean_slope = float(cand[j]), float(slope_c[j]), float(mean_c[j])
        if slope > ratio * mean_slope or min(left_c[j], right_c[j]) - slope < 0.25 * mean_slope:
            continue
        others = extrema + accepted
        if min(abs(x - o) for o in others) < min_segment_mm:
            continue
        accepted.append(x)
    out = sorted(list(zip(s, v, k)) + [(x, float(spline(x)), 0) for x in accepted])
    return [o[0] for o in out], [o[1] for o in out], [o[2] for o in out]
