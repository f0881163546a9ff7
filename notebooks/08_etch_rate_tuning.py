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
# # Fine tuning of the maximum etch rate (paper sec. 5.2.2): fig. 11
#
# With the trajectories of case 1 fixed, the predicted map is $r_1 M_1 + r_2 M_2$, where
# $M_1$, $M_2$ are the two crossed programmings' removal maps at 1 nm/s (written by
# notebook 07). The RMSD of desired and predicted maps (no piston removed: it measures
# the overall-shift deviation) is therefore quadratic in $(r_1, r_2)$: we evaluate it
# directly on a grid and compare the grid's optimum with the closed-form 2 x 2
# least-squares solution. The paper reports lowlands along $r_1 + r_2 = 2.9$ nm/s and
# a best point (1.6, 1.3) nm/s with RMSD about 0.9 nm.
#
# The grid's range is derived, not guessed: it spans the programmed rates (1, 1) and the
# closed-form optimum with `pad_nm_s` on every side, so the optimum is always inside it
# and the grid is an independent check of the closed form (direct evaluation of the
# RMSD at every grid point).
#
# The two maps are nearly collinear (each is about half the desired map), so the
# lowlands are long and flat along $r_1 + r_2 \approx$ const and the exact optimum along
# them is set by the small differences between the two programmings' errors; it can
# lie at a negative (unphysical) rate, so the non-negative optimum is reported too.

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
maps_file = "maps_case1.nc"
pad_nm_s = 0.5
n_rates = 41

# %%
from pathlib import Path

import numpy as np
import pandas as pd

from vsibf.core import PAPER_ETCH_RATE_OPTIMUM, write_netcdf, write_table
from vsibf.figures import save_figure
from vsibf.figures.twod import fig11_etch_rate_tuning
from vsibf.pipeline import load_unit_maps
from vsibf.prediction import (
    etch_rate_axes,
    etch_rate_closed_form,
    etch_rate_grid,
    grid_quadratic_optimum,
)

desired, (m1, m2) = load_unit_maps(Path(tables_dir) / maps_file)
(cf1, cf2), cf_rmsd = etch_rate_closed_form(desired, [m1, m2])
rate1, rate2 = etch_rate_axes((cf1, cf2), pad_nm_s=pad_nm_s, n=n_rates)
grid = etch_rate_grid(desired, m1, m2, rate1, rate2)
(nn1, nn2), nn_rmsd = etch_rate_closed_form(desired, [m1, m2], nonnegative=True)
q1, q2, q_rmsd = grid_quadratic_optimum(grid)
i, j = np.unravel_index(int(np.argmin(grid.values)), grid.shape)
inside = 0 < i < n_rates - 1 and 0 < j < n_rates - 1
print(
    f"grid argmin ({rate1[i]:.3f}, {rate2[j]:.3f}) nm/s, RMSD {grid.values[i, j]:.4f} nm, inside "
    f"the grid: {inside}"
)
print(
    f"closed form ({cf1:.4f}, {cf2:.4f}) nm/s, RMSD {cf_rmsd:.4f} nm; quadratic fit of the grid "
    f"({q1:.4f}, {q2:.4f})"
)
rmsd_11 = float(etch_rate_grid(desired, m1, m2, [1.0], [1.0]).values[0, 0])
print(f"at the programmed rates (1, 1) nm/s: RMSD {rmsd_11:.4f} nm")

# %%
tab = grid.to_dataframe().reset_index()[["rate1_nm_s", "rate2_nm_s", "rmsd_nm"]]
write_table(tab, "etch_rate_tuning", tables_dir, float_decimals=5, formats=("csv",))
write_netcdf(grid.to_dataset(), Path(tables_dir) / "etch_rate_tuning.nc")
opt = pd.DataFrame(
    [
        {
            "source": "grid argmin",
            "rate1_nm_s": rate1[i],
            "rate2_nm_s": rate2[j],
            "rmsd_nm": float(grid.values[i, j]),
        },
        {"source": "grid quadratic fit", "rate1_nm_s": q1, "rate2_nm_s": q2, "rmsd_nm": q_rmsd},
        {
            "source": "closed form",
            "rate1_nm_s": float(cf1),
            "rate2_nm_s": float(cf2),
            "rmsd_nm": cf_rmsd,
        },
        {
            "source": "closed form, rates >= 0",
            "rate1_nm_s": float(nn1),
            "rate2_nm_s": float(nn2),
            "rmsd_nm": nn_rmsd,
        },
        {"source": "programmed", "rate1_nm_s": 1.0, "rate2_nm_s": 1.0, "rmsd_nm": rmsd_11},
        {"source": "paper", **PAPER_ETCH_RATE_OPTIMUM},
    ]
)
write_table(
    opt,
    "etch_rate_optimum",
    tables_dir,
    float_decimals=4,
    caption="Etch-rate optimum (nm/s) and RMSD (nm)",
)
opt

# %%
fig = fig11_etch_rate_tuning(
    grid,
    (float(cf1), float(cf2), cf_rmsd),
    (PAPER_ETCH_RATE_OPTIMUM["rate1_nm_s"], PAPER_ETCH_RATE_OPTIMUM["rate2_nm_s"]),
)
save_figure(fig, "fig11_etch_rate_tuning", figures_dir)
