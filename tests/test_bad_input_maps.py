"""Bad input to the readers, the aperture tools, the programming and the metrics.

Each case must raise a clear, typed error whose message names the fault (or the file),
before any long computation: never a raw numpy/h5py/struct traceback, never NaN.
"""

import struct

import numpy as np
import pytest
import scipy.io
import xarray as xr
from metrology_files import write_datx, write_mat73, write_metropro_dat

from vsibf.maps import aperture as apm
from vsibf.maps import metrics as M
from vsibf.maps import read_surface
from vsibf.programming import scan as pg

pytest.importorskip("h5py")
pytest.importorskip("prysm")

IMG = np.add.outer(np.arange(12.0), np.arange(16.0))  # a small image, rows top-down


def _dat(tmp, **kw):
    f = tmp / "part.dat"
    write_metropro_dat(f, IMG, 1e-4, **kw)
    return f


def _datx(tmp, **kw):
    f = tmp / "part.datx"
    write_datx(f, IMG, kw.pop("pitch", (1e-4, 1e-4)), **kw)
    return f


def _mat(tmp, **vars_):
    f = tmp / "map.mat"
    scipy.io.savemat(f, vars_)
    return f


def _text(tmp, text, name="map.txt"):
    f = tmp / name
    f.write_text(text)
    return f


def _map(n1=40, n2=30, value=None):
    x1, x2 = (np.arange(n1) + 0.5), (np.arange(n2) + 0.5)
    v = np.add.outer(np.sin(x1 / 5), np.cos(x2 / 4)) + 3 if value is None else value
    return pg.make_map(v, x1, x2, "depth")


def _disc(d=20.0):
    m = _map()
    ap = apm.circular_mask(m.x1.values, m.x2.values, d)
    return m.where(xr.DataArray(ap, dims=("x1", "x2"), coords={"x1": m.x1, "x2": m.x2}))


def _edit_datx(f, fn):
    import h5py

    with h5py.File(f, "r+") as h:
        fn(h)
    return f


def _surf(h):
    return h["Data/Surface"][next(iter(h["Data/Surface"]))]


FILE_CASES: list = []
MAP_CASES: list = []


def file_case(name, exc, match):
    """Register ``fn(tmp_path)`` as a bad-file case that must raise ``exc`` matching ``match``."""

    def deco(fn):
        FILE_CASES.append(pytest.param(fn, exc, match, id=name))
        return fn

    return deco


def map_case(name, exc, match):
    """Register ``fn()`` as a bad-map case."""

    def deco(fn):
        MAP_CASES.append(pytest.param(fn, exc, match, id=name))
        return fn

    return deco


def _all_invalid(t):
    f = t / "dead.dat"
    write_metropro_dat(f, np.full((6, 8), np.nan), 1e-4)
    return f


def _mat73(t):
    f = t / "v73.mat"
    write_mat73(f, {"Z": IMG})
    return f


def _nc(t, units):
    m = _map()
    m.attrs = {} if units is None else {"units": units}
    f = t / "m.nc"
    m.to_netcdf(f, engine="scipy")
    return f


def _units(m, u):
    m = m.copy()
    m.x1.attrs["units"] = u
    return m


def _row():
    m = _map()
    keep = np.zeros((40, 30), bool)
    keep[5, 3:20] = True
    return m.where(xr.DataArray(keep, dims=("x1", "x2"), coords={"x1": m.x1, "x2": m.x2}))


# --------------------------------------------------------------------------- files


@file_case("unknown-extension", ValueError, r"x\.tif.*unknown surface format '\.tif'")
def _(t):
    read_surface(_text(t, "1 2", "x.tif"))


@file_case("missing-file", FileNotFoundError, "nope.dat")
def _(t):
    read_surface(t / "nope.dat")


@file_case("dat-too-short", ValueError, r"s\.dat.*shorter than a MetroPro header")
def _(t):
    read_surface(_text(t, "abc", "s.dat"))


@file_case("dat-wrong-magic", ValueError, r"w\.dat: not a Zygo MetroPro")
def _(t):
    read_surface(_text(t, "x" * 2000, "w.dat"))


