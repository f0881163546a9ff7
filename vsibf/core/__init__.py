"""Core models and helpers used by every layer: removal function, etching time (eq. 4) and
its compiled Gaussian-sum kernels (:mod:`vsibf.core.kernels`), trapezoid kinematics (the one
motion model), machines, Table 1, the paper's published
numbers, input validation, atomic outputs and tables. Imports nothing else of vsibf.
"""

from .atomic import atomic_path, write_netcdf, write_text
from .etching import beam_scanning_velocity, etching_time, plateau_etching_time
from .machines import (
    NUDT_2025,
    NUDT_2025_MACHINE,
    PAPER_MACHINE,
    Machine,
    full_range_time_s,
    limits_full_range_in,
)
from .motion import (
    MachineLimits,
    MotorProgram,
    block_duration_s,
    block_speed_for_duration,
    chain_positions,
    fastest_move,
    fraction_trapezoid,
    max_rest_to_rest_distance,
    program_from_waypoints,
    shaped_trapezoid,
    trapezoid_distance,
    trapezoid_duration_s,
    trapezoid_phases,
    trapezoid_shape,
    trapezoid_time_s,
)
from .paper import PAPER_ETCH_RATE_OPTIMUM, PAPER_TABLE2
from .parameters import PAPER_CENTRE_MM, PAPER_PART_MM, TABLE1
from .removal import FOUR_LN2, GAUSS_AREA_PER_FWHM, normalized_removal_1d, normalized_removal_2d
from .tables import write_table
from .units import is_millimetres, length_scale_mm, length_scale_nm
from .validation import (
    as_float_array,
    check_choice,
    check_increasing,
    check_int,
    check_same_length,
    check_scalar,
)

__all__ = [
    "is_millimetres",
    "length_scale_mm",
    "length_scale_nm",
    "FOUR_LN2",
    "GAUSS_AREA_PER_FWHM",
    "MachineLimits",
    "MotorProgram",
    "Machine",
    "NUDT_2025",
    "NUDT_2025_MACHINE",
    "PAPER_MACHINE",
    "PAPER_ETCH_RATE_OPTIMUM",
    "PAPER_TABLE2",
    "PAPER_CENTRE_MM",
    "PAPER_PART_MM",
    "TABLE1",
    "as_float_array",
    "atomic_path",
    "beam_scanning_velocity",
    "block_duration_s",
    "block_speed_for_duration",
    "chain_positions",
    "check_choice",
    "check_increasing",
    "check_int",
    "check_same_length",
    "check_scalar",
    "etching_time",
    "fastest_move",
    "fraction_trapezoid",
    "full_range_time_s",
    "limits_full_range_in",
    "max_rest_to_rest_distance",
    "normalized_removal_1d",
    "normalized_removal_2d",
    "plateau_etching_time",
    "program_from_waypoints",
    "shaped_trapezoid",
    "trapezoid_distance",
    "trapezoid_duration_s",
    "trapezoid_phases",
    "trapezoid_shape",
    "trapezoid_time_s",
    "write_netcdf",
    "write_table",
    "write_text",
]
