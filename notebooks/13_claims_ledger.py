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
# compendium measured, a bootstrap 95 % interval over the seeds (`ci_low`, `ci_high`, `n`)
# and a verdict (`reproduced`, `partly`, `not reproduced`, `undecided` when the interval
# straddles a threshold, `not testable`), decided by the rule in the `rule` column
# (`vsibf.judge.claims`). Every rule is applied the same way on every surface of the
# robustness ensemble (notebook 10: every surface family and correlation length); all of
# them are in `claims_by_surface.csv`. The headline verdict of an ensemble claim is its
# verdict on the surface most consistent with Table 2 (column `surface` says which and why);
# `elsewhere` lists the others. `robust_to_noise` says whether the verdict survives the
# numbers behind it moving by the verify command's measured noise (residuals 8 %, times
# 0.2 %, rates 10 %). `note`: case 3's margin and its unexplained residual gap.
# `evidence` names the table that backs each number. The README's "Results next to the
# paper" is this table.

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"

# %%
from vsibf.core import write_table
from vsibf.judge import build_claims, verdict_counts

claims, by_surface = build_claims(tables_dir)
write_table(claims, "claims", tables_dir, float_decimals=3, caption="Claims ledger")
write_table(by_surface, "claims_by_surface", tables_dir, float_decimals=4, formats=("csv",))
print(verdict_counts(claims))
claims