@file_case("dat-truncated", ValueError, r"part\.dat: truncated")
def _(t):
    f = _dat(t)
    f.write_bytes(f.read_bytes()[:-100])
    read_surface(f)


@file_case("dat-all-invalid", ValueError, r"dead\.dat: every height is no-data")
def _(t):
    read_surface(_all_invalid(t))


@file_case("dat-units-given", ValueError, r"units= does not apply to \.dat")
def _(t):
    read_surface(_dat(t), units="nm")


@file_case("dat-bad-pixel", ValueError, "pixel_mm must be > 0")
def _(t):
    read_surface(_dat(t), pixel_mm=-1.0)


@file_case("datx-not-hdf5", ValueError, r"h\.datx: not an HDF5")
def _(t):
    read_surface(_text(t, "hello", "h.datx"))


@file_case("datx-no-surface", ValueError, "no Data/Surface group")
def _(t):
    read_surface(_edit_datx(_datx(t), lambda h: h.__delitem__("Data")))


@file_case("datx-no-unit", ValueError, "no 'Unit' attribute")
def _(t):
    read_surface(_edit_datx(_datx(t), lambda h: _surf(h).attrs.__delitem__("Unit")))


@file_case("datx-unknown-unit", ValueError, "Unit 'Furlongs' is neither Fringes nor a length")
def _(t):
    read_surface(_datx(t, unit="Furlongs"))


@file_case("datx-no-pitch", ValueError, r"X Converter parameter 1 is 0\.0.*pixel_mm")
def _(t):
    read_surface(_datx(t, pitch=(0.0, 1e-4)))


@file_case("datx-bad-wavelength", ValueError, "bad interferometer attributes")
def _(t):
    read_surface(_datx(t, wavelength_m=0.0))


@file_case("mat-garbage", ValueError, r"g\.mat: not a readable MATLAB")
def _(t):
    read_surface(_text(t, "not a mat file at all", "g.mat"), z="Z", units="m", pixel_mm=1.0)


@file_case("mat-no-units", ValueError, "units is required for .mat")
def _(t):
    read_surface(_mat(t, Z=IMG), z="Z", pixel_mm=1.0)


@file_case("mat-unknown-variable", ValueError, r"z='Zca' is not a numeric variable")
def _(t):
    read_surface(_mat(t, Z=IMG), z="Zca", units="m")


@file_case("mat-vector-lengths", ValueError, "must match the columns")
def _(t):
    f = _mat(t, Z=IMG, x=np.arange(12.0), y=np.arange(16.0))
    read_surface(f, z="Z", x="x", y="y", units="nm", lateral_units="mm")


@file_case("mat-non-uniform", ValueError, "not uniformly spaced")
def _(t):
    f = _mat(t, Z=IMG, x=np.arange(16.0) ** 1.5, y=np.arange(12.0))
    read_surface(f, z="Z", x="x", y="y", units="nm", lateral_units="mm")


@file_case("mat-no-lateral-units", ValueError, r"give lateral_units=.*never taken from the height")
def _(t):
    f = _mat(t, Z=IMG, x=np.arange(16.0), y=np.arange(12.0))
    read_surface(f, z="Z", x="x", y="y", units="nm")


@file_case("mat-only-x", ValueError, "give both x= and y=")
def _(t):
    read_surface(_mat(t, Z=IMG, x=np.arange(16.0)), z="Z", x="x", units="nm")


@file_case("mat-unknown-unit", ValueError, "units='furlong' is not a length unit")
def _(t):
    read_surface(_mat(t, Z=IMG), z="Z", units="furlong", pixel_mm=1.0)


@file_case("mat-z-1d", ValueError, "must be a 2-D map")
def _(t):
    read_surface(_mat(t, Z=np.arange(5.0)), z="Z", units="nm", pixel_mm=1.0)


@file_case("mat-ambiguous-z", ValueError, "name the height variable")
def _(t):
    read_surface(_mat(t, A=IMG, B=IMG), units="nm", pixel_mm=1.0)


@file_case("mat73-garbage", ValueError, "not a readable HDF5")
def _(t):
    f = _text(t, "MATLAB 7.3 MAT-file" + " " * 200, "v.mat")
    read_surface(f, z="Z", units="m", pixel_mm=1.0)


