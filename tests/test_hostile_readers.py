"""Hostile files for the map readers (issue 21): no byte from outside the file, no silent garbage.

Every HDF5-based format (``.datx``, MATLAB v7.3, netCDF-4) is given files made here with h5py
whose data reaches outside the file (external links, soft links through them or dangling,
external raw storage pointing at a secret file, virtual datasets): each is refused with a
``ValueError`` naming the file and the object, and the secret's bytes never come back.
Then headers that lie (MetroPro sizes and factors, ``.datx`` factors and metadata), text that
would silently become the wrong map, and allocations that would be too large.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from metrology_files import GUID, write_datx, write_mat73, write_metropro_dat

from vsibf.maps import io as mio
from vsibf.maps import read_surface
from vsibf.maps.grid import make_map

h5py = pytest.importorskip("h5py")
pytest.importorskip("prysm")
pytest.importorskip("h5netcdf")

IMG = np.add.outer(np.arange(6.0), np.arange(8.0))  # 6 rows x 8 columns, rows top-down
SECRET = np.arange(48, dtype="<f8") * 1e3 + 123.0  # what an attacker would exfiltrate
REPO = Path(__file__).resolve().parents[1]
REAL_DATX = REPO.parent / "shared" / "data" / "zygo_strip.datx"


@pytest.fixture
def secret(tmp_path) -> Path:
    """A file outside the map, holding 48 float64 values (the 'private' data)."""
    p = tmp_path / "outside" / "private.bin"
    p.parent.mkdir()
    p.write_bytes(SECRET.tobytes())
    return p


def _other_h5(tmp_path) -> Path:
    """Another HDF5 file with a 6 x 8 dataset 'z' (the target of links and virtual sources)."""
    p = tmp_path / "outside" / "other.h5"
    p.parent.mkdir(exist_ok=True)
    with h5py.File(p, "w") as f:
        f.create_dataset("z", data=SECRET.reshape(6, 8))
    return p


# --------------------------------------------------------------------------- the attacks


def _ext_link(f, name, tmp):
    f[name] = h5py.ExternalLink(str(_other_h5(tmp)), "/z")


def _soft_through_ext(f, name, tmp):
    f["evil_ext"] = h5py.ExternalLink(str(_other_h5(tmp)), "/z")
    f[name] = h5py.SoftLink("/evil_ext")


def _soft_dangling(f, name, tmp):
    f[name] = h5py.SoftLink("/no/such/object")


def _external_storage(f, name, tmp, secret):
    f.create_dataset(name, shape=(6, 8), dtype="<f8", external=[(str(secret), 0, SECRET.nbytes)])


def _virtual(f, name, tmp):
    src = _other_h5(tmp)
    layout = h5py.VirtualLayout(shape=(6, 8), dtype="f8")
    layout[:] = h5py.VirtualSource(str(src), "z", shape=(6, 8))
    f.create_virtual_dataset(name, layout, fillvalue=0)


ATTACKS = {
    "external-link": (_ext_link, "external link"),
    "soft-link-through-external": (_soft_through_ext, "(external link|soft link to '/evil_ext')"),
    "dangling-soft-link": (_soft_dangling, "soft link"),
    "external-raw-storage": (_external_storage, "external raw storage"),
    "virtual-dataset": (_virtual, "virtual dataset"),
}


def _apply(attack, f, name, tmp, secret):
    fn, _ = ATTACKS[attack]
    if fn is _external_storage:
        fn(f, name, tmp, secret)
    else:
        fn(f, name, tmp)


def _datx_with(tmp, secret, attack, where):
    """A valid .datx, then the attack as the surface itself or as a side object."""
    p = tmp / "part.datx"
    write_datx(p, IMG, (1e-4, 1e-4))
    with h5py.File(p, "a") as f:
        if where == "surface":
            old = f[f"Data/Surface/{GUID}"]
            attrs = dict(old.attrs)
            del f[f"Data/Surface/{GUID}"]
            _apply(attack, f, f"Data/Surface/{GUID}", tmp, secret)
            obj = f.get(f"Data/Surface/{GUID}")
            if obj is not None:
                for k, v in attrs.items():
                    obj.attrs[k] = v
        else:
            _apply(attack, f, "Data/side", tmp, secret)
    return p


def _mat73_with(tmp, secret, attack, where):
    p = tmp / "map.mat"
    write_mat73(p, {"Z": IMG})
    with h5py.File(p, "a") as f:
        if where == "surface":
            del f["Z"]
            _apply(attack, f, "Z", tmp, secret)
        else:
            _apply(attack, f, "side", tmp, secret)
    return p


def _nc4_with(tmp, secret, attack, where):
    p = tmp / "map4.nc"
    m = make_map(IMG.T, np.arange(8) + 0.5, np.arange(6) + 0.5, "h")
    m.to_dataset(name="height").to_netcdf(p, engine="h5netcdf")
    with h5py.File(p, "a") as f:
        _apply(attack, f, "side" if where == "side" else "evil", tmp, secret)
    return p


MAKERS = {"datx": _datx_with, "mat73": _mat73_with, "nc4": _nc4_with}
READ_KW = {"datx": {}, "mat73": {"z": "Z", "units": "nm", "pixel_mm": 1.0}, "nc4": {"z": "height"}}


@pytest.mark.parametrize("where", ["surface", "side"])
@pytest.mark.parametrize("attack", sorted(ATTACKS))
@pytest.mark.parametrize("fmt", sorted(MAKERS))
def test_hdf5_reaching_outside_the_file_is_refused(tmp_path, secret, fmt, attack, where):
    p = MAKERS[fmt](tmp_path, secret, attack, where)
    with pytest.raises(ValueError, match=rf"{p.name}: refused: .*{ATTACKS[attack][1]}"):
        read_surface(p, **READ_KW[fmt])


@pytest.mark.parametrize("fmt", sorted(MAKERS))
def test_hdf5_external_storage_never_returns_the_secret(tmp_path, secret, fmt):
    """Whatever is raised, no map holding the secret's values comes back."""
    p = MAKERS[fmt](tmp_path, secret, "external-raw-storage", "surface")
    try:
        d = read_surface(p, **READ_KW[fmt])
    except ValueError as exc:
        assert "external raw storage" in str(exc)
        return
    assert not np.isin(np.asarray(d.values).ravel(), SECRET).any()  # pragma: no cover


