"""Process time of a 2-D case: the scan itself plus what happens between lines.

The paper's total time is the scan time, ``sum over lines of path_length / v_scan``.  A
machine also has to get from one line to the next, and two motions happen there:

* the **transverse step** of the stage from the end of line ``i`` to the start of line
  ``i+1``: the raster pitch ``W/(2n)`` (boustrophedon lines end and start on the same side),
  a rest-to-rest trapezoid at the stage's limits;
* the **diaphragm** moving from the last aperture of line ``i`` to the first aperture of line
  ``i+1``: a rest-to-rest trapezoid at the motor's limits (``MachineLimits``; up to ~75 s
  for the full 3-36 mm range at Table 1's 0.6 mm/s and 0.03 mm/s^2).

Both run at once, so a line change takes the longer of the two.  Between the two
programmings of a crossed case the workpiece is turned a quarter turn; the stage then moves
from where the last line ended to where the first line of the turned raster starts
(distance in the workpiece frame); the turn itself is not modelled (no figure is known).

The stage the paper's machine steps with is not given.  Default: the stage steps at the
scan speed of the next line (the only speed the paper's machine is known to run at) and
accelerates at ``DEFAULT_STEP_ACCEL_MM_S2``; both are parameters.  Setting up the first
line (aperture and position before the beam is switched on) is not counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.motion import fastest_move, trapezoid_duration_s
from ..core.validation import check_scalar
from ..maps.grid import map_coords, part_extent

#: Stage acceleration for line changes, mm/s^2 (a modest stage; see the module docstring).
DEFAULT_STEP_ACCEL_MM_S2 = 2.0


@dataclass(frozen=True)
class ProcessTime:
    """Scan and line-change times of one case, s.

    Attributes
    ----------
    scan_s : float
        ``sum(path_length / v_scan)`` (the paper's total time).
    step_s, diaphragm_s : numpy.ndarray
        Per line change: the stage's and the diaphragm's move durations.
    change_s : numpy.ndarray
        Per line change: ``max(step, diaphragm)`` (the two run at once).
    """

    scan_s: float
    step_s: np.ndarray
    diaphragm_s: np.ndarray
    change_s: np.ndarray

    @property
    def process_s(self) -> float:
        """Scan plus every line change, s."""
        return float(self.scan_s + self.change_s.sum())

    @property
    def scan_min(self) -> float:
        return self.scan_s / 60.0

    @property
    def process_min(self) -> float:
        return self.process_s / 60.0


def _stage_time_s(distance_mm: float, speed_mm_s: float, accel_mm_s2: float) -> float:
    return float(trapezoid_duration_s(distance_mm, speed_mm_s, accel_mm_s2))


def _workpiece_point(x1: float, x2: float, rotated: bool, lo1: float, hi1: float) -> np.ndarray:
    """A raster point of a programming's frame in the workpiece frame (mm)."""
    # The turned frame has u1 = x2 and u2 = (lo1 + hi1) - x1 (vsibf.maps.grid.rotate_quarter).
    return np.array([(lo1 + hi1) - x2, x1]) if rotated else np.array([x1, x2])


def process_time(
    result,
    *,
    step_speed_mm_s: float | None = None,
    step_accel_mm_s2: float = DEFAULT_STEP_ACCEL_MM_S2,
) -> ProcessTime:
    """Scan and line-change times of a :class:`vsibf.pipeline.case.CaseResult`.

    Parameters
    ----------
    result : CaseResult
        A finished case (its programmings, trajectories and scan speeds are used).
    step_speed_mm_s : float, optional
        Stage speed for line changes, mm/s; ``None``: the next line's scan speed.
    step_accel_mm_s2 : float
        Stage acceleration for line changes, mm/s^2.
    """
    if step_speed_mm_s is not None:
        check_scalar("step_speed_mm_s", step_speed_mm_s, lo=0, lo_open=True)
    check_scalar("step_accel_mm_s2", step_accel_mm_s2, lo=0, lo_open=True)
    limits = result.limits or getattr(result.trajectories[0][0], "limits", None)
    if limits is None:
        raise ValueError(
            "result carries no MachineLimits (result.limits): cannot time the diaphragm"
        )
    x1, _ = map_coords(result.desired)
    lo1, hi1 = part_extent(x1)
    # Lines in machining order: programming by programming, each in raster order.
    order = []
    for prog, trajs, speeds in zip(result.programmings, result.trajectories, result.v_scan_mm_s):
        for ln, tr, v in zip(prog.path.lines, trajs, speeds):
            start = _workpiece_point(ln.start_mm, ln.center_mm, prog.rotated, lo1, hi1)
            end = _workpiece_point(ln.end_mm, ln.center_mm, prog.rotated, lo1, hi1)
            order.append((start, end, float(tr.phi1_mm[0]), float(tr.phi1_mm[-1]), float(v)))
    scan = float(sum(np.linalg.norm(e - s) / v for s, e, _, _, v in order))
    step, dia = [], []
    for (_, end, _, phi_end, _), (start, _, phi_start, _, v_next) in zip(order[:-1], order[1:]):
        speed = v_next if step_speed_mm_s is None else step_speed_mm_s
        step.append(_stage_time_s(float(np.linalg.norm(start - end)), speed, step_accel_mm_s2))
        move = fastest_move(0.0, 0.0, (phi_start - phi_end) / limits.mm_per_step, limits)
        dia.append(move.move_time_s)
    step_a, dia_a = np.asarray(step), np.asarray(dia)
    return ProcessTime(scan, step_a, dia_a, np.maximum(step_a, dia_a))


def time_columns(result, **kwargs) -> dict[str, float]:
    """``{"scan_time_min": ..., "process_time_min": ...}`` of a case (see :func:`process_time`)."""
    t = process_time(result, **kwargs)
    return {"scan_time_min": t.scan_min, "process_time_min": t.process_min}


def add_time_columns(table, results, **kwargs):
    """Table 2 (``vsibf.pipeline.case.table2``) with each case's scan and process times, min."""
    out = table.copy()
    cols = [time_columns(r, **kwargs) for r in results]
    for key in ("scan_time_min", "process_time_min"):
        out[key] = [c[key] for c in cols]
    return out
