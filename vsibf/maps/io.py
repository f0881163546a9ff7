"""Reading measured surface maps: interferometer files, MATLAB, netCDF and text.

:func:`read_surface` returns the compendium's map: an ``xarray.DataArray`` of heights
in nm over cell-centred coordinates ``x1`` (horizontal) and ``x2`` (vertical) in mm,
uniform pitch and increasing, NaN outside the clear aperture, and attributes
``source_file`` (the file's name only: no folders, so no host paths reach outputs),
``source_format``, ``original_units``, ``original_lateral_units``, ``pixel_x1_mm``,
``pixel_x2_mm`` (and the interferometer's wavelength and factors where the format has
them).

Orientation
-----------
Interferometer images (``.dat``, ``.datx``) and coordinate-free grids (a ``.mat``
variable without ``x``/``y``, a text grid) are stored row by row from the top of the
image.  Their rows are flipped so that ``x2`` increases upwards: the map drawn with
``origin="lower"`` (as :mod:`vsibf.figures` does) looks like the instrument's display.
Their coordinates start at the image's lower-left corner: ``x = (i + 1/2) * pitch``.
Maps with coordinates (``.mat`` with ``x``/``y``, netCDF, x y z text) keep them, in
mm; an axis whose coordinates decrease (MATLAB maps whose rows run top-down) is
reversed so that they increase.

Formats (by extension)
----------------------
``.dat``
    Zygo MetroPro binary, read with ``prysm.io.read_zygo_dat`` (extra ``metrology``):
    heights = phase * interferometric scale factor * obliquity * wavelength /
    phase resolution (prysm applies the format's formula); the invalid-phase sentinel
    becomes NaN; pitch from the header's lateral resolution.  The header's magic number
    and the file's length are checked first so a malformed file gets a clear error.
``.datx``
    Zygo Mx HDF5, read with ``h5py`` (extra ``metrology``).  Written out here because
    prysm's ``read_zygo_datx`` (0.21.1) returns no lateral pitch (it ignores the
    ``X/Y Converter`` attributes) and requires the file's ``Attributes`` group for its
    metadata; the few lines below read exactly the format's surface, factors and
    pitch.  The surface is the dataset
    under ``Data/Surface/{GUID}`` (the one ``MetaData`` links to when there are several);
    its attributes give ``Unit`` (``Fringes``, or a length such as ``NanoMeters``),
    ``Wavelength`` (m), ``Interferometric Scale Factor``, ``Obliquity Factor``,
    ``No Data`` (values at or above it are NaN) and the pitch in m as element 1 of the
    ``X Converter``/``Y Converter`` parameters.  Fringes: nm = fringes * wavelength *
    scale factor * obliquity * 1e9.
``.mat``
    MATLAB v4-v7 with ``scipy.io.loadmat``; v7.3 (HDF5) with ``h5py``, whose arrays
    are the transposes of MATLAB's (column-major), transposed back.  Variables named by
    ``z``, ``x``, ``y``; ``x``/``y`` may be vectors (``len(x)`` columns, ``len(y)``
    rows) or meshgrid/ndgrid arrays.  ``units`` is required (the unit of ``z``; also of
    ``x``/``y`` unless ``lateral_units`` says otherwise).
``.nc``
    netCDF written by xarray: the variable ``z`` (or the only 2-D one) over dims
    ``x1, x2`` or the dims named by ``x``, ``y`` (or ``x``, ``y`` themselves);
    units from the ``units`` attributes (or ``units``/``lateral_units``).
``.txt``, ``.csv``, ``.asc``
    Plain text: three columns are ``x y z`` points (a header line and ``#`` comments
    are skipped; a missing point is NaN); any other column count is a grid of heights
    (``nan`` for no data) whose pitch is ``pixel_mm``.  ``units`` is required.

Unit names: ``nm``, ``um`` (``µm``, ``micron``), ``mm``, ``m``, ``inch``, with the usual
long spellings (``NanoMeters``, ``metres``...).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from ..core.atomic import atomic_path
from ..core.units import length_scale_nm as unit_scale_nm
from ..core.validation import check_scalar
from .grid import map_coords

_FORMATS = (".dat", ".datx", ".mat", ".nc", ".txt", ".csv", ".asc")
#: MetroPro header magic numbers (header formats 1, 2 and 3).
_METROPRO_MAGIC = (0x881B036F, 0x881B0370, 0x881B0371)
_METROPRO_HEADER_MIN = 834


def _need(module: str, fmt: str):
    try:
        return __import__(module)
    except ImportError as exc:
        raise ImportError(
            f"reading {fmt} files needs {module}, from the optional extra 'metrology': "
            "pip install 'vsibf[metrology]'"
        ) from exc


def _bad(path: Path, what: str) -> ValueError:
    return ValueError(f"{path.name}: {what}")


# --------------------------------------------------------------------------- assembling


def _uniform_axis(
    c: np.ndarray, path: Path, label: str, rtol: float = 1e-3
) -> tuple[np.ndarray, bool]:
    """Uniform, increasing cell centres from coordinates ``c`` and whether they were reversed."""
    c = np.asarray(c, dtype=float).ravel()
    if c.size < 2:
        raise _bad(path, f"{label} needs at least 2 values, got {c.size}")
    if not np.all(np.isfinite(c)):
        raise _bad(path, f"{label} has non-finite coordinates")
    flip = bool(c[-1] < c[0])
    if flip:
        c = c[::-1]
    d = np.diff(c)
    pitch = (c[-1] - c[0]) / (c.size - 1)
    if pitch <= 0 or np.any(np.abs(d - pitch) > rtol * pitch):
        raise _bad(
            path,
            f"{label} coordinates are not uniformly spaced (steps {d.min():g} to {d.max():g}); "
            "a map needs a uniform pitch",
        )
    # Rebuild exactly uniform centres from the fitted pitch (float noise in the file).
    return c[0] + pitch * np.arange(c.size), flip


def _build(
    z_img: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    path: Path,
    fmt: str,
    z_unit: str,
    xy_unit: str,
    extra: dict | None = None,
) -> xr.DataArray:
    """A map from heights ``z_img[y, x]`` in nm and increasing coordinates in mm."""
    v = np.asarray(z_img, dtype=float).T  # (x1, x2)
    v[~np.isfinite(v)] = np.nan
    if not np.isfinite(v).any():
        raise _bad(path, "every height is no-data (NaN): the file holds no clear aperture")
    attrs = {
        "long_name": "surface height",
        "units": "nm",
        "source_file": path.name,
        "source_format": fmt,
        "original_units": str(z_unit),
        "original_lateral_units": str(xy_unit),
        "pixel_x1_mm": float(x[1] - x[0]),
        "pixel_x2_mm": float(y[1] - y[0]),
    }
    attrs.update(extra or {})
    return xr.DataArray(
        v,
        dims=("x1", "x2"),
        coords={
            "x1": ("x1", np.asarray(x, float), {"units": "mm", "long_name": "x1"}),
            "x2": ("x2", np.asarray(y, float), {"units": "mm", "long_name": "x2"}),
        },
        name="height_nm",
        attrs=attrs,
    )


def _image(
    z_img: np.ndarray,
    pitch_x_mm: float,
    pitch_y_mm: float,
    path: Path,
    fmt: str,
    z_unit: str,
    xy_unit: str,
    extra: dict | None = None,
) -> xr.DataArray:
    """An image stored top row first: flip rows so that ``x2`` increases upwards."""
    z = np.asarray(z_img, dtype=float)[::-1, :]
    ny, nx = z.shape
    x = (np.arange(nx) + 0.5) * pitch_x_mm
    y = (np.arange(ny) + 0.5) * pitch_y_mm
    e = {"row_order": "image rows top-down, flipped so that x2 increases upwards"}
    e.update(extra or {})
    return _build(z, x, y, path, fmt, z_unit, xy_unit, e)


def _pitch(value: Any, path: Path, what: str) -> float:
    try:
        p = float(np.asarray(value, dtype=float).ravel()[0])
    except (TypeError, ValueError, IndexError) as exc:
        raise _bad(path, f"{what} is not a number ({value!r})") from exc
    if not math.isfinite(p) or p <= 0:
        raise _bad(
            path,
            f"{what} is {p!r} (the file has no lateral calibration); give pixel_mm= "
            "(the pixel pitch in mm)",
        )
    return p


def _grid_2d(z: np.ndarray, path: Path, label: str = "z") -> np.ndarray:
    z = np.asarray(z)
    if z.dtype.kind not in "biuf":
        raise _bad(path, f"{label} is not a real numeric array (dtype {z.dtype})")
    z = np.squeeze(z.astype(float))
    if z.ndim != 2 or min(z.shape) < 2:
        raise _bad(path, f"{label} must be a 2-D map of at least 2 x 2 cells, got shape {z.shape}")
    return z


# --------------------------------------------------------------------------- Zygo .dat


def _read_dat(path: Path, pixel_mm: float | None) -> xr.DataArray:
    import struct

    pio = _need("prysm", ".dat")
    import prysm.io  # noqa: F401  (the submodule)

    raw = path.read_bytes()
    if len(raw) < _METROPRO_HEADER_MIN:
        raise _bad(
            path,
            f"{len(raw)} bytes is shorter than a MetroPro header ({_METROPRO_HEADER_MIN} bytes)",
        )
    magic = struct.unpack(">I", raw[:4])[0]
    if magic not in _METROPRO_MAGIC:
        raise _bad(path, f"not a Zygo MetroPro .dat file (magic number {magic:#x})")
    header = struct.unpack(">I", raw[6:10])[0]
    ac_bytes = struct.unpack(">I", raw[60:64])[0]
    cw, ch = struct.unpack(">HH", raw[68:72])
    need = header + ac_bytes + 4 * cw * ch
    if cw * ch == 0:
        raise _bad(path, "the header says the phase map is empty (0 x 0 pixels)")
    if len(raw) < need:
        raise _bad(
            path,
            f"truncated: the header announces {need} bytes ({cw} x {ch} phase pixels), the "
            f"file has {len(raw)}",
        )
    try:
        d = pio.io.read_zygo_dat(str(path))
    except (struct.error, ValueError, KeyError, IndexError, UnicodeDecodeError) as exc:
        raise _bad(path, f"malformed MetroPro file ({type(exc).__name__}: {exc})") from exc
    meta = d["meta"]
    phase = np.asarray(d["phase"], dtype=float)  # nm, NaN where invalid
    px = (
        check_scalar("pixel_mm", pixel_mm, lo=0, lo_open=True)
        if pixel_mm is not None
        else _pitch(meta.get("lateral_resolution"), path, "the lateral resolution") * 1e3
    )
    extra = {
        "wavelength_nm": float(meta["wavelength"]) * 1e9,
        "interferometric_scale_factor": float(meta["scale_factor"]),
        "obliquity_factor": float(meta["obliquity_factor"]),
        "phase_resolution": int(meta["phase_res"]),
    }
    return _image(phase, px, px, path, "zygo-metropro-dat", "phase counts", "m", extra)


# --------------------------------------------------------------------------- Zygo .datx


def _attr(obj, key: str, path: Path, default: Any = None) -> Any:
    if key not in obj.attrs:
        if default is not None:
            return default
        raise _bad(path, f"the surface dataset has no {key!r} attribute")
    v = obj.attrs[key]
    if isinstance(v, np.ndarray) and v.dtype.names is None and v.size >= 1:
        v = v.ravel()[0]
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    return v


def _converter_pitch_m(obj, key: str, path: Path) -> float:
    """Lateral pitch (m) from a ``X/Y Converter`` compound attribute (parameter 1)."""
    if key not in obj.attrs:
        raise _bad(path, f"the surface dataset has no {key!r} attribute (lateral pitch)")
    c = np.asarray(obj.attrs[key]).ravel()
    rec = c[0]
    names = c.dtype.names or ()
    if "Parameters" in names:
        params = rec["Parameters"]
    else:  # unnamed compound: the parameter array is its last array-like field
        params = [f for f in (rec if names else [rec]) if np.ndim(f) >= 1][-1:]
        params = params[0] if params else None
    try:
        value = np.asarray(params, dtype=float).ravel()[1]
    except (TypeError, ValueError, IndexError) as exc:
        raise _bad(path, f"{key} has no lateral pitch parameter ({c!r})") from exc
    return _pitch(value, path, f"{key} parameter 1")


def _datx_surface(f, path: Path):
    import h5py

    try:
        group = f["Data"]["Surface"]
    except KeyError as exc:
        raise _bad(path, "no Data/Surface group: not a Zygo Mx .datx surface file") from exc
    if isinstance(group, h5py.Dataset):
        return group
    keys = [k for k in group if isinstance(group[k], h5py.Dataset)]
    if not keys:
        raise _bad(path, "Data/Surface holds no dataset")
    if len(keys) == 1:
        return group[keys[0]]
    # Several surfaces: follow the MetaData links Root -> Measurement -> Surface.
    if "MetaData" in f:
        meta = f["MetaData"][()]
        src = [str(s.decode() if isinstance(s, bytes) else s) for s in meta["Source"]]
        link = [str(s.decode() if isinstance(s, bytes) else s) for s in meta["Link"]]
        dst = [str(s.decode() if isinstance(s, bytes) else s) for s in meta["Destination"]]
        meas = [d for s, k, d in zip(src, link, dst) if s == "Root" and k == "Measurement"]
        if meas:
            surf = [d for s, k, d in zip(src, link, dst) if s == meas[0] and k == "Surface"]
            if surf and surf[0] in keys:
                return group[surf[0]]
    raise _bad(path, f"Data/Surface holds {len(keys)} datasets {keys} and no MetaData link")


def _read_datx(path: Path, pixel_mm: float | None) -> xr.DataArray:
    h5py = _need("h5py", ".datx")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise _bad(path, f"not an HDF5 (.datx) file ({exc})") from exc
    with f:
        ds = _datx_surface(f, path)
        z = _grid_2d(ds[()], path, "the surface dataset")
        unit = str(_attr(ds, "Unit", path))
        no_data = float(_attr(ds, "No Data", path, default=np.inf))
        z[z >= no_data] = np.nan
        extra: dict = {"datx_surface": ds.name}
        if unit.lower() in ("fringes", "waves"):
            wl = float(_attr(ds, "Wavelength", path))
            sf = float(_attr(ds, "Interferometric Scale Factor", path))
            ob = float(_attr(ds, "Obliquity Factor", path, default=1.0))
            if not (math.isfinite(wl) and wl > 0 and math.isfinite(sf) and math.isfinite(ob)):
                raise _bad(
                    path,
                    f"bad interferometer attributes: Wavelength={wl!r} m, Interferometric "
                    f"Scale Factor={sf!r}, Obliquity Factor={ob!r}",
                )
            z = z * wl * sf * ob * 1e9
            extra.update(
                {
                    "wavelength_nm": wl * 1e9,
                    "interferometric_scale_factor": sf,
                    "obliquity_factor": ob,
                }
            )
        else:
            try:
                z = z * unit_scale_nm(unit, "Unit")
            except ValueError as exc:
                raise _bad(path, f"surface Unit {unit!r} is neither Fringes nor a length") from exc
        if pixel_mm is not None:
            px = py = check_scalar("pixel_mm", pixel_mm, lo=0, lo_open=True)
        else:
            px = _converter_pitch_m(ds, "X Converter", path) * 1e3
            py = _converter_pitch_m(ds, "Y Converter", path) * 1e3
    return _image(z, px, py, path, "zygo-mx-datx", unit, "m", extra)


# --------------------------------------------------------------------------- MATLAB


def _mat_variables(path: Path) -> tuple[dict, str]:
    with open(path, "rb") as fh:
        head = fh.read(128)
    if head[:10] == b"MATLAB 7.3":
        h5py = _need("h5py", "MATLAB v7.3 .mat")
        out = {}
        try:
            with h5py.File(path, "r") as f:
                for k, obj in f.items():
                    if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "biuf":
                        # HDF5 holds MATLAB's column-major arrays transposed.
                        out[k] = np.asarray(obj[()]).T
        except OSError as exc:
            raise _bad(path, f"MATLAB 7.3 header but not a readable HDF5 file ({exc})") from exc
        return out, "matlab-v7.3"
    import scipy.io

    try:
        raw = scipy.io.loadmat(path)
    except NotImplementedError as exc:  # v7.3 without the usual header text
        raise _bad(path, f"unsupported MATLAB file ({exc})") from exc
    except (
        ValueError,
        TypeError,
        OSError,
        IndexError,
        EOFError,
        UnicodeDecodeError,
        scipy.io.matlab.MatReadError,
    ) as exc:  # scipy's reader raises any of these on a corrupt file
        raise _bad(path, f"not a readable MATLAB .mat file ({type(exc).__name__}: {exc})") from exc
    out = {k: v for k, v in raw.items() if not k.startswith("__") and isinstance(v, np.ndarray)}
    return out, "matlab-v5"


def _axis_from(a: np.ndarray, axis: int, path: Path, label: str) -> np.ndarray:
    """The coordinate vector of a meshgrid array ``a`` varying along ``axis``."""
    with np.errstate(all="ignore"):
        vec = np.nanmedian(a, axis=1 - axis)
    if not np.all(np.isfinite(vec)):
        raise _bad(path, f"{label} has a row or column with no finite coordinate")
    spread = np.nanmax(np.abs(a - (vec[:, None] if axis == 0 else vec[None, :])))
    pitch = np.abs(np.diff(vec)).min() if vec.size > 1 else 0.0
    if pitch > 0 and spread > 1e-3 * pitch:
        raise _bad(path, f"{label} is not a meshgrid (it varies along both axes)")
    return vec


def _read_mat(path, z, x, y, units, lateral_units, pixel_mm) -> xr.DataArray:
    vars_, fmt = _mat_variables(path)
    if z is None:
        cands = [k for k, v in vars_.items() if np.squeeze(v).ndim == 2 and min(v.shape) > 1]
        cands = [k for k in cands if k not in (x, y)]
        if len(cands) != 1:
            raise _bad(path, f"name the height variable with z=...; 2-D variables: {cands}")
        z = cands[0]
    for role, key in (("z", z), ("x", x), ("y", y)):
        if key is not None and key not in vars_:
            raise _bad(
                path, f"{role}={key!r} is not a numeric variable of the file {sorted(vars_)}"
            )
    if units is None:
        raise ValueError(
            f"{path.name}: units is required for .mat files (the unit of {z!r}: nm, um, mm, m)"
        )
    zs = unit_scale_nm(units)
    lu = units if lateral_units is None else lateral_units
    Z = _grid_2d(vars_[z], path, z) * zs
    if (x is None) != (y is None):
        raise ValueError(f"{path.name}: give both x= and y= coordinate variables, or neither")
    if x is None:
        if pixel_mm is None:
            raise ValueError(
                f"{path.name}: give x= and y= (coordinate variables) or pixel_mm= (the pitch)"
            )
        p = check_scalar("pixel_mm", pixel_mm, lo=0, lo_open=True)
        return _image(Z, p, p, path, fmt, units, "mm", {"z_variable": z})
    ls = unit_scale_nm(lu, "lateral_units") * 1e-6  # -> mm
    X = np.squeeze(np.asarray(vars_[x], dtype=float))
    Y = np.squeeze(np.asarray(vars_[y], dtype=float))
    ny, nx = Z.shape
    if X.ndim == 2 or Y.ndim == 2:
        if X.shape != Z.shape or Y.shape != Z.shape:
            raise _bad(path, f"grids {x} {X.shape}, {y} {Y.shape} and {z} {Z.shape} differ")
        # meshgrid (x along columns) or ndgrid (x along rows)?
        if np.nanmax(np.abs(np.diff(X, axis=1))) >= np.nanmax(np.abs(np.diff(X, axis=0))):
            xv, yv = _axis_from(X, 1, path, x), _axis_from(Y, 0, path, y)
        else:
            Z, X, Y = Z.T, X.T, Y.T
            xv, yv = _axis_from(X, 1, path, x), _axis_from(Y, 0, path, y)
    else:
        xv, yv = X.ravel(), Y.ravel()
        if xv.size != nx or yv.size != ny:
            raise _bad(
                path,
                f"vectors {x} ({xv.size}) and {y} ({yv.size}) must match the columns ({nx}) "
                f"and rows ({ny}) of {z} {Z.shape} (MATLAB's Z(y, x))",
            )
    xs, fx = _uniform_axis(xv * ls, path, x)
    ys, fy = _uniform_axis(yv * ls, path, y)
    if fx:
        Z = Z[:, ::-1]
    if fy:
        Z = Z[::-1, :]
    extra = {"z_variable": z, "x_variable": x, "y_variable": y}
    if fy:
        extra["row_order"] = f"{y} decreasing (rows top-down), reversed so that x2 increases"
    return _build(Z, xs, ys, path, fmt, units, lu, extra)


# --------------------------------------------------------------------------- netCDF


def _read_nc(path, z, x, y, units, lateral_units, pixel_mm) -> xr.DataArray:
    try:
        ds = xr.open_dataset(path)
    except ValueError as exc:
        raise _bad(
            path,
            f"cannot open as netCDF ({exc}); netCDF-4 files need h5netcdf or netCDF4 "
            "(pip install 'vsibf[metrology]')",
        ) from exc
    except OSError as exc:
        raise _bad(path, f"not a readable netCDF file ({exc})") from exc
    with ds:
        if z is None:
            cands = [k for k, v in ds.data_vars.items() if v.ndim == 2]
            if len(cands) != 1:
                raise _bad(path, f"name the height variable with z=...; 2-D variables: {cands}")
            z = cands[0]
        if z not in ds.data_vars:
            raise _bad(path, f"z={z!r} is not a variable of the file {sorted(ds.data_vars)}")
        da = ds[z].load()
    if da.ndim != 2:
        raise _bad(path, f"{z!r} must be 2-D, has dims {da.dims}")
    if x is None and y is None:
        if set(da.dims) == {"x1", "x2"}:
            x, y = "x1", "x2"
        elif set(da.dims) == {"x", "y"}:
            x, y = "x", "y"
        else:
            raise _bad(path, f"{z!r} has dims {da.dims}: name them with x= and y=")
    if x not in da.dims or y not in da.dims:
        raise _bad(path, f"x={x!r} and y={y!r} must be dims of {z!r} {da.dims}")
    zu = da.attrs.get("units")
    if zu is None and units is None:
        raise _bad(path, f"{z!r} has no units attribute; give units=")
    if zu is not None and units is not None and unit_scale_nm(zu) != unit_scale_nm(units):
        raise _bad(path, f"{z!r} says units={zu!r}, units={units!r} was given")
    zu = zu if zu is not None else units
    v = np.asarray(da.transpose(y, x).values, dtype=float) * unit_scale_nm(zu)
    if "aperture" in da.coords:  # an extended map saved by the compendium
        v[~np.asarray(da.coords["aperture"].transpose(y, x).values, bool)] = np.nan
    axes, lus = [], []
    for dim in (x, y):
        if dim in da.coords:
            cu = da[dim].attrs.get("units", lateral_units)
            if cu is None:
                raise _bad(path, f"coordinate {dim!r} has no units attribute; give lateral_units=")
            c, flip = _uniform_axis(
                np.asarray(da[dim].values, float) * unit_scale_nm(cu, "lateral_units") * 1e-6,
                path,
                dim,
            )
            lus.append(str(cu))
        else:
            if pixel_mm is None:
                raise _bad(path, f"dim {dim!r} has no coordinate; give pixel_mm=")
            p = check_scalar("pixel_mm", pixel_mm, lo=0, lo_open=True)
            c, flip = (np.arange(da.sizes[dim]) + 0.5) * p, False
            lus.append("mm")
        axes.append((c, flip))
    (xs, fx), (ys, fy) = axes
    if fx:
        v = v[:, ::-1]
    if fy:
        v = v[::-1, :]
    return _build(v, xs, ys, path, "netcdf", zu, lus[0], {"z_variable": z})


# --------------------------------------------------------------------------- text


def _read_text(path, units, lateral_units, pixel_mm) -> xr.DataArray:
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise _bad(path, f"cannot read ({exc})") from exc
    if lines and lines[0].startswith("Zygo ASCII"):
        raise _bad(path, "Zygo ASCII (.asc) files are not read here; export .dat or .datx")
    body = [(i, s) for i, s in enumerate(lines, 1) if s.strip() and s.lstrip()[0] not in "#%"]
    if not body:
        raise _bad(path, "no data lines")
    first = body[0][1]
    delim = next((d for d in (",", ";", "\t") if d in first), None)

    def fields(s):
        return [t.strip() for t in (s.split(delim) if delim else s.split())]

    def numeric(tok):
        try:
            float(tok)
            return True
        except ValueError:
            return tok == ""

    if not all(numeric(t) for t in fields(first)):
        body = body[1:]  # a header line of names
    rows = []
    for lineno, s in body:
        toks = fields(s)
        try:
            rows.append([float(t) if t != "" else np.nan for t in toks])
        except ValueError as exc:
            raise _bad(path, f"line {lineno} is not numeric ({s[:60]!r})") from exc
    if not rows:
        raise _bad(path, "no data lines")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        bad = next(i for (i, _), r in zip(body, rows) if len(r) != len(rows[0]))
        raise _bad(
            path, f"rows have different numbers of columns {sorted(widths)} (first at line {bad})"
        )
    a = np.array(rows, dtype=float)
    if units is None:
        raise ValueError(f"{path.name}: units is required for text files (the heights' unit)")
    zs = unit_scale_nm(units)
    if a.shape[1] == 3:
        return _xyz(a, path, units, lateral_units if lateral_units is not None else units)
    if pixel_mm is None:
        raise ValueError(f"{path.name}: a text grid needs pixel_mm= (the pitch in mm)")
    p = check_scalar("pixel_mm", pixel_mm, lo=0, lo_open=True)
    return _image(_grid_2d(a, path, "the grid") * zs, p, p, path, "text-grid", units, "mm")


def _xyz(a: np.ndarray, path: Path, units: str, lu: str) -> xr.DataArray:
    ls = unit_scale_nm(lu, "lateral_units") * 1e-6
    x, y, z = a[:, 0] * ls, a[:, 1] * ls, a[:, 2] * unit_scale_nm(units)
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise _bad(path, "x y z text: every point needs finite x and y")
    axes = []
    for c, label in ((x, "x"), (y, "y")):
        u = np.unique(c)
        if u.size < 2:
            raise _bad(path, f"x y z text: {label} takes a single value")
        d = np.diff(u)
        pitch = float(d.min())
        k = np.rint((c - u[0]) / pitch).astype(int)
        if np.max(np.abs(u[0] + k * pitch - c)) > 1e-3 * pitch:
            raise _bad(path, f"x y z text: {label} is not on a uniform grid (pitch {pitch:g} mm)")
        axes.append((u[0] + pitch * np.arange(k.max() + 1), k))
    (xs, kx), (ys, ky) = axes
    grid = np.full((ys.size, xs.size), np.nan)
    if np.any(np.bincount(ky * xs.size + kx) > 1):
        raise _bad(path, "x y z text: some (x, y) point appears twice")
    grid[ky, kx] = z
    return _build(grid, xs, ys, path, "text-xyz", units, lu)


# --------------------------------------------------------------------------- public API


def read_surface(
    path: str | Path,
    *,
    z: str | None = None,
    x: str | None = None,
    y: str | None = None,
    units: str | None = None,
    lateral_units: str | None = None,
    pixel_mm: float | None = None,
) -> xr.DataArray:
    """Read a measured surface map (see the module docstring for formats and orientation).

    Parameters
    ----------
    path : str or Path
        The file; its extension chooses the format (``.dat``, ``.datx``, ``.mat``,
        ``.nc``, ``.txt``, ``.csv``, ``.asc``).
    z, x, y : str, optional
        ``.mat``/``.nc``: names of the height variable and the coordinate variables (or
        dims) along the image's columns (``x`` -> ``x1``) and rows (``y`` -> ``x2``).
    units : str, optional
        Unit of the heights (``.mat`` and text: required; ``.nc``: when the variable has
        no ``units`` attribute).  Interferometer files carry their own.
    lateral_units : str, optional
        Unit of the ``x``/``y`` coordinates (default: ``units`` for ``.mat`` and x y z
        text; the coordinates' ``units`` attributes for ``.nc``).
    pixel_mm : float, optional
        Pixel pitch, mm, for files without coordinates (a text grid, a ``.mat`` without
        ``x``/``y``) or without lateral calibration; overrides an interferometer file's.

    Returns
    -------
    xarray.DataArray
        ``height_nm`` over ``(x1, x2)`` in mm, NaN outside the clear aperture.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Unknown extension, malformed file (the message names the file and the fault),
        missing or unknown units, non-uniform coordinates, an empty aperture.
    ImportError
        The optional extra ``metrology`` (prysm, h5py) is needed and missing.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in _FORMATS:
        raise ValueError(
            f"{p.name}: unknown surface format {ext or '(no extension)'!r}; supported: "
            f"{', '.join(_FORMATS)}"
        )
    if not p.is_file():
        raise FileNotFoundError(f"no surface file {p}")
    if pixel_mm is not None:
        check_scalar("pixel_mm", pixel_mm, lo=0, lo_open=True)
    if ext in (".dat", ".datx"):
        for k, v in (
            ("z", z),
            ("x", x),
            ("y", y),
            ("units", units),
            ("lateral_units", lateral_units),
        ):
            if v is not None:
                raise ValueError(
                    f"{p.name}: {k}= does not apply to {ext} files (they carry their own "
                    "variables and units)"
                )
        return _read_dat(p, pixel_mm) if ext == ".dat" else _read_datx(p, pixel_mm)
    if ext == ".mat":
        return _read_mat(p, z, x, y, units, lateral_units, pixel_mm)
    if ext == ".nc":
        return _read_nc(p, z, x, y, units, lateral_units, pixel_mm)
    for k, v in (("z", z), ("x", x), ("y", y)):
        if v is not None:
            raise ValueError(f"{p.name}: {k}= does not apply to text files (columns are x y z)")
    return _read_text(p, units, lateral_units, pixel_mm)


def coords_to_mm(da: xr.DataArray) -> xr.DataArray:
    """The map with ``x1``/``x2`` converted to mm from their ``units`` attributes.

    Heights with a ``units`` attribute other than nm are converted to nm too.  A
    coordinate without ``units`` is taken as mm (the compendium's convention).
    """
    out = da.copy()
    for dim in ("x1", "x2"):
        if dim not in out.coords:
            raise ValueError(f"map must have a coordinate {dim!r}, has {list(out.coords)}")
        u = out[dim].attrs.get("units", "mm")
        s = unit_scale_nm(u, f"{dim} units") * 1e-6
        attrs = dict(out[dim].attrs, units="mm")
        out = out.assign_coords({dim: (dim, np.asarray(out[dim].values, float) * s, attrs)})
    zu = out.attrs.get("units")
    if zu is not None and str(zu).strip().lower() != "nm":
        out = out * unit_scale_nm(zu, "map units")
        out.attrs = dict(da.attrs, units="nm", original_units=str(zu))
        out.name = da.name
    return out


def write_mat_surface(
    path: str | Path,
    da: xr.DataArray,
    *,
    z: str = "Zca",
    x: str = "Xca",
    y: str = "Yca",
    units: str = "m",
) -> dict[str, str]:
    """Write a map (nm over ``x1, x2`` in mm) as a MATLAB v5 file, the way metrology exports do.

    Heights and coordinate vectors in ``units`` (default metres, as the NSLS-II codes
    store ``Zca``, ``Xca``, ``Yca``), ``z`` as MATLAB's ``Z(y, x)`` (rows along
    ``x2``), NaN outside the clear aperture.  Written atomically with
    ``scipy.io.savemat``.

    Returns
    -------
    dict
        The keyword arguments that read it back with :func:`read_surface`
        (``z``, ``x``, ``y``, ``units``).
    """
    import scipy.io

    x1, x2 = map_coords(da)
    s = 1.0 / unit_scale_nm(units)  # nm -> units
    ls = 1e6 / unit_scale_nm(units)  # mm -> units
    Z = np.asarray(da.transpose("x1", "x2").values, float).T * s
    with atomic_path(path) as tmp:
        scipy.io.savemat(tmp, {z: Z, x: x1 * ls, y: x2 * ls}, do_compression=True)
    return {"z": z, "x": x, "y": y, "units": units}


__all__ = ["write_mat_surface", "coords_to_mm", "read_surface", "unit_scale_nm"]
