"""Judging the paper: the ensemble over surfaces, the claims ledger and the 2-D
head-to-head. Imports everything above, nothing of figures, hardware or compendium.
"""

from .claims import build_claims, claims_by_surface, verdict_counts, verdict_flips
from .ensemble import (
    EnsembleLogError,
    EnsembleMemberError,
    best_matching,
    ensemble_setup,
    ensemble_surface,
    error_budget_table,
    margin_time_table,
    paper_consistency,
    run_ensemble,
    run_member,
    same_surface_ratio,
    summarise,
)
from .headtohead import (
    COLUMNS,
    head_to_head,
    median_verdicts,
    surface_rows,
    variable_spot_rows,
    verdicts,
)
from .planner import PLAN_COLUMNS, PartPlan, candidate_specs, pareto_mask, plan_part

__all__ = [
    "COLUMNS",
    "EnsembleLogError",
    "EnsembleMemberError",
    "PLAN_COLUMNS",
    "PartPlan",
    "best_matching",
    "build_claims",
    "candidate_specs",
    "claims_by_surface",
    "ensemble_setup",
    "ensemble_surface",
    "error_budget_table",
    "head_to_head",
    "margin_time_table",
    "median_verdicts",
    "paper_consistency",
    "pareto_mask",
    "plan_part",
    "run_ensemble",
    "run_member",
    "same_surface_ratio",
    "summarise",
    "surface_rows",
    "variable_spot_rows",
    "verdict_counts",
    "verdict_flips",
    "verdicts",
]
