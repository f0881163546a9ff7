"""Surface-figure metrics used by the paper: RMS and PV, whole / centre / margin.

RMS is the root-mean-square height about the mean over the region (surface
roughness ``Rq``: a uniform offset, i.e. a piston, is not a figure error); PV is
``max - min`` over the region.  The paper's regions on a 300 x 300 mm part are the
whole map, the centred 240 x 240 mm square ("centering area") and the rest (margin).

Every metric is over the clear aperture only: the map's ``aperture`` coordinate when
it has one, else its finite cells (:func:`vsibf.maps.aperture.aperture_mask`); "whole"
means the whole aperture.  Two definitions of the centre:

* ``centre_size_mm`` (the paper's): the centred square of that side, centred on the
  aperture's bounding box and intersected with the aperture.  For a full map this is
  exactly the previous definition (same cells, same numbers).
* ``centre_margin_mm`` (any shape): the aperture eroded by that width, i.e. the
  aperture cells whose distance to the aperture's edge is at least
  ``centre_margin_mm``.  The distance of a cell is the distance from its centre to the
  nearest centre of a cell outside the aperture (the grid's surroundings count as
  outside; ``scipy.ndimage.distance_transform_edt``), less half a pixel (the pixel's
  extent along the line joining the two centres).  On a full rectangular map this is
  the rectangle shrunk by the margin on every side:
  on the paper's 300 x 300 mm map, ``centre_margin_mm=30`` gives the same 240 x 240 mm
  centre as ``centre_size_mm=240``.

The margin is the rest of the aperture.  Give one of the two; given neither, the centre
follows the map in the paper's proportion (:func:`default_region`: 240 of 300 mm).
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr
from scipy import ndimage

from ..core.parameters import PAPER_CENTRE_MM, PAPER_PART_MM
from ..core.validation import check_scalar
from .aperture import aperture_bounds, aperture_mask
from .grid import check_mm_units, map_coords

#: Side of a map's default centre square over the side of its clear aperture: the
#: paper's 240 of 300 mm.
CENTRE_FRACTION = PAPER_CENTRE_MM / PAPER_PART_MM
#: Width of a masked map's default margin over the aperture's smaller extent: half the
#: rest, the paper's 30 of 300 mm (on a full square the same cells as the square).
MARGIN_FRACTION = (PAPER_PART_MM - PAPER_CENTRE_MM) / (2 * PAPER_PART_MM)


def rms(values: np.ndarray | xr.DataArray, *, remove_mean: bool = True) -> float:
    """Root-mean-square (input units) about the mean, or about 0 if ``remove_mean`` is False."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("rms needs at least one finite value, got none")
    if remove_mean:
        v = v - v.mean()
    return float(np.sqrt(np.mean(v * v)))


def pv(values: np.ndarray | xr.DataArray) -> float:
    """Peak-to-valley ``max - min`` (input units) of the finite values."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("pv needs at least one finite value, got none")
    return float(v.max() - v.min())


def rmsd(a: np.ndarray | xr.DataArray, b: np.ndarray | xr.DataArray) -> float:
    """Root-mean-square deviation ``sqrt(mean((a-b)**2))`` (no piston removed)."""
    return rms(np.asarray(a, dtype=float) - np.asarray(b, dtype=float), remove_mean=False)


def _check_mm(da: xr.DataArray) -> None:

    for dim in ("x1", "x2"):
        if dim not in da.coords:
            raise ValueError(f"map must have a coordinate {dim!r} (mm), has {list(da.coords)}")
        check_mm_units(da, dim, "map")


def _mask_da(m: np.ndarray, da: xr.DataArray) -> xr.DataArray:
    """A boolean ``(x1, x2)`` array as a mask on ``da``'s grid.

    The masks are combined in numpy and wrapped once: xarray's aligned arithmetic cost
    most of :func:`region_masks`, which the pipeline calls for every map it measures.
    """
    return xr.DataArray(m, dims=("x1", "x2"), coords={"x1": da.x1, "x2": da.x2})


def _centre_square(da: xr.DataArray, size: float) -> np.ndarray:
    """The paper's centred square on a full map (the original definition, unchanged)."""
    masks = []
    for dim in ("x1", "x2"):
        x = np.asarray(da[dim].values, dtype=float)
        lo, hi = float(x.min()), float(x.max())
        # The part's extent includes half a cell at each end (cell-centred grid).
        dx = float(np.median(np.diff(x))) if x.size > 1 else 0.0
        mid = 0.5 * (lo + hi)
        if size > (hi - lo + dx) * (1 + 1e-12):
            raise ValueError(
                f"centre_size_mm={size!r} exceeds the map's extent along {dim} ({hi - lo + dx:g} "
                "mm)"
            )
        masks.append(np.abs(x - mid) <= 0.5 * size)
    return masks[0][:, None] & masks[1][None, :]


