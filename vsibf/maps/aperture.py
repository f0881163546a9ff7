"""Clear apertures of measured maps: masks, piston/tilt, and the extension beyond the aperture.

A measured map has heights only on its clear aperture (CA); the interferometer
reports nothing elsewhere.  The compendium's convention: **the clear aperture is the
map's finite cells** (NaN outside it), or, once a map has been extended, the boolean
coordinate ``aperture`` over ``(x1, x2)`` that travels with the map through xarray
arithmetic, rotation and netCDF.

Why extend at all
-----------------
The beam is wider than a pixel: a line whose centre runs just outside the aperture
still removes material inside it with its Gaussian tail, and a line's programmed
etching time ``T(x1)`` must continue past the aperture's edge (the 1-D optimiser
follows ``T`` with a diaphragm of limited speed, so a step at the edge becomes an
edge roll-off or an overshoot inside).  The programming therefore plans on a full map:
the desired map inside the aperture, unchanged, and an extension outside it.

Methods (:func:`extend_map`)
----------------------------
``"zero"``
    0 outside: the naive anchor (nothing planned past the edge; a step of the full
    depth at the edge).
``"nearest"``
    The aperture's least-squares plane plus, outside, the plane's residual at the
    nearest aperture cell (``scipy.ndimage.distance_transform_edt``).  Continuous at
    the edge, but constant along the normals, so kinks appear at corners and ridges
    where normals meet.
``"gerchberg"`` (default)
    Gerchberg-Papoulis band-limited extrapolation of the residual of the aperture's
    least-squares plane: starting from the nearest-cell values, alternately keep only
    the spatial frequencies below ``1/cutoff_mm`` (FFT on a grid with a guard band, so
    the periodic wrap does not couple opposite edges) and restore the measured values
    on the aperture; the plane is added back.  The result is the smoothest
    continuation that the measured data allow at the resolution the beam can
    reproduce (``cutoff_mm``: pass the removal width ``W``).

**Default: Gerchberg.**  The beam cannot reproduce features shorter than about its
FWHM, so what is planned past the edge should have no such features either; a
band-limited continuation keeps the line times continuous and smooth across the edge
(what the diaphragm can follow) and continues the aperture's local slope, where
``"zero"`` puts a step of the whole depth at the edge and ``"nearest"`` a kink.  The
measured effect on programming (``benchmarks/bench_aperture.py``: a 48 mm disc in a
50 mm grid, W = 8 mm, 2n = 2, four seeds; RMSD on the disc of the lines' superposed
cross-profiles, belt / deconvolution): the full map programmed without a mask gives
1.31 / 0.009 nm; masked with zero extension 1.92 / 1.37 nm, nearest 1.32 / 0.044 nm,
Gerchberg 1.31 / 0.019 nm.  With the line times smoothed along ``x1`` by the beam's
width (what a line can follow) the deconvolution gives 0.936 (full), 4.25 (zero),
0.947 (nearest), 0.930 nm (Gerchberg).

Values inside the aperture are never changed by any method.  By default the
continuation of ``"nearest"`` and ``"gerchberg"`` is clipped to the aperture's range of
values (``clip``): the beam is never planned to remove more outside the part than on
it.  Without clipping a plane stays exactly a plane under ``"nearest"`` and
``"gerchberg"`` (the plane is removed first and added back).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft as sfft
import xarray as xr
from scipy import ndimage

from ..core.validation import check_choice, check_int, check_scalar
from .grid import APERTURE_COORD, cell_edges, map_coords, part_extent

#: Extension methods of :func:`extend_map`.
EXTENSION_METHODS = ("zero", "nearest", "gerchberg")
#: Default extension method (see the module docstring for why).
DEFAULT_EXTENSION = "gerchberg"


# --------------------------------------------------------------------------- masks


def _grid(da: xr.DataArray, name: str = "map") -> tuple[np.ndarray, np.ndarray]:
    """``x1``, ``x2`` cell centres of a map (mm), uniform and increasing (else ValueError)."""

    return map_coords(da, name=name)


def map_values(da: xr.DataArray, name: str = "map") -> np.ndarray:
    """The map's values as a float array in ``(x1, x2)`` order; infinities are refused.

    NaN is allowed (it marks cells outside the clear aperture); ``inf`` is not: it is
    neither a height nor "no data", so it is reported with its position.
    """
    v = np.asarray(da.transpose("x1", "x2").values, dtype=float)
    bad = np.isinf(v)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(
            f"{name} has {int(bad.sum())} infinite value(s) (first at x1 index {i}, x2 index "
            f"{j}); heights must be finite, with NaN for cells outside the clear aperture"
        )
    return v


def aperture_mask(da: xr.DataArray, name: str = "map") -> np.ndarray:
    """Boolean clear aperture of a map, ``(x1, x2)`` order.

    The map's ``aperture`` coordinate when it has one (cells inside it must be
    finite), otherwise its finite cells.  Raises ``ValueError`` when the aperture is
    empty (an all-NaN map).
    """
    v = map_values(da, name)
    if APERTURE_COORD in da.coords:
        c = da.coords[APERTURE_COORD]
        if set(c.dims) != {"x1", "x2"}:
            raise ValueError(
                f"{name}'s {APERTURE_COORD!r} coordinate must have dims (x1, x2), got {c.dims}"
            )
        m = np.asarray(c.transpose("x1", "x2").values).astype(bool)
        if np.any(m & ~np.isfinite(v)):
            raise ValueError(
                f"{name} has NaN on {int(np.sum(m & ~np.isfinite(v)))} cell(s) inside its "
                f"{APERTURE_COORD!r} coordinate; a cell of the clear aperture needs a height"
            )
    else:
        m = np.isfinite(v)
    if not m.any():
        raise ValueError(
            f"{name} has no cell on its clear aperture (every value is NaN): nothing to "
            "figure; check the file's no-data value and units"
        )
    return m


def is_full(da: xr.DataArray) -> bool:
    """True when every cell of the map is on the clear aperture (finite, no mask)."""
    return bool(aperture_mask(da).all())


def with_aperture(da: xr.DataArray, mask: np.ndarray | xr.DataArray) -> xr.DataArray:
    """The map with the boolean ``aperture`` coordinate set to ``mask`` (``(x1, x2)`` order)."""
    m = np.asarray(mask.transpose("x1", "x2").values if isinstance(mask, xr.DataArray) else mask)
    d = da.transpose("x1", "x2")
    if m.shape != d.shape:
        raise ValueError(f"aperture mask has shape {m.shape}, the map {d.shape}")
    return d.assign_coords({APERTURE_COORD: (("x1", "x2"), m.astype(bool))})


def masked(da: xr.DataArray) -> xr.DataArray:
    """The map with NaN outside its clear aperture (the ``aperture`` coordinate dropped)."""
    m = aperture_mask(da)
    d = da.transpose("x1", "x2")
    out = d.where(xr.DataArray(m, dims=("x1", "x2"), coords={"x1": d.x1, "x2": d.x2}))
    return out.drop_vars(APERTURE_COORD, errors="ignore")


def aperture_extent(da: xr.DataArray) -> tuple[tuple[float, float], tuple[float, float]]:
    """Outer cell edges of the clear aperture's bounding box, mm: ``((lo1, hi1), (lo2, hi2))``."""

    return aperture_bounds(da)


