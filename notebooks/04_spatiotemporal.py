# ---
# jupyter:
#   jupytext:
#     cell_metadata_filter: tags,-all
#     notebook_metadata_filter: kernelspec,-jupytext.text_representation
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Fig. 3 — spatio-temporal view of conventional and variable-spot 1-D figuring
#
# Paper sec. 3.2: both processes get the same sinusoidal target removal.
#
# * (a) **Conventional IBF**: a fixed Gaussian spot (FWHM = `spot_fwhm_mm`) with variable
#   speed. Dwell times come from Richardson-Lucy deconvolution (`deconvlucy`'s basic
#   iteration, `vsibf.conventional.dwell1d.richardson_lucy_dwell`, a fixed number of
#   iterations) on a dwell grid extended by the spot radius; they are converted to a
#   stage motion (`pitch / dwell` per pixel) within the stage's speed and acceleration
#   limits, and the removal of that realised motion is computed with
#   `vsibf.core.etching.etching_time` (paper eq. 4).
# * (b) **Variable-spot IBF**: constant scan speed (Table 1), aperture trajectory
#   optimised by `vsibf.line.solve.optimize_line` within the diaphragm motor's limits.
#
# The image is the track of the normalized removal function $B_n(s;t)$ (eq. 3) in the
# (s, t) plane; below it, the target removal (solid) and the calculated removal (dotted).
#
# The comparison after it goes past the paper: residual, process time and the peak
# speed/acceleration of each process's moving axis, and how the conventional process
# degrades as the stage's acceleration limit falls or the target's period shrinks. The
# stage limits are our assumption (the paper has no stage for the conventional case).

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
line_length_mm = 300.0
pitch_mm = 0.5
mean_removal_nm = 20.0
amplitude_nm = 10.0
period_mm = 150.0
spot_fwhm_mm = 36.0
phi2_mm = 36.0
v_scan_mm_s = 1.10
rl_iterations = 500
vs_max_iter = 240
stage_v_max_mm_s = 20.0
stage_a_max_mm_s2 = 2.0
sweep_a_min_mm_s2 = 0.01
sweep_a_max_mm_s2 = 100.0
sweep_n_accel = 13
sweep_period_min_mm = 75.0
sweep_period_max_mm = 300.0
sweep_n_periods = 7

# %%
import warnings

import numpy as np
import pandas as pd

from vsibf.conventional import (
    StageLimits,
    acceleration_sweep,
    compare_processes,
    dwell_to_velocity,
    plan_motion,
    richardson_lucy_dwell,
    sinusoid_target_nm,
)
from vsibf.core import TABLE1, write_table
from vsibf.figures import save_figure
from vsibf.figures.spatiotemporal import fig03_spatiotemporal, fig03x_conventional_vs_variable_spot
from vsibf.line import UnreachableTargetWarning, line_problem, optimize_line
from vsibf.maps import rms

phi0_mm = TABLE1.phi0_mm
rate = TABLE1.r_etch_max_nm_s
stage = StageLimits(stage_v_max_mm_s, stage_a_max_mm_s2)
s = np.arange(0.0, line_length_mm + pitch_mm / 2, pitch_mm)
target = sinusoid_target_nm(s, mean_removal_nm, amplitude_nm, period_mm)

# %% [markdown]
# ## Both processes on the Fig. 3 target

# %%
dwell = richardson_lucy_dwell(
    s, target, fwhm_mm=spot_fwhm_mm, phi0_mm=phi0_mm, r_etch_max_nm_s=rate, n_iter=rl_iterations
)
unlimited = plan_motion(
    dwell.s_mm, dwell.dwell_s, fwhm_mm=spot_fwhm_mm, phi0_mm=phi0_mm, limits=StageLimits.unlimited()
)
realised = plan_motion(
    dwell.s_mm, dwell.dwell_s, fwhm_mm=spot_fwhm_mm, phi0_mm=phi0_mm, limits=stage
)
removal_realised = realised.removal_nm(s, rate)
with warnings.catch_warnings():
    # A short quick run may not reach the target closely; the table reports what it reaches.
    warnings.simplefilter("ignore", UnreachableTargetWarning)
    line = line_problem(
        s,
        target / rate,
        phi2_mm=phi2_mm,
        phi0_mm=phi0_mm,
        limits=TABLE1.limits,
        v_scan_mm_s=v_scan_mm_s,
        r=TABLE1.r,
    )
    vs = optimize_line(line, max_iter=vs_max_iter)
