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
# # Fig. 2 — normalized Gaussian removal function
#
# Paper eq. 2:
# $B_n = \frac{\Phi_1\Phi_2}{\Phi_0^2}\exp\{-4\ln 2[((x_1-s_1)/\Phi_1)^2+((x_2-s_2)/\Phi_2)^2]\}$.
# The FWHMs equal the aperture sides and the peak falls linearly with the aperture
# area. The caption's values: $\Phi_1$ = 18 mm, $\Phi_2$ = 36 mm ($\Phi_0$ = 36 mm, Table 1).

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
phi1_mm = 18.0
phi2_mm = 36.0
grid_step_mm = 0.5

# %%
from vsibf.core import TABLE1
from vsibf.figures import save_figure
from vsibf.figures.removal import fig02_removal_function, removal_function_map

phi0_mm = TABLE1.phi0_mm
b = removal_function_map(phi1_mm, phi2_mm, phi0_mm, grid_step_mm)
print(
    f"peak = {float(b.max()):.4f} (expected phi1*phi2/phi0^2 = "
    f"{phi1_mm * phi2_mm / phi0_mm**2:.4f})"
)
fig = fig02_removal_function(phi1_mm, phi2_mm, phi0_mm, grid_step_mm)
path = save_figure(fig, "fig02_removal_function", figures_dir)