def circular_mask(
    x1: np.ndarray,
    x2: np.ndarray,
    diameter_mm: float,
    *,
    centre_mm: tuple[float, float] | None = None,
    inner_diameter_mm: float = 0.0,
) -> np.ndarray:
    """Round (or annular) aperture on cell centres, ``(x1, x2)`` order.

    A cell is inside when its centre is within ``diameter_mm/2`` of ``centre_mm``
    (default: the grid's centre) and not within ``inner_diameter_mm/2``.
    """
    d = check_scalar("diameter_mm", diameter_mm, lo=0, lo_open=True)
    di = check_scalar("inner_diameter_mm", inner_diameter_mm, lo=0, hi=d, hi_open=True)
    x1 = np.asarray(x1, float)
    x2 = np.asarray(x2, float)
    if centre_mm is None:
        c1, c2 = 0.5 * (x1[0] + x1[-1]), 0.5 * (x2[0] + x2[-1])
    else:
        c1, c2 = (
            check_scalar(
                "centre_mm",
                c,
            )
            for c in centre_mm
        )
    r2 = (x1[:, None] - c1) ** 2 + (x2[None, :] - c2) ** 2
    return (r2 <= (d / 2) ** 2) & (r2 >= (di / 2) ** 2 if di > 0 else True)


# --------------------------------------------------------------------------- piston and tilt


