import numpy as np
import pytest

from vsibf.maps import centre_mask, pv, random_rough_surface, rms, surface_metrics
from vsibf.maps.metrics import rmsd
from vsibf.maps.surface import autocorrelation_length_mm


def test_rms_and_pv_exact_and_coords():
    z = random_rough_surface(300, 300.0, 12.9, 50.0, seed=3, pv_nm=60.0)
    assert z.dims == ("x1", "x2")
    assert z.x1.attrs["units"] == "mm" and z.attrs["units"] == "nm"
    assert float(z.x1[0]) == pytest.approx(0.5) and float(z.x1[-1]) == pytest.approx(299.5)
    assert rms(z) == pytest.approx(12.9, rel=1e-12)
    assert pv(z) == pytest.approx(60.0, rel=1e-9)
    assert float(z.mean()) == pytest.approx(0.0, abs=1e-9)


def test_rms_only_keeps_gaussian_heights():
    z = random_rough_surface(256, 256.0, 5.0, 8.0, seed=1)
    assert rms(z) == pytest.approx(5.0, rel=1e-12)
    assert z.attrs["tail_stretch_beta"] == 0.0
    v = z.values.ravel() / 5.0
    # Gaussian heights: skewness ~0, kurtosis ~3
    assert abs(np.mean(v**3)) < 0.15
    assert np.mean(v**4) == pytest.approx(3.0, abs=0.3)


@pytest.mark.parametrize("cl", [6.0, 12.0])
def test_gaussian_autocorrelation_length(cl):
    z = random_rough_surface(512, 512.0, 1.0, cl, seed=7)
    assert autocorrelation_length_mm(z) == pytest.approx(cl, rel=0.1)


def test_reproducible_and_seed_dependent():
    a = random_rough_surface(64, 64.0, 1.0, 8.0, seed=5)
    b = random_rough_surface(64, 64.0, 1.0, 8.0, seed=5)
    c = random_rough_surface(64, 64.0, 1.0, 8.0, seed=6)
    assert np.array_equal(a.values, b.values)
    assert not np.allclose(a.values, c.values)


def test_regions_of_paper():
    z = random_rough_surface(300, 300.0, 12.9, 50.0, seed=3)
    m = centre_mask(z, 240.0)
    assert int(m.sum()) == 240 * 240
    met = surface_metrics(z)
    assert met["rms_whole_nm"] == pytest.approx(12.9)
    assert met["rms_centre_nm"] == pytest.approx(rms(z.values[m.values]))
    assert met["pv_whole_nm"] >= max(met["pv_centre_nm"], met["pv_margin_nm"]) - 1e-12


def test_metric_helpers():
    assert rms([1.0, 3.0]) == pytest.approx(1.0)
    assert rms([1.0, 3.0], remove_mean=False) == pytest.approx(np.sqrt(5.0))
    assert rmsd([1.0, 2.0], [1.0, 4.0]) == pytest.approx(np.sqrt(2.0))
    assert pv([-2.0, 5.0]) == 7.0


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(n=4), "n"),
        (dict(rms_nm=0.0), "rms_nm"),
        (dict(corr_length_mm=-1.0), "corr_length_mm"),
        (dict(pv_nm=10.0), "pv_nm"),
        (dict(seed=-1), "seed"),
        (dict(corr_length_mm=0.1), "corr_length_mm"),
    ],
)
def test_bad_input(kw, name):
    args = dict(n=64, length_mm=64.0, rms_nm=12.9, corr_length_mm=8.0, seed=0)
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        random_rough_surface(**args)


# --------------------------------------------------------------------------- clear apertures

from vsibf.maps import circular_mask, make_map  # noqa: E402
from vsibf.maps import metrics as M  # noqa: E402
from vsibf.maps.aperture import with_aperture  # noqa: E402


