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
# # Robustness of Table 2: many surfaces, several correlation lengths (judging the paper)
#
# Table 2 of the paper rests on one surface, whose correlation length the paper does not
# give; ours (notebook 07) on seed 3 with a 50 mm correlation length. Here every member of
# an ensemble of surfaces (`seeds` x `corr_lengths_mm`, each drawn with notebook 07's recipe:
# RSG surface, 300 x 300 mm at 1 mm, RMS 12.9 nm, PV 60 nm) goes through the same pipeline
# for the paper's three cases and our best improved row. Outputs: every member's Table 2
# row with its scan and process times and error budget, a summary per case and correlation
# length, how consistent the paper's Table 2 is with each correlation length, the error
# budget, figs 13 and 14, and the improved row against the paper's method on the same
# surfaces. Members are appended to `build/ensemble/ensemble_rows.csv` as they finish; an
# interrupted run resumes there.
#
# PV: the RMS is exact and a monotone cubic stretch of the tails makes PV/RMS exact; for
# seeds whose natural PV/RMS is too high for a monotone cubic (short correlation lengths) a
# monotone `asinh` compression is used instead (column `pv_method`).
#
# Surface families: `gaussian` (the paper's RSG recipe, Gaussian autocorrelation) and
# `power-law` (a fractal ABC spectrum with the NIF optics' 1-D PSD slope 1.55, the
# correlation length being its roll-off; `vsibf.maps.surface.power_law_surface`), both with
# the paper's RMS and PV (column `surface_family`).
#
# Size: the first `n_seeds` of `seeds` at every correlation length and family: 16 x 5 x 2 =
# 160 members. A member costs about 4 s on one core here (seed 3, 50 mm, 3.85-4.00 s;
# `benchmarks/bench_member.py`), 1.77x less than with scipy's trf as the line solver in the
# same process (the compiled `"lm"` of `vsibf.line.lm` is the default since issue 19);
# members run whole on the pool, two at a time on two cores (`benchmarks/bench_ensemble.py`).
# In a fresh clone the 160 members took 468 s of this notebook and `make reproduce` 11 min
# 50 s in all. A smaller ensemble: `-p n_seeds=8`; the log resumes, so a run can go in
# pieces, and `vsibf.judge.ensemble.run_ensemble` takes any `concurrent.futures` executor
# (e.g. a dask.distributed client's) to run it on a cluster. The ledger's bootstrap
# intervals show what 16 seeds can and cannot decide (`undecided`).
#
# Line changes with the beam on: every member row also carries the residual with the
# removal of the beam during the line changes (`*_beam_on_nm`, `line_change_peak_nm`;
# `vsibf.pipeline.process.line_change_removal`). Case 3's margin: its scan time with a
# 20 mm and a 30 mm margin over the Gaussian surfaces (`case3_margin_time.csv`), and on the
# reference surface its residual at both margins (the residual gap to the paper stays
# unexplained by the margin).
#
# `None` surface parameters take the paper recipe (`vsibf.pipeline.cases.PAPER_SURFACE`, the values
# of notebook 07).

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
seeds = [3, 0, 1, 2, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
n_seeds = 16
surface_families = ["gaussian", "power-law"]
corr_lengths_mm = [30.0, 50.0, 75.0, 100.0, 150.0]
case3_margins_mm = [20.0, 30.0]
cases = ["case 1", "case 2", "case 3", "improved"]  # "improved": vsibf.pipeline.cases.BEST_IMPROVED
reference_seed = 3
reference_corr_length_mm = 50.0
n_cells = None
length_mm = None
margin_mm = 30.0
centre_size_mm = None  # mm; None: the map's own, 0.8 x its side (240 mm on the paper's part)
max_iter = None
workers = 0

# %%
import dataclasses
from pathlib import Path

import pandas as pd
from IPython.display import display

from vsibf.core import PAPER_TABLE2, write_table
from vsibf.figures import save_figure
from vsibf.figures.judge import fig13_robustness, fig14_error_budget
from vsibf.judge import (
    best_matching,
    ensemble_setup,
    ensemble_surface,
    error_budget_table,
    margin_time_table,
    paper_consistency,
    run_ensemble,
    same_surface_ratio,
    summarise,
)
from vsibf.pipeline import case as f2
from vsibf.pipeline import default_executor

member_seeds = seeds[:n_seeds]
specs, settings, surface_kwargs = ensemble_setup(
    cases,
    margin_mm=margin_mm,
    centre_size_mm=centre_size_mm,
    max_iter=max_iter,
    n_cells=n_cells,
    length_mm=length_mm,
)
log_path = Path(tables_dir).parent / "build" / "ensemble" / "ensemble_rows.csv"
executor = default_executor(workers or None)
try:
    rows = run_ensemble(
        member_seeds,
        corr_lengths_mm,
        specs,
        settings,
        log_path=log_path,
        surface_kwargs=surface_kwargs,
        executor=executor,
        surface_families=surface_families,
    )
finally:
    executor.shutdown()

# %% [markdown]
# ## Every member, and the summary per case and correlation length

# %%
write_table(rows, "table2_ensemble", tables_dir, float_decimals=3, formats=("csv",))
summary = summarise(rows)
write_table(summary, "table2_ensemble_summary", tables_dir, float_decimals=4, formats=("csv", "md"))
display(summary[summary["quantity"] == "rms_centre_nm"])

# %% [markdown]
# ## Which surface did the paper use?

# %%
consistency = paper_consistency(rows)
write_table(consistency, "paper_consistency", tables_dir, float_decimals=3)
for family in surface_families:
    best_cl, score, resisting, resisting_fraction = best_matching(consistency, family)
    print(
        f"{family}: best matching correlation length {best_cl:g} mm (mean fraction of members "
        f"within 25 % of the paper's numbers: {score:.2f}); the number that resists most: "
        f"{resisting} (at best {resisting_fraction:.2f} of the members within 25 %)"
    )

# %% [markdown]
# ## Error budget and fig. 14; fig. 13

# %%
budget = error_budget_table(rows, seed=reference_seed, corr_length_mm=reference_corr_length_mm)
write_table(budget, "error_budget", tables_dir, float_decimals=3)
save_figure(fig14_error_budget(budget), "fig14_error_budget", figures_dir)
save_figure(fig13_robustness(summary, PAPER_TABLE2), "fig13_robustness", figures_dir)

# %% [markdown]
# ## The improved programming against the paper's method, on the same surfaces

# %%
improved = [s.name for s in specs if s.name not in PAPER_TABLE2]
same = pd.DataFrame(
    [
        {
            "surface_family": family,
            "improved": name,
            "reference": "case 2",
            **same_surface_ratio(rows[rows["surface_family"] == family], name, "case 2"),
        }
        for family in surface_families
        for name in improved
    ]
)
write_table(same, "improved_vs_paper_method", tables_dir, float_decimals=3)
same

# %% [markdown]
# ## Case 3: the margin's effect on its time, and on its residual
#
# The paper's case 3 takes 791.2 min, 3.58x case 2's 221 min. Its time is set by the line
# length (the part plus two margins) and the eq.-6 speed; the 30 mm margin of the other
# cases is a modelling choice. Times over the Gaussian surfaces (programming and speeds
# only, no optimisation needed); on the reference surface also the residual of a full run.

# %%
by_name = {s.name: s for s in specs}
c3, c2 = by_name["case 3"], by_name["case 2"]
ref_rows = rows[
    (rows["surface_family"] == "gaussian")
    & (rows["seed"] == reference_seed)
    & (rows["corr_length_mm"] == reference_corr_length_mm)
].set_index("case")
z_ref = ensemble_surface(reference_seed, reference_corr_length_mm, **surface_kwargs)
ref_rms = []
executor = default_executor(workers or None)
try:
    margins = margin_time_table(
        member_seeds,
        corr_lengths_mm,
        c3,
        c2,
        settings,
        case3_margins_mm,
        surface_kwargs=surface_kwargs,
        executor=executor,
    )
    for m in case3_margins_mm:
        if m == c3.margin_mm and "case 3" in ref_rows.index:
            ref_rms.append(float(ref_rows.loc["case 3", "rms_centre_nm"]))
            continue
        res = f2.run_case(
            z_ref, dataclasses.replace(c3, margin_mm=m), settings, executor=executor, progress=False
        )
        ref_rms.append(res.metrics()["rms_centre_nm"])
finally:
    executor.shutdown()
margins["reference_surface"] = f"seed {reference_seed}, cl {reference_corr_length_mm:g} mm"
margins["reference_rms_centre_nm"] = ref_rms
margins["paper_scan_time_min"] = PAPER_TABLE2["case 3"]["total_time_min"]
margins["paper_rms_centre_nm"] = PAPER_TABLE2["case 3"]["rms_centre_nm"]
write_table(margins, "case3_margin_time", tables_dir, float_decimals=3)
margins
