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
# # Fig. 1 — IBF with the variable diaphragm
#
# A teaching schematic of the variable diaphragm: two shutter pairs (S11/S12 moving,
# driven by one linear motor; S21/S22 temporarily fixed) collimate the round ion beam
# into a rectangle $\Phi_1 \times \Phi_2$, with $\Phi = kD$ (paper eq. 1).
# Turn the apertures below and rerun to see the rectangle change.

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
phi1_mm = 18.0
phi2_mm = 24.0
phi0_mm = 36.0

# %%
from vsibf.figures import save_figure
from vsibf.figures.schematic import fig01_ibf_diaphragm

fig = fig01_ibf_diaphragm(phi1_mm=phi1_mm, phi2_mm=phi2_mm, phi0_mm=phi0_mm)
path = save_figure(fig, "fig01_ibf_diaphragm", figures_dir)
print(path.name)