def _centre_square_masked(da: xr.DataArray, ap: np.ndarray, size: float) -> np.ndarray:
    """Centred square of side ``size`` on the aperture's bounding box, within the aperture."""

    bounds = aperture_bounds(da)
    masks = []
    for dim, (lo, hi) in zip(("x1", "x2"), bounds):
        if size > (hi - lo) * (1 + 1e-12):
            raise ValueError(
                f"centre_size_mm={size!r} exceeds the clear aperture's extent along {dim} "
                f"({hi - lo:g} mm); give centre_margin_mm for a centre relative to the aperture"
            )
        masks.append(
            np.abs(np.asarray(da[dim].values, dtype=float) - 0.5 * (lo + hi)) <= 0.5 * size
        )
    return masks[0][:, None] & masks[1][None, :] & ap


def edge_distance_mm(da: xr.DataArray) -> xr.DataArray:
    """Distance (mm) of every aperture cell's centre to the clear aperture's edge.

    The distance to the nearest centre of a cell outside the aperture (the grid's
    surroundings count as outside) less half a pixel along the joining line; 0 outside
    the aperture.  Exact for the sides of a rectangle; on a pixelated disc it is within
    about a third of a pixel of ``R - r``.
    """

    x1, x2 = map_coords(da)
    d1, d2 = float(x1[1] - x1[0]), float(x2[1] - x2[0])
    m = aperture_mask(da)
    pad = np.pad(m, 1, constant_values=False)
    dist, idx = ndimage.distance_transform_edt(pad, sampling=(d1, d2), return_indices=True)
    i, j = np.indices(pad.shape)
    a1 = np.abs(i - idx[0]) * d1
    a2 = np.abs(j - idx[1]) * d2
    # Half a pixel along the joining line: 0.5 * |(u1 d1, u2 d2)| with u the unit vector.
    half = 0.5 * np.sqrt((a1 * d1) ** 2 + (a2 * d2) ** 2) / np.where(dist > 0, dist, 1.0)
    e = np.where(pad, dist - half, 0.0)[1:-1, 1:-1]
    return xr.DataArray(
        e,
        dims=("x1", "x2"),
        coords={"x1": da.x1, "x2": da.x2},
        name="edge_distance_mm",
        attrs={"units": "mm"},
    )


def default_region(da: xr.DataArray) -> dict[str, float]:
    """The centre of a map given no region, as keywords of :func:`region_masks`.

    A full square map: the centred square of :data:`CENTRE_FRACTION` of its side
    (``{"centre_size_mm": 0.8 x side}``: the paper's 240 mm on its 300 mm part).  Any
    other map (masked, or a non-square rectangle): the clear aperture eroded by
    :data:`MARGIN_FRACTION` of its smaller extent (``{"centre_margin_mm": 0.1 x ...}``).
    Every length derives from the map's own extent (mm).
    """
    _check_mm(da)
    (lo1, hi1), (lo2, hi2) = aperture_bounds(da)
    e1, e2 = hi1 - lo1, hi2 - lo2
    if bool(aperture_mask(da).all()) and math.isclose(e1, e2, rel_tol=1e-9):
        return {"centre_size_mm": CENTRE_FRACTION * e1}
    return {"centre_margin_mm": MARGIN_FRACTION * min(e1, e2)}


