"""Bad input to the conventional IBF API: each a clear ValueError naming the parameter.

Issue 10 items 7 and 8 (1-D), and the 2-D dwell-time / stage-realisation API (issue 12).
Every case must fail fast with a ``ValueError`` whose message names the offending
parameter; none may return NaN or raise a raw numpy/scipy error.
"""

import math

import numpy as np
import pytest
import xarray as xr

from vsibf.conventional import (
    StageLimits,
    conventional_rows,
    dwell_time_2d,
    plan_motion,
    realise_raster,
    richardson_lucy_dwell,
    rough_strip,
    spot_peak_rate_nm_s,
)

F, Q = 4.0, 8.1


def _map(values=None, h=0.5, n=(24, 16), x1_units="mm", units="nm", x1=None):
    v = np.ones(n) if values is None else np.asarray(values)
    c1 = (np.arange(v.shape[0]) + 0.5) * h if x1 is None else np.asarray(x1, float)
    c2 = (np.arange(v.shape[1]) + 0.5) * h
    return xr.DataArray(
        v,
        dims=("x1", "x2"),
        coords={"x1": ("x1", c1, {"units": x1_units}), "x2": ("x2", c2, {"units": "mm"})},
        attrs={"units": units},
    )


Z = _map(np.random.default_rng(0).normal(size=(24, 16)))


def _dwell(**kw):
    args = {"fwhm_mm": F, "peak_rate_nm_s": Q}
    args.update(kw)
    z = args.pop("desired_nm", Z)
    return dwell_time_2d(z, **args)


def _solution():
    return dwell_time_2d(Z, fwhm_mm=F, peak_rate_nm_s=Q, method="rl", n_iter=3)


def _rows(**kw):
    args = {"fwhm_mm": F, "peak_rate_nm_s": Q, "stages": [StageLimits()], "surface": "s"}
    args.update(kw)
    return conventional_rows(Z, **args)


S = np.arange(0.0, 40.0, 0.5)

