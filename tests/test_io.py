"""Reading measured maps: round trips through files written here, in every supported format."""

import sys

import numpy as np
import pytest
import scipy.io
import xarray as xr
from metrology_files import write_datx, write_mat73, write_metropro_dat

from vsibf.maps import read_surface
from vsibf.maps.io import coords_to_mm, unit_scale_nm
from vsibf.programming import scan as pg

pytest.importorskip("h5py")
pytest.importorskip("prysm")

NY, NX = 24, 36  # image rows (y), columns (x): deliberately not square


@pytest.fixture(scope="module")
def image_nm():
    """A known height image (nm), rows top-down, NaN outside a round aperture."""
    r, c = np.mgrid[0:NY, 0:NX]
    h = 30.0 * np.sin(c / 5.0) + 0.8 * r - 10.0 * np.cos(r / 4.0)
    h[(r - NY / 2 + 0.5) ** 2 + (c - NX / 2 + 0.5) ** 2 > 11.0**2] = np.nan
    return h


def as_map(image):
    """What the reader must return for an image stored top row first: x2 upwards."""
    return image[::-1, :].T


def check_map(d, image, atol, pitch_x_mm, pitch_y_mm, origin=(0.0, 0.0)):
    assert d.dims == ("x1", "x2") and d.shape == (NX, NY)
    assert d.attrs["units"] == "nm" and d.x1.attrs["units"] == "mm"
    np.testing.assert_array_equal(np.isnan(d.values), np.isnan(as_map(image)))
    np.testing.assert_allclose(d.values, as_map(image), atol=atol, equal_nan=True)
    np.testing.assert_allclose(d.x1, origin[0] + (np.arange(NX) + 0.5) * pitch_x_mm, rtol=1e-6)
    np.testing.assert_allclose(d.x2, origin[1] + (np.arange(NY) + 0.5) * pitch_y_mm, rtol=1e-6)
    assert d.attrs["pixel_x1_mm"] == pytest.approx(pitch_x_mm, rel=1e-6)
    assert d.attrs["pixel_x2_mm"] == pytest.approx(pitch_y_mm, rel=1e-6)
    pg.map_coords(d)  # uniform, increasing, mm: usable by the programming


# --------------------------------------------------------------------------- Zygo


@pytest.mark.parametrize("phase_res, obliquity", [(1, 1.0), (0, 1.05), (2, 0.97)])
def test_metropro_dat_round_trip(tmp_path, image_nm, phase_res, obliquity):
    f = tmp_path / "mirror.dat"
    write_metropro_dat(f, image_nm, 0.25e-3, obliquity=obliquity, phase_res=phase_res)
    d = read_surface(f)
    step = 0.5 * obliquity * 632.8 / {0: 4096, 1: 32768, 2: 131072}[phase_res]
    check_map(d, image_nm, 0.51 * step + 1e-6, 0.25, 0.25)
    assert d.attrs["source_file"] == "mirror.dat"  # the name only: no host path
    assert d.attrs["wavelength_nm"] == pytest.approx(632.8, rel=1e-6)
    assert d.attrs["obliquity_factor"] == pytest.approx(obliquity, rel=1e-6)


def test_metropro_dat_applies_scale_factor_and_wavelength(tmp_path, image_nm):
    # The same counts mean twice the height at twice the wavelength x scale factor.
    a, b = tmp_path / "a.dat", tmp_path / "b.dat"
    write_metropro_dat(a, image_nm, 1e-4, wavelength_m=632.8e-9, scale_factor=0.5)
    counts = write_metropro_dat(b, image_nm, 1e-4, wavelength_m=632.8e-9, scale_factor=0.5)
    raw = bytearray(b.read_bytes())
    import struct

    struct.pack_into(">f", raw, 164, 1.0)  # scale factor 0.5 -> 1
    b.write_bytes(bytes(raw))
    da, db = read_surface(a), read_surface(b)
    np.testing.assert_allclose(db.values, 2 * da.values, rtol=1e-6, equal_nan=True)
    assert counts.dtype == np.dtype(">i4")


def test_metropro_dat_pixel_override(tmp_path, image_nm):
    f = tmp_path / "nocal.dat"
    write_metropro_dat(f, image_nm, 0.0)
    with pytest.raises(ValueError, match="nocal.dat.*pixel_mm"):
        read_surface(f)
    check_map(read_surface(f, pixel_mm=0.5), image_nm, 0.01, 0.5, 0.5)


