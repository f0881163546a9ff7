import numpy as np
import pytest

from vsibf.metrics import centre_mask, pv, rms, rmsd, surface_metrics
from vsibf.surface import autocorrelation_length_mm, random_rough_surface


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