def region_masks(
    da: xr.DataArray,
    centre_size_mm: float | None = None,
    *,
    centre_margin_mm: float | None = None,
) -> dict[str, xr.DataArray]:
    """Boolean ``aperture``, ``centre`` and ``margin`` masks (dims ``x1, x2``) of a map.

    See the module docstring; give ``centre_size_mm`` or ``centre_margin_mm`` (mm;
    neither: :func:`default_region`).
    """
    _check_mm(da)
    if centre_size_mm is not None and centre_margin_mm is not None:
        raise ValueError(
            f"give centre_size_mm ({centre_size_mm!r}) or centre_margin_mm "
            f"({centre_margin_mm!r}), not both"
        )
    if centre_size_mm is None and centre_margin_mm is None:
        return region_masks(da, **default_region(da))
    ap = aperture_mask(da)
    if centre_margin_mm is not None:
        m = check_scalar("centre_margin_mm", centre_margin_mm, lo=0)
        e = edge_distance_mm(da).values
        tol = 1e-9 * float(max(np.ptp(da.x1.values), np.ptp(da.x2.values), 1.0))
        centre = ap & (e >= m - tol)
    else:
        size = check_scalar("centre_size_mm", centre_size_mm, lo=0, lo_open=True)
        centre = _centre_square(da, size) if bool(ap.all()) else _centre_square_masked(da, ap, size)
    return {
        "aperture": _mask_da(ap, da),
        "centre": _mask_da(centre, da),
        "margin": _mask_da(ap & ~centre, da),
    }


def centre_mask(
    da: xr.DataArray,
    centre_size_mm: float | None = None,
    *,
    centre_margin_mm: float | None = None,
) -> xr.DataArray:
    """Boolean mask (dims ``x1, x2``) of a map's centre region (see the module docstring).

    The map must have 1-D coordinates ``x1`` and ``x2`` in mm.  ``centre_size_mm``:
    the centred square of that side; ``centre_margin_mm``: the clear aperture eroded by
    that width (neither: :func:`default_region`).
    """
    return region_masks(da, centre_size_mm, centre_margin_mm=centre_margin_mm)["centre"]


def surface_metrics(
    da: xr.DataArray,
    centre_size_mm: float | None = None,
    *,
    centre_margin_mm: float | None = None,
) -> dict[str, float]:
    """RMS and PV (map units, nm) over the clear aperture, its centre and its margin.

    Returns a dict with keys ``rms_whole_nm, pv_whole_nm, rms_centre_nm, pv_centre_nm,
    rms_margin_nm, pv_margin_nm`` ("whole" is the whole clear aperture; the margin's
    are NaN when it is empty).  Regions: :func:`region_masks`.
    """
    reg = region_masks(da, centre_size_mm, centre_margin_mm=centre_margin_mm)
    a = reg["aperture"].transpose(*da.dims).values
    c = reg["centre"].transpose(*da.dims).values
    g = reg["margin"].transpose(*da.dims).values
    v = np.asarray(da.values, dtype=float)
    if not c.any():
        raise ValueError(
            f"the centre region is empty (centre_size_mm={centre_size_mm!r}, "
            f"centre_margin_mm={centre_margin_mm!r})"
        )
    whole = v if a.all() else v[a]
    out = {"rms_whole_nm": rms(whole), "pv_whole_nm": pv(whole)}
    out["rms_centre_nm"], out["pv_centre_nm"] = rms(v[c]), pv(v[c])
    if np.any(g):
        out["rms_margin_nm"], out["pv_margin_nm"] = rms(v[g]), pv(v[g])
    else:
        out["rms_margin_nm"] = out["pv_margin_nm"] = float("nan")
    return out
