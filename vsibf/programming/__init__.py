"""Scan path programming (paper sec. 4.1): raster, layers, belt-like surfaces,
superposition, crossing, and the bounded deconvolution. Imports core and maps.
"""

from .scan import (
    DEFAULT_MARGIN_MM,
    DEFAULT_REGULARIZATION,
    Programming,
    belt_maps,
    check_case_geometry,
    check_layers,
    profile_extremes,
    program,
    program_deconvolution,
    programmed_map,
    programming_rmsd,
    raster,
    superpose_lines,
)

__all__ = [
    "DEFAULT_MARGIN_MM",
    "DEFAULT_REGULARIZATION",
    "Programming",
    "belt_maps",
    "check_case_geometry",
    "check_layers",
    "profile_extremes",
    "program",
    "program_deconvolution",
    "programmed_map",
    "programming_rmsd",
    "raster",
    "superpose_lines",
]
