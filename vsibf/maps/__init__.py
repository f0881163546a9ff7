"""Maps: grids (``x1``/``x2`` in mm, one unit parser), clear apertures, metrics, random
surfaces and readers of measured files. Imports :mod:`vsibf.core` only.
"""

from .aperture import (
    APERTURE_COORD,
    DEFAULT_EXTENSION,
    EXTENSION_METHODS,
    aperture_bounds,
    aperture_mask,
    circular_mask,
    extend_map,
    is_full,
    map_aperture,
    map_values,
    masked,
    remove_piston_tilt,
)
from .grid import (
    cell_edges,
    make_map,
    map_coords,
    mask_coord,
    part_extent,
    rotate_quarter,
    unrotate_quarter,
)
from .io import read_surface, write_mat_surface
from .metrics import centre_mask, pv, region_masks, rms, surface_metrics
from .surface import masked_rough_surface, random_rough_surface

__all__ = [
    "APERTURE_COORD",
    "DEFAULT_EXTENSION",
    "EXTENSION_METHODS",
    "aperture_bounds",
    "aperture_mask",
    "cell_edges",
    "centre_mask",
    "circular_mask",
    "extend_map",
    "is_full",
    "make_map",
    "map_aperture",
    "map_coords",
    "map_values",
    "mask_coord",
    "masked",
    "masked_rough_surface",
    "part_extent",
    "pv",
    "random_rough_surface",
    "read_surface",
    "region_masks",
    "remove_piston_tilt",
    "rms",
    "rotate_quarter",
    "surface_metrics",
    "unrotate_quarter",
    "write_mat_surface",
]