removal_vs = rate * vs.etching_time_s

fig = fig03_spatiotemporal(s, target, realised, removal_realised, vs, removal_vs)
path = save_figure(fig, "fig03_spatiotemporal", figures_dir)

# %%
table = pd.DataFrame(
    compare_processes(
        s,
        target,
        dwell=dwell,
        limited=realised,
        unlimited=unlimited,
        variable_spot=vs,
        r_etch_max_nm_s=rate,
    )
)
written = write_table(
    table,
    "conventional_vs_variable_spot",
    tables_dir,
    float_decimals=4,
    caption="Conventional (Richardson-Lucy dwell) vs variable-spot IBF on the Fig. 3 target",
)
table

# %% [markdown]
# ## Beyond the paper: stage acceleration limit and target period

# %%
a_values = np.geomspace(sweep_a_min_mm_s2, sweep_a_max_mm_s2, sweep_n_accel)
a_sweep = acceleration_sweep(
    s, target, dwell, a_values, v_max_mm_s=stage_v_max_mm_s, r_etch_max_nm_s=rate
)

periods = np.linspace(sweep_period_min_mm, sweep_period_max_mm, sweep_n_periods)
p_rows = []
for P in periods:
    z = sinusoid_target_nm(s, mean_removal_nm, amplitude_nm, float(P))
    d = richardson_lucy_dwell(
        s, z, fwhm_mm=spot_fwhm_mm, phi0_mm=phi0_mm, r_etch_max_nm_s=rate, n_iter=rl_iterations
    )
    m = plan_motion(d.s_mm, d.dwell_s, fwhm_mm=spot_fwhm_mm, phi0_mm=phi0_mm, limits=stage)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnreachableTargetWarning)
        line = line_problem(
            s,
            z / rate,
            phi2_mm=phi2_mm,
            phi0_mm=phi0_mm,
            limits=TABLE1.limits,
            v_scan_mm_s=v_scan_mm_s,
            r=TABLE1.r,
        )
        t = optimize_line(line, max_iter=vs_max_iter)
    p_rows.append(
        {
            "period_mm": float(P),
            "rl_ideal_nm": d.residual_rms_nm,
            "rl_realised_nm": rms(m.removal_nm(s, rate) - z),
            "variable_spot_nm": rms(rate * t.etching_time_s - z),
        }
    )
p_sweep = pd.DataFrame(p_rows)
p_sweep

# %%
edges = realised.pixel_edges_mm
speeds = {
    "conventional, commanded": (
        np.repeat(edges, 2)[1:-1],
        np.repeat(dwell_to_velocity(dwell.dwell_s, dwell.pitch_mm), 2),
    ),
    "conventional, realised": (realised.knot_s_mm, realised.knot_v_mm_s),
    "variable spot": (np.asarray(vs.center_mm), np.full(np.size(vs.center_mm), vs.v_scan_mm_s)),
}
removals = {
    "RL dwell, ideal": dwell.removal_ca_nm,
    "RL dwell, realised": removal_realised,
    "variable spot": removal_vs,
}
fig = fig03x_conventional_vs_variable_spot(
    s,
    target,
    removals,
    speeds,
    stage_v_max_mm_s,
    a_sweep,
    {"RL dwell, ideal": dwell.residual_rms_nm, "variable spot": rms(removal_vs - target)},
    {
        "period_mm": p_sweep["period_mm"].to_numpy(),
        "RL dwell, ideal": p_sweep["rl_ideal_nm"].to_numpy(),
        "RL dwell, realised": p_sweep["rl_realised_nm"].to_numpy(),
        "variable spot": p_sweep["variable_spot_nm"].to_numpy(),
    },
    stage_a_max_mm_s2=stage_a_max_mm_s2,
)
path_x = save_figure(fig, "fig03x_conventional_vs_variable_spot", figures_dir)
