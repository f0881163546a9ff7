"""The shoulder rule of the division points written point by point, as it was at 4988839.

A reference for ``tests/test_trajectory.py`` (today's search evaluates its splines on
arrays and must accept the same points) and for ``benchmarks/_legacy_member_paths.py``
(the code the array version replaced, timed against it).  Scalar spline calls only.
"""

import numpy as np
from scipy.interpolate import PPoly


def shoulders_one_by_one(sp, s_lo, s_hi, s, min_segment_mm, ratio) -> list[float]:
    """Accepted shoulders (mm, increasing) of spline ``sp`` given the extrema ``s`` (mm)."""
    d1, d2, d3 = sp.derivative(), sp.derivative(2), sp.derivative(3)
    infl = PPoly.from_spline(d2).roots(extrapolate=False)
    infl = np.unique(infl[np.isfinite(infl) & (infl > s_lo) & (infl < s_hi)])
    cand = [x for x in infl if np.sign(d1(x)) * d3(x) > 0]
    extrema = [s_lo] + list(s) + [s_hi]
    accepted = []
    for x in sorted(cand, key=lambda x: abs(float(d1(x)))):
        i = int(np.searchsorted(extrema, x))
        a, b = extrema[i - 1], extrema[i]
        mean_slope = abs(float(sp(b) - sp(a))) / (b - a)
        slope = abs(float(d1(x)))
        left = np.max(np.abs(d1(np.linspace(a, x, 64))))
        right = np.max(np.abs(d1(np.linspace(x, b, 64))))
        if slope > ratio * mean_slope or min(left, right) - slope < 0.25 * mean_slope:
            continue
        if min(abs(x - o) for o in extrema + accepted) < min_segment_mm:
            continue
        accepted.append(x)
    return sorted(accepted)