@pytest.mark.parametrize(
    "unit, scale", [("Fringes", None), ("NanoMeters", 1.0), ("MicroMeters", 1e3)]
)
def test_datx_round_trip(tmp_path, image_nm, unit, scale):
    f = tmp_path / "part.datx"
    wl, sf, ob = 632.8e-9, 0.5, 1.03
    stored = image_nm / (wl * sf * ob * 1e9) if scale is None else image_nm / scale
    no_data = 1.7976931348623157e308
    write_datx(f, np.where(np.isnan(stored), no_data, stored), (0.2e-3, 0.3e-3), unit=unit,
               wavelength_m=wl, scale_factor=sf, obliquity=ob)  # fmt: skip
    d = read_surface(f)
    check_map(d, image_nm, 1e-9, 0.2, 0.3)
    assert d.attrs["original_units"] == unit
    assert d.attrs["source_file"] == "part.datx"


def test_datx_flat_surface_layout(tmp_path, image_nm):
    f = tmp_path / "flat.datx"
    write_datx(f, np.nan_to_num(image_nm, nan=1e308), (1e-4, 1e-4), unit="NanoMeters",
               no_data=1e308, flat=True)  # fmt: skip
    check_map(read_surface(f), image_nm, 1e-9, 0.1, 0.1)


# --------------------------------------------------------------------------- MATLAB


def test_mat_v5_meshgrid_in_metres_rows_top_down(tmp_path, image_nm):
    # A MATLAB map: Zca(y, x) in metres, Yca descending (image rows top-down).
    x = -4.5e-3 + 0.25e-3 * np.arange(NX)
    y = 3.0e-3 - 0.25e-3 * np.arange(NY)
    X, Y = np.meshgrid(x, y)
    f = tmp_path / "map.mat"
    scipy.io.savemat(f, {"Zca": image_nm * 1e-9, "Xca": X, "Yca": Y})
    d = read_surface(f, z="Zca", x="Xca", y="Yca", units="m", lateral_units="m")
    check_map(d, image_nm, 1e-9, 0.25, 0.25, origin=(-4.625, y[-1] * 1e3 - 0.125))
    assert d.attrs["original_units"] == "m"


def test_mat_v5_vectors_ndgrid_and_pixel(tmp_path, image_nm):
    x = 0.5 * np.arange(NX)
    y = 0.5 * np.arange(NY)[::-1]
    f = tmp_path / "v.mat"
    X, Y = np.meshgrid(x, y, indexing="xy")
    scipy.io.savemat(f, {"Z": image_nm, "x": x, "y": y, "Xn": X.T, "Yn": Y.T, "Zn": image_nm.T})
    a = read_surface(f, z="Z", x="x", y="y", units="nm", lateral_units="mm")
    b = read_surface(f, z="Zn", x="Xn", y="Yn", units="nm", lateral_units="mm")  # ndgrid
    c = read_surface(f, z="Z", units="nm", pixel_mm=0.5)
    for d in (a, b):
        check_map(d, image_nm, 1e-12, 0.5, 0.5, origin=(-0.25, -0.25))
    check_map(c, image_nm, 1e-12, 0.5, 0.5)


def test_written_mat_is_byte_stable_and_reads_back(tmp_path, monkeypatch):
    # scipy stamps the v5 header with time.asctime(); two writes at "different times"
    # must still give the same bytes, and scipy must still read the file.
    import time

    from vsibf.maps.io import write_mat_surface

    x = np.linspace(-20.0, 20.0, 9)
    da = xr.DataArray(
        np.outer(np.cos(x / 10), np.sin(x / 7)),
        dims=("x1", "x2"),
        coords={"x1": x, "x2": x},
    )
    paths = []
    for i, stamp in enumerate(("Mon Jan  1 00:00:00 2001", "Tue Feb  2 11:11:11 2022")):
        monkeypatch.setattr(time, "asctime", lambda *a, s=stamp: s)
        paths.append(tmp_path / f"m{i}.mat")
        kw = write_mat_surface(paths[-1], da)
    a, b = (p.read_bytes() for p in paths)
    assert a == b
    assert b"Created on" not in a[:116] and a.startswith(b"MATLAB 5.0 MAT-file")
    back = read_surface(paths[0], **kw)
    np.testing.assert_allclose(back.transpose("x1", "x2").values, da.values, rtol=1e-12)


def test_mat_v73_is_read_transposed_back(tmp_path, image_nm):
    x = 1e-3 * 0.4 * np.arange(NX)
    y = 1e-3 * 0.4 * np.arange(NY)[::-1]
    X, Y = np.meshgrid(x, y)
    f = tmp_path / "big.mat"
    write_mat73(f, {"Zca": image_nm * 1e-9, "Xca": X, "Yca": Y})
    d = read_surface(f, z="Zca", x="Xca", y="Yca", units="m", lateral_units="m")
    check_map(d, image_nm, 1e-9, 0.4, 0.4, origin=(-0.2, -0.2))
    assert d.attrs["source_format"] == "matlab-v7.3"