@file_case("mat73-no-coordinates", ValueError, "pixel_mm")
def _(t):
    read_surface(_mat73(t), z="Z", units="m")


@file_case("nc-no-units", ValueError, "no units attribute; give units=")
def _(t):
    read_surface(_nc(t, units=None))


@file_case("nc-conflicting-units", ValueError, "says units='um'")
def _(t):
    read_surface(_nc(t, units="um"), units="nm")


@file_case("nc-garbage", ValueError, r"g\.nc: cannot open as netCDF")
def _(t):
    read_surface(_text(t, "garbage", "g.nc"))


@file_case("text-ragged", ValueError, "different numbers of columns")
def _(t):
    read_surface(_text(t, "1 2 3 4\n5 6 7\n"), units="nm", pixel_mm=1.0)


@file_case("text-not-numeric", ValueError, "line 3 is not numeric")
def _(t):
    read_surface(_text(t, "1 2 3 4\n5 6 7 8\n9 x 1 2\n"), units="nm", pixel_mm=1.0)


@file_case("text-grid-no-pitch", ValueError, "pixel_mm")
def _(t):
    read_surface(_text(t, "1 2 3 4\n5 6 7 8\n"), units="nm")


@file_case("text-no-units", ValueError, "units is required for text")
def _(t):
    read_surface(_text(t, "1 2 3 4\n5 6 7 8\n"), pixel_mm=1.0)


@file_case("text-empty", ValueError, "no data lines")
def _(t):
    read_surface(_text(t, "# nothing\n\n"), units="nm")


@file_case("xyz-duplicate", ValueError, "appears twice")
def _(t):
    read_surface(_text(t, "0 0 1\n1 0 2\n0 1 3\n0 0 4\n"), units="nm", lateral_units="mm")


@file_case("xyz-non-uniform", ValueError, "not on a uniform grid")
def _(t):
    read_surface(_text(t, "0 0 1\n1 0 2\n2.5 0 3\n0 1 4\n"), units="nm", lateral_units="mm")


@file_case("xyz-no-lateral-units", ValueError, r"needs lateral_units=.*never taken from the height")
def _(t):
    read_surface(_text(t, "0 0 1\n1 0 2\n0 1 3\n1 1 4\n"), units="nm")


@file_case("zygo-ascii", ValueError, "Zygo ASCII")
def _(t):
    read_surface(_text(t, "Zygo ASCII Data File - Format 2\n", "z.asc"), units="nm")


# --------------------------------------------------------------------------- maps


@map_case("nan-only-map", ValueError, "no cell on its clear aperture")
def _():
    pg.program(_map() * np.nan, 8.0, 2)


@map_case("inf-in-map", ValueError, "infinite value")
def _():
    pg.program(_map(value=np.where(np.eye(40, 30) > 0, np.inf, 1.0)), 8.0, 2)


@map_case("coords-in-um", ValueError, "has units 'um'.*coords_to_mm")
def _():
    pg.program(_units(_map(), "um"), 8.0, 2)


@map_case("coords-in-m", ValueError, "has units 'm'")
def _():
    M.surface_metrics(_units(_map(), "m"), 10.0)


@map_case("descending-coords", ValueError, "uniform and increasing")
def _():
    pg.raster(_map().isel(x1=slice(None, None, -1)), 8.0, 2)


@map_case("aperture-smaller-than-beam", ValueError, r"width_mm=24\.0 is larger than the clear")
def _():
    pg.program(_disc(20.0), 24.0, 2, margin_mm=12.0)


@map_case("crossed-aperture-narrow-in-x1", ValueError, "along x1.*crossed")
def _():
    pg.check_case_geometry(_map(n1=20, n2=40).isel(x1=slice(0, 12)), 14.0, 2, crossed=True)


@map_case("margin-below-half-width", ValueError, "margin_mm must be >= width_mm/2")
def _():
    pg.check_case_geometry(_disc(), 8.0, 2, margin_mm=3.0)


@map_case("width-below-two-pixels", ValueError, "less than two pixels")
def _():
    pg.check_case_geometry(_disc(), 1.0, 2)


@map_case("bad-extension-method", ValueError, "method must be one of")
def _():
    apm.extend_map(_disc(), "spline")


