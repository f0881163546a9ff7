"""A case end to end: spec, run, Table 2, line jobs on any executor, case files, the
paper's cases, process time, measured parts. Imports core, maps, programming, line,
prediction.
"""

from .case import (
    TABLE2_COLUMNS,
    CaseResult,
    CaseSpec,
    FiguringSettings,
    desired_depth,
    programming_rmsd_grid,
    run_cases,
)
from .casefiles import load_unit_maps, save_case_maps
from .cases import (
    PAPER_SURFACE,
    case_by_name,
    cases_named,
    improved_cases,
    paper_cases,
    paper_surface,
)
from .linejobs import InlineExecutor, default_executor, default_workers
from .measured import (
    measured_maps,
    measured_table,
    moves_table,
    programs_table,
    synthetic_measured_map,
)
from .process import (
    DEFAULT_STEP_ACCEL_MM_S2,
    ScheduledLine,
    add_time_columns,
    line_schedule,
    process_time,
    result_limits,
    time_columns,
)

__all__ = [
    "CaseResult",
    "CaseSpec",
    "DEFAULT_STEP_ACCEL_MM_S2",
    "FiguringSettings",
    "InlineExecutor",
    "PAPER_SURFACE",
    "ScheduledLine",
    "TABLE2_COLUMNS",
    "add_time_columns",
    "case_by_name",
    "cases_named",
    "default_executor",
    "default_workers",
    "desired_depth",
    "improved_cases",
    "line_schedule",
    "load_unit_maps",
    "measured_maps",
    "measured_table",
    "moves_table",
    "paper_cases",
    "paper_surface",
    "process_time",
    "programming_rmsd_grid",
    "programs_table",
    "result_limits",
    "run_cases",
    "save_case_maps",
    "synthetic_measured_map",
    "time_columns",
]