CASES = [
    # --- desired_nm: type, dims, units, grid, values
    ("map-ndarray", lambda: _dwell(desired_nm=np.ones((24, 16))), "desired_nm must be an xarray"),
    (
        "map-dims",
        lambda: _dwell(desired_nm=xr.DataArray(np.ones((4, 4)), dims=("x", "y"))),
        "desired_nm must have dims",
    ),
    ("map-um", lambda: _dwell(desired_nm=_map(x1_units="um")), "x1 must be in mm"),
    ("map-metres", lambda: _dwell(desired_nm=_map(x1_units="m")), "x1 must be in mm"),
    ("map-values-in-m", lambda: _dwell(desired_nm=_map(units="m")), "desired_nm must be in nm"),
    (
        "map-non-uniform",
        lambda: _dwell(desired_nm=_map(x1=np.r_[np.arange(23) * 0.5, 20.0])),
        "uniform and increasing",
    ),
    (
        "map-decreasing",
        lambda: _dwell(desired_nm=_map(x1=np.arange(24)[::-1] * 0.5)),
        "uniform and increasing",
    ),
    ("map-too-few-cells", lambda: _dwell(desired_nm=_map(n=(2, 16))), "at least 3 cells"),
    (
        "map-inf",
        lambda: _dwell(desired_nm=_map(np.where(np.eye(24, 16) > 0, np.inf, 1.0))),
        "must not hold inf",
    ),
    ("map-all-nan", lambda: _dwell(desired_nm=_map(np.full((24, 16), np.nan))), "finite cells"),
    (
        "map-strings",
        lambda: _dwell(desired_nm=_map(np.full((24, 16), "a"))),
        "desired_nm must be numeric",
    ),
    (
        "map-complex",
        lambda: _dwell(desired_nm=_map(np.ones((24, 16)) * (1 + 1j))),
        "desired_nm must be real",
    ),
    ("map-too-coarse", lambda: _dwell(desired_nm=_map(h=3.0)), "fwhm_mm/2"),
    (
        "map-too-large",
        lambda: _dwell(desired_nm=_map(np.zeros((2001, 2001)), h=0.1, n=None)),
        "more than 4000000",
    ),
    # --- spot
    ("fwhm-zero", lambda: _dwell(fwhm_mm=0.0), "fwhm_mm"),
    ("fwhm-nan", lambda: _dwell(fwhm_mm=math.nan), "fwhm_mm"),
    ("fwhm-string", lambda: _dwell(fwhm_mm="4"), "fwhm_mm"),
    ("rate-negative", lambda: _dwell(peak_rate_nm_s=-1.0), "peak_rate_nm_s"),
    ("rate-array", lambda: _dwell(peak_rate_nm_s=[8.1, 8.1]), "peak_rate_nm_s"),
    ("spot-model", lambda: _dwell(spot_model="gauss"), "spot_model"),
    # --- dwell grid
    ("pitch-coarse", lambda: _dwell(dwell_pitch_mm=3.0), "dwell_pitch_mm"),
    ("pitch-negative", lambda: _dwell(dwell_pitch_mm=-1.0), "dwell_pitch_mm"),
    ("pitch-triple", lambda: _dwell(dwell_pitch_mm=(1.0, 1.0, 1.0)), "dwell_pitch_mm"),
    ("pitch-tiny", lambda: _dwell(dwell_pitch_mm=0.01), "dwell grid would hold"),
    ("extension-negative", lambda: _dwell(extension_mm=-1.0), "extension_mm"),
    ("cutoff-small", lambda: _dwell(cutoff_fwhm=1.0), "cutoff_fwhm"),
    # --- solver options
    ("method", lambda: _dwell(method="svd"), "method"),
    ("min-dwell-negative", lambda: _dwell(min_dwell_s=-0.1), "min_dwell_s"),
    ("piston-nan", lambda: _dwell(piston_nm=math.nan), "piston_nm"),
    ("rl-piston-too-low", lambda: _dwell(method="rl", piston_nm=-100.0), "piston_nm"),
    ("eps-zero", lambda: _dwell(eps=0.0), "eps"),
    ("eps-one", lambda: _dwell(eps=1.0), "eps"),
    ("bounded-string", lambda: _dwell(bounded="yes"), "bounded"),
    ("max-iter-zero", lambda: _dwell(max_iter=0), "max_iter"),
    ("max-iter-float", lambda: _dwell(max_iter=2.5), "max_iter"),
    ("gamma-negative", lambda: _dwell(method="rifta", gamma=-1.0), "gamma"),
    ("n-piston-iter", lambda: _dwell(method="rifta", n_piston_iter=0), "n_piston_iter"),
    ("n-iter", lambda: _dwell(method="rl", n_iter=0), "n_iter"),
    ("edge-width", lambda: _dwell(edge_width_mm=-1.0), "edge_width_mm"),
    # --- stage realisation
    ("realise-not-solution", lambda: realise_raster(Z, StageLimits()), "solution must be"),
    ("realise-limits-tuple", lambda: realise_raster(_solution(), (20.0, 2.0)), "limits"),
    (
        "realise-shutter",
        lambda: realise_raster(_solution(), StageLimits(), shutter="no"),
        "shutter",
    ),
    (
        "realise-samples",
        lambda: realise_raster(_solution(), StageLimits(), samples_per_segment=0),
        "samples_per_segment",
    ),
    (
        "realise-unlimited-zero-dwell",
        lambda: realise_raster(
            dwell_time_2d(Z, fwhm_mm=F, peak_rate_nm_s=Q, method="rifta"), StageLimits.unlimited()
        ),
        "v_max_mm_s",
    ),
    ("stage-v-string", lambda: StageLimits(v_max_mm_s="20"), "v_max_mm_s"),
    ("stage-a-zero", lambda: StageLimits(a_max_mm_s2=0.0), "a_max_mm_s2"),
    # --- head-to-head rows
    ("rows-single-stage", lambda: _rows(stages=StageLimits()), "stages"),
    ("rows-tuple-stage", lambda: _rows(stages=[(20.0, 2.0)]), "stages"),
    ("rows-surface", lambda: _rows(surface=""), "surface"),
    ("rows-min-dwell", lambda: _rows(min_dwell_s=0.1), "min_dwell_s"),
    ("rows-floor-negative", lambda: _rows(dwell_floors_s=(0.0, -1.0)), r"dwell_floors_s\[1\]"),
    ("rows-floor-empty", lambda: _rows(dwell_floors_s=()), "dwell_floors_s"),
    ("rows-select", lambda: _rows(select="worst"), "select"),
    ("rows-fwhm", lambda: _rows(fwhm_mm=-4.0), "fwhm_mm"),
    # --- test maps and spot conversion
    ("strip-size", lambda: rough_strip((10.0, 5.0, 1.0), 0.5, 1.0, 2.0, 0), "size_mm"),
    ("strip-pitch", lambda: rough_strip((10.0, 5.0), 4.0, 1.0, 2.0, 0), "pitch_mm"),
    ("strip-rms", lambda: rough_strip((10.0, 5.0), 0.5, 0.0, 2.0, 0), "rms_nm"),
    ("spot-rate-fwhm-above-phi0", lambda: spot_peak_rate_nm_s(40.0, 1.0, 36.0), "fwhm_mm"),
    # --- 1-D (issue 10 item 8: plan_motion names its own parameters)
    (
        "plan-motion-lengths",
        lambda: plan_motion(S, np.ones(S.size - 1), fwhm_mm=20.0, phi0_mm=36.0),
        "s_dwell_mm has 80, dwell_s has 79",
    ),
    (
        "plan-motion-nan",
        lambda: plan_motion(S, np.r_[np.ones(S.size - 1), np.nan], fwhm_mm=20.0, phi0_mm=36.0),
        "dwell_s must be finite",
    ),
    (
        "plan-motion-grid",
        lambda: plan_motion(S[::-1], np.ones(S.size), fwhm_mm=20.0, phi0_mm=36.0),
        "s_dwell_mm must be strictly increasing",
    ),
    (
        "plan-motion-short",
        lambda: plan_motion(S[:2], np.ones(2), fwhm_mm=20.0, phi0_mm=36.0),
        "s_dwell_mm must hold at least 3",
    ),
]


