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
# # Table 1 — simulation parameters
#
# Written from `vsibf.core.parameters.TABLE1`, the object every model and notebook takes its
# defaults from (not a typed copy of the paper). The last row, the smallest aperture,
# is our documented choice: the paper leaves it open.

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"

# %%
import pandas as pd

from vsibf.core import TABLE1, write_table

table1 = pd.DataFrame(TABLE1.rows())
table1["value"] = [
    f"{v:g}" if not float(v).is_integer() or v < 1 else f"{v:.0f}" for v in table1["value"]
]
written = write_table(
    table1, "table1_parameters", tables_dir, caption="Simulation parameters (paper Table 1)"
)
table1