def test_netcdf4_with_internal_soft_link_passes_the_check(tmp_path, secret):
    p = _nc4_with(tmp_path, secret, "dangling-soft-link", "side")
    with h5py.File(p, "a") as f:
        del f["side"]
        f["alias"] = h5py.SoftLink("/height")
    with h5py.File(p, "r") as f:
        mio.check_hdf5_safe(f, p)  # no error: the link stays inside the file


@pytest.mark.parametrize("fmt", ["datx", "mat73"])
def test_hdf5_with_internal_soft_link_is_read(tmp_path, secret, fmt):
    """A soft link to an object of the same file is harmless and accepted."""
    p = MAKERS[fmt](tmp_path, secret, "external-link", "side")
    with h5py.File(p, "a") as f:  # replace the bad side object with an internal soft link
        del f["Data/side" if fmt == "datx" else "side"]
        f["alias"] = h5py.SoftLink("/Data" if fmt == "datx" else "/" + next(iter(f.keys())))
    d = read_surface(p, **READ_KW[fmt])
    assert d.shape in ((8, 6), (6, 8))
    assert np.isfinite(d.values).all()


@pytest.mark.parametrize("ext", [".datx", ".mat", ".nc", ".txt", ".csv", ".asc", ".dat"])
def test_symlinked_file_is_refused(tmp_path, ext):
    target = tmp_path / f"real{ext}"
    target.write_text("1 2\n3 4\n")
    link = tmp_path / f"link{ext}"
    os.symlink(target, link)
    with pytest.raises(ValueError, match=rf"link\{ext}: refused: the path is a symbolic link"):
        read_surface(link, units="nm", pixel_mm=1.0) if ext not in (
            ".dat",
            ".datx",
        ) else read_surface(link)


def test_symlink_to_a_system_file_is_refused_before_reading(tmp_path):
    link = tmp_path / "passwd.txt"
    os.symlink("/etc/passwd", link)
    with pytest.raises(ValueError, match="symbolic link") as info:
        read_surface(link, units="nm", pixel_mm=1.0)
    assert "root:" not in str(info.value)


