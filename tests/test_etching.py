import numpy as np
import pytest
from scipy.integrate import quad

from vsibf.core import (
    GAUSS_AREA_PER_FWHM,
    beam_scanning_velocity,
    etching_time,
    normalized_removal_1d,
    plateau_etching_time,
)


def constant_pass(phi1, v, length=300.0, dt=0.5, margin=120.0):
    t = np.arange(0.0, (length + 2 * margin) / v + dt, dt)
    return t, -margin + v * t, np.full(t.size, phi1)


@pytest.mark.parametrize(
    "phi1, v, dt", [(18.0, 1.1, 0.5), (3.0, 1.1, 2.0), (36.0, 0.4, 5.0), (10.0, 3.0, 0.1)]
)
def test_analytic_plateau(phi1, v, dt):
    t, c, p = constant_pass(phi1, v, dt=dt)
    s = np.linspace(50, 250, 41)
    T = etching_time(s, t, c, p, phi2=36.0, phi0=36.0)
    expected = phi1 * 36.0 / 36.0**2 * 1.0645 * phi1 / v
    np.testing.assert_allclose(T, expected, rtol=1e-3)
    np.testing.assert_allclose(T, plateau_etching_time(phi1, 36.0, 36.0, v), rtol=1e-9)


def test_two_passes_add():
    t, c, p = constant_pass(12.0, 1.5)
    t2 = np.concatenate([t, t[-1] + 1 + t])
    c2 = np.concatenate([c, c[::-1]])
    p2 = np.concatenate([p, np.full(t.size, 20.0)])
    s = np.linspace(60, 240, 10)
    T = etching_time(s, t2, c2, p2, phi2=24.0, phi0=36.0)
    expected = plateau_etching_time(12.0, 24.0, 36.0, 1.5) + plateau_etching_time(
        20.0, 24.0, 36.0, 1.5
    )
    np.testing.assert_allclose(T, expected, rtol=1e-6)


def test_stationary_beam_is_dwell_times_removal():
    # A beam at rest for 10 s: T(s) = 10 * B_n(s).
    t = np.array([0.0, 10.0])
    s = np.linspace(-30, 30, 13)
    T = etching_time(s, t, [5.0, 5.0], [12.0, 12.0], phi2=36.0, phi0=36.0)
    np.testing.assert_allclose(T, 10 * normalized_removal_1d(s, 5.0, 12.0, 36.0, 36.0), rtol=1e-12)


def test_varying_trajectory_against_fine_quadrature():
    # Variable speed and aperture (a smooth analytic trajectory) sampled every 0.5 s,
    # against adaptive quadrature of the analytic integrand.
    def c_of(tt):
        return 20 + 1.2 * tt + 15 * np.sin(tt / 25)

    def p_of(tt):
        return 10 + 8 * np.sin(tt / 30) ** 2

    t = np.arange(0, 200.0 + 1e-9, 0.5)
    s = np.linspace(0, 300, 61)
    T = etching_time(s, t, c_of(t), p_of(t), phi2=24.0, phi0=36.0)

    def ref(si):
        def f(tt):
            return normalized_removal_1d(si, c_of(tt), p_of(tt), 24.0, 36.0)

        return quad(f, 0, 200, limit=500, epsabs=1e-13, epsrel=1e-10)[0]

    R = np.array([ref(si) for si in s])
    np.testing.assert_allclose(T, R, rtol=1e-4, atol=1e-7 * R.max())


def test_coarse_samples_are_refined():
    # Samples 20 s apart (beam moves ~2 FWHM between them): refinement of the
    # piecewise-linear trajectory gives the same result as sampling it finely.
    t = np.linspace(0, 200, 11)
    c = 10 + 1.4 * t
    p = 8 + 0.04 * t
    s = np.linspace(0, 300, 31)
    T = etching_time(s, t, c, p, phi2=24.0, phi0=36.0)
    tf = np.linspace(0, 200, 20001)
    Tf = etching_time(s, tf, np.interp(tf, t, c), np.interp(tf, t, p), phi2=24.0, phi0=36.0)
    np.testing.assert_allclose(T, Tf, rtol=2e-4, atol=1e-4 * Tf.max())


