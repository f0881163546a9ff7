"""Conventional dwell-time IBF, the baseline: stage limits and motion, 1-D and 2-D
dwell maps, raster realisation, head-to-head rows. Imports core and maps.
"""

from .dwell1d import (
    StageLimits,
    acceleration_sweep,
    compare_processes,
    dwell_to_velocity,
    plan_motion,
    richardson_lucy_dwell,
    sinusoid_target_nm,
)
from .dwell2d import (
    ROW_COLUMNS,
    DwellClippedWarning,
    conventional_rows,
    dwell_time_2d,
    realise_raster,
    removal_operator,
    residual_metrics,
    rough_strip,
    spot_peak_rate_nm_s,
)

__all__ = [
    "DwellClippedWarning",
    "ROW_COLUMNS",
    "StageLimits",
    "acceleration_sweep",
    "compare_processes",
    "conventional_rows",
    "dwell_time_2d",
    "dwell_to_velocity",
    "plan_motion",
    "realise_raster",
    "removal_operator",
    "residual_metrics",
    "richardson_lucy_dwell",
    "rough_strip",
    "sinusoid_target_nm",
    "spot_peak_rate_nm_s",
]