# --------------------------------------------------------------------------- netCDF, text


def test_netcdf_round_trip_of_a_compendium_map(tmp_path, image_nm):
    m = pg.make_map(as_map(image_nm), (np.arange(NX) + 0.5) * 2, (np.arange(NY) + 0.5) * 2, "h")
    f = tmp_path / "map.nc"
    m.to_netcdf(f, engine="scipy")
    d = read_surface(f)
    check_map(d, image_nm, 0, 2.0, 2.0)


def test_netcdf_other_dims_and_units(tmp_path, image_nm):
    da = xr.DataArray(
        image_nm[::-1] * 1e-3,
        dims=("y", "x"),
        coords={
            "y": ("y", (np.arange(NY) + 0.5) * 500.0, {"units": "um"}),
            "x": ("x", (np.arange(NX) + 0.5) * 500.0, {"units": "um"}),
        },
        name="height",
        attrs={"units": "um"},
    )
    f = tmp_path / "um.nc"
    da.to_dataset().to_netcdf(f, engine="scipy")
    check_map(read_surface(f), image_nm, 1e-9, 0.5, 0.5)


def test_text_grid_and_xyz_columns(tmp_path, image_nm):
    g = tmp_path / "grid.txt"
    np.savetxt(g, image_nm, fmt="%.6f", header="heights in nm")
    check_map(read_surface(g, units="nm", pixel_mm=0.5), image_nm, 1e-6, 0.5, 0.5)
    r, c = np.mgrid[0:NY, 0:NX]
    pts = np.column_stack([(c.ravel() + 0.5) * 0.5, (NY - 0.5 - r.ravel()) * 0.5, image_nm.ravel()])
    pts = pts[np.isfinite(pts[:, 2])]  # no-data points simply absent
    f = tmp_path / "points.csv"
    f.write_text("x,y,z\n" + "\n".join(",".join(f"{v:.9g}" for v in p) for p in pts) + "\n")
    d = read_surface(f, units="nm", lateral_units="mm")
    # The grid spans the points' extent: the round aperture's bounding box.
    full = read_surface(g, units="nm", pixel_mm=0.5)
    sub = full.sel(x1=d.x1, x2=d.x2, method="nearest")
    np.testing.assert_allclose(d.values, sub.values, atol=1e-6, equal_nan=True)
    assert int(np.isfinite(d.values).sum()) == int(np.isfinite(image_nm).sum())


# --------------------------------------------------------------------------- helpers


def test_missing_extra_names_it(tmp_path, image_nm, monkeypatch):
    f = tmp_path / "m.dat"
    write_metropro_dat(f, image_nm, 1e-4)
    monkeypatch.setitem(sys.modules, "prysm", None)
    with pytest.raises(ImportError, match=r"vsibf\[metrology\]"):
        read_surface(f)
    g = tmp_path / "m.datx"
    write_datx(g, np.nan_to_num(image_nm), (1e-4, 1e-4), unit="NanoMeters")
    monkeypatch.setitem(sys.modules, "h5py", None)
    with pytest.raises(ImportError, match="metrology"):
        read_surface(g)


def test_coords_to_mm_and_map_coords_refuses_other_units():
    m = pg.make_map(np.ones((4, 3)), [500.0, 1500, 2500, 3500], [0.0, 1000, 2000], "h")
    m.x1.attrs["units"] = m.x2.attrs["units"] = "um"
    with pytest.raises(ValueError, match="x1 has units 'um'.*coords_to_mm"):
        pg.map_coords(m)
    c = coords_to_mm(m)
    np.testing.assert_allclose(c.x1, [0.5, 1.5, 2.5, 3.5])
    np.testing.assert_allclose(c.x2, [0.0, 1.0, 2.0])
    m2 = m.copy()
    m2.attrs["units"] = "um"
    assert float(coords_to_mm(m2).max()) == pytest.approx(1000.0)
    assert unit_scale_nm("NanoMeters") == 1.0 and unit_scale_nm("m") == 1e9


def test_netcdf4_file_via_h5netcdf(tmp_path, image_nm):
    pytest.importorskip("h5netcdf")
    m = pg.make_map(as_map(image_nm), (np.arange(NX) + 0.5) * 0.5, (np.arange(NY) + 0.5) * 0.5, "h")
    f = tmp_path / "map4.nc"
    m.to_dataset(name="height").to_netcdf(f, engine="h5netcdf")
    check_map(read_surface(f, z="height"), image_nm, 0, 0.5, 0.5)
