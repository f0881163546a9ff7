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
# # 2-D head-to-head: variable spot against conventional dwell-time figuring
#
# The paper concludes that variable-spot IBF "is a promising alternative to the
# conventional IBF" but never runs conventional IBF in 2-D. Here both figure the same maps:
# the paper's surface (notebook 07's recipe, for the ensemble's `seeds` at its correlation
# length; seed 3 is notebook 07's map) and a measured-like 50 mm round mirror
# (notebook 11's stand-in, on a machine scaled to it). Variable spot: the paper's case 2 and
# our improved row. Conventional: a fixed spot of the same width (FWHM = W, the
# variable-spot machine's diaphragm fixed), its dwell map by
# `vsibf.conventional.dwell2d.dwell_time_2d` (`method`), realised as feed rates along a
# raster by a stage of limited speed and acceleration (the dwell floor that leaves the
# least residual, per stage). The stages run
# from slow (the paper's premise in its introduction and fig. 3: a stage that cannot follow
# the dwell map) to modern. Variable spot scans at its constant eq.-6 speed; the stage only
# steps between its lines. Both keep the beam on between lines: conventional's turnarounds
# etch, and so do variable spot's line changes (at each stage's limits, with the
# diaphragm's actual moves; `vsibf.pipeline.process.line_change_removal`).
#
# Surface families: the paper's Gaussian-autocorrelation recipe for `seeds`, and the
# power-law (fractal) family of notebook 10 for `power_law_seeds` (same RMS and PV).
# `vs_conventional_2d_medians.csv`: per stage and family, the median over the paper-recipe
# surfaces of variable spot's residual and time over conventional's, with bootstrap 95 %
# intervals (the ledger's C32).

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
stages_v_max_mm_s = [2.0, 20.0, 200.0]
stages_a_max_mm_s2 = [0.2, 2.0, 20.0]
dwell_floors_s = [0.0, 0.1, 0.2, 0.4]
method = "tikhonov"
cases = ["case 2", "improved"]
seeds = [3, 0, 1, 2]
power_law_seeds = [3, 0]
n_cells = None
length_mm = None
corr_length_mm = None
margin_mm = 30.0
centre_size_mm = None  # mm; None: the map's own, 0.8 x its side (240 mm on the paper's part)
max_iter = None
round_part = True
round_seed = 3
round_width_mm = 8.0
round_phi0_mm = 8.0
workers = 0

# %%
from IPython.display import display

from vsibf.conventional import StageLimits
from vsibf.core import NUDT_2025_MACHINE, PAPER_MACHINE, Machine, write_table
from vsibf.figures import save_figure
from vsibf.figures.judge import fig16_vs_conventional
from vsibf.judge import ensemble_surface, head_to_head, median_verdicts, verdicts
from vsibf.pipeline import (
    PAPER_SURFACE,
    cases_named,
    default_executor,
    synthetic_measured_map,
)
from vsibf.pipeline import case as f2

stages = [StageLimits(v, a) for v, a in zip(stages_v_max_mm_s, stages_a_max_mm_s2)]
opt = {} if max_iter is None else {"max_iter": max_iter}
paper_settings = f2.FiguringSettings.for_machine(
    PAPER_MACHINE, centre_size_mm=centre_size_mm, **opt
)
specs = cases_named(cases, margin_mm)
families = [("gaussian", "", seeds), ("power-law", ", power-law", power_law_seeds)]
maps = [
    (
        f"paper surface{tag} (seed {seed})",
        ensemble_surface(
            seed,
            corr_length_mm or PAPER_SURFACE["corr_length_mm"],
            n_cells=n_cells or PAPER_SURFACE["n_cells"],
            length_mm=length_mm or PAPER_SURFACE["length_mm"],
            family=family,
        ),
        specs,
        paper_settings,
    )
    for family, tag, family_seeds in families
    for seed in family_seeds
]
if round_part:
    round_machine = Machine(diaphragm=NUDT_2025_MACHINE, phi0_mm=round_phi0_mm)
    round_settings = f2.FiguringSettings.for_machine(round_machine, pad_mm=round_width_mm, **opt)
    part = synthetic_measured_map(round_seed)
    round_specs = [
        f2.CaseSpec(
            "belt, 2n=2, crossed", 2, round_width_mm, crossed=True, margin_mm=round_width_mm
        ),
        f2.CaseSpec(
            "deconvolution, 2n=2",
            2,
            round_width_mm,
            method="deconvolution",
            margin_mm=round_width_mm,
        ),
    ]
    maps.append(
        (
            f"round mirror {part.attrs['aperture_diameter_mm']:g} mm",
            part,
            round_specs,
            round_settings,
        )
    )

executor = default_executor(workers or None)
try:
    table = head_to_head(
        maps, stages, method=method, dwell_floors_s=dwell_floors_s, executor=executor
    )
finally:
    executor.shutdown()
write_table(table, "vs_conventional_2d", tables_dir, float_decimals=4)
v = verdicts(table)
write_table(v, "vs_conventional_2d_verdicts", tables_dir, float_decimals=4)
medians = median_verdicts(v)
write_table(medians, "vs_conventional_2d_medians", tables_dir, float_decimals=4)
display(medians)
save_figure(fig16_vs_conventional(table), "fig16_vs_conventional", figures_dir)
display(v)
