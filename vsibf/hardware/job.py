"""A plan as a lab job: per line the G-code, the stage path on the same clock, a manifest.

:func:`lab_job` turns a finished :class:`vsibf.pipeline.case.CaseResult` into what a lab runs:

* per line, in machining order, the diaphragm's timed program as GRBL 1.1h G-code
  (:func:`vsibf.hardware.gcode.program_to_gcode`: integer steps, ``$100/$110/$120`` checked);
* the stage path on the same clock: for every line its constant-speed scan (start and end in
  the workpiece frame, mm; speed, mm/s) and before it the line change (the stage's step and
  the diaphragm's move to the line's first aperture, timed as :func:`vsibf.pipeline.process_time`
  times them);
* a manifest: the machine, GRBL settings, line order, start apertures, expected durations.

Synchronisation: a line starts at ``t = 0`` of its own clock with the stage at ``start_mm``
and the diaphragm at ``phi1_start_mm`` (positioned during the line change before it);
the stage then scans at ``v_scan_mm_s`` and the line's G-code file is streamed at the same
instant (its ``G4`` dwells and blocks run on that clock).  The G-code's axis is the aperture
itself: ``X`` in mm of aperture, ``$100`` = steps per mm of aperture (``1 / mm_per_step``).

Everything is compiled and checked in memory before anything is written
(:func:`grbl_settings` says which machine GRBL cannot drive), and :func:`write_lab_job`
writes each file atomically, the manifest last.  Units: mm, mm/s, s, steps; GRBL's mm/min.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..core.atomic import write_text
from ..core.motion import MachineLimits
from ..core.validation import check_scalar
from ..pipeline.linejobs import InlineExecutor
from ..pipeline.process import (
    DEFAULT_STEP_ACCEL_MM_S2,
    line_schedule,
    process_time,
    result_limits,
)
from .executed import ExecutedLine, executed_etching_time
from .gcode import program_to_gcode
from .numerics import GRBL_MAX_STEP_RATE_HZ, GRBL_MIN_STEP_RATE_HZ

#: Written into every manifest; :func:`write_lab_job` replaces only folders holding one.
JOB_FORMAT = "vsibf lab job 1"
MANIFEST_NAME = "manifest.json"


@dataclass(frozen=True)
class GrblSettings:
    """GRBL 1.1h settings for a diaphragm: ``$100`` steps/mm, ``$110`` mm/min, ``$120`` mm/s^2.

    ``idle_lock_ms`` is ``$1`` (GRBL's default 25 ms): the G-code's dwells allow for it.
    """

    steps_per_mm: float
    max_rate_mm_min: float
    accel_mm_s2: float
    travel_mm: tuple[float, float]
    idle_lock_ms: int = 25

    def lines(self) -> list[str]:
        """The ``$1``, ``$100``, ``$110``, ``$120`` lines that configure the board."""
        return [
            f"$1={self.idle_lock_ms:d}",
            f"$100={self.steps_per_mm:.6g}",
            f"$110={self.max_rate_mm_min:.6g}",
            f"$120={self.accel_mm_s2:.6g}",
        ]


def grbl_settings(limits: MachineLimits) -> GrblSettings:
    """The GRBL settings that drive a diaphragm with ``limits``; refused where GRBL cannot.

    ``$100 = 1 / mm_per_step`` (steps per mm of aperture), ``$110 = 60 v_max mm_per_step``
    and ``$120 = a_max mm_per_step``.  GRBL 1.1h on an ATmega328p steps at most
    ``GRBL_MAX_STEP_RATE_HZ`` (30 kHz; it answers a faster ``$110`` with ``error:11``) and at
    least ``GRBL_MIN_STEP_RATE_HZ`` (30.52 steps/s): a motor limit above the first raises
    ``ValueError`` naming the gear that would fit; a top speed below the second cannot be
    planned (every block would run faster than planned).
    """
    if not isinstance(limits, MachineLimits):
        raise ValueError(f"limits must be a MachineLimits, got {type(limits).__name__}")
    k = float(limits.mm_per_step)
    v = float(limits.v_max_steps_s)
    if v > GRBL_MAX_STEP_RATE_HZ:
        # The same speed in mm/s with a coarser gear: v k / k' <= 30 kHz.
        k_min = v * k / GRBL_MAX_STEP_RATE_HZ
        raise ValueError(
            f"limits.v_max_steps_s={v:.6g} steps/s exceeds GRBL 1.1h's "
            f"{GRBL_MAX_STEP_RATE_HZ:g} steps/s (the board answers $110 with error:11); the "
            f"same {v * k:.6g} mm/s needs mm_per_step >= {k_min:.6g} mm/step "
            f"(at most {1.0 / k_min:.6g} steps/mm), got {k:.6g}"
        )
    if v < GRBL_MIN_STEP_RATE_HZ:
        raise ValueError(
            f"limits.v_max_steps_s={v:.6g} steps/s is below GRBL 1.1h's slowest step rate "
            f"{GRBL_MIN_STEP_RATE_HZ:.4g} steps/s: every move would run faster than planned"
        )
    return GrblSettings(
        steps_per_mm=1.0 / k,
        max_rate_mm_min=60.0 * v * k,
        accel_mm_s2=float(limits.a_max_steps_s2) * k,
        travel_mm=(float(limits.phi_min_mm), float(limits.phi_max_mm)),
    )


@dataclass(frozen=True)
class JobLine:
    """One line of a lab job (times s on the line's clock, positions mm, workpiece frame)."""

    order: int
    programming: int
    rotated: bool
    line: int
    start_mm: tuple[float, float]
    end_mm: tuple[float, float]
    v_scan_mm_s: float
    scan_s: float
    phi1_start_mm: float
    phi1_end_mm: float
    program_s: float
    moves: int
    change_before_s: float
    gcode: tuple[str, ...] = field(repr=False)

    @property
    def file_name(self) -> str:
        return f"line_{self.order + 1:04d}.nc"


@dataclass(frozen=True)
class LabJob:
    """A plan ready for the lab: settings, lines in order, and the manifest's header."""

    settings: GrblSettings
    lines: tuple[JobLine, ...]
    header: dict

    @property
    def scan_s(self) -> float:
        return float(sum(ln.scan_s for ln in self.lines))

    @property
    def process_s(self) -> float:
        """Scans plus line changes, s (:func:`vsibf.pipeline.process_time`'s ``process_s``)."""
        return float(sum(ln.scan_s + ln.change_before_s for ln in self.lines))

    def table(self) -> pd.DataFrame:
        """One row per line: the manifest as a table (mm, mm/s, s)."""
        rows = []
        for ln in self.lines:
            rows.append(
                {
                    "order": ln.order + 1,
                    "file": ln.file_name,
                    "programming": ln.programming,
                    "rotated": ln.rotated,
                    "line": ln.line,
                    "start_x1_mm": ln.start_mm[0],
                    "start_x2_mm": ln.start_mm[1],
                    "end_x1_mm": ln.end_mm[0],
                    "end_x2_mm": ln.end_mm[1],
                    "v_scan_mm_s": ln.v_scan_mm_s,
                    "scan_s": ln.scan_s,
                    "phi1_start_mm": ln.phi1_start_mm,
                    "phi1_end_mm": ln.phi1_end_mm,
                    "moves": ln.moves,
                    "gcode_lines": len(ln.gcode),
                    "program_s": ln.program_s,
                    "change_before_s": ln.change_before_s,
                }
            )
        return pd.DataFrame(rows)

    def manifest(self) -> dict:
        """The manifest (JSON-ready): header, GRBL settings, totals, and every line."""
        s = self.settings
        return {
            "format": JOB_FORMAT,
            **self.header,
            "grbl": {
                "$100_steps_per_mm": s.steps_per_mm,
                "$110_mm_min": s.max_rate_mm_min,
                "$120_mm_s2": s.accel_mm_s2,
                "$1_ms": s.idle_lock_ms,
                "travel_mm": list(s.travel_mm),
                "setup_lines": s.lines(),
            },
            "synchronisation": (
                "each line starts at t = 0 of its own clock with the stage at start_mm and "
                "the diaphragm at phi1_start_mm (positioned during the line change before "
                "it); the stage scans at v_scan_mm_s and the line's G-code file is streamed "
                "at the same instant"
            ),
            "n_lines": len(self.lines),
            "scan_s": self.scan_s,
            "process_s": self.process_s,
            "lines": [
                {k: (bool(v) if isinstance(v, np.bool_) else v) for k, v in row.items()}
                for row in self.table().to_dict(orient="records")
            ],
        }


def _line_gcode(prog, settings: GrblSettings, sample_dt_s: float) -> list[str]:
    """One line's G-code (:func:`program_to_gcode` with the job's GRBL settings)."""
    return program_to_gcode(
        prog,
        settings.steps_per_mm,
        sample_dt_s=sample_dt_s,
        max_rate_mm_min=settings.max_rate_mm_min,
        accel_mm_s2=settings.accel_mm_s2,
        travel_mm=settings.travel_mm,
        idle_lock_s=settings.idle_lock_ms / 1000.0,
    )


def lab_job(
    result,
    *,
    sample_dt_s: float = 1.0,
    step_speed_mm_s: float | None = None,
    step_accel_mm_s2: float = DEFAULT_STEP_ACCEL_MM_S2,
    machine_name: str = "",
    executor: cf.Executor | None = None,
) -> LabJob:
    """The lab job of a finished case: every line's G-code compiled and checked in memory.

    Parameters
    ----------
    result : CaseResult
        A finished case whose lines carry motor programs (:func:`vsibf.line.solve.optimize_line`).
    sample_dt_s : float
        Longest G-code segment inside a ramp, s (:func:`program_to_gcode`).
    step_speed_mm_s, step_accel_mm_s2 : float
        The stage's line-change speed (mm/s; None: the next line's scan speed) and
        acceleration (mm/s^2), as :func:`vsibf.pipeline.process_time`.
    machine_name : str
        A label for the manifest.
    executor : concurrent.futures.Executor, optional
        Compiles the lines' G-code side by side (e.g. the planner's process pool); default
        one after another here.  The same lines either way.

    Raises
    ------
    ValueError
        The diaphragm's limits exceed GRBL's (:func:`grbl_settings`), a line has no motor
        program, or a program cannot be compiled (its message names the line).
    """
    check_scalar("sample_dt_s", sample_dt_s, lo=0, lo_open=True)
    if step_speed_mm_s is not None:
        check_scalar("step_speed_mm_s", step_speed_mm_s, lo=0, lo_open=True)
    check_scalar("step_accel_mm_s2", step_accel_mm_s2, lo=0, lo_open=True)
    limits = result_limits(result)
    settings = grbl_settings(limits)
    schedule = line_schedule(result)
    changes = process_time(
        result, step_speed_mm_s=step_speed_mm_s, step_accel_mm_s2=step_accel_mm_s2
    ).change_s
    programs = []
    for ln in schedule:
        prog = getattr(ln.trajectory, "program", None)
        if prog is None or not prog.moves:
            raise ValueError(
                f"line {ln.order + 1} (programming {ln.programming}, line {ln.line}) has no "
                "motor program: run the case with the pattern-search optimiser"
            )
        programs.append(prog)
    pool = InlineExecutor() if executor is None else executor
    futures = [pool.submit(_line_gcode, p, settings, sample_dt_s) for p in programs]
    out = []
    for ln, prog, fut in zip(schedule, programs, futures):
        try:
            gcode = fut.result()
        except ValueError as exc:
            raise ValueError(
                f"line {ln.order + 1} (programming {ln.programming}, line {ln.line}): {exc}"
            ) from exc
        # the line change before it: the stage's step and the diaphragm's move at once
        change = float(changes[ln.order - 1]) if ln.order else 0.0
        out.append(
            JobLine(
                order=ln.order,
                programming=ln.programming,
                rotated=ln.rotated,
                line=ln.line,
                start_mm=(float(ln.start_mm[0]), float(ln.start_mm[1])),
                end_mm=(float(ln.end_mm[0]), float(ln.end_mm[1])),
                v_scan_mm_s=ln.v_scan_mm_s,
                scan_s=ln.scan_s,
                phi1_start_mm=ln.phi1_start_mm,
                phi1_end_mm=ln.phi1_end_mm,
                program_s=float(prog.t_end_s),
                moves=len(prog.moves),
                change_before_s=change,
                gcode=tuple(gcode),
            )
        )
    spec = result.spec
    header = {
        "machine": {
            "name": machine_name,
            "phi_min_mm": float(limits.phi_min_mm),
            "phi_max_mm": float(limits.phi_max_mm),
            "mm_per_step": float(limits.mm_per_step),
            "v_max_steps_s": float(limits.v_max_steps_s),
            "a_max_steps_s2": float(limits.a_max_steps_s2),
            "stage_step_speed_mm_s": None if step_speed_mm_s is None else float(step_speed_mm_s),
            "stage_step_accel_mm_s2": float(step_accel_mm_s2),
        },
        "case": {
            "name": spec.name,
            "width_mm": float(spec.width_mm),
            "layers": int(spec.layers),
            "crossed": bool(spec.crossed),
            "method": spec.method,
            "rates_nm_s": [float(r) for r in np.atleast_1d(result.rates_nm_s)],
        },
    }
    return LabJob(settings, tuple(out), header)


def _is_job_folder(folder: Path) -> bool:
    """A folder this module wrote (its manifest says so) or an empty one."""
    if not any(folder.iterdir()):
        return True
    man = folder / MANIFEST_NAME
    if not man.is_file() or man.is_symlink():
        return False
    try:
        return json.loads(man.read_text()).get("format") == JOB_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


_OURS = re.compile(r"line_\d{4}\.nc|manifest\.json|lines\.csv")


def write_lab_job(job: LabJob, folder: str | Path) -> Path:
    """Write ``job`` into ``folder``: ``line_NNNN.nc`` per line, ``lines.csv``, ``manifest.json``.

    Each file is written atomically and the manifest last, so a folder with a manifest holds a
    whole job.  ``folder`` may be new, empty, or a job this function wrote before (its files
    are replaced, stale ``line_*.nc`` of a longer job removed); anything else, a symbolic
    link, or a folder holding other files is refused (``FileExistsError``).  Returns the
    manifest's path.
    """
    folder = Path(folder)
    if folder.is_symlink():
        raise FileExistsError(f"folder={str(folder)!r} is a symbolic link; refusing to write")
    if folder.exists():
        if not folder.is_dir():
            raise FileExistsError(f"folder={str(folder)!r} exists and is not a folder")
        if not _is_job_folder(folder):
            raise FileExistsError(
                f"folder={str(folder)!r} holds files that are not a vsibf lab job (no "
                f"{MANIFEST_NAME} with format {JOB_FORMAT!r}); choose an empty or new folder"
            )
        strangers = [p.name for p in folder.iterdir() if not _OURS.fullmatch(p.name)]
        if strangers or any(p.is_symlink() for p in folder.iterdir()):
            raise FileExistsError(
                f"folder={str(folder)!r} holds files this job did not write "
                f"({', '.join(sorted(strangers)[:3]) or 'a symbolic link'}); refusing to write"
            )
    folder.mkdir(parents=True, exist_ok=True)
    man = folder / MANIFEST_NAME
    if man.exists():
        man.unlink()  # the old job is no longer whole while its files are replaced
    keep = {ln.file_name for ln in job.lines}
    for p in folder.glob("line_*.nc"):
        if p.name not in keep:
            p.unlink()
    for ln in job.lines:
        write_text(folder / ln.file_name, "\n".join(ln.gcode) + "\n")
    write_text(folder / "lines.csv", job.table().to_csv(index=False, float_format="%.6g"))
    text = json.dumps(job.manifest(), indent=1, allow_nan=False)
    return write_text(man, text + "\n")


@dataclass(frozen=True)
class ExecutedJobLine:
    """One job line as the controller executed it, next to the plan.

    ``t_s`` (s from the start of streaming) and ``x_mm`` (aperture, mm) are the driver's
    status log; ``planned_mm`` the plan's aperture at those times; ``line`` the
    :class:`ExecutedLine` (eq.-4 etching times on the line, s); ``rate_nm_s`` the line's
    etch rate at ``phi0`` (removal = rate x etching time, nm).
    """

    order: int
    t_s: np.ndarray
    x_mm: np.ndarray
    planned_mm: np.ndarray
    line: ExecutedLine
    rate_nm_s: float
    program_end_s: float

    def summary(self) -> dict:
        """Aperture RMS/max deviation (mm), last-step lag (s), removal RMS difference (nm)."""
        dev = self.x_mm - self.planned_mm
        moved = np.flatnonzero(np.diff(self.x_mm))
        last = float(self.t_s[moved[-1] + 1]) if moved.size else float(self.t_s[0])
        removal = self.rate_nm_s * self.line.planned_s
        return {
            "order": self.order + 1,
            "aperture_rms_dev_mm": float(np.sqrt(np.mean(dev**2))),
            "aperture_max_dev_mm": float(np.max(np.abs(dev))),
            "last_step_lag_s": last - self.program_end_s,
            "removal_planned_pv_nm": float(np.ptp(removal)),
            "removal_rms_diff_nm": self.rate_nm_s * self.line.rms_difference_s,
            "removal_max_diff_nm": float(
                self.rate_nm_s * np.max(np.abs(self.line.executed_s - self.line.planned_s))
            ),
        }


def busiest_line(job: LabJob) -> int:
    """Index (0-based, machining order) of the line with the most moves (the first of ties)."""
    return max(range(len(job.lines)), key=lambda j: (job.lines[j].moves, -j))


def run_job_line(
    job: LabJob,
    result,
    index: int,
    motor,
    *,
    configure: bool = False,
    poll_interval_s: float = 0.05,
) -> ExecutedJobLine:
    """Run line ``index`` of ``job`` on ``motor`` and compare what it did with the plan.

    Parameters
    ----------
    job : LabJob
        From :func:`lab_job` of ``result``.
    result : CaseResult
        The plan (its line's trajectory gives the planned aperture and beam path).
    index : int
        The line, 0-based in machining order (:func:`busiest_line` picks a demanding one).
    motor : GrblMotor
        A connected driver (a real board or ``emulator://``).
    configure : bool
        Send the job's ``$1/$100/$110/$120`` first (a fresh or emulated board).  Otherwise the
        board's settings must already be the job's: a board set up differently is refused
        (``ValueError`` listing the lines to send), never changed behind the user's back.
    poll_interval_s : float
        Status-report interval while the line runs, s (the log's resolution).
    """
    if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(job.lines):
        raise ValueError(f"index must be an int in [0, {len(job.lines)}), got {index!r}")
    check_scalar("poll_interval_s", poll_interval_s, lo=0, lo_open=True, hi=1.0)
    ln = job.lines[index]
    tr = line_schedule(result)[index].trajectory
    s = job.settings
    want = {
        1: float(s.idle_lock_ms),
        100: s.steps_per_mm,
        110: s.max_rate_mm_min,
        120: s.accel_mm_s2,
    }
    if configure:
        for n, v in want.items():
            motor.set_setting(n, v)
    have = motor.settings()
    wrong = [n for n, v in want.items() if not math.isclose(have.get(n, math.nan), v, rel_tol=1e-5)]
    if wrong:
        raise ValueError(
            "the board's settings differ from the job's ("
            + ", ".join(f"${n}={have.get(n)!r}" for n in wrong)
            + "); send "
            + ", ".join(s.lines())
            + " or pass configure=True"
        )
    motor.move_to(ln.phi1_start_mm)
    motor.status_log = []
    old_poll = motor.poll_interval_s
    motor.poll_interval_s = poll_interval_s
    t0 = motor.clock.now()
    try:
        budget = 1.25 * ln.program_s + 60.0
        motor.stream(list(ln.gcode), timeout_s=budget)
        motor.wait_until_idle(budget)
    finally:
        motor.poll_interval_s = old_poll
    t = np.array([st.t_s for st in motor.status_log]) - t0
    x = np.array([st.x_mm for st in motor.status_log])
    prog = tr.program
    planned = np.clip(prog.sample(t)[0] / s.steps_per_mm, s.travel_mm[0], s.travel_mm[1])
    ex = executed_etching_time(
        t,
        x * s.steps_per_mm,
        s.steps_per_mm,
        tr.t_s,
        tr.center_mm,
        tr.phi1_mm,
        tr.s_mm,
        phi2_mm=tr.phi2_mm,
        phi0_mm=tr.phi0_mm,
    )
    rate = float(np.atleast_1d(result.rates_nm_s)[ln.programming - 1])
    return ExecutedJobLine(index, t, x, planned, ex, rate, float(prog.t_end_s))


__all__ = [
    "ExecutedJobLine",
    "GrblSettings",
    "JOB_FORMAT",
    "JobLine",
    "LabJob",
    "busiest_line",
    "grbl_settings",
    "lab_job",
    "run_job_line",
    "write_lab_job",
]