def fit_plane(da: xr.DataArray) -> dict[str, float]:
    """Least-squares plane ``p + t1 (x1 - c1) + t2 (x2 - c2)`` over the clear aperture.

    ``(c1, c2)`` is the aperture's centroid (mm), so ``p`` is the aperture's mean
    (piston, map units) and ``t1, t2`` the tilts (map units per mm; nm/mm = urad).
    """
    x1, x2 = _grid(da)
    m = aperture_mask(da)
    v = map_values(da)
    X1, X2 = np.meshgrid(x1, x2, indexing="ij")
    a1, a2, z = X1[m], X2[m], v[m]
    c1, c2 = float(a1.mean()), float(a2.mean())
    if z.size < 3 or np.ptp(a1) == 0 or np.ptp(a2) == 0:
        raise ValueError(
            f"a plane needs an aperture that spans both x1 and x2, got {z.size} cell(s) over "
            f"{np.ptp(a1):g} x {np.ptp(a2):g} mm"
        )
    A = np.stack([np.ones_like(a1), a1 - c1, a2 - c2], axis=1)
    coef = np.linalg.lstsq(A, z, rcond=None)[0]
    return {
        "piston": float(coef[0]),
        "tilt_x1_per_mm": float(coef[1]),
        "tilt_x2_per_mm": float(coef[2]),
        "centroid_x1_mm": c1,
        "centroid_x2_mm": c2,
    }