@map_case("program-bad-extension", ValueError, "method must be one of")
def _():
    pg.program(_disc(), 8.0, 2, extension="spline")


@map_case("outside-weight-negative", ValueError, "outside_weight")
def _():
    pg.program(_disc(), 8.0, 2, method="deconvolution", outside_weight=-1.0)


@map_case("crossed-not-bool", ValueError, "crossed must be True or False")
def _():
    pg.program(_map(), 8.0, 2, crossed="no")


@map_case("centre-margin-too-large", ValueError, "centre region is empty")
def _():
    M.surface_metrics(_disc(), centre_margin_mm=15.0)


@map_case("centre-size-and-margin", ValueError, "not both")
def _():
    M.surface_metrics(_disc(), 10.0, centre_margin_mm=2.0)


@map_case("centre-size-exceeds-aperture", ValueError, "exceeds the clear aperture")
def _():
    M.surface_metrics(_disc(), 25.0)


@map_case("centre-margin-negative", ValueError, "centre_margin_mm must be >= 0")
def _():
    M.surface_metrics(_disc(), centre_margin_mm=-1.0)


@map_case("gerchberg-cutoff-below-two-pixels", ValueError, "cutoff_mm=1.0 is below two pixels")
def _():
    apm.extend_map(_disc(), cutoff_mm=1.0)


@map_case("pad-negative", ValueError, "pad_mm must be >= 0")
def _():
    apm.extend_map(_disc(), "zero", pad_mm=-2.0)


@map_case("nan-inside-declared-aperture", ValueError, "NaN on .* inside its 'aperture'")
def _():
    pg.program(apm.with_aperture(_disc(), np.ones((40, 30), bool)), 8.0, 2)


@map_case("plane-on-a-single-row", ValueError, "spans both x1 and x2")
def _():
    apm.remove_piston_tilt(_row())


@map_case("deconvolve-nan", ValueError, "finite depth map")
def _():
    path = pg.raster(_map(), 8.0, 2)
    pg.deconvolve_lines(np.full((3, 30), np.nan), np.arange(30.0) + 0.5, path, r_etch_nm_s=1.0)


@map_case("deconvolve-weights-shape", ValueError, "weights must be")
def _():
    path = pg.raster(_map(), 8.0, 2)
    x2 = np.arange(30.0) + 0.5
    pg.deconvolve_lines(np.ones((40, 30)), x2, path, r_etch_nm_s=1.0, weights=np.ones((3, 3)))


@map_case("belt-profiles-nan", ValueError, "needs a finite map")
def _():
    pg.belt_profiles(_disc(), pg.raster(_disc(), 8.0, 2))


@map_case("circular-mask-bad-diameter", ValueError, "diameter_mm")
def _():
    apm.circular_mask(np.arange(4.0), np.arange(4.0), -3.0)


@map_case("with-aperture-wrong-shape", ValueError, "shape")
def _():
    apm.with_aperture(_map(), np.ones((3, 3), bool))


@map_case("not-a-dataarray", ValueError, "surface must be an xarray.DataArray")
def _():
    pg.check_case_geometry(np.ones((10, 10)), 4.0, 2)


@map_case("metrics-nan-only", ValueError, "no cell on its clear aperture")
def _():
    M.surface_metrics(_map() * np.nan, centre_margin_mm=2.0)


@pytest.mark.parametrize("make, exc, match", FILE_CASES)
def test_bad_files(tmp_path, make, exc, match):
    with pytest.raises(exc, match=match):
        make(tmp_path)


@pytest.mark.parametrize("make, exc, match", MAP_CASES)
def test_bad_maps(make, exc, match):
    with pytest.raises(exc, match=match):
        make()


def test_enough_cases():
    assert len(FILE_CASES) + len(MAP_CASES) >= 25
    ids = [c.id for c in FILE_CASES + MAP_CASES]
    assert len(set(ids)) == len(ids)


def test_dat_header_fault_is_named(tmp_path):
    # A header announcing more pixels than the file holds, found before prysm reads it.
    f = _dat(tmp_path)
    raw = bytearray(f.read_bytes())
    struct.pack_into(">HH", raw, 68, 500, 500)
    f.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match=r"part\.dat: truncated.*500 x 500"):
        read_surface(f)
