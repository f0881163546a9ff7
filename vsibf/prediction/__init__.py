"""Prediction: the removal of a set of line trajectories (the prediction sum) and
etch-rate fine tuning. Imports core, maps and programming.
"""

from .etchrate import etch_rate_axes, etch_rate_closed_form, etch_rate_grid, grid_quadratic_optimum
from .predict import (
    SampledLine,
    SampledTrajectory,
    line_etching_profile,
    predict_programming,
    predicted_map,
)

__all__ = [
    "SampledLine",
    "SampledTrajectory",
    "etch_rate_axes",
    "etch_rate_closed_form",
    "etch_rate_grid",
    "grid_quadratic_optimum",
    "line_etching_profile",
    "predict_programming",
    "predicted_map",
]
