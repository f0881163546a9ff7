"""Conventional IBF baseline: dwell-time deconvolution and dwell -> motion conversion."""

import math

import numpy as np
import pytest

from vsibf.conventional import StageLimits, plan_motion, richardson_lucy_dwell
from vsibf.conventional.dwell1d import (
    RADIUS_FWHM,
    commanded_kinematics,
    convolve_dwell,
    dwell_grid,
    gaussian_kernel,
    inverse_filter_dwell,
)
from vsibf.core import etching_time

FWHM, PHI0, PITCH = 20.0, 36.0, 0.5


def _line(length_mm=120.0):
    return np.arange(0.0, length_mm + PITCH / 2, PITCH)


def _exact_target(s):
    """A target that is exactly b (x) t_true for a known smooth positive dwell map."""
    s_d, in_ca = dwell_grid(s, RADIUS_FWHM * FWHM)
    t_true = 0.05 + 0.03 * np.sin(2 * np.pi * s_d / 70.0) + 0.02 * np.exp(-(((s_d - 40) / 15) ** 2))
    _, b = gaussian_kernel(PITCH, FWHM, PHI0)
    return convolve_dwell(t_true, b)[in_ca], t_true


def test_kernel_is_centred_and_normalized():
    off, b = gaussian_kernel(PITCH, FWHM, PHI0)
    assert b.size % 2 == 1 and off[b.size // 2] == 0.0
    assert b[b.size // 2] == pytest.approx(FWHM**2 / PHI0**2)
    np.testing.assert_allclose(b, b[::-1])
    # A delta dwell removes the kernel centred on it, also for kernels longer than the line.
    t = np.zeros(41)
    t[13] = 1.0
    out = convolve_dwell(t, b)
    assert out.size == t.size and int(np.argmax(out)) == 13


def test_rl_recovers_exact_convolution():
    s = _line()
    target, _ = _exact_target(s)
    sol = richardson_lucy_dwell(s, target, fwhm_mm=FWHM, phi0_mm=PHI0, n_iter=3000)
    h = sol.history_rms_nm
    assert h[-1] < 1e-3 * np.ptp(target)
    # The L2 residual of RL is not guaranteed monotone, but on this smooth problem it is.
    assert np.all(np.diff(h) <= 1e-12 * h[0])
    assert sol.residual_rms_nm == pytest.approx(h[-1])
    assert sol.total_dwell_s == pytest.approx(np.sum(sol.dwell_s))


def test_rl_plateau_stop_returns_best_iterate():
    s = _line()
    target, _ = _exact_target(s)
    sol = richardson_lucy_dwell(
        s, target, fwhm_mm=FWHM, phi0_mm=PHI0, n_iter=5000, stop="plateau", rtol=1e-2
    )
    assert sol.n_iter < 5000 and "rtol" in sol.info["reason"]
    assert sol.residual_rms_nm == pytest.approx(np.min(sol.history_rms_nm))


def test_rl_non_negative_and_volume_conserving():
    s = _line()
    # Hard target: steps and zeros; exact positivity is by construction of the update.
    target = np.where((s > 30) & (s < 50), 5.0, 0.0) + np.where(s > 90, 2.0, 0.0)
    sol = richardson_lucy_dwell(
        s, target, fwhm_mm=FWHM, phi0_mm=PHI0, r_etch_max_nm_s=2.0, n_iter=200
    )
    assert np.all(sol.dwell_s >= 0)
    assert np.sum(sol.removal_ca_nm) == pytest.approx(np.sum(target), rel=1e-10)
    sol_p = richardson_lucy_dwell(
        s, target - 1.0, fwhm_mm=FWHM, phi0_mm=PHI0, piston_nm=1.0, n_iter=50
    )
    assert np.sum(sol_p.removal_ca_nm) == pytest.approx(np.sum(target), rel=1e-10)


@pytest.mark.parametrize("solver", [richardson_lucy_dwell, inverse_filter_dwell])
def test_delta_target_gives_dwell_peak_at_the_delta(solver):
    # The kernel-centring pitfall: a corner-padded kernel shifts t by the kernel radius.
    s = _line(100.0)
    for k in (37, 120, 171):
        z = np.zeros(s.size)
        z[k] = 1.0
        sol = solver(s, z, fwhm_mm=FWHM, phi0_mm=PHI0)
        assert sol.s_mm[int(np.argmax(sol.dwell_s))] == pytest.approx(s[k])


def test_inverse_filter_fits_reachable_target():
    s = _line()
    target, _ = _exact_target(s)
    sol = inverse_filter_dwell(s, target, fwhm_mm=FWHM, phi0_mm=PHI0)
    assert np.all(sol.dwell_s >= 0)
    assert sol.residual_rms_nm < 0.02 * np.ptp(target)
    assert sol.info["gamma"] > 0 and sol.piston_nm >= 0


def test_motion_respects_limits_exactly():
    rng = np.random.default_rng(3)
    s = _line(60.0)
    dwell = rng.uniform(0.0, 0.4, s.size)
    lim = StageLimits(v_max_mm_s=3.0, a_max_mm_s2=0.7)
    m = plan_motion(s, dwell, fwhm_mm=FWHM, phi0_mm=PHI0, limits=lim)
    assert m.v_peak_mm_s <= lim.v_max_mm_s * (1 + 1e-12)
    assert m.a_peak_mm_s2 <= lim.a_max_mm_s2 * (1 + 1e-9)
    assert m.a_peak_mm_s2 == pytest.approx(lim.a_max_mm_s2, rel=1e-9)  # it is active here
    # Never faster than commanded: the knots of pixel j stay below pitch/dwell_j.
    cmd = np.repeat(np.minimum(m.commanded_v_mm_s, lim.v_max_mm_s), 4)
    assert np.all(m.knot_v_mm_s <= cmd * (1 + 1e-12))
    # Sampled positions move forward, and their finite-difference speed obeys v_max.
    v_fd = np.diff(m.center_mm) / np.diff(m.t_s)
    assert np.all(v_fd > 0) and np.max(v_fd) <= lim.v_max_mm_s * (1 + 1e-9)
    assert m.duration_s >= np.sum(dwell)


def test_unlimited_motion_reproduces_dwell_model():
    s = _line()
    target, _ = _exact_target(s)
    sol = richardson_lucy_dwell(s, target, fwhm_mm=FWHM, phi0_mm=PHI0, n_iter=300)
    v_cmd, a_cmd = commanded_kinematics(sol.dwell_s, sol.pitch_mm)
    for lim in (
        StageLimits.unlimited(),
        StageLimits(v_max_mm_s=2 * v_cmd.max(), a_max_mm_s2=math.inf),
    ):
        m = plan_motion(sol.s_mm, sol.dwell_s, fwhm_mm=FWHM, phi0_mm=PHI0, limits=lim)
        assert m.duration_s == pytest.approx(sol.total_dwell_s, rel=1e-12)
        np.testing.assert_allclose(m.knot_v_mm_s, np.repeat(v_cmd, 4), rtol=1e-12)
        # The removal is exactly etching_time of the sampled trajectory ...
        direct = etching_time(s, m.t_s, m.center_mm, FWHM, phi2=FWHM, phi0=PHI0)
        np.testing.assert_array_equal(m.removal_nm(s, 1.0), direct)
        # ... and equals the discrete dwell model up to the pixel quadrature (pitch << fwhm).
        np.testing.assert_allclose(direct, sol.removal_ca_nm, rtol=2e-4, atol=1e-6)
    # With an acceleration limit far above what the dwell map needs, the motion deviates
    # only at the speed steps between pixels.
    m = plan_motion(
        sol.s_mm,
        sol.dwell_s,
        fwhm_mm=FWHM,
        phi0_mm=PHI0,
        limits=StageLimits(math.inf, 1e3 * np.nanmax(np.abs(a_cmd))),
    )
    np.testing.assert_allclose(m.removal_nm(s, 1.0), sol.removal_ca_nm, rtol=1e-3)


def test_bad_inputs_name_the_parameter():
    s = _line(40.0)
    z = np.ones(s.size)
    kw = dict(fwhm_mm=FWHM, phi0_mm=PHI0)
    with pytest.raises(ValueError, match="piston_nm"):
        richardson_lucy_dwell(s, z - 2.0, **kw)
    with pytest.raises(ValueError, match="uniformly spaced"):
        richardson_lucy_dwell(np.r_[s[:-1], s[-1] + 1.0], z, **kw)
    with pytest.raises(ValueError, match="fwhm_mm"):
        richardson_lucy_dwell(s, z, fwhm_mm=40.0, phi0_mm=PHI0)
    with pytest.raises(ValueError, match="n_iter"):
        richardson_lucy_dwell(s, z, n_iter=0, **kw)
    with pytest.raises(ValueError, match="stop"):
        richardson_lucy_dwell(s, z, stop="sometimes", **kw)
    with pytest.raises(ValueError, match="mismatched"):
        richardson_lucy_dwell(s, z[:-1], **kw)
    with pytest.raises(ValueError, match="target_removal_nm must be finite"):
        richardson_lucy_dwell(s, np.r_[z[:-1], np.nan], **kw)
    with pytest.raises(ValueError, match="pitch"):
        richardson_lucy_dwell(np.arange(0, 200.0, 15.0), np.ones(14), **kw)
    with pytest.raises(ValueError, match="gamma"):
        inverse_filter_dwell(s, z, gamma=-1.0, **kw)
    with pytest.raises(ValueError, match="v_max_mm_s"):
        StageLimits(v_max_mm_s=0.0)
    with pytest.raises(ValueError, match="a_max_mm_s2"):
        StageLimits(a_max_mm_s2=float("nan"))
    with pytest.raises(ValueError, match="dwell_s must be >= 0"):
        plan_motion(s, -z, **kw)
    zero = np.r_[0.0, z[1:]]
    with pytest.raises(ValueError, match=r"dwell_s\[0\]"):
        plan_motion(s, zero, limits=StageLimits.unlimited(), **kw)
    with pytest.raises(ValueError, match="limits"):
        plan_motion(s, z, limits=(1.0, 2.0), **kw)
    with pytest.raises(ValueError, match="samples_per_segment"):
        plan_motion(s, z, samples_per_segment=0, **kw)


def test_pixel_times_match_the_motion_block_profile():
    # Each pixel is one planner block (vsibf.core.motion.block_duration_s): entered and left at
    # the boundary speeds of the forward/backward passes, nominal speed = its cap.
    from vsibf.core import block_duration_s

    rng = np.random.default_rng(11)
    s = _line(30.0)
    dwell = rng.uniform(0.05, 0.5, s.size)
    lim = StageLimits(v_max_mm_s=4.0, a_max_mm_s2=0.5)
    m = plan_motion(s, dwell, fwhm_mm=FWHM, phi0_mm=PHI0, limits=lim)
    kv = m.knot_v_mm_s.reshape(-1, 4)
    cap = np.minimum(m.commanded_v_mm_s, lim.v_max_mm_s)
    expected = block_duration_s(PITCH, kv[:, 0], kv[:, 3], cap, lim.a_max_mm_s2)
    # Times at the pixel edges, from the sampled trajectory.
    t_edges = np.interp(m.pixel_edges_mm, m.center_mm, m.t_s)
    np.testing.assert_allclose(np.diff(t_edges), expected, rtol=1e-9)
    assert m.duration_s == pytest.approx(expected.sum(), rel=1e-12)


def test_rl_long_extension_gives_zero_not_nan():
    # Issue 10 item 7: dwell points beyond the kernel's reach were 0/0 = NaN.
    s = np.arange(0.0, 300.0 + PITCH / 2, PITCH)
    z = 20.0 + 10.0 * np.sin(2 * np.pi * s / 150.0)
    sol = richardson_lucy_dwell(s, z, fwhm_mm=36.0, phi0_mm=36.0, extension_mm=150.0, n_iter=30)
    assert np.all(np.isfinite(sol.dwell_s)) and np.all(sol.dwell_s >= 0)
    far = np.minimum(np.abs(sol.s_mm - s[0]), np.abs(sol.s_mm - s[-1])) > 3.0 * 36.0 + PITCH
    far &= ~sol.in_ca
    assert far.any() and np.all(sol.dwell_s[far] == 0.0)
    near = richardson_lucy_dwell(s, z, fwhm_mm=36.0, phi0_mm=36.0, n_iter=30)
    assert sol.residual_rms_nm == pytest.approx(near.residual_rms_nm, rel=0.05)
