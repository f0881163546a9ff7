"""The teaching model of notebook 00: analytic plateau, scaling laws, the motor's limits."""

import numpy as np
import pytest

from vsibf.core import TABLE1, plateau_etching_time
from vsibf.line import hand_set_line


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
