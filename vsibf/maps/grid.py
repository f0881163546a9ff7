"""Map grids: the ``x1``/``x2`` coordinates of a map (mm), cell edges, the quarter turn.

A map is an ``xarray.DataArray`` over cell-centred coordinates ``x1``, ``x2`` (mm, attribute
``units``); the part spans each coordinate's cells, i.e. half a cell beyond the first and last
centre.  Every module that reads a map's geometry goes through :func:`map_coords`.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..core.units import is_millimetres

#: Name of the boolean ``(x1, x2)`` coordinate that marks the clear aperture.
APERTURE_COORD = "aperture"


def check_mm_units(da: xr.DataArray, dim: str, name: str = "map") -> None:
    """Refuse a coordinate ``dim`` whose ``units`` attribute is not mm (none is taken as mm).

    Spellings are those of :mod:`vsibf.core.units` (the one unit parser): a known unit other
    than mm gets a ``ValueError`` saying how to convert it, an unknown one a ``ValueError``
    naming it and the units allowed.
    """
    unit = da[dim].attrs.get("units")
    if unit is None:
        return
    if not is_millimetres(unit, f"{name} coordinate {dim} units"):
        raise ValueError(
            f"{name} coordinate {dim} has units {unit!r}; maps are in mm: convert with "
            "vsibf.maps.io.coords_to_mm(map) (it scales nm, um, mm, m, inch)"
        )


def map_coords(da: xr.DataArray, name: str = "map") -> tuple[np.ndarray, np.ndarray]:
    """The ``x1`` and ``x2`` cell centres (mm) of a map, checked to be uniform and increasing.

    A coordinate whose ``units`` attribute is not millimetres (e.g. ``"um"`` or ``"m"``)
    is refused with a ``ValueError`` that says how to convert it
    (:func:`vsibf.maps.io.coords_to_mm`); a coordinate without ``units`` is taken as mm.
    """
    if not isinstance(da, xr.DataArray):
        raise ValueError(f"{name} must be an xarray.DataArray, got {type(da).__name__}")
    if set(da.dims) != {"x1", "x2"}:
        raise ValueError(f"{name} must have dims ('x1', 'x2'), got {da.dims}")
    out = []
    for dim in ("x1", "x2"):
        check_mm_units(da, dim, name)
        x = np.asarray(da[dim].values, dtype=float)
        if x.size < 2:
            raise ValueError(f"{name} needs at least 2 cells along {dim}, got {x.size}")
        d = np.diff(x)
        if (
            not np.all(np.isfinite(x))
            or np.any(d <= 0)
            or not np.allclose(d, d[0], rtol=1e-6, atol=1e-9)
        ):
            raise ValueError(
                f"{name} coordinate {dim} must be uniform and increasing (cell centres, mm)"
            )
        out.append(x)
    return out[0], out[1]


def cell_edges(x: np.ndarray) -> np.ndarray:
    """Cell edges (mm) of uniform cell centres ``x`` (``x.size + 1`` values)."""
    dx = float(x[1] - x[0])
    return np.concatenate([x - dx / 2, [x[-1] + dx / 2]])


def part_extent(x: np.ndarray) -> tuple[float, float]:
    """``(lo, hi)`` of the part along a coordinate: the outer cell edges, mm."""
    e = cell_edges(x)
    return float(e[0]), float(e[-1])


def make_map(
    values: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    name: str,
    units: str = "nm",
    attrs: dict | None = None,
    aperture: np.ndarray | None = None,
) -> xr.DataArray:
    """A ``(x1, x2)`` map with mm coordinates (the compendium's map convention).

    ``aperture`` (boolean, ``(x1, x2)``) is attached as the ``aperture`` coordinate.
    """
    a = {"units": units}
    a.update(attrs or {})
    coords = {
        "x1": ("x1", np.asarray(x1, float), {"units": "mm"}),
        "x2": ("x2", np.asarray(x2, float), {"units": "mm"}),
    }
    if aperture is not None:
        coords[APERTURE_COORD] = (("x1", "x2"), np.asarray(aperture, bool))
    return xr.DataArray(
        np.asarray(values, dtype=float),
        dims=("x1", "x2"),
        coords=coords,
        name=name,
        attrs=a,
    )


def mask_coord(da: xr.DataArray) -> np.ndarray | None:
    """The ``aperture`` coordinate as a ``(x1, x2)`` array, or None."""
    if APERTURE_COORD not in da.coords:
        return None
    return np.asarray(da.coords[APERTURE_COORD].transpose("x1", "x2").values, bool)


def rotate_quarter(da: xr.DataArray) -> xr.DataArray:
    """The map seen from the workpiece turned a quarter turn (counter-clockwise).

    New coordinates ``u1 = x2`` and ``u2 = (lo1 + hi1) - x1`` (the part stays in place),
    so lines along the new ``x1`` run along the workpiece's ``x2``.  Works for any
    ``x1``/``x2`` cell counts; the ``aperture`` coordinate turns with the map.
    """
    x1, x2 = map_coords(da)
    lo, hi = part_extent(x1)
    v = np.asarray(da.transpose("x1", "x2").values)
    m = mask_coord(da)
    return make_map(
        v[::-1, :].T,
        x2,
        (lo + hi) - x1[::-1],
        da.name or "map",
        da.attrs.get("units", "nm"),
        {k: w for k, w in da.attrs.items() if k != "units"},
        None if m is None else m[::-1, :].T,
    )


def unrotate_quarter(da: xr.DataArray) -> xr.DataArray:
    """Inverse of :func:`rotate_quarter` (back to the workpiece frame)."""
    u1, u2 = map_coords(da)
    lo, hi = part_extent(u2)
    v = np.asarray(da.transpose("x1", "x2").values)
    m = mask_coord(da)
    return make_map(
        v[:, ::-1].T,
        (lo + hi) - u2[::-1],
        u1,
        da.name or "map",
        da.attrs.get("units", "nm"),
        {k: w for k, w in da.attrs.items() if k != "units"},
        None if m is None else m[:, ::-1].T,
    )