# --------------------------------------------------------------------------- MetroPro .dat


def _dat(tmp, **kw) -> Path:
    p = tmp / "part.dat"
    write_metropro_dat(p, kw.pop("img", IMG), 1e-4, **kw)
    return p


def _poke(p: Path, fmt: str, offset: int, value) -> Path:
    raw = bytearray(p.read_bytes())
    struct.pack_into(fmt, raw, offset, value)
    p.write_bytes(bytes(raw))
    return p


@pytest.mark.parametrize("size", [0, 1, 100, 833, 835, 4096, 2**31])
def test_dat_header_size_must_match_the_format(tmp_path, size):
    p = _poke(_dat(tmp_path), ">I", 6, size)
    with pytest.raises(ValueError, match=rf"header size field is {size} bytes.*834 bytes"):
        read_surface(p)


@pytest.mark.parametrize("field, offset", [("wavelength", 168), ("obliquity factor", 176)])
@pytest.mark.parametrize("value", [0.0, -632.8e-9, -1.0, float("nan"), float("inf")])
def test_dat_wavelength_and_obliquity_must_be_positive(tmp_path, field, offset, value):
    p = _poke(_dat(tmp_path), ">f", offset, value)
    with pytest.raises(ValueError, match=rf"part\.dat: the header's {field}.*positive number"):
        read_surface(p)


@pytest.mark.parametrize("value", [0.0, -0.5])
def test_dat_scale_factor_must_be_positive(tmp_path, value):
    p = _poke(_dat(tmp_path), ">f", 164, value)
    with pytest.raises(ValueError, match="interferometric scale factor"):
        read_surface(p)


@pytest.mark.parametrize("shape", [(6, 1), (1, 8), (1, 1)])
def test_dat_one_pixel_wide_is_a_clear_error(tmp_path, shape):
    p = _dat(tmp_path, img=np.ones(shape))
    with pytest.raises(ValueError, match=r"part\.dat: the phase map is \d+ x \d+ pixels"):
        read_surface(p)


def test_dat_huge_phase_map_is_refused_before_reading(tmp_path):
    p = _dat(tmp_path)
    _poke(p, ">H", 68, 65535)
    _poke(p, ">H", 70, 65535)
    with pytest.raises(ValueError, match="65535 x 65535 = 4294836225 cells, more than"):
        read_surface(p)


def test_dat_phase_map_over_the_cell_limit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(mio, "MAX_CELLS", 47)
    with pytest.raises(ValueError, match="phase map has 6 x 8 = 48 cells, more than"):
        read_surface(_dat(tmp_path))


def test_dat_valid_file_still_reads(tmp_path):
    d = read_surface(_dat(tmp_path))
    assert d.shape == (8, 6)
    assert d.attrs["pixel_x1_mm"] == pytest.approx(0.1, rel=1e-6)


# --------------------------------------------------------------------------- Zygo .datx


def _datx(tmp, **kw) -> Path:
    p = tmp / "part.datx"
    write_datx(p, kw.pop("img", IMG), kw.pop("pitch", (1e-4, 1e-4)), **kw)
    return p


@pytest.mark.parametrize("key", ["scale_factor", "obliquity", "wavelength_m"])
@pytest.mark.parametrize("value", [0.0, -0.5, -1.0, float("inf")])
def test_datx_factors_must_be_positive(tmp_path, key, value):
    p = _datx(tmp_path, **{key: value})
    with pytest.raises(ValueError, match=r"part\.datx: bad interferometer attributes.*positive"):
        read_surface(p)


def _set_attr(p: Path, key: str, value) -> Path:
    with h5py.File(p, "a") as f:
        f[f"Data/Surface/{GUID}"].attrs[key] = value
    return p


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("Wavelength", np.array([], dtype=float), "'Wavelength' is empty"),
        ("Wavelength", np.array([b"red"]), "'Wavelength' is not a number"),
        ("No Data", np.array([b"none"]), "'No Data' is not a number"),
        ("X Converter", np.array([1.0]), "X Converter has no lateral pitch"),
        ("Y Converter", np.array([], dtype=float), "Y Converter has no lateral pitch"),
        ("Unit", np.array([b"Parsecs"]), "neither Fringes nor a length"),
    ],
)
def test_datx_malformed_attributes(tmp_path, key, value, match):
    p = _set_attr(_datx(tmp_path), key, value)
    with pytest.raises(ValueError, match=match):
        read_surface(p)