def plane_values(plane: dict[str, float], x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """The plane of :func:`fit_plane` on the cell centres ``x1, x2`` (mm), ``(x1, x2)`` order."""
    return (
        plane["piston"]
        + plane["tilt_x1_per_mm"] * (np.asarray(x1)[:, None] - plane["centroid_x1_mm"])
        + plane["tilt_x2_per_mm"] * (np.asarray(x2)[None, :] - plane["centroid_x2_mm"])
    )


def remove_piston_tilt(da: xr.DataArray, *, tilt: bool = True) -> tuple[xr.DataArray, dict]:
    """Remove the aperture's piston (mean) and, by default, its tilt (least-squares plane).

    A shop removes tilt by aligning the part, not by etching it away; this returns the
    map that remains to be figured and what was removed (for the table).

    Returns
    -------
    (xarray.DataArray, dict)
        The map (heights in its units, NaN kept outside the aperture) and
        ``{"piston_nm", "tilt_x1_urad", "tilt_x2_urad", "removed_rms_nm",
        "removed_pv_nm", "centroid_x1_mm", "centroid_x2_mm"}`` for a map in nm and mm
        (nm/mm = urad); tilts are 0 with ``tilt=False``.
    """
    x1, x2 = _grid(da)
    m = aperture_mask(da)
    plane = fit_plane(da)
    if not tilt:
        plane["tilt_x1_per_mm"] = plane["tilt_x2_per_mm"] = 0.0
    p = plane_values(plane, x1, x2)
    d = da.transpose("x1", "x2")
    out = d - xr.DataArray(p, dims=("x1", "x2"), coords={"x1": d.x1, "x2": d.x2})
    out.name, out.attrs = d.name, dict(d.attrs)
    removed = p[m] - p[m].mean()
    info = {
        "piston_nm": plane["piston"],
        "tilt_x1_urad": plane["tilt_x1_per_mm"],
        "tilt_x2_urad": plane["tilt_x2_per_mm"],
        "removed_rms_nm": float(np.sqrt(np.mean(removed**2))),
        "removed_pv_nm": float(np.ptp(p[m])),
        "centroid_x1_mm": plane["centroid_x1_mm"],
        "centroid_x2_mm": plane["centroid_x2_mm"],
    }
    out.attrs.update({f"removed_{k}": v for k, v in info.items()})
    return out, info


# --------------------------------------------------------------------------- extension


def _regrid(
    da: xr.DataArray, pad_mm: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Values, aperture and cell centres on the output grid of :func:`extend_map`.

    ``pad_mm=None`` keeps the map's grid; a number gives the aperture's bounding box
    grown by ``ceil(pad_mm / pitch)`` cells on every side (cropping or padding the map,
    same pitch and cell positions).
    """
    x1, x2 = _grid(da)
    v = map_values(da)
    m = aperture_mask(da)
    if pad_mm is None:
        return v, m, x1, x2
    pad = check_scalar("pad_mm", pad_mm, lo=0)
    idx, axes = [], []
    for x, axis in ((x1, 1), (x2, 0)):
        nz = np.flatnonzero(m.any(axis=axis))
        dx = float(x[1] - x[0])
        k = int(math.ceil(pad / dx - 1e-9))
        lo, hi = int(nz[0]) - k, int(nz[-1]) + k  # inclusive indices, may leave the map
        idx.append((lo, hi))
        axes.append(x[0] + dx * np.arange(lo, hi + 1))
    (lo1, hi1), (lo2, hi2) = idx
    n1, n2 = hi1 - lo1 + 1, hi2 - lo2 + 1
    vo = np.full((n1, n2), np.nan)
    mo = np.zeros((n1, n2), bool)
    s1 = slice(max(lo1, 0), min(hi1, x1.size - 1) + 1)
    s2 = slice(max(lo2, 0), min(hi2, x2.size - 1) + 1)
    t1 = slice(s1.start - lo1, s1.stop - lo1)
    t2 = slice(s2.start - lo2, s2.stop - lo2)
    vo[t1, t2] = v[s1, s2]
    mo[t1, t2] = m[s1, s2]
    return vo, mo, axes[0], axes[1]


def _nearest_fill(r: np.ndarray, m: np.ndarray, sampling: tuple[float, float]) -> np.ndarray:
    """``r`` on ``m``; elsewhere the value of the nearest cell of ``m`` (Euclidean, in mm)."""
    idx = ndimage.distance_transform_edt(~m, sampling=sampling, return_indices=True)[1]
    return r[idx[0], idx[1]]


def gerchberg_extrapolate(
    values: np.ndarray,
    mask: np.ndarray,
    pitch_mm: tuple[float, float],
    cutoff_mm: float,
    *,
    iterations: int = 300,
    tol: float = 1e-6,
) -> tuple[np.ndarray, int]:
    """Gerchberg-Papoulis band-limited extrapolation of ``values`` from ``mask`` (arrays).

    Iterates ``g <- values on mask, lowpass(g) elsewhere`` from the nearest-cell fill,
    with an ideal circular low-pass that keeps spatial frequencies ``|k| <= 1/cutoff_mm``
    (cycles/mm), on a grid grown by a guard band of ``2 cutoff_mm`` (at least 8 cells)
    per side so that the FFT's periodic wrap does not couple opposite edges.  Stops when
    the largest change outside the mask falls below ``tol`` times the RMS of ``values``
    on the mask (or after ``iterations``).

    Returns
    -------
    (ndarray, int)
        The extended array (``values`` unchanged on ``mask``) and the iterations used.
    """
    cut = check_scalar("cutoff_mm", cutoff_mm, lo=0, lo_open=True)
    iterations = check_int("iterations", iterations, lo=1)
    tol = check_scalar("tol", tol, lo=0)
    d1, d2 = (float(p) for p in pitch_mm)
    if cut < 2 * max(d1, d2):
        raise ValueError(
            f"cutoff_mm={cutoff_mm!r} is below two pixels ({2 * max(d1, d2):g} mm): no "
            "frequency would be removed; use at least the beam's width"
        )
    n1, n2 = values.shape
    g1 = max(8, int(math.ceil(2 * cut / d1)))
    g2 = max(8, int(math.ceil(2 * cut / d2)))
    N1 = sfft.next_fast_len(n1 + 2 * g1, real=True)
    N2 = sfft.next_fast_len(n2 + 2 * g2, real=True)
    M = np.zeros((N1, N2), bool)
    V = np.zeros((N1, N2))
    M[g1 : g1 + n1, g2 : g2 + n2] = mask
    V[g1 : g1 + n1, g2 : g2 + n2] = np.where(mask, values, 0.0)
    g = _nearest_fill(V, M, (d1, d2))
    k1 = sfft.fftfreq(N1, d=d1)[:, None]
    k2 = sfft.rfftfreq(N2, d=d2)[None, :]
    keep = (k1**2 + k2**2) <= (1.0 / cut) ** 2
    scale = float(np.sqrt(np.mean(values[mask] ** 2))) or 1.0
    known = V[M]
    used = 0
    for used in range(1, iterations + 1):  # noqa: B007 - the count is returned
        h = sfft.irfft2(sfft.rfft2(g) * keep, s=(N1, N2))
        h[M] = known
        change = float(np.max(np.abs(h[~M] - g[~M]))) if (~M).any() else 0.0
        g = h
        if change <= tol * scale:
            break
    out = g[g1 : g1 + n1, g2 : g2 + n2].copy()
    out[mask] = values[mask]
    return out, used


def extend_map(
    da: xr.DataArray,
    method: str = DEFAULT_EXTENSION,
    *,
    pad_mm: float | None = None,
    cutoff_mm: float | None = None,
    iterations: int = 300,
    tol: float = 1e-6,
    clip: bool = True,
) -> xr.DataArray:
    """Extend a map beyond its clear aperture (see the module docstring for the methods).

    Parameters
    ----------
    da : xarray.DataArray
        Map over ``x1, x2`` (mm); its clear aperture is its ``aperture`` coordinate or
        its finite cells.
    method : {"zero", "nearest", "gerchberg"}
        Extension method; default :data:`DEFAULT_EXTENSION`.
    pad_mm : float, optional
        ``None`` keeps the map's grid; a number makes the grid the aperture's bounding
        box grown by at least ``pad_mm`` on every side (crops surplus no-data border,
        adds cells where the beam's tail needs planning).
    cutoff_mm : float, optional
        Gerchberg: shortest spatial period kept, mm; default a tenth of the aperture's
        smaller extent (at least 4 pixels).  Pass the removal width ``W``.
    iterations, tol
        Gerchberg: iteration limit and relative stopping tolerance.  Gerchberg
        converges slowly far from the aperture; stopping after a fixed number of
        iterations is its usual regularisation (the result is deterministic).
    clip : bool
        ``"nearest"``/``"gerchberg"``: clip the extension to the aperture's range of
        values (default).  The plane continued past the edge would otherwise ask for
        more (or less) removal outside the aperture than anywhere on it (up to 20 % of
        the range in the corners of a round part's grid), which slows the eq.-6 speed
        and raises the piston for cells nobody measures.  ``False`` keeps the pure
        continuation (a plane stays a plane).

    Returns
    -------
    xarray.DataArray
        A finite map (same name, units and attributes, plus ``extension_*``
        attributes) with the ``aperture`` coordinate; inside the aperture the values are
        exactly the input's.
    """
    check_choice("method", method, EXTENSION_METHODS)
    v, m, x1, x2 = _regrid(da, pad_mm)
    d1, d2 = float(x1[1] - x1[0]), float(x2[1] - x2[0])
    attrs = dict(da.attrs)
    attrs["extension_method"] = method
    if method == "zero":
        out = np.where(m, v, 0.0)
    else:
        tmp = xr.DataArray(v, dims=("x1", "x2"), coords={"x1": x1, "x2": x2})
        tmp = with_aperture(tmp, m)
        plane = fit_plane(tmp)
        p = plane_values(plane, x1, x2)
        r = np.where(m, v - p, 0.0)
        if method == "nearest":
            out = _nearest_fill(r, m, (d1, d2)) + p
        else:
            if cutoff_mm is None:
                (lo1, hi1), (lo2, hi2) = aperture_extent(tmp)
                cutoff_mm = max(0.1 * min(hi1 - lo1, hi2 - lo2), 4 * max(d1, d2))
            ext, used = gerchberg_extrapolate(
                r, m, (d1, d2), cutoff_mm, iterations=iterations, tol=tol
            )
            out = ext + p
            attrs["extension_cutoff_mm"] = float(cutoff_mm)
            attrs["extension_iterations"] = int(used)
        if clip:
            out = np.clip(out, v[m].min(), v[m].max())
        attrs["extension_clipped"] = int(bool(clip))
        out[m] = v[m]
    res = xr.DataArray(
        out,
        dims=("x1", "x2"),
        coords={
            "x1": ("x1", x1, dict(da["x1"].attrs) or {"units": "mm"}),
            "x2": ("x2", x2, dict(da["x2"].attrs) or {"units": "mm"}),
        },
        name=da.name,
        attrs=attrs,
    )
    return with_aperture(res, m)


__all__ = [
    "APERTURE_COORD",
    "DEFAULT_EXTENSION",
    "EXTENSION_METHODS",
    "aperture_extent",
    "aperture_mask",
    "circular_mask",
    "extend_map",
    "fit_plane",
    "gerchberg_extrapolate",
    "is_full",
    "map_values",
    "masked",
    "plane_values",
    "remove_piston_tilt",
    "with_aperture",
]


def map_aperture(da: xr.DataArray, name: str = "map") -> np.ndarray | None:
    """The clear aperture of a map (``(x1, x2)`` boolean), or None for a full map.

    See :func:`vsibf.maps.aperture.aperture_mask`; ``None`` when every cell is on it.
    """
    m = aperture_mask(da, name)
    return None if m.all() else m


def aperture_bounds(
    da: xr.DataArray, name: str = "map"
) -> tuple[tuple[float, float], tuple[float, float]]:
    """``((lo1, hi1), (lo2, hi2))``: outer cell edges of the aperture's bounding box, mm.

    For a full map, the part's extent (:func:`part_extent`).
    """
    x1, x2 = map_coords(da, name)
    m = map_aperture(da, name)
    if m is None:
        return part_extent(x1), part_extent(x2)
    out = []
    for x, axis in ((x1, 1), (x2, 0)):
        e = cell_edges(x)
        idx = np.flatnonzero(m.any(axis=axis))
        out.append((float(e[idx[0]]), float(e[idx[-1] + 1])))
    return out[0], out[1]
