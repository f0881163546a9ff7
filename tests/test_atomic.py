"""Atomic output: a failure mid-write never replaces a good file with a truncated one."""

import numpy as np
import pytest
import xarray as xr

from vsibf.core import atomic_path, write_netcdf, write_text


def test_success_replaces_and_leaves_no_temporary(tmp_path):
    dest = tmp_path / "sub" / "table.csv"
    write_text(dest, "old\n")
    write_text(dest, "new\n")
    assert dest.read_text() == "new\n"
    assert [p.name for p in dest.parent.iterdir()] == ["table.csv"]


def test_failure_keeps_the_old_file(tmp_path):
    dest = tmp_path / "maps.nc"
    ds = xr.Dataset({"z": (("x1",), np.arange(4.0))})
    write_netcdf(ds, dest)
    good = dest.read_bytes()
    with pytest.raises(RuntimeError, match="killed"):
        with atomic_path(dest) as tmp:
            tmp.write_bytes(good[:50])  # a torn write ...
            raise RuntimeError("killed")  # ... then the crash
    assert dest.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["maps.nc"]
    with xr.open_dataset(dest, engine="scipy") as back:
        np.testing.assert_array_equal(back["z"].values, np.arange(4.0))


def test_temporary_keeps_the_suffix(tmp_path):
    with atomic_path(tmp_path / "fig01_x.png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path
        tmp.write_bytes(b"png")
