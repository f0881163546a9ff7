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
long spellings (``NanoMeters``, ``metres``...), parsed by :mod:`vsibf.core.units` (the one
unit parser).

Hostile files
-------------
Each reader checks the file against itself before it uses a value, and refuses with a
``ValueError`` naming the file and the fault:

- a symbolic link (any format): the file itself must be given;
- HDF5 (``.datx``, MATLAB v7.3, netCDF-4): an external link, a soft link that does not
  end at an object of the file, external raw storage or a virtual dataset anywhere in
  the file (:func:`check_hdf5_safe`, before any data is read);
- more than :data:`MAX_CELLS` cells (from the header or the dataset's shape, before
  anything is allocated), a text file above :data:`MAX_TEXT_BYTES`;
- MetroPro: a header size other than the format's, a wavelength, scale factor or
  obliquity that is not a positive number, fewer than 2 x 2 pixels;
- ``.datx``: such factors, malformed ``MetaData`` or converter attributes, a text surface;
- a pixel pitch outside :data:`PIXEL_MM_RANGE` (``pixel_mm=`` or the file's own);
- x y z text whose points fill less than :data:`MIN_XYZ_FILL` of the grid their smallest
  steps span (not one uniform grid); with ``pixel_mm=`` three columns are a grid;
- a netCDF ``aperture`` that is not a boolean (or 0/1) mask.

A UTF-8 byte-order mark (spreadsheet exports) is not part of the first line.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from ..core.atomic import atomic_path
from ..core.units import length_scale_nm as unit_scale_nm
from ..core.validation import check_scalar
from .grid import map_coords

_FORMATS = (".dat", ".datx", ".mat", ".nc", ".txt", ".csv", ".asc")
#: Largest map read, cells (a 7,000 x 7,000 image; 400 MB as float64).  Checked from the
#: header before anything is allocated.
MAX_CELLS = 50_000_000
#: Allowed pixel pitch, mm (1 nm to 10 m): ``pixel_mm=`` and a file's lateral calibration.
PIXEL_MM_RANGE = (1e-6, 1e4)
#: An x y z text file must fill at least this fraction of the grid its coordinates span.
MIN_XYZ_FILL = 0.25
#: Largest text file read, bytes.
MAX_TEXT_BYTES = 1 << 30
#: HDF5 files start with this signature (at offset 0, or after a user block of 512 * 2**k).
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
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


def _check_cells(path: Path, shape: tuple[int, ...], what: str) -> None:
    """Refuse a map of more than :data:`MAX_CELLS` cells before it is allocated."""
    n = math.prod(int(s) for s in shape)
    if n > MAX_CELLS:
        raise _bad(
            path,
            f"{what} has {' x '.join(str(int(s)) for s in shape)} = {n} cells, more than the "
            f"reader's limit of {MAX_CELLS} cells (vsibf.maps.io.MAX_CELLS); crop or bin it first",
        )


def _check_pixel(pixel_mm: Any, path: Path | None = None, what: str = "pixel_mm") -> float:
    """A pixel pitch in mm within :data:`PIXEL_MM_RANGE` (``ValueError`` naming ``what``)."""
    lo, hi = PIXEL_MM_RANGE
    try:
        p = float(check_scalar(what, pixel_mm, lo=0, lo_open=True))
    except ValueError as exc:
        if path is None:
            raise
        raise _bad(path, str(exc)) from None
    if not lo <= p <= hi:
        msg = f"{what}={pixel_mm!r} mm is outside the allowed pixel pitch {lo:g} to {hi:g} mm"
        raise ValueError(msg) if path is None else _bad(path, msg)
    return p


def check_hdf5_safe(f: Any, path: Path) -> None:
    """Refuse an HDF5 file that reaches outside itself (before any data is read).

    Every link of the open file ``f`` (an ``h5py.File``) is visited without being
    followed: an external link, or a soft link whose target is not an object of this file
    (a dangling link, or one through an external link), is refused; so is a dataset with
    external raw storage (``H5Pset_external``: its bytes live in another file, e.g.
    ``/etc/passwd``) and a virtual dataset (its bytes come from other files).

    Raises
    ------
    ValueError
        Naming the file, the object and what it points at.
    """
    import h5py

    problems: list[str] = []

    def visit(name: str, link: Any) -> None:
        if isinstance(link, h5py.ExternalLink):
            problems.append(f"{name!r} is an external link to {link.filename}:{link.path}")
        elif isinstance(link, h5py.SoftLink):
            target = link.path
            ok = False
            try:
                obj = f.get(target, getlink=True)
                ok = obj is not None and not isinstance(obj, h5py.ExternalLink)
            except (KeyError, RuntimeError, OSError, ValueError):
                ok = False
            if not ok:
                problems.append(f"{name!r} is a soft link to {target!r}, not an object of the file")
        elif not isinstance(link, h5py.HardLink):
            problems.append(f"{name!r} is a {type(link).__name__}, not a hard link")
        if problems:
            return
        obj = f.get(name)
        if isinstance(obj, h5py.Dataset):
            plist = obj.id.get_create_plist()
            if plist.get_layout() == h5py.h5d.VIRTUAL:
                problems.append(
                    f"dataset {name!r} is a virtual dataset (its data is in other files)"
                )
            elif plist.get_external_count() > 0:
                ext = plist.get_external(0)[0]
                ext = ext.decode("utf-8", "replace") if isinstance(ext, bytes) else str(ext)
                problems.append(f"dataset {name!r} has external raw storage in {ext!r}")

    try:
        f.visititems_links(lambda name, link: visit(name, link) if not problems else True)
    except (KeyError, RuntimeError, OSError) as exc:
        raise _bad(
            path, f"cannot walk the HDF5 file's links ({type(exc).__name__}: {exc})"
        ) from None
    if problems:
        raise _bad(
            path,
            f"refused: {problems[0]}; the readers only read data stored inside the file itself",
        )


def _open_hdf5(path: Path, fmt: str):
    """``h5py.File`` opened read-only and checked with :func:`check_hdf5_safe`."""
    h5py = _need("h5py", fmt)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise _bad(path, f"not an HDF5 ({fmt}) file: not a readable HDF5 file ({exc})") from exc
    try:
        check_hdf5_safe(f, path)
    except BaseException:
        f.close()
        raise
    return f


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
    lo, hi = (v * 1e-3 for v in PIXEL_MM_RANGE)  # the files give metres
    if not lo <= p <= hi:
        raise _bad(
            path,
            f"{what} is {p!r} m, outside the allowed pixel pitch {lo:g} to {hi:g} m; "
            "give pixel_mm= (the pixel pitch in mm)",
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
    want = 4096 if magic == _METROPRO_MAGIC[2] else _METROPRO_HEADER_MIN
    if header != want:
        raise _bad(
            path,
            f"the header size field is {header} bytes; a MetroPro header of this format "
            f"(magic {magic:#x}) is {want} bytes",
        )
    ac_bytes = struct.unpack(">I", raw[60:64])[0]
    cw, ch = struct.unpack(">HH", raw[68:72])
    need = header + ac_bytes + 4 * cw * ch
    if cw * ch == 0:
        raise _bad(path, "the header says the phase map is empty (0 x 0 pixels)")
    if min(cw, ch) < 2:
        raise _bad(path, f"the phase map is {cw} x {ch} pixels; a map needs at least 2 x 2")
    _check_cells(path, (ch, cw), "the phase map")
    if len(raw) < need:
        raise _bad(
            path,
            f"truncated: the header announces {need} bytes ({cw} x {ch} phase pixels), the "
            f"file has {len(raw)}",
        )
    # The factors of heights = phase x S x O x wavelength / R, from the header (big-endian
    # float32 at the format's offsets), checked before prysm multiplies with them.
    for offset, label in (
        (164, "interferometric scale factor"),
        (168, "wavelength (m)"),
        (176, "obliquity factor"),
    ):
        value = float(struct.unpack(">f", raw[offset : offset + 4])[0])
        if not (math.isfinite(value) and value > 0):
            raise _bad(
                path,
                f"the header's {label} is {value!r}; it must be a positive number (heights "
                "are phase x scale factor x obliquity x wavelength / resolution)",
            )
    try:
        d = pio.io.read_zygo_dat(str(path))
    except (struct.error, ValueError, KeyError, IndexError, UnicodeDecodeError) as exc:
        raise _bad(path, f"malformed MetroPro file ({type(exc).__name__}: {exc})") from exc
    meta = d["meta"]
    phase = np.asarray(d["phase"], dtype=float)  # nm, NaN where invalid
    if phase.shape != (ch, cw):
        raise _bad(path, f"the phase map read is {phase.shape}, the header says {(ch, cw)}")
    px = (
        _check_pixel(pixel_mm)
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
    try:
        v = obj.attrs[key]
    except (OSError, TypeError, ValueError) as exc:
        raise _bad(path, f"the surface attribute {key!r} cannot be read ({exc})") from None
    if isinstance(v, np.ndarray) and v.dtype.names is None:
        if v.size < 1:
            raise _bad(path, f"the surface attribute {key!r} is empty")
        v = v.ravel()[0]
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    return v


def _attr_float(obj, key: str, path: Path, default: float | None = None) -> float:
    """A numeric attribute of the surface dataset (``ValueError`` naming it otherwise)."""
    v = _attr(obj, key, path, default)
    try:
        return float(v)
    except (TypeError, ValueError):
        raise _bad(path, f"the surface attribute {key!r} is not a number ({v!r})") from None


def _converter_pitch_m(obj, key: str, path: Path) -> float:
    """Lateral pitch (m) from a ``X/Y Converter`` compound attribute (parameter 1)."""
    if key not in obj.attrs:
        raise _bad(path, f"the surface dataset has no {key!r} attribute (lateral pitch)")
    try:
        c = np.asarray(obj.attrs[key]).ravel()
        rec = c[0]
        names = c.dtype.names or ()
        if "Parameters" in names:
            params = rec["Parameters"]
        else:  # unnamed compound: the parameter array is its last array-like field
            params = [f for f in (rec if names else [rec]) if np.ndim(f) >= 1][-1:]
            params = params[0] if params else None
        value = np.asarray(params, dtype=float).ravel()[1]
    except (TypeError, ValueError, IndexError, KeyError, OSError) as exc:
        raise _bad(
            path, f"{key} has no lateral pitch parameter ({type(exc).__name__}: {exc})"
        ) from None
    return _pitch(value, path, f"{key} parameter 1")


def _texts(table, field: str) -> list[str]:
    return [str(s.decode("utf-8", "replace") if isinstance(s, bytes) else s) for s in table[field]]


def _datx_surface(f, path: Path):
    import h5py

    try:
        group = f["Data"]["Surface"]
    except (KeyError, TypeError, ValueError) as exc:
        raise _bad(path, "no Data/Surface group: not a Zygo Mx .datx surface file") from exc
    if isinstance(group, h5py.Dataset):
        return group
    if not isinstance(group, h5py.Group):
        raise _bad(path, "Data/Surface is neither a group nor a dataset")
    keys = [k for k in group if isinstance(group.get(k), h5py.Dataset)]
    if not keys:
        raise _bad(path, "Data/Surface holds no dataset")
    if len(keys) == 1:
        return group[keys[0]]
    # Several surfaces: follow the MetaData links Root -> Measurement -> Surface.
    if isinstance(f.get("MetaData"), h5py.Dataset):
        try:
            meta = f["MetaData"][()]
            src, link, dst = (_texts(meta, k) for k in ("Source", "Link", "Destination"))
        except (KeyError, ValueError, TypeError, IndexError, OSError) as exc:
            raise _bad(
                path,
                f"malformed MetaData table ({type(exc).__name__}: {exc}); it must have the "
                "fields Source, Link and Destination",
            ) from None
        meas = [d for s, k, d in zip(src, link, dst) if s == "Root" and k == "Measurement"]
        if meas:
            surf = [d for s, k, d in zip(src, link, dst) if s == meas[0] and k == "Surface"]
            if surf and surf[0] in keys:
                return group[surf[0]]
    raise _bad(path, f"Data/Surface holds {len(keys)} datasets {keys} and no MetaData link")


def _read_datx(path: Path, pixel_mm: float | None) -> xr.DataArray:
    with _open_hdf5(path, ".datx") as f:
        ds = _datx_surface(f, path)
        _check_cells(path, ds.shape, "the surface dataset")
        if ds.dtype.kind not in "biuf":
            raise _bad(path, f"the surface dataset is not numeric (dtype {ds.dtype})")
        z = _grid_2d(ds[()], path, "the surface dataset")
        unit = str(_attr(ds, "Unit", path))
        no_data = _attr_float(ds, "No Data", path, default=np.inf)
        z[z >= no_data] = np.nan
        extra: dict = {"datx_surface": ds.name}
        if unit.lower() in ("fringes", "waves"):
            wl = _attr_float(ds, "Wavelength", path)
            sf = _attr_float(ds, "Interferometric Scale Factor", path)
            ob = _attr_float(ds, "Obliquity Factor", path, default=1.0)
            if not all(math.isfinite(v) and v > 0 for v in (wl, sf, ob)):
                raise _bad(
                    path,
                    f"bad interferometer attributes: Wavelength={wl!r} m, Interferometric "
                    f"Scale Factor={sf!r}, Obliquity Factor={ob!r}; each must be a positive "
                    "number (heights = fringes x wavelength x scale factor x obliquity)",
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
            px = py = _check_pixel(pixel_mm)
        else:
            px = _converter_pitch_m(ds, "X Converter", path) * 1e3
            py = _converter_pitch_m(ds, "Y Converter", path) * 1e3
    return _image(z, px, py, path, "zygo-mx-datx", unit, "m", extra)


# --------------------------------------------------------------------------- MATLAB


def _mat_variables(path: Path) -> tuple[dict, str]:
    with open(path, "rb") as fh:
        head = fh.read(128)
    if head[:10] == b"MATLAB 7.3":
        out = {}
        with _open_hdf5(path, "MATLAB v7.3 .mat") as f:
            import h5py

            for k in f:
                obj = f.get(k)
                if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "biuf":
                    _check_cells(path, obj.shape, f"variable {k!r}")
                    try:
                        # HDF5 holds MATLAB's column-major arrays transposed.
                        out[k] = np.asarray(obj[()]).T
                    except OSError as exc:
                        raise _bad(path, f"variable {k!r} cannot be read ({exc})") from None
        return out, "matlab-v7.3"
    import scipy.io

    try:
        for k, shape, _cls in scipy.io.whosmat(path):  # headers only: sizes before loading
            _check_cells(path, shape, f"variable {k!r}")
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
    lu = lateral_units
    Z = _grid_2d(vars_[z], path, z) * zs
    if (x is None) != (y is None):
        raise ValueError(f"{path.name}: give both x= and y= coordinate variables, or neither")
    if x is None:
        if pixel_mm is None:
            raise ValueError(
                f"{path.name}: give x= and y= (coordinate variables) or pixel_mm= (the pitch)"
            )
        p = _check_pixel(pixel_mm)
        return _image(Z, p, p, path, fmt, units, "mm", {"z_variable": z})
    if lu is None:
        raise ValueError(
            f"{path.name}: give lateral_units= (the unit of the coordinates {x!r}, {y!r}: nm, "
            "um, mm, m) or pixel_mm=; it is never taken from the height unit"
        )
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


def _is_hdf5(path: Path) -> bool:
    """Whether ``path`` is an HDF5 file (netCDF-4 is), signature at 0 or after a user block."""
    with open(path, "rb") as fh:
        offset, size = 0, path.stat().st_size
        while offset + 8 <= size:
            fh.seek(offset)
            if fh.read(8) == _HDF5_MAGIC:
                return True
            offset = 512 if offset == 0 else offset * 2
    return False


def _check_aperture(a: xr.DataArray, path: Path) -> np.ndarray:
    """The ``aperture`` coordinate as a boolean mask: booleans, or integers 0/1 only."""
    v = np.asarray(a.values)
    if v.dtype.kind == "b":
        return v
    if v.dtype.kind in "iu" or (v.dtype.kind == "f" and np.all(np.isfinite(v))):
        if np.all((v == 0) | (v == 1)):
            return v.astype(bool)
    raise _bad(
        path,
        f"the 'aperture' coordinate must be a boolean mask (or 0/1), got dtype {v.dtype} "
        f"(e.g. {v.ravel()[:3].tolist()!r})",
    )


def _read_nc(path, z, x, y, units, lateral_units, pixel_mm) -> xr.DataArray:
    if _is_hdf5(path):  # netCDF-4: refuse links and storage outside the file first
        _open_hdf5(path, "netCDF-4 .nc").close()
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
        _check_cells(path, ds[z].shape, f"variable {z!r}")
        if ds[z].dtype.kind not in "biuf":
            raise _bad(path, f"variable {z!r} is not numeric (dtype {ds[z].dtype})")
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
        v[~_check_aperture(da.coords["aperture"].transpose(y, x), path)] = np.nan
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
            p = _check_pixel(pixel_mm)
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
        size = path.stat().st_size
        if size > MAX_TEXT_BYTES:
            raise _bad(
                path,
                f"{size} bytes is more than the text reader's limit of {MAX_TEXT_BYTES} bytes "
                "(vsibf.maps.io.MAX_TEXT_BYTES)",
            )
        # utf-8-sig: a spreadsheet export's byte-order mark is not part of the first line.
        lines = path.read_text(encoding="utf-8-sig", errors="replace").splitlines()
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
    _check_cells(path, (len(rows), max(len(r) for r in rows)), "the text table")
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
    if a.shape[1] == 3 and pixel_mm is None:
        if lateral_units is None:
            raise ValueError(
                f"{path.name}: x y z text needs lateral_units= (the unit of x and y: nm, um, "
                "mm, m); it is never taken from the height unit"
            )
        return _xyz(a, path, units, lateral_units)
    if pixel_mm is None:
        raise ValueError(f"{path.name}: a text grid needs pixel_mm= (the pitch in mm)")
    if lateral_units is not None:
        raise ValueError(
            f"{path.name}: lateral_units= applies to x y z text only; a text grid's pitch is "
            "pixel_mm= (mm)"
        )
    p = _check_pixel(pixel_mm)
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
        with np.errstate(over="ignore"):
            span = (float(u[-1]) - float(u[0])) / pitch + 1
        if not math.isfinite(span) or span > MAX_CELLS or span > a.shape[0] / MIN_XYZ_FILL:
            raise _bad(
                path,
                f"x y z text: {a.shape[0]} points whose smallest {label} step is {pitch:g} mm "
                f"span {span:.3g} grid columns along {label}: the points are not on one "
                f"uniform grid (they must fill at least {MIN_XYZ_FILL:g} of it)",
            )
        k = np.rint((c - u[0]) / pitch).astype(int)
        if np.max(np.abs(u[0] + k * pitch - c)) > 1e-3 * pitch:
            raise _bad(path, f"x y z text: {label} is not on a uniform grid (pitch {pitch:g} mm)")
        axes.append((u[0] + pitch * np.arange(k.max() + 1), k))
    (xs, kx), (ys, ky) = axes
    cells = xs.size * ys.size
    if cells > MAX_CELLS or a.shape[0] < MIN_XYZ_FILL * cells:
        raise _bad(
            path,
            f"x y z text: {a.shape[0]} points span a {xs.size} x {ys.size} grid at the "
            f"smallest steps ({xs[1] - xs[0]:g} x {ys[1] - ys[0]:g} mm), which they fill to "
            f"{a.shape[0] / cells:.2g} (at least {MIN_XYZ_FILL:g} needed, at most "
            f"{MAX_CELLS} cells): the points are not on one uniform grid",
        )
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
        Unit of the ``x``/``y`` coordinates: required for a ``.mat`` with ``x``/``y`` and
        for x y z text (never taken from the height unit); ``.nc``: the coordinates'
        ``units`` attributes unless given.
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
    if not isinstance(path, str | os.PathLike) or (isinstance(path, str) and not path.strip()):
        raise ValueError(f"path={path!r} is not a file path (give a str or pathlib.Path)")
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in _FORMATS:
        raise ValueError(
            f"{p.name}: unknown surface format {ext or '(no extension)'!r}; supported: "
            f"{', '.join(_FORMATS)}"
        )
    if p.is_symlink():
        raise ValueError(
            f"{p.name}: refused: the path is a symbolic link (to {os.readlink(p)!r}); give the "
            "file itself"
        )
    if not p.is_file():
        raise FileNotFoundError(f"no surface file {p}")
    if pixel_mm is not None:
        _check_pixel(pixel_mm)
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


#: The descriptive text of the MAT v5 header :func:`write_mat_surface` writes (116 bytes).
_MAT_HEADER_TEXT = b"MATLAB 5.0 MAT-file, Platform: posix, written by vsibf".ljust(116)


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
    ``scipy.io.savemat``; its header's "Created on" date is replaced by fixed text (the
    same map gives the same bytes).

    Returns
    -------
    dict
        The keyword arguments that read it back with :func:`read_surface`
        (``z``, ``x``, ``y``, ``units``, ``lateral_units``).
    """
    import scipy.io

    x1, x2 = map_coords(da)
    s = 1.0 / unit_scale_nm(units)  # nm -> units
    ls = 1e6 / unit_scale_nm(units)  # mm -> units
    Z = np.asarray(da.transpose("x1", "x2").values, float).T * s
    with atomic_path(path) as tmp:
        scipy.io.savemat(tmp, {z: Z, x: x1 * ls, y: x2 * ls}, do_compression=True)
        with open(tmp, "r+b") as fh:  # the 116-byte text of a v5 header: no timestamp
            fh.write(_MAT_HEADER_TEXT)
    return {"z": z, "x": x, "y": y, "units": units, "lateral_units": units}


__all__ = ["check_hdf5_safe", "coords_to_mm", "read_surface", "unit_scale_nm", "write_mat_surface"]
