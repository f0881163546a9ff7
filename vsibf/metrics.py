"""Surface-figure metrics used by the paper: RMS and PV, whole / centre / margin.

RMS is the root-mean-square height about the mean over the region (surface
roughness ``Rq``: a uniform offset, i.e. a piston, is not a figure error); PV is
``max - min`` over the region.  The paper's regions on a 300 x 300 mm part are the
whole map, the centred 240 x 240 mm square ("centering area") and the rest (margin).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ._validation import check_scalar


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


def centre_mask(da: xr.DataArray, centre_size_mm: float = 240.0) -> xr.DataArray:
    """Boolean mask of the centred square of side ``centre_size_mm`` (mm) of a map.

    The map must have 1-D coordinates ``x1`` and ``x2`` in mm.
    """
    for dim in ("x1", "x2"):
        if dim not in da.coords:
            raise ValueError(f"map must have a coordinate {dim!r} (mm), has {list(da.coords)}")
    size = check_scalar("centre_size_mm", centre_size_mm, lo=0, lo_open=True)
    masks = []
    for dim in ("x1", "x2"):
        x = da[dim]
        lo, hi = float(x.min()), float(x.max())
        # The part's extent includes half a cell at each end (cell-centred grid).
        dx = float(np.median(np.diff(x.values))) if x.size > 1 else 0.0
        mid = 0.5 * (lo + hi)
        if size > (hi - lo + dx) * (1 + 1e-12):
            raise ValueError(
                f"centre_size_mm={size!r} exceeds the map's extent along {dim} ({hi - lo + dx:g} "
                "mm)"
            )
        masks.append(np.abs(x - mid) <= 0.5 * size)
    return masks[0] & masks[1]


def surface_metrics(da: xr.DataArray, centre_size_mm: float = 240.0) -> dict[str, float]:
    """RMS and PV (map units, nm) over the whole map, its centre and its margin.

    Returns a dict with keys ``rms_whole_nm, pv_whole_nm, rms_centre_nm, pv_centre_nm,
    rms_margin_nm, pv_margin_nm``.
    """
    c = centre_mask(da, centre_size_mm).transpose(*da.dims).values
    v = np.asarray(da.values, dtype=float)
    out = {"rms_whole_nm": rms(v), "pv_whole_nm": pv(v)}
    out["rms_centre_nm"], out["pv_centre_nm"] = rms(v[c]), pv(v[c])
    if np.any(~c):
        out["rms_margin_nm"], out["pv_margin_nm"] = rms(v[~c]), pv(v[~c])
    else:
        out["rms_margin_nm"] = out["pv_margin_nm"] = float("nan")
    return out