def _legacy_surface_metrics(da, centre_size_mm=240.0):
    """The implementation before clear apertures (commit d21c0e1), kept as the reference."""
    masks = []
    for dim in ("x1", "x2"):
        x = da[dim]
        lo, hi = float(x.min()), float(x.max())
        dx = float(np.median(np.diff(x.values))) if x.size > 1 else 0.0
        mid = 0.5 * (lo + hi)
        assert centre_size_mm <= (hi - lo + dx) * (1 + 1e-12)
        masks.append(np.abs(x - mid) <= 0.5 * centre_size_mm)
    c = (masks[0] & masks[1]).transpose(*da.dims).values
    v = np.asarray(da.values, dtype=float)
    out = {"rms_whole_nm": rms(v), "pv_whole_nm": pv(v)}
    out["rms_centre_nm"], out["pv_centre_nm"] = rms(v[c]), pv(v[c])
    if np.any(~c):
        out["rms_margin_nm"], out["pv_margin_nm"] = rms(v[~c]), pv(v[~c])
    else:
        out["rms_margin_nm"] = out["pv_margin_nm"] = float("nan")
    return out


@pytest.fixture(scope="module")
def paper_map():
    return random_rough_surface(300, 300.0, 12.9, 50.0, seed=3, pv_nm=60.0)


def test_paper_regions_as_before(paper_map):
    # Values of the implementation before clear apertures, on the paper's benchmark map.
    before = {
        "rms_whole_nm": 12.899999999999999,
        "pv_whole_nm": 59.99999999999986,
        "rms_centre_nm": 13.39836475264239,
        "pv_centre_nm": 58.2215657225842,
        "rms_margin_nm": 11.504590240983546,
        "pv_margin_nm": 49.21786216759039,
    }
    # The map comes from an FFT, whose last bits depend on the CPU's SIMD kernels: the
    # recorded values hold to 1e-12 relative (measured: at most 4e-16 on an AMD EPYC
    # against the Intel host they were recorded on).
    legacy = _legacy_surface_metrics(paper_map)
    assert legacy == pytest.approx(before, rel=1e-12, abs=0.0)
    # On one machine, the new regions select the very same cells as the legacy ones, so
    # the same reductions over them agree to the bit.
    assert surface_metrics(paper_map) == legacy
    assert surface_metrics(paper_map, 240.0) == legacy
    # The aperture-relative centre (the full square eroded by 30 mm) is the same region.
    assert surface_metrics(paper_map, centre_margin_mm=30.0) == legacy
    for size in (100.5, 200.0, 241.0, 299.0, 300.0):
        a = centre_mask(paper_map, size).values
        b = centre_mask(paper_map, centre_margin_mm=(300.0 - size) / 2).values
        assert np.array_equal(a, b), size
        np.testing.assert_equal(
            surface_metrics(paper_map, size), _legacy_surface_metrics(paper_map, size)
        )


def test_metrics_use_the_clear_aperture_only():
    z = random_rough_surface(80, 80.0, 5.0, 10.0, seed=2)
    ap = circular_mask(z.x1.values, z.x2.values, 60.0)
    m = z.where(make_map(ap, z.x1, z.x2, "a").astype(bool))
    met = surface_metrics(m, centre_margin_mm=10.0)
    assert met["rms_whole_nm"] == pytest.approx(rms(z.values[ap]), rel=1e-12)
    assert met["pv_whole_nm"] == pytest.approx(pv(z.values[ap]), rel=1e-12)
    # Values outside a declared aperture do not count, whatever they are.
    junk = with_aperture(z.where(make_map(ap, z.x1, z.x2, "a").astype(bool), 1e6), ap)
    assert surface_metrics(junk, centre_margin_mm=10.0) == met
    reg = M.region_masks(m, centre_margin_mm=10.0)
    assert not np.any(reg["centre"].values & ~ap) and not np.any(reg["margin"].values & ~ap)
    assert np.array_equal(reg["centre"].values | reg["margin"].values, ap)


def test_centre_of_a_disc_and_an_annulus_is_the_eroded_shape():
    px = 0.5
    x = (np.arange(200) + 0.5) * px
    r = np.hypot(x[:, None] - 50.0, x[None, :] - 50.0)
    for inner in (0.0, 30.0):
        ap = circular_mask(x, x, 80.0, inner_diameter_mm=inner)
        m = make_map(np.where(ap, 1.0, np.nan), x, x, "h")
        c = centre_mask(m, centre_margin_mm=10.0).values
        # The eroded shape: radii [inner/2 + 10, 30], sharp to within a pixel.
        lo, hi = (inner / 2 + 10.0 if inner else -1.0), 30.0
        assert np.all(c[(r > lo + px) & (r < hi - px)])
        assert not np.any(c[(r < lo - px) | (r > hi + px)])
        # Distance to the edge: 40 - r (and r - 15 from the hole), within a pixel.
        e = M.edge_distance_mm(m).values
        expect = np.minimum(40.0 - r, r - inner / 2) if inner else 40.0 - r
        assert np.max(np.abs(e[ap] - expect[ap])) < px
        assert abs(np.mean(e[ap] - expect[ap])) < 0.4 * px