@pytest.mark.parametrize(
    "pitch, match",
    [
        ((-1e-4, 1e-4), "X Converter parameter 1 is -0.0001"),
        ((1e-4, 0.0), "Y Converter parameter 1 is 0.0"),
        ((1e-300, 1e-4), "outside the allowed pixel pitch"),
        ((1e-4, 1e3), "outside the allowed pixel pitch"),
        ((float("nan"), 1e-4), "X Converter parameter 1 is nan"),
    ],
)
def test_datx_lateral_pitch_must_be_plausible(tmp_path, pitch, match):
    with pytest.raises(ValueError, match=match):
        read_surface(_datx(tmp_path, pitch=pitch))


def _two_surfaces(tmp: Path, meta) -> Path:
    p = _datx(tmp)
    with h5py.File(p, "a") as f:
        f.create_dataset("Data/Surface/{OTHER}", data=IMG)
        del f["MetaData"]
        if meta is not None:
            f.create_dataset("MetaData", data=meta)
    return p


@pytest.mark.parametrize(
    "meta",
    [
        np.arange(4.0),  # not a table
        np.array([(b"Root", b"Measurement")], dtype=[("Source", "S8"), ("Link", "S12")]),
        np.zeros(0, dtype=[("Source", "S8"), ("Link", "S8"), ("Destination", "S8")]),
        None,
    ],
    ids=["numbers", "missing-field", "empty", "absent"],
)
def test_datx_malformed_metadata_is_a_clear_error(tmp_path, meta):
    p = _two_surfaces(tmp_path, meta)
    with pytest.raises(ValueError, match=r"part\.datx: (malformed MetaData|Data/Surface holds 2)"):
        read_surface(p)


def test_datx_text_surface_is_refused(tmp_path):
    p = tmp_path / "part.datx"
    with h5py.File(p, "w") as f:
        f.create_dataset(f"Data/Surface/{GUID}", data=np.array([[b"a", b"b"], [b"c", b"d"]]))
    with pytest.raises(ValueError, match="not numeric"):
        read_surface(p)


def test_datx_huge_surface_is_refused_before_allocating(tmp_path):
    """200k x 200k cells (320 GB as float64): refused from the shape, nothing is read."""
    p = tmp_path / "part.datx"
    with h5py.File(p, "w") as f:
        f.create_dataset(f"Data/Surface/{GUID}", shape=(200_000, 200_000), dtype="f8")
    with pytest.raises(ValueError, match="200000 x 200000 = 40000000000 cells, more than"):
        read_surface(p)


def test_real_zygo_datx_still_reads():
    if not REAL_DATX.is_file():
        pytest.skip(f"{REAL_DATX} is absent")
    d = read_surface(REAL_DATX)
    assert d.shape == (33, 259)
    assert d.attrs["pixel_x1_mm"] == pytest.approx(1.0, rel=1e-6)
    v = d.values[np.isfinite(d.values)]
    assert 10.0 < float(np.sqrt(np.mean((v - v.mean()) ** 2))) < 1000.0  # tens of nm RMS


# --------------------------------------------------------------------------- text


def _text(tmp, body: str, name="map.txt", encoding="utf-8") -> Path:
    p = tmp / name
    p.write_bytes(body.encode(encoding))
    return p


def test_bom_text_keeps_its_first_data_line(tmp_path):
    body = "0,0,1.5\n1,0,2.5\n0,1,3.5\n1,1,4.5\n"
    d = read_surface(_text(tmp_path, "\ufeff" + body, "m.csv"), units="nm", lateral_units="nm")
    assert np.nansum(d.values) == pytest.approx(12.0, abs=1e-9)
    assert np.isfinite(d.values).all()


def test_bom_text_with_header_drops_only_the_header(tmp_path):
    body = "\ufeffx,y,z\n0,0,1\n1,0,2\n0,1,3\n1,1,4\n"
    d = read_surface(_text(tmp_path, body, "m.csv"), units="nm", lateral_units="nm")
    assert np.nansum(d.values) == pytest.approx(10.0, abs=1e-9)


