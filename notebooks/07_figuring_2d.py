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
# # 2-D variable-spot figuring (paper sec. 5.2): Table 2, figs 7, 8, 10
#
# For each case: desired etch-depth map (surface minus its minimum, plus the smallest
# piston that keeps every target reachable with the smallest aperture), scan path
# programming, one 1-D trajectory optimisation per line (`vsibf.line.solve.optimize_line`,
# in parallel), and a 2-D simulation of eq. 2 along the programmed path and speed with
# each line's optimised $\Phi_1(t)$ and fixed $\Phi_2 = W$. Error map = desired -
# predicted; RMS (piston removed) and PV over the whole 300 x 300 mm, the centre
# 240 x 240 mm and the margin; total time = $\sum$ path length / $v_{scan}$ (eq. 6, one
# speed per case: the paper's constant scanning velocity).
#
# Cases 1-3 are the paper's (belt averaging). The extra rows go beyond it:
# *deconvolution* solves, for every $x_1$, the non-negative (floored) least-squares
# line times whose superposed Gaussian cross-profiles reproduce the map; *fine-tuned*
# uses the closed-form (non-negative) maximum etch rate(s) of sec. 5.2.2 with the same
# trajectories; a smaller *r* scans more slowly (the diaphragm's limited speed and
# acceleration then cover more of each line's shape) and a narrower *W* resolves more
# detail across the lines; both cost time (total time ~ 1/(r W^2)). Two layers rather
# than four: at equal total time their lines are scanned at half the speed. The line
# optimiser divides each line at its extrema and at its shoulders (see notebook 05).
# Surface parameters: see notebook 06.

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
# Surface: None = the paper's recipe (vsibf.pipeline.cases.PAPER_SURFACE: 300 cells over
# 300 mm, RMS 12.9 nm, PV 60 nm, 50 mm, seed 3); a value replaces the recipe's.
n_cells = None
length_mm = None
rms_nm = None
pv_nm = None
corr_length_mm = None
seed = None
margin_mm = 30.0
centre_size_mm = None  # mm; None: the map's own, 0.8 x its side (240 mm on the paper's part)
max_iter = 240
r = 0.9
r_etch_nm_s = 1.0
floor_safety = 1.5
regularization = 1e-4
workers = 0
include_improved = True

# %%
from pathlib import Path

from IPython.display import display

from vsibf.core import TABLE1, write_table
from vsibf.figures import save_figure
from vsibf.figures.twod import fig07_error_maps, fig08_error_distribution, fig10_centre_and_margin
from vsibf.pipeline import (
    add_time_columns,
    default_executor,
    improved_cases,
    paper_cases,
    paper_surface,
    save_case_maps,
)
from vsibf.pipeline import case as f2

surface = paper_surface(n_cells, length_mm, rms_nm, pv_nm, corr_length_mm, seed)
settings = f2.FiguringSettings(
    limits=TABLE1.limits,
    r=r,
    max_iter=max_iter,
    r_etch_nm_s=r_etch_nm_s,
    floor_safety=floor_safety,
    centre_size_mm=centre_size_mm,
)
paper = paper_cases(margin_mm)
improved = improved_cases(margin_mm, regularization)
specs = paper + (improved if include_improved else [])
build_dir = Path(tables_dir).parent / "build"
results = f2.run_cases(
    surface, specs, settings, executor=default_executor(workers or None), partial_dir=build_dir
)
# Fine tuning of the etch rates (sec. 5.2.2) needs no new trajectories: refit the rates.
results[3:3] = [f2.fine_tuned(results[0]), f2.fine_tuned(results[1])]
by_name = {res.spec.name: res for res in results}

# %% [markdown]
# ## Table 2 (with the extra rows) and the comparison with the paper

# %%
t2 = add_time_columns(f2.table2(results), results)  # scan (the paper's) and process time
write_table(
    t2,
    "table2_three_cases",
    tables_dir,
    float_decimals=3,
    caption="Predicted results after one figuring iteration (RMS/PV in nm, times in min)",
)
cmp = f2.compare_with_paper(t2)
write_table(
    cmp, "table2_vs_paper", tables_dir, float_decimals=3, caption="Ours vs the paper's Table 2"
)
details = f2.case_details(results, reference="case 2")
write_table(details, "table2_details", tables_dir, float_decimals=3, caption="Per-case details")
display(t2)
display(details)

# %% [markdown]
# ## Fig. 7: desired, programmed, predicted and error maps (case 1, crossed)

# %%
c1 = by_name["case 1"]
fig = fig07_error_maps(
    c1.desired, c1.programmed, c1.predicted, "case 1: 2n = 2, W = 24 mm, crossed"
)
save_figure(fig, "fig07_error_maps", figures_dir)

# %% [markdown]
# ## Fig. 8: distribution of the etch-depth differences

# %%
fig = fig08_error_distribution(
    {name: by_name[name].error for name in ("case 1", "case 2", "case 3")}
)
save_figure(fig, "fig08_error_distribution", figures_dir)

# %% [markdown]
# ## Fig. 10: centre and margin of case 2's error map

# %%
fig = fig10_centre_and_margin(by_name["case 2"].error, title="case 2", **by_name["case 2"].regions)
save_figure(fig, "fig10_centre_margin", figures_dir)

# %% [markdown]
# ## Maps as netCDF (float32) for notebook 08 and for readers
# `maps_case1.nc` holds the two crossed programmings' removal maps at unit etch rate.

# %%
for i, name in enumerate(("case 1", "case 2", "case 3"), 1):
    save_case_maps(by_name[name], Path(tables_dir) / f"maps_case{i}.nc")
