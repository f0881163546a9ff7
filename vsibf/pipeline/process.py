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

The beam stays on during a line change
--------------------------------------
The paper's machine has no shutter: while the stage steps to the next line and the
diaphragm moves to that line's first aperture (10-13 s per change at Table 1's limits), the
beam keeps etching, ``margin_mm`` outside the part's edge along ``x1`` at the apertures the
lines end and start with.  :func:`line_change_removal` integrates eq. 2 over every change
with the actual histories: the stage's trapezoid from the end of line ``i`` to the start of
line ``i+1`` (then at rest there until the diaphragm arrives) and the diaphragm's trapezoid
from line ``i``'s last aperture to line ``i+1``'s first (then at rest), ``phi2 = W``, at the
programming's etch rate.  This removal is *modelled, not compensated* (the paper's planning
ignores it; so does ours): :func:`beam_on_metrics` gives the residual it leaves.  It adds no
time (it happens during the line changes, which :func:`process_time` already counts).  The
move between the two programmings of a crossed case (the quarter turn) is taken with the
beam off.  Conventional figuring is treated alike: its raster's turnarounds etch too
(:func:`vsibf.conventional.dwell2d.realise_raster`, ``shutter=False``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..core.motion import fastest_move, trapezoid_distance, trapezoid_duration_s
from ..core.removal import FOUR_LN2
from ..core.validation import check_scalar
from ..maps.grid import map_coords, part_extent
from .case import build_programmings, scan_speeds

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


@dataclass(frozen=True)
class ScheduledLine:
    """One line of a case in machining order, in the workpiece frame.

    Attributes
    ----------
    order : int
        Position in machining order (0 first).
    programming : int
        1, or 2 for the crossed (quarter-turned) programming.
    rotated : bool
        The programming's frame is turned a quarter turn from the workpiece's.
    line : int
        The line's index in its programming's raster.
    start_mm, end_mm : numpy.ndarray
        Beam centre ``(x1, x2)`` at the line's start and end, mm (workpiece frame).
    phi1_start_mm, phi1_end_mm : float
        The planned aperture at the start and end of the line, mm.
    v_scan_mm_s : float
        The stage's constant scan speed along the line, mm/s.
    trajectory : object
        The line's trajectory (``t_s``, ``center_mm``, ``phi1_mm``, ``program``, ...).
    """

    order: int
    programming: int
    rotated: bool
    line: int
    start_mm: np.ndarray
    end_mm: np.ndarray
    phi1_start_mm: float
    phi1_end_mm: float
    v_scan_mm_s: float
    trajectory: object

    @property
    def scan_s(self) -> float:
        """Duration of the constant-speed scan, s."""
        return float(np.linalg.norm(self.end_mm - self.start_mm)) / self.v_scan_mm_s


def line_schedule(result) -> list[ScheduledLine]:
    """Every line of a :class:`vsibf.pipeline.case.CaseResult` in machining order.

    Programming by programming, each in raster order (boustrophedon); positions in the
    workpiece frame (mm), so consecutive lines give the stage's line-change moves.
    """
    x1, _ = map_coords(result.desired)
    lo1, hi1 = part_extent(x1)
    out = []
    for pi, (prog, trajs, speeds) in enumerate(
        zip(result.programmings, result.trajectories, result.v_scan_mm_s), 1
    ):
        for ln, tr, v in zip(prog.path.lines, trajs, speeds):
            out.append(
                ScheduledLine(
                    order=len(out),
                    programming=pi,
                    rotated=bool(prog.rotated),
                    line=int(ln.index),
                    start_mm=_workpiece_point(ln.start_mm, ln.center_mm, prog.rotated, lo1, hi1),
                    end_mm=_workpiece_point(ln.end_mm, ln.center_mm, prog.rotated, lo1, hi1),
                    phi1_start_mm=float(tr.phi1_mm[0]),
                    phi1_end_mm=float(tr.phi1_mm[-1]),
                    v_scan_mm_s=float(v),
                    trajectory=tr,
                )
            )
    return out


def result_limits(result):
    """The diaphragm's :class:`vsibf.core.MachineLimits` a case was optimised with."""
    limits = result.limits or getattr(result.trajectories[0][0], "limits", None)
    if limits is None:
        raise ValueError(
            "result carries no MachineLimits (result.limits): cannot time the diaphragm"
        )
    return limits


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
    limits = result_limits(result)
    order = [
        (ln.start_mm, ln.end_mm, ln.phi1_start_mm, ln.phi1_end_mm, ln.v_scan_mm_s)
        for ln in line_schedule(result)
    ]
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


#: Time step (s) of the line-change integration (the beam moves < 0.1 mm per step).
CHANGE_DT_S = 0.05
#: Half-width of the window the line-change removal is computed on, in FWHMs (exp(-36 ln 2)).
_CUT_FWHM = 3.0


def _gaussian_rows(x: np.ndarray, centre: np.ndarray, fwhm: np.ndarray) -> np.ndarray:
    return np.exp(-FOUR_LN2 * ((x[None, :] - centre[:, None]) / fwhm[:, None]) ** 2)


def line_change_removal(
    result,
    *,
    step_speed_mm_s: float | None = None,
    step_accel_mm_s2: float = DEFAULT_STEP_ACCEL_MM_S2,
    dt_s: float = CHANGE_DT_S,
) -> xr.DataArray:
    """Removal (nm, workpiece frame) of the beam during the line changes (beam on).

    See the module docstring.  ``step_speed_mm_s`` and ``step_accel_mm_s2`` are the stage's
    (as :func:`process_time`); ``dt_s`` (s, > 0) the integration step.
    """
    if step_speed_mm_s is not None:
        check_scalar("step_speed_mm_s", step_speed_mm_s, lo=0, lo_open=True)
    check_scalar("step_accel_mm_s2", step_accel_mm_s2, lo=0, lo_open=True)
    check_scalar("dt_s", dt_s, lo=0, lo_open=True, hi=1.0)
    limits = result_limits(result)
    phi0 = float(limits.phi_max_mm)
    total = None
    for prog, trajs, speeds, rate in zip(
        result.programmings, result.trajectories, result.v_scan_mm_s, result.rates_nm_s
    ):
        x1, x2 = map_coords(prog.depth)
        w = float(prog.path.width_mm)
        out = np.zeros((x1.size, x2.size))
        lines = prog.path.lines
        for i in range(len(lines) - 1):
            a, b = lines[i], lines[i + 1]
            p_end, p_start = float(trajs[i].phi1_mm[-1]), float(trajs[i + 1].phi1_mm[0])
            d1, d2 = b.start_mm - a.end_mm, b.center_mm - a.center_mm
            dist = float(np.hypot(d1, d2))
            v = float(speeds[i + 1]) if step_speed_mm_s is None else float(step_speed_mm_s)
            t_step = float(trapezoid_duration_s(dist, v, step_accel_mm_s2))
            move = fastest_move(0.0, 0.0, (p_start - p_end) / limits.mm_per_step, limits)
            t_end = max(t_step, move.move_time_s)
            if t_end <= 0:
                continue
            n = max(2, int(np.ceil(t_end / dt_s)))
            t = (np.arange(n) + 0.5) * (t_end / n)
            frac = trapezoid_distance(t, dist, v, step_accel_mm_s2) / dist if dist else 0 * t
            s1, s2 = a.end_mm + frac * d1, a.center_mm + frac * d2
            pos = np.sign(move.distance_steps) * move.travelled_steps(t)
            phi = np.clip(p_end + pos * limits.mm_per_step, limits.phi_min_mm, phi0)
            # Only cells within a few FWHM of the beam get anything (outside: < 1e-10).
            r1 = _CUT_FWHM * float(phi.max())
            r2 = _CUT_FWHM * w
            j1 = np.flatnonzero((x1 >= s1.min() - r1) & (x1 <= s1.max() + r1))
            j2 = np.flatnonzero((x2 >= s2.min() - r2) & (x2 <= s2.max() + r2))
            if j1.size == 0 or j2.size == 0:
                continue
            weight = (t_end / n) * phi * w / phi0**2  # s, times the eq.-2 peak factor
            g1 = _gaussian_rows(x1[j1], s1, phi) * weight[:, None]
            g2 = _gaussian_rows(x2[j2], s2, np.full(n, w))
            out[np.ix_(j1, j2)] += g1.T @ g2
        m = prog.to_workpiece(out * float(rate), "line_change_removal_nm")
        total = m if total is None else total + m.transpose(*total.dims)
    total = total.transpose("x1", "x2")
    total.attrs.update({"units": "nm", "long_name": "removal during line changes (beam on)"})
    return total


def beam_on_metrics(result, removal: xr.DataArray | None = None, **kwargs) -> dict[str, float]:
    """RMS/PV (nm) of the residual with the line changes' removal (beam on).

    Keys: ``rms_whole_beam_on_nm`` ... ``pv_margin_beam_on_nm`` (the regions of
    :meth:`CaseResult.metrics`) and ``line_change_peak_nm``, the largest line-change removal
    on the clear aperture.  ``removal``: :func:`line_change_removal` output (computed from
    ``kwargs`` when None).
    """
    rem = line_change_removal(result, **kwargs) if removal is None else removal
    err = result.error.transpose("x1", "x2")
    rem = rem.transpose("x1", "x2")
    if rem.shape != err.shape:
        raise ValueError(f"removal shape {rem.shape} does not match the error map {err.shape}")
    e = err.copy(data=err.values - rem.values)
    m = result.region_metrics(e)
    out = {k.replace("_nm", "_beam_on_nm"): v for k, v in m.items()}
    ok = result.aperture
    out["line_change_peak_nm"] = float(np.max(rem.values[ok])) if ok.any() else float("nan")
    return out


def planned_scan_time_s(surface: xr.DataArray, spec, settings) -> float:
    """The scan time (s, ``sum(path_length / v_scan)``) a case would take, without optimising.

    The programming and the eq.-6 speeds only (:func:`vsibf.pipeline.case.build_programmings`,
    :func:`vsibf.pipeline.case.scan_speeds`): what :attr:`CaseResult.total_time_s` gives after
    a full :func:`vsibf.pipeline.case.run_case`, at a fraction of its cost.
    """
    _, progs, _ = build_programmings(surface, spec, settings)
    speeds = scan_speeds(progs, spec, settings)
    return float(sum(np.sum(p.path.path_lengths_mm / v) for p, v in zip(progs, speeds)))