def test_non_square_full_map_centre_is_the_eroded_rectangle():
    z = random_rough_surface(120, 120.0, 2.0, 10.0, seed=0).isel(x2=slice(0, 70))
    c = centre_mask(z, centre_margin_mm=10.0).values
    assert c.sum() == 100 * 50
    x1, x2 = z.x1.values, z.x2.values
    want = ((x1 > 10) & (x1 < 110))[:, None] & ((x2 > 10) & (x2 < 60))[None, :]
    assert np.array_equal(c, want)
    with pytest.raises(ValueError, match="centre_size_mm=96.0 exceeds"):
        surface_metrics(z, 96.0)


def test_default_region_follows_the_map_not_the_papers_part():
    # The paper's proportion (240 of 300 mm), never its 240 mm: a 100 mm square gets an
    # 80 mm centre (a fixed 240 mm square would not fit and raise).
    assert M.CENTRE_FRACTION * 300.0 == pytest.approx(240.0, rel=1e-15)
    assert M.MARGIN_FRACTION * 300.0 == pytest.approx(30.0, rel=1e-15)
    z = random_rough_surface(100, 100.0, 2.0, 10.0, seed=1)
    assert M.default_region(z) == {"centre_size_mm": pytest.approx(80.0, rel=1e-12)}
    assert int(centre_mask(z).sum()) == 80 * 80
    assert surface_metrics(z) == surface_metrics(z, 80.0)
    # A non-square or masked map: the aperture eroded by 0.1 x its smaller extent.
    r = random_rough_surface(120, 120.0, 2.0, 10.0, seed=0).isel(x2=slice(0, 70))
    assert M.default_region(r) == {"centre_margin_mm": pytest.approx(7.0, rel=1e-12)}
    assert surface_metrics(r) == surface_metrics(r, centre_margin_mm=7.0)
    x = (np.arange(100) + 0.5) * 1.0
    disc = make_map(np.where(circular_mask(x, x, 60.0), 1.0, np.nan), x, x, "h")
    assert M.default_region(disc) == {"centre_margin_mm": pytest.approx(6.0, rel=1e-12)}


def test_centre_size_on_a_masked_map_is_centred_on_the_aperture():
    x = (np.arange(100) + 0.5) * 1.0
    ap = circular_mask(x, x, 40.0, centre_mm=(30.0, 60.0))
    m = make_map(np.where(ap, 1.0, np.nan), x, x, "h")
    c = centre_mask(m, 20.0).values
    X1, X2 = np.meshgrid(x, x, indexing="ij")
    assert np.all(np.abs(X1[c] - 30.0) <= 10.0) and np.all(np.abs(X2[c] - 60.0) <= 10.0)
    assert c.sum() == 400
    with pytest.raises(ValueError, match="clear aperture's extent"):
        centre_mask(m, 50.0)
    with pytest.raises(ValueError, match="not both"):
        centre_mask(m, 20.0, centre_margin_mm=5.0)


def test_masked_rough_surface_on_a_disc():
    from vsibf.maps import masked_rough_surface

    z = masked_rough_surface(100, 50.0, 4.0, 8.0, seed=1, diameter_mm=40.0)
    ap = np.isfinite(z.values)
    assert ap.sum() * 0.25 == pytest.approx(np.pi * 20.0**2, rel=0.02)
    assert rms(z) == pytest.approx(4.0, rel=1e-12) and float(z.mean()) == pytest.approx(0, abs=1e-9)
    assert surface_metrics(z, centre_margin_mm=4.0)["rms_whole_nm"] == pytest.approx(4.0)
    ring = masked_rough_surface(
        100, 50.0, 4.0, 8.0, seed=1, diameter_mm=40.0, inner_diameter_mm=10.0
    )
    assert np.isnan(ring.values[50, 50]) and np.isfinite(ring.values[50, 30])
    with pytest.raises(ValueError, match="diameter_mm"):
        masked_rough_surface(100, 50.0, 4.0, 8.0, seed=1, diameter_mm=60.0)
