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
# # Scan path programming (paper sec. 4.1): figs 4 and 9
#
# Rastering (boustrophedon lines along $x_1$), grouping into $2n$ layers (raster spacing
# $W/2n$), belt-like surfaces (each line's band of width $W$ averaged across $x_2$) and
# their point-to-point superposition into the programmed map; crossing turns the
# workpiece a quarter turn and programs again (each programming takes half the depth).
#
# **Benchmark surface.** The paper's desired map: 300 x 300 mm at 1 mm, PV 60 nm,
# RMS 12.9 nm, Gaussian autocorrelation (RSG construction). The paper gives no
# correlation length; we use **50 mm** (PV/RMS of RSG fields at 50 mm on 300 mm is
# about 4.6-5.5, around the paper's 60/12.9 = 4.65) and **seed 3**, the first of seeds
# 0-39 whose natural PV/RMS (4.658) is within 0.2 % of 4.65, so the monotone tail
# stretch that makes PV exact is negligible (beta ~ -5e-4).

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
fig4_width_mm = 24.0
fig4_layers = 2
widths_mm = [6.0, 9.0, 12.0, 18.0, 24.0, 30.0, 36.0]
layers_list = [2, 4, 6, 8]

# %%
from vsibf.core import write_table
from vsibf.figures import save_figure
from vsibf.figures.twod import fig04_scan_path_programming, fig09_programming_rmsd
from vsibf.maps import pv, rms
from vsibf.pipeline import desired_depth, paper_cases, paper_surface, programming_rmsd_grid

surface = paper_surface(n_cells, length_mm, rms_nm, pv_nm, corr_length_mm, seed)
depth = desired_depth(surface)
print(
    f"surface: RMS {rms(surface):.2f} nm, PV {pv(surface):.2f} nm, tail stretch beta "
    f"{surface.attrs['tail_stretch_beta']:.2e}"
)

# %% [markdown]
# ## Fig. 4: rastering, grouping, superposing on the benchmark map

# %%
fig = fig04_scan_path_programming(depth, fig4_width_mm, fig4_layers, margin_mm)
save_figure(fig, "fig04_scan_path_programming", figures_dir)

# %% [markdown]
# ## Fig. 9: RMSD of desired and programmed maps over $W$ and $2n$
#
# (a) the programmed map as the paper defines it (mean of the belt-like surfaces);
# (b) what the lines deliver if every 1-D target were met exactly (the Gaussian
# cross-profiles superposed), the part of the error the programming alone causes.
# The three cases of Table 2 are marked.

# %%
grid = programming_rmsd_grid(surface, widths_mm, layers_list, margin_mm=margin_mm)
write_table(
    grid, "fig09_programming_rmsd", tables_dir, caption="RMSD of desired and programmed maps (nm)"
)
cases = [(c.name, c.width_mm, c.layers, c.crossed) for c in paper_cases(margin_mm)]
fig = fig09_programming_rmsd(grid, cases)
save_figure(fig, "fig09_programming_rmsd", figures_dir)
grid
