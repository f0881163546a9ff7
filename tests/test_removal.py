import math

import numpy as np
import pytest
from scipy.integrate import quad

from vsibf.core import GAUSS_AREA_PER_FWHM, normalized_removal_1d, normalized_removal_2d


def test_peak_is_aperture_area_ratio():
    b = normalized_removal_1d(5.0, 5.0, 18.0, 36.0, 36.0)
    assert b == pytest.approx(18 * 36 / 36**2)
    b2 = normalized_removal_2d(1.0, 2.0, 1.0, 2.0, 18.0, 24.0, 36.0)
    assert b2 == pytest.approx(18 * 24 / 36**2)


@pytest.mark.parametrize("phi1", [3.0, 18.0, 36.0])
def test_fwhm_equals_aperture(phi1):
    peak = normalized_removal_1d(0.0, 0.0, phi1, 36.0, 36.0)
    half = normalized_removal_1d(phi1 / 2, 0.0, phi1, 36.0, 36.0)
    assert half == pytest.approx(peak / 2, rel=1e-12)
    # along x2 the FWHM is phi2
    p2 = normalized_removal_2d(0.0, 12.0, 0.0, 0.0, 10.0, 24.0, 36.0)
    assert p2 == pytest.approx(10 * 24 / 36**2 / 2, rel=1e-12)


def test_gaussian_area_constant():
    assert GAUSS_AREA_PER_FWHM == pytest.approx(1.0645, abs=5e-5)
    area, _ = quad(lambda x: normalized_removal_1d(x, 0.0, 12.0, 36.0, 36.0), -100, 100)
    assert area == pytest.approx(12 * 36 / 36**2 * GAUSS_AREA_PER_FWHM * 12, rel=1e-10)


def test_2d_is_separable_product():
    x1 = np.linspace(-30, 30, 7)[:, None]
    x2 = np.linspace(-20, 20, 5)[None, :]
    b2 = normalized_removal_2d(x1, x2, 1.0, -2.0, 15.0, 24.0, 36.0)
    b1 = normalized_removal_1d(x1, 1.0, 15.0, 24.0, 36.0)
    g2 = np.exp(-4 * math.log(2) * ((x2 + 2.0) / 24.0) ** 2)
    np.testing.assert_allclose(b2, b1 * g2, rtol=1e-13)


def test_broadcasting_over_time_samples():
    s = np.linspace(0, 100, 11)[:, None]
    c = np.array([10.0, 50.0, 90.0])[None, :]
    p = np.array([5.0, 10.0, 20.0])[None, :]
    assert normalized_removal_1d(s, c, p, 36.0, 36.0).shape == (11, 3)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(phi1=0.0), "phi1"),
        (dict(phi1=-1.0), "phi1"),
        (dict(phi1=40.0), "phi1"),
        (dict(phi1=float("nan")), "phi1"),
        (dict(phi2=0.0), "phi2"),
        (dict(phi0=-3.0), "phi0"),
        (dict(s=float("nan")), "s"),
    ],
)
def test_bad_input_names_parameter(kwargs, name):
    args = dict(s=0.0, center=0.0, phi1=10.0, phi2=36.0, phi0=36.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        normalized_removal_1d(**args)
