"""One line's diaphragm trajectory: S-curve targets and division points, the line problem,
the paper's pattern search and the solvers (:func:`optimize_line`). Imports core only.
"""

from .handset import (
    FixedSpotLine,
    HandSetLine,
    fixed_spot_line,
    hand_set_line,
    headless,
    removal_until,
)
from .patternsearch import PatternSearchResult, pattern_search
from .problem import DivisionOptions, LineProblem, line_problem
from .scurve import division_points, target_spline
from .solve import LineTrajectory, UnreachableTargetWarning, aperture_guess_mm, optimize_line
from .targets import demo_quality_table, demo_targets, fig5_demo_target, planted_target
from .warmup import warm_compiled_kernels

__all__ = [
    "DivisionOptions",
    "FixedSpotLine",
    "HandSetLine",
    "LineProblem",
    "LineTrajectory",
    "PatternSearchResult",
    "UnreachableTargetWarning",
    "aperture_guess_mm",
    "demo_quality_table",
    "demo_targets",
    "division_points",
    "fig5_demo_target",
    "fixed_spot_line",
    "hand_set_line",
    "headless",
    "line_problem",
    "optimize_line",
    "pattern_search",
    "planted_target",
    "removal_until",
    "target_spline",
    "warm_compiled_kernels",
]
