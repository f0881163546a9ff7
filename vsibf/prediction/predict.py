"""Prediction of a 2-D removal map from the lines' trajectories (paper sec. 5.2).

A line at ``x2 = c`` scanned along ``x1`` with aperture ``phi1(t)`` and fixed ``phi2 = W``
removes ``r_etch * T(x1) * exp(-4 ln2 ((x2 - c)/W)**2)`` (nm), where ``T`` (s) is the
line's eq.-4 etching time computed from its trajectory on the part's cells.  Eq. 2
factorises at every instant and ``s2`` is constant along a line, so this separable form
is the exact time integral of eq. 2.  Crossed lines are predicted in the turned frame and
turned back onto the workpiece's exact coordinates (:meth:`Programming.to_workpiece`: a
quarter turn and back rounds coordinates that are not binary fractions, e.g. a 0.52 mm
pitch, in the last bits, and xarray would then drop the misaligned rows when the maps
are added).

Anything with a sampled beam trajectory (:class:`SampledTrajectory`: ``t_s``,
``center_mm``, ``phi1_mm``) can be predicted; :class:`vsibf.line.solve.LineTrajectory`
is one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import xarray as xr

from ..core.etching import DEFAULT_CUTOFF_FWHM, etching_time
from ..core.validation import as_float_array, check_increasing, check_same_length
from ..maps.grid import map_coords
from ..programming.scan import Programming, superpose_lines


@runtime_checkable
class SampledTrajectory(Protocol):
    """A line's beam trajectory sampled in time: what the prediction needs.

    Attributes
    ----------
    t_s : numpy.ndarray
        Strictly increasing sample times, s.
    center_mm : numpy.ndarray
        Beam centre along the line at ``t_s``, mm.
    phi1_mm : numpy.ndarray
        Variable aperture (FWHM along the line) at ``t_s``, mm.
    """

    t_s: np.ndarray
    center_mm: np.ndarray
    phi1_mm: np.ndarray


@dataclass(frozen=True)
class SampledLine:
    """The smallest :class:`SampledTrajectory`: a line's samples and nothing else.

    For trajectories that did not come from :func:`vsibf.line.solve.solve` (a log of a
    machine run, another planner).  Times in s, positions and apertures in mm;
    ``rmsd_s`` is the line's etching-time RMSD against its target if known (s).
    """

    t_s: np.ndarray
    center_mm: np.ndarray
    phi1_mm: np.ndarray
    rmsd_s: float = float("nan")

    def __post_init__(self) -> None:
        t = as_float_array("t_s", self.t_s, ndim=1)
        c = as_float_array("center_mm", self.center_mm, ndim=1)
        p = as_float_array("phi1_mm", self.phi1_mm, ndim=1)
        check_same_length(t_s=t, center_mm=c, phi1_mm=p)
        check_increasing("t_s", t)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "center_mm", c)
        object.__setattr__(self, "phi1_mm", p)


def line_etching_profile(
    traj: SampledTrajectory, s_mm: np.ndarray, phi2_mm: float, phi0_mm: float
) -> np.ndarray:
    """Eq.-4 etching time (s) of a line's trajectory on ``s_mm`` (mm)."""
    return etching_time(s_mm, traj.t_s, traj.center_mm, traj.phi1_mm, phi2=phi2_mm, phi0=phi0_mm)


def _line_profile(traj, s_mm: np.ndarray, phi2_mm: float, phi0_mm: float) -> np.ndarray:
    """:func:`line_etching_profile`, or the one the trajectory carries when it was computed
    by the same call: on the same grid with the same apertures and cutoff (a line's
    :class:`vsibf.line.solve.LineTrajectory`; the equalities are of identical inputs, so
    the values are the same bits; computing it again cost 7 % of an ensemble member)."""
    own = getattr(traj, "etching_time_s", None)
    if (
        own is not None
        and getattr(traj, "cutoff_fwhm", None) == DEFAULT_CUTOFF_FWHM
        and getattr(traj, "phi2_mm", None) == phi2_mm
        and getattr(traj, "phi0_mm", None) == phi0_mm
        and np.array_equal(getattr(traj, "s_mm", ()), s_mm)
    ):
        return np.asarray(own, dtype=float)
    return line_etching_profile(traj, s_mm, phi2_mm, phi0_mm)


def predict_programming(
    prog: Programming, trajectories: Sequence[SampledTrajectory], phi0_mm: float
) -> xr.DataArray:
    """Removal (nm) of one programming's lines at unit etch rate (1 nm/s), workpiece frame.

    ``sum_j T_j(x1) exp(-4 ln2 ((x2-c_j)/W)^2)`` with ``T_j`` from each trajectory, on
    the workpiece's exact coordinates, with the ``aperture`` coordinate of a masked map.
    """
    if len(trajectories) != len(prog.path.lines):
        raise ValueError(
            f"need one trajectory per line ({len(prog.path.lines)}), got {len(trajectories)}"
        )
    x1, x2 = map_coords(prog.depth)
    T = np.array([_line_profile(tr, x1, prog.path.width_mm, phi0_mm) for tr in trajectories])
    return prog.to_workpiece(superpose_lines(T, x2, prog.path, 1.0), "removal_unit_rate_nm")


def predicted_map(unit_maps: Sequence[xr.DataArray], rates_nm_s: Sequence[float]) -> xr.DataArray:
    """Predicted removal (nm): ``sum_p rate_p * M_p`` of the unit-rate maps ``M_p`` (nm at 1 nm/s).

    The one place the programmings' maps are combined (a run, a fine tuning, a refit).
    """
    rates = np.asarray(rates_nm_s, dtype=float)
    if rates.ndim != 1 or rates.size != len(unit_maps) or rates.size == 0:
        raise ValueError(
            f"rates_nm_s must hold one rate per unit map ({len(unit_maps)}), got {rates_nm_s!r}"
        )
    pred = sum((r * m for r, m in zip(rates[1:], unit_maps[1:])), rates[0] * unit_maps[0])
    pred.name, pred.attrs = "predicted_nm", {"units": "nm"}
    return pred


__all__ = [
    "SampledLine",
    "SampledTrajectory",
    "line_etching_profile",
    "predict_programming",
    "predicted_map",
]
