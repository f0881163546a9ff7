"""FROZEN REFERENCE: four paths of a member as they were at 4988839, before this stop's trims.

Kept only so that ``benchmarks/bench_member_paths.py`` can time today's versions against
the code they replaced, in the same process, and check that the rows are the same bits.
Not part of the package; never edit it.  :func:`install` swaps these into the package's
modules and returns a function that puts today's back:

* the region masks (:func:`vsibf.maps.metrics.region_masks`) combined with xarray's
  aligned arithmetic;
* the shoulder search of the division points evaluating its splines point by point;
* each derivative spline built afresh (``spline.derivative(j)``) where it is used;
* a pattern's decision vector packed with ``broadcast_to`` and ``concatenate``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import xarray as xr

from vsibf.core.validation import check_scalar
from vsibf.line import problem, scurve
from vsibf.maps import metrics
from vsibf.maps.aperture import aperture_bounds, aperture_mask
from vsibf.programming import scan

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from scurve_reference import shoulders_one_by_one  # noqa: E402


def _aperture_da(da):
    m = aperture_mask(da)
    return xr.DataArray(m, dims=("x1", "x2"), coords={"x1": da.x1, "x2": da.x2})


def _centre_square(da, size):
    masks = []
    for dim in ("x1", "x2"):
        x = da[dim]
        lo, hi = float(x.min()), float(x.max())
        dx = float(np.median(np.diff(x.values))) if x.size > 1 else 0.0
        mid = 0.5 * (lo + hi)
        if size > (hi - lo + dx) * (1 + 1e-12):
            raise ValueError(f"centre_size_mm={size!r} exceeds the map's extent along {dim}")
        masks.append(np.abs(x - mid) <= 0.5 * size)
    return masks[0] & masks[1]


def _centre_square_masked(da, ap, size):
    bounds = aperture_bounds(da)
    masks = []
    for dim, (lo, hi) in zip(("x1", "x2"), bounds):
        if size > (hi - lo) * (1 + 1e-12):
            raise ValueError(f"centre_size_mm={size!r} exceeds the clear aperture along {dim}")
        masks.append(np.abs(da[dim] - 0.5 * (lo + hi)) <= 0.5 * size)
    return masks[0] & masks[1] & ap


def region_masks(da, centre_size_mm=None, *, centre_margin_mm=None):
    metrics._check_mm(da)
    if centre_size_mm is None and centre_margin_mm is None:
        return region_masks(da, **metrics.default_region(da))
    ap = _aperture_da(da)
    if centre_margin_mm is not None:
        m = check_scalar("centre_margin_mm", centre_margin_mm, lo=0)
        e = metrics.edge_distance_mm(da)
        tol = 1e-9 * float(max(np.ptp(da.x1.values), np.ptp(da.x2.values), 1.0))
        centre = ap & (e >= m - tol)
    else:
        size = check_scalar("centre_size_mm", centre_size_mm, lo=0, lo_open=True)
        centre = _centre_square(da, size) if bool(ap.all()) else _centre_square_masked(da, ap, size)
    return {"aperture": ap, "centre": centre, "margin": ap & ~centre}


def _stationary_points(spline, d1, d2, s_lo, s_hi):
    """Today's, with its two derivative splines built afresh (as at 4988839)."""
    return _today_stationary(spline, spline.derivative(), spline.derivative(2), s_lo, s_hi)


def _derivatives(spline, n):
    """Nothing built up front: at 4988839 every use built its own derivative splines."""
    return [None] * n


def _add_shoulders(spline, derivs, s_lo, s_hi, s, v, k, min_segment_mm, ratio):
    """The shoulder search point by point (``tests/scurve_reference.py``)."""
    accepted = shoulders_one_by_one(spline, s_lo, s_hi, s, min_segment_mm, ratio)
    out = sorted(list(zip(s, v, k)) + [(x, float(spline(x)), 0) for x in accepted])
    return [o[0] for o in out], [o[1] for o in out], [o[2] for o in out]


_today_stationary = scurve._stationary_points


def pack(self, aperture_mm, sigma, omega, shift_s=None):
    m = self.n_moves
    parts = [
        np.broadcast_to(np.asarray(aperture_mm, float), (m + 1,)),
        np.broadcast_to(np.asarray(sigma, float), (m,)),
        np.broadcast_to(np.asarray(omega, float), (m,)),
    ]
    if self.shifts:
        sh = np.zeros(m - 1) if shift_s is None else np.asarray(shift_s, float)
        parts.append(np.broadcast_to(sh, (m - 1,)))
    return np.concatenate(parts)


def install():
    """Swap the reference paths in; returns a function that restores today's."""
    saved = [
        (metrics, "region_masks", metrics.region_masks),
        (scan, "region_masks", scan.region_masks),
        (scurve, "_stationary_points", scurve._stationary_points),
        (scurve, "_derivatives", scurve._derivatives),
        (scurve, "_add_shoulders", scurve._add_shoulders),
        (problem.LinePattern, "pack", problem.LinePattern.pack),
    ]
    metrics.region_masks = scan.region_masks = region_masks
    scurve._stationary_points = _stationary_points
    scurve._derivatives = _derivatives
    scurve._add_shoulders = _add_shoulders
    problem.LinePattern.pack = pack

    def restore():
        for obj, name, value in saved:
            setattr(obj, name, value)

    return restore
