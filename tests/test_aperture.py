"""Clear apertures: masks, piston/tilt removal, and the extension beyond the aperture."""

import numpy as np
import pytest
import xarray as xr
from scipy import ndimage

from vsibf.maps import aperture as apm
from vsibf.programming import scan as pg

DX = 0.5


def grid(n1=90, n2=70):
    return (np.arange(n1) + 0.5) * DX, (np.arange(n2) + 0.5) * DX


def masked_map(values, mask, x1, x2):
    return pg.make_map(np.where(mask, values, np.nan), x1, x2, "h")


@pytest.fixture(scope="module")
def disc():
    x1, x2 = grid()
    m = apm.circular_mask(x1, x2, 30.0)
    return x1, x2, m


def test_circular_and_annular_masks():
    x1, x2 = grid(101, 101)
    m = apm.circular_mask(x1, x2, 40.0)
    # Area close to the disc's (pixel-centre counting).
    assert m.sum() * DX * DX == pytest.approx(np.pi * 20.0**2, rel=0.01)
    ring = apm.circular_mask(x1, x2, 40.0, inner_diameter_mm=20.0)
    assert ring.sum() * DX * DX == pytest.approx(np.pi * (20.0**2 - 10.0**2), rel=0.02)
    assert not ring[50, 50] and m[50, 50]


def test_aperture_mask_from_nan_or_coordinate(disc):
    x1, x2, m = disc
    d = masked_map(np.ones(m.shape), m, x1, x2)
    np.testing.assert_array_equal(apm.aperture_mask(d), m)
    e = apm.with_aperture(d.fillna(0.0), m)
    np.testing.assert_array_equal(apm.aperture_mask(e), m)
    assert not apm.is_full(d) and apm.is_full(d.fillna(0.0))
    np.testing.assert_array_equal(np.isnan(apm.masked(e).values), ~m)
    with pytest.raises(ValueError, match="no cell on its clear aperture"):
        apm.aperture_mask(d * np.nan)


@pytest.mark.parametrize("method", ["nearest", "gerchberg"])
def test_a_plane_stays_a_plane(disc, method):
    x1, x2, m = disc
    plane = 3.0 + 0.4 * x1[:, None] - 0.25 * x2[None, :]
    e = apm.extend_map(masked_map(plane, m, x1, x2), method, clip=False)
    np.testing.assert_allclose(e.values, plane, atol=1e-9)
    # Clipped (the default): the plane inside the aperture's range, held beyond it.
    c = apm.extend_map(masked_map(plane, m, x1, x2), method)
    lo, hi = plane[m].min(), plane[m].max()
    np.testing.assert_allclose(c.values, np.clip(plane, lo, hi), atol=1e-9)


@pytest.mark.parametrize("method", apm.EXTENSION_METHODS)
def test_values_inside_the_aperture_never_change(disc, method):
    x1, x2, m = disc
    rng = np.random.default_rng(3)
    v = ndimage.gaussian_filter(rng.normal(size=m.shape), 4) * 50 + 7
    d = masked_map(v, m, x1, x2)
    e = apm.extend_map(d, method, cutoff_mm=6.0)
    assert np.array_equal(e.values[m], d.values[m])  # bit for bit
    assert np.isfinite(e.values).all()
    np.testing.assert_array_equal(apm.aperture_mask(e), m)
    if method == "zero":
        assert np.all(e.values[~m] == 0)


def test_nearest_takes_the_nearest_aperture_cell_residual(disc):
    x1, x2, m = disc
    rng = np.random.default_rng(1)
    v = rng.normal(size=m.shape)
    d = masked_map(v, m, x1, x2)
    e = apm.extend_map(d, "nearest")
    plane = apm.plane_values(apm.fit_plane(d), x1, x2)
    inside = np.argwhere(m)
    for i, j in [(0, 0), (89, 69), (45, 0), (10, 60)]:  # brute force the nearest cell
        k = inside[np.argmin((inside[:, 0] - i) ** 2 + (inside[:, 1] - j) ** 2)]
        expect = v[k[0], k[1]] - plane[k[0], k[1]] + plane[i, j]
        assert e.values[i, j] == pytest.approx(expect, abs=1e-12)


def test_gerchberg_continues_a_band_limited_surface_better_than_nearest(disc):
    # A smooth (band-limited) surface: its continuation within a few mm of the edge is
    # recovered much better by the band-limited extrapolation than by nearest values.
    x1, x2, m = disc
    truth = 10 * np.sin(2 * np.pi * x1[:, None] / 25.0) * np.cos(2 * np.pi * x2[None, :] / 30.0)
    d = masked_map(truth, m, x1, x2)
    dist = ndimage.distance_transform_edt(~m) * DX
    ring = (dist > 0) & (dist <= 3.0)
    err = {}
    for method in ("zero", "nearest", "gerchberg"):
        e = apm.extend_map(d, method, cutoff_mm=12.0, clip=False)
        err[method] = float(np.sqrt(np.mean((e.values - truth)[ring] ** 2)))
    # Measured: zero 5.3, nearest 1.9, gerchberg 0.89 (amplitude 10).
    assert err["gerchberg"] < 0.6 * err["nearest"] < err["zero"]
    assert err["gerchberg"] < 0.12 * 10