def test_unsorted_positions_keep_order():
    t, c, p = constant_pass(18.0, 1.1)
    s = np.array([200.0, 10.0, 150.0, -50.0])
    T = etching_time(s, t, c, p, phi2=36.0, phi0=36.0)
    T_sorted = etching_time(np.sort(s), t, c, p, phi2=36.0, phi0=36.0)
    np.testing.assert_allclose(T, T_sorted[np.argsort(np.argsort(s))])


def test_scanning_velocity_eq6():
    T = np.array([1.0, 31.36, 5.0])
    v = beam_scanning_velocity(T, 36.0, 36.0, r=0.9)
    assert v == pytest.approx(0.9 * 1.0645 * 36 / 31.36, rel=1e-4)
    assert v == pytest.approx(1.10, abs=5e-4)
    # r = 1: the largest aperture exactly gives max(T) on a plateau
    v1 = beam_scanning_velocity(T, 24.0, 36.0)
    assert plateau_etching_time(36.0, 24.0, 36.0, v1) == pytest.approx(T.max())
    assert GAUSS_AREA_PER_FWHM * 24 / 31.36 == pytest.approx(v1)


@pytest.mark.parametrize(
    "change, name",
    [
        (dict(t=[0.0, 2.0, 1.0]), "t"),
        (dict(t=[0.0, 0.0, 1.0]), "t"),
        (dict(center=[0.0, 1.0]), "mismatched"),
        (dict(phi1=[1.0, -1.0, 2.0]), "phi1"),
        (dict(phi1=[1.0, 40.0, 2.0]), "phi1"),
        (dict(phi1=[1.0, np.nan, 2.0]), "phi1"),
        (dict(s=[0.0, np.nan]), "s"),
        (dict(phi2=0.0), "phi2"),
        (dict(phi0=-1.0), "phi0"),
    ],
)
def test_bad_input(change, name):
    args = dict(
        s=[0.0, 1.0],
        t=[0.0, 1.0, 2.0],
        center=[0.0, 1.0, 2.0],
        phi1=[5.0, 5.0, 5.0],
        phi2=10.0,
        phi0=36.0,
    )
    args.update(change)
    s, t, c, p = args.pop("s"), args.pop("t"), args.pop("center"), args.pop("phi1")
    with pytest.raises(ValueError, match=name):
        etching_time(s, t, c, p, **args)


def test_scanning_velocity_bad_input():
    with pytest.raises(ValueError, match="target_etching_time_s"):
        beam_scanning_velocity([0.0, -1.0], 36.0, 36.0)
    with pytest.raises(ValueError, match="r must"):
        beam_scanning_velocity([1.0], 36.0, 36.0, r=1.5)
    with pytest.raises(ValueError, match="phi2"):
        beam_scanning_velocity([1.0], 40.0, 36.0)


def test_one_coarse_interval_gets_its_own_subdivision(monkeypatch):
    """Issue 10: one factor for every interval asked a long fine trajectory for 1e8 nodes."""
    from vsibf.core import etching

    s = np.arange(0.0, 100.5, 1.0)
    t = np.r_[np.linspace(0.0, 10.0, 2001), 20.0]  # 2000 fine samples, then one coarse one
    c = np.r_[np.linspace(0.0, 10.0, 2001), 100.0]
    ref = etching_time(s, t, c, 10.0, phi2=24.0, phi0=36.0)  # uniform factor: 29 x 2001 nodes
    monkeypatch.setattr(etching, "MAX_NODES", 20_000)  # now only per-interval fits
    got = etching_time(s, t, c, 10.0, phi2=24.0, phi0=36.0)
    np.testing.assert_allclose(got, ref, rtol=2e-3, atol=1e-6 * ref.max())
    monkeypatch.setattr(etching, "MAX_NODES", 1_000)
    with pytest.raises(ValueError, match="quadrature nodes"):
        etching_time(s, t, c, 10.0, phi2=24.0, phi0=36.0)
