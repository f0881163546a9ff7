"""The teaching model of notebook 00: analytic plateau, scaling laws, the motor's limits."""

import numpy as np
import pytest

from vsibf.core import TABLE1, plateau_etching_time
from vsibf.line import fixed_spot_line, hand_set_line, removal_until


def test_constant_aperture_gives_the_analytic_plateau():
    line = hand_set_line([20.0] * 5, v_scan_mm_s=1.1, phi2_mm=36.0)
    mid = (line.s_mm > 80) & (line.s_mm < 220)
    expected = plateau_etching_time(20.0, 36.0, TABLE1.phi0_mm, 1.1)
    np.testing.assert_allclose(line.etching_time_s[mid], expected, rtol=1e-6)
    assert line.peak_speed_mm_s == 0 and line.feasible


def test_removal_scales_with_rate_and_inverse_speed():
    phis = [12.0, 30.0, 18.0, 25.0]
    a = hand_set_line(phis, v_scan_mm_s=1.0, phi2_mm=24.0, r_etch_nm_s=1.0)
    # Same samples along the line (dt halves with the speed), so only the physics differs.
    b = hand_set_line(phis, v_scan_mm_s=2.0, phi2_mm=24.0, r_etch_nm_s=3.0, dt_s=0.25)
    np.testing.assert_allclose(b.removal_nm, 1.5 * a.removal_nm, rtol=1e-6)
    # The aperture changes twice as fast, and accelerates four times as hard, at 2x speed.
    assert b.peak_speed_mm_s == pytest.approx(2 * a.peak_speed_mm_s, rel=1e-6)
    assert b.peak_accel_mm_s2 == pytest.approx(4 * a.peak_accel_mm_s2, rel=1e-6)


def test_a_steep_profile_is_infeasible():
    line = hand_set_line([3.0, 36.0, 3.0, 36.0, 3.0, 36.0], v_scan_mm_s=1.1, phi2_mm=36.0)
    assert not line.feasible and line.peak_accel_mm_s2 > TABLE1.limits.a_max_mm_s2


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"control_phi1_mm": [2.0, 10.0]}, "control_phi1_mm"),
        ({"control_phi1_mm": [10.0]}, "control_phi1_mm"),
        ({"control_phi1_mm": [10.0, np.nan]}, "control_phi1_mm"),
        ({"v_scan_mm_s": 0.0}, "v_scan_mm_s"),
        ({"phi2_mm": 40.0}, "phi2_mm"),
        ({"r_etch_nm_s": -1.0}, "r_etch_nm_s"),
    ],
)
def test_bad_input_names_the_parameter(kw, name):
    args = {"control_phi1_mm": [10.0, 20.0], "v_scan_mm_s": 1.0, "phi2_mm": 24.0, **kw}
    phis = args.pop("control_phi1_mm")
    with pytest.raises(ValueError, match=name):
        hand_set_line(phis, **args)


def test_headless_flag(monkeypatch):
    from vsibf.compendium.reproduce import HEADLESS_ENV
    from vsibf.line import headless

    monkeypatch.delenv(HEADLESS_ENV, raising=False)
    assert not headless()
    monkeypatch.setenv(HEADLESS_ENV, "1")
    assert headless()


def test_fixed_spot_line_gives_the_same_removal_at_a_variable_speed():
    line = hand_set_line([12.0, 30.0, 18.0, 25.0, 20.0], v_scan_mm_s=1.1, phi2_mm=36.0)
    fixed = fixed_spot_line(
        line.s_mm, line.removal_nm, phi1_mm=36.0, phi2_mm=36.0, phi0_mm=36.0, r_etch_nm_s=1.0
    )
    mid = (line.s_mm > 60) & (line.s_mm < 240)
    rel = np.sqrt(np.mean((fixed.removal_nm - line.removal_nm)[mid] ** 2)) / np.mean(
        line.removal_nm[mid]
    )
    assert rel < 0.06  # the plateau inversion, blurred by the 36 mm spot: a few per cent
    # Where less is to be removed, the stage runs faster (v ~ 1/R).
    i_lo, i_hi = np.argmin(line.removal_nm[mid]), np.argmax(line.removal_nm[mid])
    s_lo, s_hi = line.s_mm[mid][i_lo], line.s_mm[mid][i_hi]
    v = np.interp([s_lo, s_hi], fixed.center_mm, fixed.speed_mm_s)
    assert v[0] > 1.2 * v[1]
    # A constant removal is a constant speed, that of the plateau law.
    flat = fixed_spot_line(
        line.s_mm, np.full(line.s_mm.size, 20.0), phi1_mm=30.0, phi2_mm=36.0, phi0_mm=36.0
    )
    expected = plateau_etching_time(30.0, 36.0, 36.0, 1.0) * TABLE1.r_etch_max_nm_s / 20.0
    np.testing.assert_allclose(flat.speed_mm_s, expected, rtol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"removal_nm": np.zeros(301)}, "removal_nm must be finite and > 0"),
        ({"removal_nm": np.ones(5)}, "removal_nm must have the shape"),
        ({"phi1_mm": -1.0}, "phi1_mm"),
    ],
)
def test_fixed_spot_line_refuses_bad_input(kwargs, match):
    args = {"s_mm": np.arange(0.0, 301.0), "removal_nm": np.ones(301), "phi1_mm": 20.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        fixed_spot_line(args.pop("s_mm"), args.pop("removal_nm"), phi2_mm=36.0, **args)


def test_removal_builds_up_to_the_whole_scan():
    line = hand_set_line([12.0, 30.0, 18.0, 25.0], v_scan_mm_s=1.1, phi2_mm=24.0)
    assert np.all(removal_until(line, 0.0) == 0)
    half = removal_until(line, line.t_s[-1] / 2)
    np.testing.assert_allclose(removal_until(line, line.t_s[-1]), line.removal_nm, rtol=1e-12)
    # Half-way the first part of the line is (nearly) done and the last is untouched.
    assert half[line.s_mm < 50].min() > 0.95 * line.removal_nm[line.s_mm < 50].min()
    assert half[line.s_mm > 250].max() < 1e-6
    assert np.all(np.diff([removal_until(line, t).sum() for t in (50, 150, 250)]) > 0)
    with pytest.raises(ValueError, match="t_until_s"):
        removal_until(line, -1.0)