def test_gerchberg_extension_is_band_limited_smooth(disc):
    x1, x2, m = disc
    rng = np.random.default_rng(5)
    v = rng.normal(size=m.shape) * 5  # rough inside: the extension must still be smooth
    d = masked_map(v, m, x1, x2)
    e = apm.extend_map(d, "gerchberg", cutoff_mm=10.0)
    far = ndimage.distance_transform_edt(~m) * DX > 4.0
    lap_g = np.abs(ndimage.laplace(e.values))[far].mean()
    lap_n = np.abs(ndimage.laplace(apm.extend_map(d, "nearest").values))[far].mean()
    assert lap_g < 0.2 * lap_n
    assert e.attrs["extension_method"] == "gerchberg" and e.attrs["extension_cutoff_mm"] == 10.0


def test_extend_pads_and_crops_to_the_aperture(disc):
    x1, x2, m = disc
    d = masked_map(np.ones(m.shape), m, x1, x2)
    e = apm.extend_map(d, "nearest", pad_mm=5.0)
    (lo1, hi1), (lo2, hi2) = apm.aperture_extent(d)
    ex1, ex2 = pg.map_coords(e)
    assert ex1[0] - DX / 2 == pytest.approx(lo1 - 5.0) and ex1[-1] + DX / 2 == pytest.approx(
        hi1 + 5.0
    )
    assert ex2[0] - DX / 2 == pytest.approx(lo2 - 5.0)
    assert int(apm.aperture_mask(e).sum()) == int(m.sum())  # nothing lost or invented
    np.testing.assert_allclose(e.values, 1.0)
    # Cells keep their positions (a sub-grid of the original lattice).
    assert np.allclose(((ex1 - x1[0]) / DX) % 1, 0) and np.allclose(((ex2 - x2[0]) / DX) % 1, 0)
    # Padding beyond the original grid: the aperture touches the edge.
    big = apm.extend_map(pg.make_map(np.ones((20, 10)), *grid(20, 10), "f"), "zero", pad_mm=2.0)
    assert big.shape == (28, 18) and float(big.sum()) == 200.0


def test_piston_and_tilt_removal(disc):
    x1, x2, m = disc
    rng = np.random.default_rng(2)
    bump = ndimage.gaussian_filter(rng.normal(size=m.shape), 3)
    tilted = 12.0 + 0.3 * (x1[:, None] - 20) - 0.15 * (x2[None, :] - 10) + bump
    d = masked_map(tilted, m, x1, x2)
    out, info = apm.remove_piston_tilt(d)
    v = out.values[m]
    # Nothing planar is left: a fresh fit of the residual is zero.
    again = apm.fit_plane(out)
    assert abs(again["tilt_x1_per_mm"]) < 1e-12 and abs(again["tilt_x2_per_mm"]) < 1e-12
    assert abs(v.mean()) < 1e-12
    assert info["tilt_x1_urad"] == pytest.approx(0.3, abs=0.01)
    assert info["tilt_x2_urad"] == pytest.approx(-0.15, abs=0.01)
    assert np.isnan(out.values[~m]).all()
    # Piston only keeps the tilt.
    p_only, info_p = apm.remove_piston_tilt(d, tilt=False)
    assert info_p["tilt_x1_urad"] == 0 and float(np.nanmean(p_only)) == pytest.approx(0, abs=1e-12)
    np.testing.assert_allclose(p_only.values[m], d.values[m] - d.values[m].mean())
    assert info["removed_pv_nm"] > info["removed_rms_nm"] > 0


def test_rotation_carries_the_aperture(disc):
    x1, x2, m = disc
    e = apm.extend_map(masked_map(np.ones(m.shape), m, x1, x2), "zero")
    r = pg.rotate_quarter(e)
    assert r.shape == (m.shape[1], m.shape[0])
    np.testing.assert_array_equal(apm.aperture_mask(pg.unrotate_quarter(r)), m)
    np.testing.assert_array_equal(apm.aperture_mask(r), m[::-1, :].T)


def test_aperture_coordinate_survives_netcdf(tmp_path, disc):
    x1, x2, m = disc
    e = apm.extend_map(masked_map(np.ones(m.shape), m, x1, x2), "nearest")
    e.to_netcdf(tmp_path / "e.nc", engine="scipy")
    back = xr.open_dataarray(tmp_path / "e.nc", engine="scipy")
    np.testing.assert_array_equal(apm.aperture_mask(back), m)
