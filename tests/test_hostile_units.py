"""The one unit parser (issue 17): every spelling, every caller, clear errors naming the unit."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from vsibf.conventional import dwell2d
from vsibf.core.units import (
    LENGTH_UNITS,
    canonical_length_unit,
    is_millimetres,
    length_scale_mm,
    length_scale_nm,
)
from vsibf.maps.grid import make_map, map_coords
from vsibf.maps.io import coords_to_mm, unit_scale_nm


@pytest.mark.parametrize(
    "unit, nm",
    [
        ("nm", 1.0),
        ("NanoMeters", 1.0),
        ("nanometre", 1.0),
        ("Nano Meters", 1.0),
        (b"NanoMeters", 1.0),
        ("um", 1e3),
        ("µm", 1e3),
        ("μm", 1e3),
        ("micron", 1e3),
        ("Microns", 1e3),
        ("micrometres", 1e3),
        ("mm", 1e6),
        ("MilliMeters", 1e6),
        ("milli-metre", 1e6),
        (" mm ", 1e6),
        ("m", 1e9),
        ("Meters", 1e9),
        ("metres", 1e9),
        ("in", 25.4e6),
        ("inch", 25.4e6),
        ("Inches", 25.4e6),
    ],
)
def test_spellings(unit, nm):
    assert length_scale_nm(unit) == pytest.approx(nm, rel=1e-15)
    assert length_scale_mm(unit) == pytest.approx(nm * 1e-6, rel=1e-15)
    assert unit_scale_nm(unit) == pytest.approx(nm, rel=1e-15)  # the reader uses the same parser


@pytest.mark.parametrize("unit", ["furlong", "nmm", "k m", "", "pixels", "Fringes", "inchs"])
def test_unknown_unit_names_the_parameter_and_the_unit(unit):
    with pytest.raises(ValueError, match=rf"heights={unit!r} is not a length unit.*nm, um, mm"):
        length_scale_nm(unit, "heights")


@pytest.mark.parametrize("unit", [None, 1.0, 3, ["mm"]])
def test_non_text_unit_is_refused(unit):
    with pytest.raises(ValueError, match="is not a unit name"):
        canonical_length_unit(unit, "units")


def test_long_unit_is_refused_and_cut_in_the_message():
    with pytest.raises(ValueError, match=r"\.\.\.'") as info:
        length_scale_nm("m" * 1000)
    assert len(str(info.value)) < 300


def test_canonical_names():
    assert LENGTH_UNITS == ("nm", "um", "mm", "m", "inch")
    assert [canonical_length_unit(u) for u in ("NanoMeters", "µm", "millimetres", "metre")] == [
        "nm",
        "um",
        "mm",
        "m",
    ]
    assert is_millimetres("Millimeters") and not is_millimetres("m")


def _map(unit):
    m = make_map(np.zeros((4, 3)), np.arange(4) + 0.5, np.arange(3) + 0.5, "z")
    return m.assign_coords(x1=("x1", m.x1.values, {"units": unit}))


@pytest.mark.parametrize("unit", ["mm", "millimeter", "Milli Metres", "MILLIMETRES"])
def test_map_coords_accepts_every_mm_spelling(unit):
    x1, _ = map_coords(_map(unit))
    np.testing.assert_allclose(x1, np.arange(4) + 0.5, atol=1e-12)


@pytest.mark.parametrize("unit", ["um", "m", "inch"])
def test_map_coords_refuses_other_units_with_the_conversion(unit):
    with pytest.raises(ValueError, match="convert with vsibf.maps.io.coords_to_mm"):
        map_coords(_map(unit))


def test_map_coords_unknown_unit_names_it():
    with pytest.raises(ValueError, match=r"x1 units='parsec' is not a length unit"):
        map_coords(_map("parsec"))


def test_coords_to_mm_uses_the_parser():
    m = coords_to_mm(_map("um"))
    np.testing.assert_allclose(m.x1.values, (np.arange(4) + 0.5) * 1e-3, rtol=1e-12)


@pytest.mark.parametrize("unit", ["millimeters", "Millimetres", "mm"])
def test_dwell2d_axis_accepts_every_mm_spelling(unit):
    da = xr.DataArray(
        np.zeros((4, 4)),
        dims=("x1", "x2"),
        coords={"x1": ("x1", np.arange(4.0), {"units": unit}), "x2": np.arange(4.0)},
    )
    np.testing.assert_allclose(dwell2d._check_axis("desired", da, "x1"), np.arange(4.0))


@pytest.mark.parametrize("unit, match", [("um", "must be in mm"), ("cubits", "not a length")])
def test_dwell2d_axis_refuses_other_units(unit, match):
    da = xr.DataArray(
        np.zeros((4, 4)),
        dims=("x1", "x2"),
        coords={"x1": ("x1", np.arange(4.0), {"units": unit}), "x2": np.arange(4.0)},
    )
    with pytest.raises(ValueError, match=match):
        dwell2d._check_axis("desired", da, "x1")
