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

# %%

# %% [markdown]
# # The claims ledger: the paper's results and conclusions, and what holds
#
# Every quantitative result and conclusion of the paper's sections 4-6, next to what the
# compendium measured and a verdict (`reproduced`, `partly`, `not reproduced`,
# `not testable`) decided by the rules in `vsibf.judge.claims` from the robustness ensemble
# (notebook 10), not from one seed. `evidence` names the table that backs each number.
# The README's "Results next to the paper" is this table.

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"

# %%
from vsibf.core import write_table
from vsibf.judge import build_claims, verdict_counts

claims = build_claims(tables_dir)
write_table(claims, "claims", tables_dir, float_decimals=3, caption="Claims ledger")
print(verdict_counts(claims))
claims
