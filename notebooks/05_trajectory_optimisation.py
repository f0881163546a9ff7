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
# # Figs. 5 and 6 — trajectory optimisation of 1-D figuring
#
# The target etching-time profile is represented by a B-spline, split at its stationary
# points into S-curves; each S-curve is matched by one trapezoidal velocity profile of the
# diaphragm motor, and the optimiser adjusts the apertures at the division points and the
# ramps of each trapezoid (the S-curve transformation, paper sec. 4.2). The paper used
# generalized pattern search (`method = "gps"`); our default, a compiled bounded
# Levenberg-Marquardt iteration on the same pattern (`"lm"`), is 18-76 times faster on the
# six targets below and reaches a lower RMSD on five (0.9 % higher on the Gaussian bump);
# scipy's `least_squares` (`"trf"`, the default before issue 19) takes 1.6-2.2 times as
# long as `"lm"`, its RMSD 0.9-3.2 % lower on four targets, the same on the ramp and 1.5x
# higher on the planted chain (`benchmarks/bench_line.py`).
# Parameters are Table 1's: $v_{scan}$ = 1.10 mm/s from eq. 6 with $r$ = 0.9,
# $v_u$ = 600 steps/s, $a_u$ = 30 steps/s², $\Phi_0$ = 36 mm, $N_{iter,max}$ = 240.
# Try a smaller `max_iter`; set `shift_divisions = False` and `shoulder_slope_ratio = 0.0` to
# use the paper's pattern only (division points at the extrema, fixed in time).

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
length_mm = 300.0
ds_mm = 1.0
phi2_mm = 36.0
r = 0.9
max_iter = 240
shift_divisions = True
shoulder_slope_ratio = 1.0
method = "lm"

# %%
import numpy as np
import pandas as pd

from vsibf.core import TABLE1, write_table
from vsibf.figures import save_figure
from vsibf.figures.oned import fig05_iteration, fig05b_convergence, fig06_etching_time_calculation
from vsibf.line import (
    DivisionOptions,
    demo_quality_table,
    fig5_demo_target,
    line_problem,
    optimize_line,
)

s = np.arange(0.0, length_mm + ds_mm / 2, ds_mm)
target = fig5_demo_target(s, length_mm=length_mm)
# One line description (beyond the target) for every line of this notebook.
line_kw = dict(
    phi2_mm=phi2_mm,
    limits=TABLE1.limits,
    r=r,
    division=DivisionOptions(
        shift_divisions=shift_divisions, shoulder_slope_ratio=shoulder_slope_ratio
    ),
)
traj = optimize_line(line_problem(s, target, **line_kw), method=method, max_iter=max_iter)
print(
    f"v_scan = {traj.v_scan_mm_s:.3f} mm/s, RMSD = {traj.rmsd_s:.4f} s "
    f"({100 * traj.relative_rmsd:.2f} % of the target's range), {traj.search.n_iter} iterations"
)

# %%
save_figure(fig05_iteration(traj), "fig05_trajectory_iteration", figures_dir)
save_figure(fig05b_convergence(traj), "fig05b_convergence", figures_dir)
save_figure(fig06_etching_time_calculation(traj), "fig06_etching_time_calculation", figures_dir)

# %% [markdown]
# ## The motor program (what the controller executes)
# One rest-to-rest trapezoid per move, in steps, steps/s and steps/s².

# %%
program = pd.DataFrame(traj.program.as_table())
write_table(
    program,
    "fig05_motor_program",
    tables_dir,
    float_decimals=3,
    caption="Motor program of the fig. 5 line (steps, s, steps/s, steps/s^2)",
)
program

# %% [markdown]
# ## Quality on a few targets of our own
# Each target is optimised with the same parameters; the planted chain's etching time comes
# from a known feasible trajectory, so it is reachable by construction.

# %%
quality = demo_quality_table(s, method=method, max_iter=max_iter, **line_kw)
write_table(
    quality,
    "line_optimisation_quality",
    tables_dir,
    caption="1-D trajectory optimisation on several targets (RMSD in s and % of the target range)",
)
quality

# %% [markdown]
# ## The paper's method on the same targets
# Generalized pattern search (`method = "gps"`, Table 1's 240 iterations): the feasibility
# the paper claims for fig. 5, measured on every target (every trajectory within the limits).

# %%
quality_gps = demo_quality_table(s, method="gps", max_iter=max_iter, **line_kw)
write_table(
    quality_gps,
    "line_optimisation_quality_gps",
    tables_dir,
    caption="The paper's pattern search (240 iterations) on the same targets",
)
quality_gps