def test_bom_text_grid_keeps_its_first_row(tmp_path):
    d = read_surface(_text(tmp_path, "\ufeff1 2 3 4\n5 6 7 8\n"), units="nm", pixel_mm=1.0)
    assert d.shape == (4, 2)
    assert np.nansum(d.values) == pytest.approx(36.0, abs=1e-9)


def test_xyz_with_a_tiny_step_is_refused_not_a_huge_grid(tmp_path):
    """4 points whose smallest x step is 1e-6 mm would be a 3,000,001 x 2 grid."""
    p = _text(tmp_path, "0 0 1\n0.000001 0 2\n1 1 3\n3 1 4\n")
    with pytest.raises(ValueError, match=r"4 points whose smallest x step is 1e-06 mm span 3e\+06"):
        read_surface(p, units="nm", lateral_units="mm")


@pytest.mark.parametrize(
    "body",
    [
        "0 0 1\n10 0 2\n0.001 1 3\n",  # x step 0.001 over a 10 mm x range
        "0 0 1\n1 0 1\n2 0 1\n100 1 1\n",  # one far point
    ],
)
def test_xyz_sparse_points_are_refused(tmp_path, body):
    with pytest.raises(ValueError, match="not on one uniform grid"):
        read_surface(_text(tmp_path, body), units="nm", lateral_units="nm")


def test_xyz_with_a_few_missing_points_still_reads(tmp_path):
    pts = [(i, j, i + 10 * j) for i in range(4) for j in range(4) if (i, j) != (3, 3)]
    d = read_surface(
        _text(tmp_path, "".join(f"{a} {b} {c}\n" for a, b, c in pts)),
        units="nm",
        lateral_units="nm",
    )
    assert d.shape == (4, 4)
    assert int(np.isnan(d.values).sum()) == 1


def test_three_column_grid_with_pixel_mm_is_a_grid(tmp_path):
    """With pixel_mm= a 3-column text is a grid of heights, not x y z points."""
    p = _text(tmp_path, "1 2 3\n4 5 6\n7 8 9\n10 11 12\n")
    d = read_surface(p, units="nm", pixel_mm=0.5)
    assert d.shape == (3, 4)  # 3 columns along x1, 4 rows along x2
    assert d.attrs["source_format"] == "text-grid"
    assert np.nansum(d.values) == pytest.approx(78.0, abs=1e-9)
    assert d.attrs["pixel_x1_mm"] == pytest.approx(0.5, abs=1e-12)


def test_three_column_grid_with_lateral_units_is_refused(tmp_path):
    p = _text(tmp_path, "1 2 3\n4 5 6\n")
    with pytest.raises(ValueError, match="lateral_units= applies to x y z text only"):
        read_surface(p, units="nm", pixel_mm=1.0, lateral_units="um")


@pytest.mark.parametrize("pixel", [1e-320, 5e-324, 1e-7, 1e5, 1e300])
def test_pixel_mm_outside_the_range_is_refused(tmp_path, pixel):
    p = _text(tmp_path, "1 2\n3 4\n")
    with pytest.raises(ValueError, match=r"pixel_mm=.* outside the allowed pixel pitch"):
        read_surface(p, units="nm", pixel_mm=pixel)


@pytest.mark.parametrize("pixel", [0.0, -1.0, float("nan"), float("inf"), "1", True])
def test_pixel_mm_not_positive_is_refused(tmp_path, pixel):
    p = _text(tmp_path, "1 2\n3 4\n")
    with pytest.raises(ValueError, match="pixel_mm"):
        read_surface(p, units="nm", pixel_mm=pixel)


@pytest.mark.parametrize("pixel", [1e-6, 1e4])
def test_pixel_mm_at_the_limits_is_accepted(tmp_path, pixel):
    d = read_surface(_text(tmp_path, "1 2\n3 4\n"), units="nm", pixel_mm=pixel)
    assert d.attrs["pixel_x1_mm"] == pytest.approx(pixel, rel=1e-12)


def test_text_larger_than_the_cell_limit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(mio, "MAX_CELLS", 10)
    with pytest.raises(ValueError, match="more than the reader's limit of 10 cells"):
        read_surface(_text(tmp_path, "1 2 3 4\n" * 3), units="nm", pixel_mm=1.0)