@pytest.mark.parametrize("call, match", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_a_clear_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_plan_motion_errors_do_not_name_the_target():
    # Issue 10 item 8: the old message named target_removal_nm.
    with pytest.raises(ValueError) as info:
        plan_motion(S, np.ones(S.size - 1), fwhm_mm=20.0, phi0_mm=36.0)
    assert "target_removal_nm" not in str(info.value)


def test_rl_long_extension_is_finite():
    # Issue 10 item 7: FWHM 36 mm, extension 150 mm gave NaN dwell times (0/0).
    s = np.arange(0.0, 300.25, 0.5)
    z = 20.0 + 10.0 * np.sin(2 * np.pi * s / 150.0)
    sol = richardson_lucy_dwell(s, z, fwhm_mm=36.0, phi0_mm=36.0, extension_mm=150.0, n_iter=20)
    assert np.all(np.isfinite(sol.dwell_s)) and np.isfinite(sol.residual_rms_nm)


def test_no_nan_results_on_awkward_but_valid_maps():
    # A map with holes (an interferometer's dropouts) and a one-cell-wide neck: all
    # three methods give finite dwell and residual on the CA.
    rng = np.random.default_rng(1)
    v = rng.normal(size=(30, 20))
    v[10:12, 5:7] = np.nan
    v[:, 10] = np.where(np.arange(30) == 15, v[:, 10], np.nan)
    z = _map(v, n=None)
    for method in ("tikhonov", "rifta", "rl"):
        sol = dwell_time_2d(z, fwhm_mm=F, peak_rate_nm_s=Q, method=method)
        ca = np.isfinite(v)
        assert np.all(np.isfinite(sol.dwell_s.values))
        assert np.all(np.isfinite(sol.residual_nm.values[ca]))
        assert np.all(np.isnan(sol.residual_nm.values[~ca]))
