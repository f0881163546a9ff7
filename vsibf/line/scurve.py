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

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import BSpline, PPoly, make_smoothing_spline

from ..core.validation import as_float_array, check_increasing, check_same_length, check_scalar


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
    if smoothing is not None:
        smoothing = check_scalar("smoothing", smoothing, lo=0)
    return make_smoothing_spline(s, T, lam=smoothing)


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


def stationary_points(spline: BSpline, s_lo: float, s_hi: float) -> DivisionPoints:
    """All interior extrema of ``spline`` on ``(s_lo, s_hi)`` (no simplification)."""
    d1 = spline.derivative()
    roots = PPoly.from_spline(d1).roots(extrapolate=False)
    roots = np.unique(roots[np.isfinite(roots) & (roots > s_lo) & (roots < s_hi)])
    d2 = spline.derivative(2)(roots) if roots.size else np.array([])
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
    min_segment_mm: float = 15.0,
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
        closer than half of it to an end is dropped.
    min_prominence : float
        Adjacent extrema whose values differ by less than this fraction of the
        spline's range on ``[s_lo, s_hi]`` are removed as a pair.
    shoulder_slope_ratio : float
        If > 0, also divide monotone stretches at shoulders whose slope is below this
        fraction of the stretch's mean slope (beyond the paper; ``kind`` 0).
    """
    min_segment_mm = check_scalar("min_segment_mm", min_segment_mm, lo=0)
    min_prominence = check_scalar("min_prominence", min_prominence, lo=0, hi=1)
    dp = stationary_points(spline, s_lo, s_hi)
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
        s, v, k = _add_shoulders(spline, s_lo, s_hi, s, v, k, min_segment_mm, shoulder_slope_ratio)
    return DivisionPoints(np.asarray(s, float), np.asarray(v, float), np.asarray(k, int))


def _add_shoulders(spline, s_lo, s_hi, s, v, k, min_segment_mm, ratio):
    """Split monotone stretches at shoulders (kind 0).

    A shoulder is a local minimum of ``|T'|`` (an inflection point where the slope
    nearly vanishes) whose slope is below ``ratio`` times the mean slope of the
    stretch it lies in, and clearly below the steepest slope on either side of it
    (a dip of at least a quarter of the mean slope, so a straight ramp has none).
    The diaphragm nearly stops there, so it is a natural rest point, and one
    trapezoid per stretch could not form the shoulder.  Flattest shoulders are taken
    first, each at least ``min_segment_mm`` from every other division point.
    """
    d1, d2, d3 = spline.derivative(), spline.derivative(2), spline.derivative(3)
    infl = PPoly.from_spline(d2).roots(extrapolate=False)
    infl = np.unique(infl[np.isfinite(infl) & (infl > s_lo) & (infl < s_hi)])
    # local minima of |T'|: d/ds |T'| = sign(T') T'' crosses zero upwards
    cand = [x for x in infl if np.sign(d1(x)) * d3(x) > 0]
    extrema = [s_lo] + list(s) + [s_hi]
    accepted = []
    for x in sorted(cand, key=lambda x: abs(float(d1(x)))):
        i = int(np.searchsorted(extrema, x))
        a, b = extrema[i - 1], extrema[i]
        mean_slope = abs(float(spline(b) - spline(a))) / (b - a)
        slope = abs(float(d1(x)))
        left = np.max(np.abs(d1(np.linspace(a, x, 64))))
        right = np.max(np.abs(d1(np.linspace(x, b, 64))))
        if slope > ratio * mean_slope or min(left, right) - slope < 0.25 * mean_slope:
            continue
        others = extrema + accepted
        if min(abs(x - o) for o in others) < min_segment_mm:
            continue
        accepted.append(x)
    out = sorted(list(zip(s, v, k)) + [(x, float(spline(x)), 0) for x in accepted])
    return [o[0] for o in out], [o[1] for o in out], [o[2] for o in out]