def test_text_larger_than_the_byte_limit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(mio, "MAX_TEXT_BYTES", 16)
    with pytest.raises(ValueError, match="more than the text reader's limit of 16 bytes"):
        read_surface(_text(tmp_path, "1 2 3 4\n" * 3), units="nm", pixel_mm=1.0)


# --------------------------------------------------------------------------- netCDF, MATLAB


def _nc(tmp, aperture) -> Path:
    m = make_map(IMG.T, np.arange(8) + 0.5, np.arange(6) + 0.5, "h")
    m = m.assign_coords(aperture=(("x1", "x2"), aperture))
    p = tmp / "m.nc"
    m.to_dataset(name="height").to_netcdf(p, engine="scipy")
    return p


@pytest.mark.parametrize(
    "aperture",
    [
        np.full((8, 6), "yes"),
        np.full((8, 6), "0"),
        np.full((8, 6), 2.0),
        np.full((8, 6), -1, dtype=np.int32),
        np.full((8, 6), 0.5),
    ],
    ids=["strings", "string-zeros", "twos", "minus-one", "halves"],
)
def test_netcdf_aperture_must_be_a_mask(tmp_path, aperture):
    with pytest.raises(ValueError, match=r"m\.nc: the 'aperture' coordinate must be a boolean"):
        read_surface(_nc(tmp_path, aperture), z="height")


def test_netcdf_integer_aperture_masks(tmp_path):
    ap = np.ones((8, 6), dtype=np.int8)
    ap[0, 0] = 0
    d = read_surface(_nc(tmp_path, ap), z="height")
    assert int(np.isnan(d.values).sum()) == 1


def test_netcdf_huge_variable_is_refused_before_loading(tmp_path, monkeypatch):
    monkeypatch.setattr(mio, "MAX_CELLS", 40)
    with pytest.raises(ValueError, match="48 cells, more than the reader's limit of 40"):
        read_surface(_nc(tmp_path, np.ones((8, 6), bool)), z="height")


def test_netcdf_text_variable_is_refused(tmp_path):
    ds = xr.Dataset({"z": (("x1", "x2"), np.full((3, 3), "a"))})
    p = tmp_path / "t.nc"
    ds.to_netcdf(p, engine="h5netcdf")
    with pytest.raises(ValueError, match="not numeric"):
        read_surface(p, z="z", units="nm", pixel_mm=1.0)


def test_mat_v5_huge_variable_is_refused_before_loading(tmp_path, monkeypatch):
    import scipy.io

    p = tmp_path / "m.mat"
    scipy.io.savemat(p, {"Z": np.ones((10, 10))})
    monkeypatch.setattr(mio, "MAX_CELLS", 50)
    with pytest.raises(ValueError, match="variable 'Z' has 10 x 10 = 100 cells"):
        read_surface(p, z="Z", units="nm", pixel_mm=1.0)


def test_mat73_huge_variable_is_refused_before_loading(tmp_path, monkeypatch):
    p = tmp_path / "m.mat"
    write_mat73(p, {"Z": np.ones((10, 10))})
    monkeypatch.setattr(mio, "MAX_CELLS", 50)
    with pytest.raises(ValueError, match="100 cells, more than"):
        read_surface(p, z="Z", units="nm", pixel_mm=1.0)


# --------------------------------------------------------------------------- the call itself


@pytest.mark.parametrize("path", [None, 3, 2.5, b"map.txt", ["map.txt"], "", "   "])
def test_read_surface_of_a_non_path(path):
    with pytest.raises(ValueError, match=r"path=.* is not a file path"):
        read_surface(path)


@pytest.mark.parametrize(
    "body",
    [
        "0 0 1\n1e-300 0 2\n1e300 1 3\n1 1 4\n",  # a span of 1e600 steps: overflow
        "0 0 1\n1e-9 0 2\n1e9 1 3\n",
    ],
)
def test_xyz_with_an_absurd_span_is_refused_before_any_grid(tmp_path, body):
    with pytest.raises(ValueError, match="not on one uniform grid"):
        read_surface(_text(tmp_path, body), units="nm", lateral_units="nm")
