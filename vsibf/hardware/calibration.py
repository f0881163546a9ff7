"""Calibration traverse of the diaphragm axis: ISO 230-2 bidirectional test + dynamics.

An open-loop stepper only knows its commanded step count, so the traverse compares
commanded positions with an independent reference (dial gauge, encoder, or the
emulator's gauge):

* ISO 230-2 linear cycle: ``m >= 5`` targets ``P_i``, ``n >= 5`` approaches from each
  direction, each pass starting from an overrun beyond the end target so that every
  target is approached in the pass' direction.  The reference is zeroed at a datum
  (``P_1`` approached upwards, ``datum_readings`` readings averaged); deviations are
  ``x_ij = (r_ij - r_datum + P_1) - P_i``.  Statistics: :func:`iso230_2`.
* Linearity: least squares ``measured = g P + c + h d`` (``d = +1`` up, ``-1`` down):
  gear ratio ``g`` (actual/commanded travel, so ``k = g / $100`` mm/step and the
  corrected ``$100`` is ``$100 / g``), offset ``c`` and backlash ``-2 h``.
* Dynamics: a long move at ``$110`` in each direction, ``?`` polled every
  ``poll_s``; a trapezoid (latency, peak speed, acceleration) fitted to the reported
  positions is compared with ``$110``/``$120``.

Every reading is appended to ``<workdir>/readings.csv`` as it is taken (one write,
flushed and fsync'd: the log of the run), together with ``traverse.json`` describing the
run; ``resume=True`` continues an interrupted traverse after its last reading
(re-homing first if homing is enabled).  A kill during an append can leave a torn last
row (no line ending); a resume drops it, says so (:attr:`TraverseResult.repaired`, a
logged warning) and takes that reading again, and no row is ever appended to an
unterminated file.  The other files (``traverse.json``, ``datum.json``, the netCDF of
:func:`save_dataset`) are written atomically (:mod:`vsibf.core.atomic`).  Before anything
moves, every argument and every commanded position (targets, overruns, dynamics moves)
is checked; on any error or Ctrl-C motion is stopped (feed hold and jog cancel) before
the exception propagates.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from ..core.atomic import write_netcdf, write_text
from ..core.motion import trapezoid_distance, trapezoid_duration_s
from ..core.validation import as_float_array, strict_flag, strict_integer, strict_pair, strict_real
from .driver import (
    DEFAULT_TRAVEL_MM,
    GrblAlarm,
    GrblDisconnected,
    GrblMotor,
    GrblPositionError,
    GrblProtocolError,
    GrblResetDetected,
    GrblTimeout,
)
from .emulator import URL_PARAMS, parse_url
from .numerics import grbl_min_speed_mm_s

log = logging.getLogger(__name__)

READING_FIELDS = (
    "seq",
    "cycle",
    "direction",
    "target_index",
    "target_mm",
    "grbl_mm",
    "reference_mm",
    "t_s",
)
DYN_FIELDS = ("run", "t_s", "x_mm", "state")


# --------------------------------------------------------------------------------------
# References
# --------------------------------------------------------------------------------------
class EmulatorGauge:
    """The emulator's independent gauge (``motor.serial.device.gauge_mm()``), mm."""

    kind = "emulator"

    def __init__(self, motor: GrblMotor) -> None:
        dev = getattr(motor.serial, "device", None)
        if dev is None:
            raise ValueError(f"reference='emulator' needs an emulator:// port, got {motor.port!r}")
        self._dev = dev

    def __call__(self) -> float:
        return float(self._dev.gauge_mm())


class GrblReference:
    """GRBL's own reported position (no independent check: a dry run), mm."""

    kind = "grbl"

    def __init__(self, motor: GrblMotor) -> None:
        self._motor = motor

    def __call__(self) -> float:
        return self._motor.position_mm()


class ManualGauge:
    """Ask the operator for the dial-gauge reading (mm) at each point."""

    kind = "manual"

    def __init__(self, prompt: Callable[[str], str] = input) -> None:
        self._prompt = prompt

    def __call__(self) -> float:
        while True:
            text = self._prompt("dial gauge reading (mm): ")
            try:
                return float(text)
            except ValueError:
                print(f"not a number: {text!r}")


def make_reference(kind: str, motor: GrblMotor) -> Callable[[], float]:
    """Reference for ``kind`` in ``("emulator", "grbl", "manual")``."""
    if kind == "emulator":
        return EmulatorGauge(motor)
    if kind == "grbl":
        return GrblReference(motor)
    if kind == "manual":
        return ManualGauge()
    raise ValueError(f"reference must be one of ('emulator', 'grbl', 'manual'), got {kind!r}")


# --------------------------------------------------------------------------------------
# Configuration and plan
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TraverseConfig:
    """Parameters of a calibration traverse (mm, s, mm/min).

    Attributes
    ----------
    targets_mm : tuple of float
        ISO 230-2 target positions (>= 5, strictly increasing), mm.
    repetitions : int
        Approaches per target and direction (>= 5).
    overrun_mm : float
        Overrun beyond the end targets before a pass reverses, mm.
    feed_mm_min : float or None
        Feed of the approaches (None: ``G0`` at ``$110``), mm/min.
    dwell_s : float
        Settling time before each reading, s.
    datum_readings : int
        Readings averaged at the datum (``P_1`` approached upwards).
    dynamics_distance_mm : float
        Length of the long moves for the velocity/acceleration check (0: skip), mm.
    poll_s : float
        Status polling period during the dynamics moves, s.
    travel_mm : (float, float)
        Allowed axis positions, mm; nothing outside is ever commanded.
    home : bool
        Home (``$H``) before starting and on resume, if homing is enabled (``$22=1``).
    retries : int
        Re-approaches of a target after a recoverable fault (timeout, garbled reply,
        wrong position).
    """

    targets_mm: tuple[float, ...]
    repetitions: int = 5
    overrun_mm: float = 1.0
    feed_mm_min: float | None = None
    dwell_s: float = 1.0
    datum_readings: int = 3
    dynamics_distance_mm: float = 20.0
    poll_s: float = 0.02
    travel_mm: tuple[float, float] = DEFAULT_TRAVEL_MM
    home: bool = True
    retries: int = 2

    def __post_init__(self) -> None:
        raw = self.targets_mm
        if isinstance(raw, (str, bytes)) or not hasattr(raw, "__iter__"):
            raise ValueError(f"targets_mm must be a sequence of positions (mm), got {raw!r}")
        t = tuple(strict_real(f"targets_mm[{i}]", v, unit="mm") for i, v in enumerate(raw))
        object.__setattr__(self, "targets_mm", t)
        object.__setattr__(self, "travel_mm", strict_pair("travel_mm", self.travel_mm, unit="mm"))
        if len(t) < 5:
            raise ValueError(f"targets_mm needs at least 5 targets (ISO 230-2), got {len(t)}: {t}")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"targets_mm must be strictly increasing, got {t}")
        strict_integer("repetitions", self.repetitions, lo=5)
        strict_real("overrun_mm", self.overrun_mm, unit="mm", lo=0, lo_open=True)
        if self.feed_mm_min is not None:
            strict_real("feed_mm_min", self.feed_mm_min, unit="mm/min", lo=0, lo_open=True)
        strict_real("dwell_s", self.dwell_s, unit="s", lo=0)
        strict_integer("datum_readings", self.datum_readings, lo=1)
        strict_real("dynamics_distance_mm", self.dynamics_distance_mm, unit="mm", lo=0)
        strict_real("poll_s", self.poll_s, unit="s", lo=0, lo_open=True)
        strict_flag("home", self.home)
        strict_integer("retries", self.retries, lo=0)
        lo, hi = self.travel_mm
        for name, x in self.commanded_positions().items():
            if not lo <= x <= hi:
                raise ValueError(f"{name} = {x:.6g} mm lies outside travel_mm = ({lo}, {hi}) mm")

    def commanded_positions(self) -> dict[str, float]:
        """Every position the traverse will command, by name, mm."""
        t = self.targets_mm
        out = {f"targets_mm[{i}]": x for i, x in enumerate(t)}
        out["targets_mm[0] - overrun_mm"] = t[0] - self.overrun_mm
        out["targets_mm[-1] + overrun_mm"] = t[-1] + self.overrun_mm
        if self.dynamics_distance_mm:
            out["targets_mm[0] + dynamics_distance_mm"] = t[0] + self.dynamics_distance_mm
        return out

    def plan(self) -> list[tuple[int, int, int]]:
        """Reading order ``(cycle, direction, target_index)`` of the linear cycle."""
        m = len(self.targets_mm)
        out = []
        for j in range(self.repetitions):
            out += [(j, 1, i) for i in range(m)]
            out += [(j, -1, i) for i in reversed(range(m))]
        return out

    def to_json(self) -> dict:
        d = asdict(self)
        d["targets_mm"] = list(self.targets_mm)
        d["travel_mm"] = list(self.travel_mm)
        return d


# --------------------------------------------------------------------------------------
# ISO 230-2 statistics
# --------------------------------------------------------------------------------------
def iso230_2(dev_up: np.ndarray, dev_down: np.ndarray) -> dict[str, np.ndarray | float]:
    """ISO 230-2 bidirectional statistics from deviations ``x_ij`` (shape ``(m, n)``).

    Returns per-target arrays (``xbar_up``, ``xbar_down``, ``xbar``, ``s_up``, ``s_down``,
    ``B_i``, ``R_up_i``, ``R_down_i``, ``R_i``) and scalars: reversal ``B = max|B_i|``,
    mean reversal ``B_mean``, repeatabilities ``R_up``, ``R_down``, ``R``, systematic
    deviations ``E_up``, ``E_down``, ``E`` (bidirectional), range of the mean
    bidirectional deviation ``M``, accuracies ``A_up``, ``A_down``, ``A``; same units as
    the input.  Sample standard deviations use ``n - 1``.
    """
    up = np.asarray(dev_up, dtype=float)
    dn = np.asarray(dev_down, dtype=float)
    if up.ndim != 2 or up.shape != dn.shape or up.shape[1] < 2:
        raise ValueError(
            f"dev_up and dev_down must both have shape (m, n>=2), got {up.shape} and {dn.shape}"
        )
    xu, xd = up.mean(axis=1), dn.mean(axis=1)
    su, sd = up.std(axis=1, ddof=1), dn.std(axis=1, ddof=1)
    B_i = xu - xd
    Ru_i, Rd_i = 4 * su, 4 * sd
    R_i = np.maximum(2 * su + 2 * sd + np.abs(B_i), np.maximum(Ru_i, Rd_i))
    xbar = 0.5 * (xu + xd)
    both = np.r_[xu, xd]
    return {
        "xbar_up": xu,
        "xbar_down": xd,
        "xbar": xbar,
        "s_up": su,
        "s_down": sd,
        "B_i": B_i,
        "R_up_i": Ru_i,
        "R_down_i": Rd_i,
        "R_i": R_i,
        "B": float(np.max(np.abs(B_i))),
        "B_mean": float(np.mean(B_i)),
        "R_up": float(Ru_i.max()),
        "R_down": float(Rd_i.max()),
        "R": float(R_i.max()),
        "E_up": float(xu.max() - xu.min()),
        "E_down": float(xd.max() - xd.min()),
        "E": float(both.max() - both.min()),
        "M": float(xbar.max() - xbar.min()),
        "A_up": float((xu + 2 * su).max() - (xu - 2 * su).min()),
        "A_down": float((xd + 2 * sd).max() - (xd - 2 * sd).min()),
        "A": float(
            max((xu + 2 * su).max(), (xd + 2 * sd).max())
            - min((xu - 2 * su).min(), (xd - 2 * sd).min())
        ),
    }


def fit_linearity(
    target_mm: np.ndarray, measured_mm: np.ndarray, direction: np.ndarray
) -> dict[str, float]:
    """Least squares ``measured = g target + c + h direction``; returns g, c, backlash ``-2h``.

    Also returns standard errors (``*_se``) from the residual variance.
    """
    P = as_float_array("target_mm", target_mm).ravel()
    y = as_float_array("measured_mm", measured_mm).ravel()
    d = as_float_array("direction", direction).ravel()
    if not P.size == y.size == d.size or P.size < 4:
        raise ValueError(
            "target_mm, measured_mm and direction must have the same size (>= 4 readings), "
            f"got {P.size}, {y.size} and {d.size}"
        )
    X = np.column_stack([P, np.ones_like(P), d])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    dof = max(P.size - 3, 1)
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    se = np.sqrt(np.diag(cov))
    return {
        "gear": float(coef[0]),
        "offset_mm": float(coef[1]),
        "backlash_mm": float(-2 * coef[2]),
        "gear_se": float(se[0]),
        "offset_se_mm": float(se[1]),
        "backlash_se_mm": float(2 * se[2]),
        "residual_rms_mm": float(np.sqrt(s2)),
    }


# --------------------------------------------------------------------------------------
# Dynamics
# --------------------------------------------------------------------------------------
def trapezoid_position(
    t_s: np.ndarray,
    distance_mm: float,
    v_mm_s: float,
    a_mm_s2: float,
    t0_s: float = 0.0,
    floor_mm_s: float = 0.0,
) -> np.ndarray:
    """Travelled distance (mm) at times ``t_s`` (s) of a rest-to-rest trapezoid from ``t0_s``.

    Peak speed ``v_mm_s`` (lowered to ``sqrt(a D)`` for a triangular move), acceleration
    and deceleration ``a_mm_s2``: :func:`vsibf.core.motion.trapezoid_distance`.  With
    ``floor_mm_s`` > 0 the move is GRBL's execution of it: no step slower than the floor
    (AMASS, :func:`vsibf.hardware.numerics.grbl_min_speed_mm_s`), so each ramp's part below
    it runs at the floor, in half its time (the move ends ``floor / a`` earlier).
    """
    u = np.asarray(t_s, dtype=float) - t0_s
    D, a, vf = float(distance_mm), float(a_mm_s2), float(floor_mm_s)
    peak = min(float(v_mm_s), math.sqrt(a * abs(D)))
    if vf <= 0 or peak <= vf:
        if vf > 0:  # the whole move at the floor
            return np.clip(vf * u, 0.0, abs(D))
        return trapezoid_distance(u, distance_mm, v_mm_s, a_mm_s2)
    delta, d_f = vf / (2 * a), vf * vf / (2 * a)
    T = float(trapezoid_duration_s(D, v_mm_s, a))
    mid = trapezoid_distance(u + delta, distance_mm, v_mm_s, a_mm_s2)
    end_start = T - vf / a - delta  # exec time where the final ramp reaches the floor
    return np.where(
        u < delta,
        np.clip(vf * u, 0.0, None),
        np.where(u <= end_start, mid, np.minimum(abs(D) - d_f + vf * (u - end_start), abs(D))),
    )


def fit_trapezoid(
    t_s: np.ndarray,
    travelled_mm: np.ndarray,
    distance_mm: float,
    v0_mm_s: float,
    a0_mm_s2: float,
    floor_mm_s: float = 0.0,
) -> dict[str, float]:
    """Fit latency, peak speed and acceleration of a rest-to-rest move to sampled positions.

    ``floor_mm_s``: GRBL's slowest step rate in mm/s (:func:`trapezoid_position`); without it
    the floor's early start shows as a negative latency (about ``-floor / (2 a)``).
    """
    from scipy.optimize import least_squares

    t = as_float_array("t_s", t_s, ndim=1)
    s = as_float_array("travelled_mm", travelled_mm, ndim=1)
    if t.size != s.size or t.size < 4:
        raise ValueError(
            f"t_s and travelled_mm must have the same length (>= 4 samples), got {t.size} and "
            f"{s.size}"
        )
    for name, v in (("distance_mm", distance_mm), ("v0_mm_s", v0_mm_s), ("a0_mm_s2", a0_mm_s2)):
        strict_real(name, v, lo=0, lo_open=True)

    floor = strict_real("floor_mm_s", floor_mm_s, unit="mm/s", lo=0)

    def resid(p):
        return trapezoid_position(t, distance_mm, p[1], p[2], p[0], floor) - s

    r = least_squares(
        resid,
        x0=[0.0, v0_mm_s, a0_mm_s2],
        x_scale=[0.01, v0_mm_s, a0_mm_s2],
        bounds=([-1.0, 1e-6, 1e-6], [10.0, 100 * v0_mm_s, 100 * a0_mm_s2]),
    )
    return {
        "latency_s": float(r.x[0]),
        "v_mm_s": float(r.x[1]),
        "a_mm_s2": float(r.x[2]),
        "rms_mm": float(np.sqrt(np.mean(r.fun**2))),
    }


# --------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------
def _drop_torn_row(path: Path) -> str | None:
    """Cut a CSV log back to its last line ending; describe what was dropped (or None).

    Each row is written with its line ending in one write, so a row without one was cut
    off mid-write (a kill, a full disk): even if it parses, its last field may be
    truncated.  The file is truncated in place (and fsync'd) so the next append starts
    on a fresh line.
    """
    if not path.exists():
        return None
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return None
    cut = data.rfind(b"\n") + 1
    with open(path, "r+b") as f:
        f.truncate(cut)
        f.flush()
        os.fsync(f.fileno())
    tail = data[cut:].decode("utf-8", errors="replace")
    what = "a torn header" if cut == 0 else "an incomplete last row"
    return f"dropped {what} {tail!r} from {path} (no line ending: cut off mid-write)"


def _append(path: Path, fields: Sequence[str], row: dict, *, fsync: bool = True) -> None:
    """Append one row (header first) in one write; flush it (and ``fsync`` it to disk).

    A file that does not end with a line ending is cut back first (see
    :func:`_drop_torn_row`), so a row is never glued onto a torn one.
    """
    dropped = _drop_torn_row(path)
    if dropped:
        log.warning("%s", dropped)
    new = not path.exists() or path.stat().st_size == 0
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n")
    if new:
        w.writeheader()
    w.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in row.items()})
    with open(path, "a", newline="") as f:
        f.write(buf.getvalue())
        f.flush()
        if fsync:
            os.fsync(f.fileno())


#: Largest position (mm) a reading may hold: a diaphragm axis and its reference gauge
#: measure millimetres; a value beyond this is a corrupted or edited log, not a reading.
MAX_READING_MM = 1e4


def _bad_reading(vals: dict[str, float]) -> str:
    """Why a parsed readings row is impossible ('' if it is not)."""
    for name in ("target_mm", "grbl_mm", "reference_mm"):
        if not (math.isfinite(vals[name]) and abs(vals[name]) <= MAX_READING_MM):
            return f"{name}={vals[name]!r} is not a position within +-{MAX_READING_MM:g} mm"
    if not (math.isfinite(vals["t_s"]) and vals["t_s"] >= 0):
        return f"t_s={vals['t_s']!r} is not a time >= 0 s"
    for name in ("seq", "cycle", "target_index"):
        if not (math.isfinite(vals[name]) and vals[name] >= 0 and vals[name] == int(vals[name])):
            return f"{name}={vals[name]!r} is not an integer >= 0"
    if vals["direction"] not in (-1.0, 1.0):
        return f"direction={vals['direction']!r} is not -1 or +1"
    return ""


def _read_json(path: Path, keys: Sequence[str]) -> dict:
    """A JSON object from ``path`` holding ``keys``; a clear ``ValueError`` if it does not."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(
            f"{path} is not valid JSON ({exc}); the working files were edited or corrupted: "
            "restore it or start over with resume=False"
        ) from None
    if not isinstance(data, dict) or any(k not in data for k in keys):
        raise ValueError(
            f"{path} must be a JSON object with the keys {list(keys)}, got {data!r:.200}; "
            "restore it or start over with resume=False"
        )
    return data


def read_readings(workdir: str | Path) -> pd.DataFrame:
    """Readings taken so far (empty frame if none).

    An incomplete last row (no line ending: a write cut off) is left out; the file is not
    modified here (a resumed traverse drops it and takes that reading again).

    Raises
    ------
    ValueError
        If the header or a complete row is malformed (naming the line).
    """
    p = Path(workdir) / "readings.csv"
    if not p.exists() or p.stat().st_size == 0:
        return pd.DataFrame(columns=list(READING_FIELDS))
    text = p.read_text(encoding="utf-8", errors="replace")
    complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(complete)))
    if not rows:
        return pd.DataFrame(columns=list(READING_FIELDS))
    if tuple(rows[0]) != READING_FIELDS:
        raise ValueError(f"{p}: header {rows[0]} is not {list(READING_FIELDS)}")
    for k, r in enumerate(rows[1:], start=2):
        bad = len(r) != len(READING_FIELDS)
        if not bad:
            try:
                vals = dict(zip(READING_FIELDS, (float(v) for v in r)))
            except ValueError:
                bad = True
            else:
                bad = _bad_reading(vals)
        if bad:
            raise ValueError(
                f"{p} line {k} is malformed ({','.join(r)!r}); the log was edited or "
                "corrupted: fix or remove that line, or start over with resume=False"
            )
    return pd.read_csv(io.StringIO(complete))


def _prepare_workdir(workdir: Path, meta: dict, resume: bool) -> tuple[pd.DataFrame, list[str]]:
    """Readings to continue from and what was repaired (a torn last row dropped)."""
    workdir.mkdir(parents=True, exist_ok=True)
    meta_path = workdir / "traverse.json"
    files = [workdir / "readings.csv", workdir / "dynamics.csv", workdir / "datum.json", meta_path]
    if resume and meta_path.exists():
        old = _read_json(meta_path, ("config", "port", "reference"))
        if old != meta:
            diff = sorted(k for k in set(old) | set(meta) if old.get(k) != meta.get(k))
            raise ValueError(
                f"cannot resume the traverse in {workdir}: its parameters differ in {diff}; "
                "use the same parameters or resume=False to start over"
            )
        done = read_readings(workdir)  # validates the complete rows before changing anything
        repaired = [d for d in (_drop_torn_row(workdir / "readings.csv"),) if d]
        for d in repaired:
            log.warning("%s; that reading will be taken again", d)
        return done, repaired
    for p in files:
        if p.exists():
            p.unlink()
    write_text(meta_path, json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return read_readings(workdir), []


# --------------------------------------------------------------------------------------
# The traverse
# --------------------------------------------------------------------------------------
@dataclass
class TraverseResult:
    """Output of :func:`run_traverse`: the dataset and the summary table.

    ``faults_recovered`` lists the transmission errors and move faults recovered from (by
    the driver and by the traverse's re-approaches), in order; ``repaired`` what a resume
    dropped from the working files (a torn last row).
    """

    dataset: xr.Dataset
    table: pd.DataFrame
    readings: pd.DataFrame
    dynamics: pd.DataFrame
    resumed_from: int = 0
    faults_recovered: list[str] = field(default_factory=list)
    repaired: list[str] = field(default_factory=list)


def _retry_moves(motor: GrblMotor, cfg: TraverseConfig, what: str, moves) -> None:
    """Run ``moves(attempt)``; on a recoverable fault stop the axis and try again.

    The traverse's retry mechanism for whole approaches (the driver re-sends single
    lines itself): up to ``cfg.retries`` retries, a reset is never retried, and each
    recovered fault is recorded in ``motor.recovered``.
    """
    for attempt in range(cfg.retries + 1):
        try:
            moves(attempt)
            return
        except (GrblTimeout, GrblProtocolError, GrblPositionError) as exc:
            if isinstance(exc, GrblResetDetected) or attempt == cfg.retries:
                raise
            motor.recovered.append(f"{type(exc).__name__}: {exc}; {what} made again")
            log.warning("retrying %s after %s", what, exc)
            try:
                motor.stop()
            except (GrblTimeout, GrblProtocolError):
                motor.soft_reset()


def _approach(
    motor: GrblMotor, cfg: TraverseConfig, target: float, direction: int, pre_position: bool
) -> None:
    """Move to ``target`` arriving in ``direction``; retry recoverable faults."""
    pre = target - cfg.overrun_mm if direction > 0 else target + cfg.overrun_mm

    def moves(attempt: int) -> None:
        if pre_position or attempt > 0:
            motor.move_to(pre, feed_mm_min=cfg.feed_mm_min)
        motor.move_to(target, feed_mm_min=cfg.feed_mm_min)

    _retry_moves(motor, cfg, f"the approach to {target:.4f} mm", moves)


def _dynamics_run(
    motor: GrblMotor, cfg: TraverseConfig, run: int, start: float, end: float, dyn_path: Path
) -> list[dict]:
    motor.move_to(start, feed_mm_min=cfg.feed_mm_min)
    motor.clock.sleep(cfg.dwell_s)
    t_cmd = motor.clock.now()
    motor.move_to(end, feed_mm_min=motor.max_rate_mm_min, wait=False)
    rows = []
    duration = 1.5 * motor.move_time_s(end - start) + 2.0
    for st in motor.sample_motion(duration, cfg.poll_s):
        row = {"run": run, "t_s": st.t_s - t_cmd, "x_mm": st.x_mm, "state": st.state}
        _append(dyn_path, DYN_FIELDS, row, fsync=False)  # flushed; fsync once per run below
        rows.append(row)
    with open(dyn_path, "a") as f:
        os.fsync(f.fileno())
    motor.check_position(end, motor.wait_until_idle(motor.timeout_s + 1.0))
    return rows


def run_traverse(
    motor: GrblMotor,
    config: TraverseConfig,
    workdir: str | Path,
    *,
    reference: Callable[[], float] | str = "emulator",
    resume: bool = False,
    progress: Callable[[str], None] | None = None,
) -> TraverseResult:
    """Run (or resume) the calibration traverse and analyse it; see the module docstring.

    Parameters
    ----------
    motor : GrblMotor
        Connected driver; ``motor.travel_mm`` must contain ``config.travel_mm``.
    config : TraverseConfig
        Targets, repetitions, overrun, ...
    workdir : path
        Folder of the working files (``readings.csv``, ``dynamics.csv``, ``traverse.json``).
    reference : callable or str
        Returns the reference reading in mm; or ``"emulator"``, ``"grbl"``, ``"manual"``.
    resume : bool
        Continue the readings in ``workdir`` (same parameters) instead of starting over.
    progress : callable, optional
        Called with a short text after each reading.

    Raises
    ------
    ValueError
        For a bad argument, before anything moves.
    GrblError, KeyboardInterrupt
        After stopping the motion; the readings taken so far stay in ``workdir``.
    """
    if not isinstance(motor, GrblMotor):
        raise ValueError(f"motor must be a connected GrblMotor, got {motor!r}")
    if not isinstance(config, TraverseConfig):
        raise ValueError(f"config must be a TraverseConfig, got {config!r}")
    if not isinstance(workdir, (str, os.PathLike)) or str(workdir) == "":
        raise ValueError(f"workdir must be a folder path, got {workdir!r}")
    if not (callable(reference) or isinstance(reference, str)):
        raise ValueError(
            "reference must be 'emulator', 'grbl', 'manual' or a callable returning mm, "
            f"got {reference!r}"
        )
    resume = strict_flag("resume", resume)
    if progress is not None and not callable(progress):
        raise ValueError(f"progress must be a callable taking a str, or None, got {progress!r}")
    lo, hi = config.travel_mm
    if lo < motor.travel_mm[0] - 1e-9 or hi > motor.travel_mm[1] + 1e-9:
        raise ValueError(
            f"config.travel_mm={config.travel_mm} exceeds the driver's travel_mm={motor.travel_mm}"
        )
    ref_kind = reference if isinstance(reference, str) else getattr(reference, "kind", "callable")
    ref = make_reference(reference, motor) if isinstance(reference, str) else reference
    workdir = Path(workdir)
    meta = {"config": config.to_json(), "port": port_identity(motor.port), "reference": ref_kind}
    done, repaired = _prepare_workdir(workdir, meta, resume)
    for msg in repaired:
        if progress:
            progress(msg)
    plan = config.plan()
    resumed_from = len(done)
    for k, row in enumerate(done.itertuples()):
        if (
            k >= len(plan)
            or row.seq != k
            or (row.cycle, row.direction, row.target_index) != plan[k]
        ):
            raise ValueError(
                f"{workdir / 'readings.csv'} row {k} does not match the traverse plan; start over"
            )
    n_recovered = len(motor.recovered)
    targets = config.targets_mm
    try:
        if motor.alarm_locked or (config.home and int(motor._settings.get(22, 0))):
            if int(motor._settings.get(22, 0)):
                motor.home()
            else:
                raise GrblAlarm(
                    motor.alarm_code or 0,
                    "controller is alarm-locked and homing is disabled; "
                    "check the axis, then unlock ($X) and run again",
                )
        datum_path = workdir / "datum.json"
        if resumed_from and datum_path.exists():
            datum = _read_json(datum_path, ("reference_mm",))["reference_mm"]
            if (
                isinstance(datum, bool)
                or not isinstance(datum, (int, float))
                or not (math.isfinite(datum) and abs(datum) <= MAX_READING_MM)
            ):
                raise ValueError(
                    f"{datum_path}: reference_mm={datum!r} is not a position within "
                    f"+-{MAX_READING_MM:g} mm; restore it or start over with resume=False"
                )
        else:
            _approach(motor, config, targets[0], +1, pre_position=True)
            motor.clock.sleep(config.dwell_s)
            datum = float(np.mean([ref() for _ in range(config.datum_readings)]))
            write_text(
                datum_path, json.dumps({"reference_mm": datum, "target_mm": targets[0]}) + "\n"
            )
        seq = resumed_from
        prev: tuple[int, int, int] | None = plan[seq - 1] if seq else None
        first = True
        for cycle, direction, i in plan[resumed_from:]:
            new_pass = prev is None or prev[1] != direction or prev[0] != cycle or first
            if new_pass and not first and prev is not None:
                # overrun beyond the end target before reversing (ISO 230-2)
                over = (
                    targets[-1] + config.overrun_mm
                    if prev[1] > 0
                    else targets[0] - config.overrun_mm
                )
                _safe_move(motor, config, over)
            _approach(motor, config, targets[i], direction, pre_position=first)
            first = False
            motor.clock.sleep(config.dwell_s)
            r = float(ref())
            st = motor.status()
            row = {
                "seq": seq,
                "cycle": cycle,
                "direction": direction,
                "target_index": i,
                "target_mm": targets[i],
                "grbl_mm": st.x_mm,
                "reference_mm": r,
                "t_s": st.t_s,
            }
            _append(workdir / "readings.csv", READING_FIELDS, row)
            seq += 1
            prev = (cycle, direction, i)
            if progress:
                progress(
                    f"reading {seq}/{len(plan)}: P{i + 1}={targets[i]:g} mm "
                    f"{'up' if direction > 0 else 'down'}"
                )
        dyn_path = workdir / "dynamics.csv"
        if config.dynamics_distance_mm and not _dynamics_complete(dyn_path):
            if dyn_path.exists():
                dyn_path.unlink()
            a, b = targets[0], targets[0] + config.dynamics_distance_mm
            _dynamics_run(motor, config, +1, a, b, dyn_path)
            _dynamics_run(motor, config, -1, b, a, dyn_path)
            _append(dyn_path, DYN_FIELDS, {"run": 0, "t_s": 0.0, "x_mm": 0.0, "state": "complete"})
    except BaseException as exc:
        _stop_quietly(motor, exc)
        raise
    readings = read_readings(workdir)
    dynamics = (
        pd.read_csv(dyn_path)
        if config.dynamics_distance_mm
        else pd.DataFrame(columns=list(DYN_FIELDS))
    )
    dynamics = dynamics[dynamics["run"] != 0]
    ds, table = analyse(
        readings,
        dynamics,
        config,
        datum,
        motor_settings=motor._settings,
        port=motor.port,
        reference_kind=ref_kind,
    )
    return TraverseResult(
        ds, table, readings, dynamics, resumed_from, motor.recovered[n_recovered:], repaired
    )


def _safe_move(motor: GrblMotor, cfg: TraverseConfig, x: float) -> None:
    """Move to ``x`` (mm); retry recoverable faults."""
    _retry_moves(
        motor,
        cfg,
        f"the move to {x:.4f} mm",
        lambda attempt: motor.move_to(x, feed_mm_min=cfg.feed_mm_min),
    )


def _dynamics_complete(path: Path) -> bool:
    return path.exists() and path.read_text().rstrip().endswith("complete")


def _stop_quietly(motor: GrblMotor, exc: BaseException) -> None:
    """Feed hold + jog cancel (and wait for the stop) before an error propagates."""
    if isinstance(exc, GrblDisconnected):
        log.error("serial link lost; cannot stop the axis from here: %s", exc)
        return
    try:
        motor.stop()
    except BaseException as exc2:  # noqa: BLE001 - the original error matters more
        try:
            motor.feed_hold()
            motor.jog_cancel()
        except BaseException:  # noqa: BLE001
            pass
        log.error("stopping the axis after %r failed: %s", exc, exc2)


# --------------------------------------------------------------------------------------
# Analysis
# --------------------------------------------------------------------------------------
def analyse(
    readings: pd.DataFrame,
    dynamics: pd.DataFrame,
    config: TraverseConfig,
    datum_reference_mm: float,
    *,
    motor_settings: dict[int, float],
    port: str = "",
    reference_kind: str = "",
) -> tuple[xr.Dataset, pd.DataFrame]:
    """ISO 230-2 statistics, linearity fit and dynamics fit as a Dataset and a table.

    Deviations are in micrometres (``*_um``), positions in mm.
    """
    m, n = len(config.targets_mm), config.repetitions
    if len(readings) != len(config.plan()):
        raise ValueError(
            f"need {len(config.plan())} readings for the analysis, have {len(readings)}"
        )
    P = np.array(config.targets_mm)
    meas = np.full((m, 2, n), np.nan)
    grbl = np.full((m, 2, n), np.nan)
    for r in readings.itertuples():
        k = 0 if r.direction > 0 else 1
        meas[r.target_index, k, r.cycle] = r.reference_mm - datum_reference_mm + P[0]
        grbl[r.target_index, k, r.cycle] = r.grbl_mm
    dev_um = (meas - P[:, None, None]) * 1000.0
    st = iso230_2(dev_um[:, 0, :], dev_um[:, 1, :])
    dirs = np.broadcast_to(np.array([1.0, -1.0])[None, :, None], meas.shape)
    lin = fit_linearity(np.broadcast_to(P[:, None, None], meas.shape), meas, dirs)
    spm = float(motor_settings.get(100, math.nan))
    v_nom = float(motor_settings.get(110, math.nan)) / 60.0
    a_nom = float(motor_settings.get(120, math.nan))

    dyn_fit = {"latency_s": math.nan, "v_mm_s": math.nan, "a_mm_s2": math.nan, "rms_mm": math.nan}
    t_dyn = dynamics["t_s"].to_numpy(float) if len(dynamics) else np.zeros(0)
    x_dyn = dynamics["x_mm"].to_numpy(float) if len(dynamics) else np.zeros(0)
    run_dyn = dynamics["run"].to_numpy(int) if len(dynamics) else np.zeros(0, int)
    fit_dyn = np.full(t_dyn.shape, np.nan)
    if len(dynamics):
        fits = []
        for run in (1, -1):
            sel = run_dyn == run
            x0 = x_dyn[sel][0]
            D = config.dynamics_distance_mm
            trav = (x_dyn[sel] - x0) * run
            vf = grbl_min_speed_mm_s(spm) if spm > 0 else 0.0  # GRBL steps no slower (AMASS)
            f = fit_trapezoid(t_dyn[sel], trav, D, v_nom, a_nom, vf)
            fits.append(f)
            fit_dyn[sel] = x0 + run * trapezoid_position(
                t_dyn[sel], D, f["v_mm_s"], f["a_mm_s2"], f["latency_s"], vf
            )
        dyn_fit = {k: float(np.mean([f[k] for f in fits])) for k in fits[0]}

    planted = _planted(port, spm)
    ds = xr.Dataset(
        data_vars={
            "reading_mm": (
                ("target", "direction", "approach"),
                meas,
                {"units": "mm", "long_name": "position by the reference"},
            ),
            "grbl_mm": (
                ("target", "direction", "approach"),
                grbl,
                {"units": "mm", "long_name": "position reported by GRBL"},
            ),
            "deviation_um": (
                ("target", "direction", "approach"),
                dev_um,
                {"units": "um", "long_name": "x_ij = measured - target"},
            ),
            "mean_deviation_um": (
                ("target", "direction"),
                np.column_stack([st["xbar_up"], st["xbar_down"]]),
                {"units": "um"},
            ),
            "std_um": (
                ("target", "direction"),
                np.column_stack([st["s_up"], st["s_down"]]),
                {"units": "um"},
            ),
            "repeatability_unidirectional_um": (
                ("target", "direction"),
                np.column_stack([st["R_up_i"], st["R_down_i"]]),
                {"units": "um"},
            ),
            "mean_bidirectional_deviation_um": (("target",), st["xbar"], {"units": "um"}),
            "reversal_um": (("target",), st["B_i"], {"units": "um"}),
            "repeatability_um": (("target",), st["R_i"], {"units": "um"}),
            "dyn_t_s": (
                ("dyn_sample",),
                t_dyn,
                {"units": "s", "long_name": "time after the move command"},
            ),
            "dyn_x_mm": (("dyn_sample",), x_dyn, {"units": "mm"}),
            "dyn_run": (("dyn_sample",), run_dyn.astype(np.int32), {"long_name": "+1 up, -1 down"}),
            "dyn_fit_x_mm": (
                ("dyn_sample",),
                fit_dyn,
                {"units": "mm", "long_name": "fitted trapezoid"},
            ),
        },
        coords={
            "target": ("target", np.arange(m, dtype=np.int32)),
            "target_mm": ("target", P, {"units": "mm"}),
            "direction": (
                "direction",
                np.array([1, -1], dtype=np.int32),
                {"flag_meanings": "up down"},
            ),
            "approach": ("approach", np.arange(1, n + 1, dtype=np.int32)),
        },
    )
    scalars = {
        "gear_ratio": lin["gear"],
        "gear_ratio_se": lin["gear_se"],
        "offset_mm": lin["offset_mm"],
        "backlash_mm": lin["backlash_mm"],
        "backlash_se_mm": lin["backlash_se_mm"],
        "residual_rms_mm": lin["residual_rms_mm"],
        "k_mm_per_step": lin["gear"] / spm,
        "corrected_steps_per_mm": spm / lin["gear"],
        **{
            f"{k}_um": st[k]
            for k in (
                "B",
                "B_mean",
                "R",
                "R_up",
                "R_down",
                "E",
                "E_up",
                "E_down",
                "M",
                "A",
                "A_up",
                "A_down",
            )
        },
        "v_fit_mm_s": dyn_fit["v_mm_s"],
        "a_fit_mm_s2": dyn_fit["a_mm_s2"],
        "latency_s": dyn_fit["latency_s"],
        "dyn_fit_rms_mm": dyn_fit["rms_mm"],
        "setting_100_steps_per_mm": spm,
        "setting_110_mm_min": v_nom * 60,
        "setting_120_mm_s2": a_nom,
        "datum_reference_mm": float(datum_reference_mm),
    }
    ds.attrs.update({k: float(v) for k, v in scalars.items()})
    ds.attrs.update({f"planted_{k}": float(v) for k, v in planted.items()})
    ds.attrs.update(
        {
            "port": port,
            "reference": reference_kind,
            "config": json.dumps(config.to_json(), sort_keys=True),
            "standard": "ISO 230-2 bidirectional linear cycle",
        }
    )
    table = _summary_table(scalars, planted)
    return ds, table


def port_identity(port: str) -> str:
    """``port`` without the fault, timing and clock parameters (what a resume must match)."""
    if not port.startswith("emulator://"):
        return port
    from urllib.parse import parse_qsl, urlencode, urlsplit

    parts = urlsplit(port)
    keep = [
        (k, v)
        for k, v in parse_qsl(parts.query, keep_blank_values=True)
        if URL_PARAMS.get(k, ("plant",))[0] in ("plant", "device") and k != "speedup"
    ]
    return f"emulator://{parts.netloc}{parts.path}" + (f"?{urlencode(keep)}" if keep else "")


def _planted(port: str, steps_per_mm: float) -> dict[str, float]:
    """What an emulated bench was given, in the traverse's terms.

    ``gear`` is the actual travel per commanded travel: the plant's gear ratio times its
    nominal travel per step times ``$100`` (1 times the gear when ``$100`` matches the
    mechanism, 1/4 of it for GRBL's default 250 steps/mm on a 1000 steps/mm axis).
    """
    if not port.startswith("emulator://"):
        return {}

    u = parse_url(port)
    per_step = u.plant.k_nominal_mm_per_step * steps_per_mm
    return {
        "gear": u.plant.gear * per_step,
        "backlash_mm": u.plant.backlash_mm,
        "noise_mm": u.plant.noise_mm,
    }


def _summary_table(s: dict, planted: dict) -> pd.DataFrame:
    spm = s["setting_100_steps_per_mm"]
    nan = math.nan
    pg = planted.get("gear", nan)
    pb = planted.get("backlash_mm", nan)
    rows = [
        ("gear ratio (actual / commanded travel)", "g", s["gear_ratio"], "1", 1.0, pg),
        (
            "travel per step",
            "k",
            1000.0 * s["k_mm_per_step"],
            "um/step",
            1000.0 / spm,
            1000.0 * pg / spm,
        ),
        ("corrected steps per mm", "$100", s["corrected_steps_per_mm"], "steps/mm", spm, spm / pg),
        ("offset at axis 0 (fit)", "phi_offset", 1000.0 * s["offset_mm"], "um", 0.0, nan),
        ("backlash (fit)", "b", 1000.0 * s["backlash_mm"], "um", 0.0, 1000.0 * pb),
        ("reversal value", "B", s["B_um"], "um", nan, 1000.0 * pb),
        ("mean reversal value", "B_mean", s["B_mean_um"], "um", nan, -1000.0 * pb),
        ("repeatability, bidirectional", "R", s["R_um"], "um", nan, nan),
        ("repeatability, up", "R_up", s["R_up_um"], "um", nan, nan),
        ("repeatability, down", "R_down", s["R_down_um"], "um", nan, nan),
        ("systematic deviation, bidirectional", "E", s["E_um"], "um", nan, nan),
        ("range of mean bidirectional deviation", "M", s["M_um"], "um", nan, nan),
        ("accuracy, bidirectional", "A", s["A_um"], "um", nan, nan),
        (
            "peak speed (fitted trapezoid)",
            "v_max",
            s["v_fit_mm_s"] * spm,
            "steps/s",
            s["setting_110_mm_min"] / 60 * spm,
            nan,
        ),
        (
            "acceleration (fitted trapezoid)",
            "a_max",
            s["a_fit_mm_s2"] * spm,
            "steps/s^2",
            s["setting_120_mm_s2"] * spm,
            nan,
        ),
        ("command-to-motion latency", "t_lat", s["latency_s"], "s", nan, nan),
    ]
    return pd.DataFrame(rows, columns=["quantity", "symbol", "value", "unit", "nominal", "planted"])


def save_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write the traverse dataset as netCDF3 (``engine="scipy"``, byte-stable), atomically.

    A crash mid-write leaves the previous file (or none), never a truncated one.
    """
    if not isinstance(ds, xr.Dataset):
        raise ValueError(f"ds must be an xarray.Dataset, got {type(ds).__name__}")
    return write_netcdf(ds, Path(path), engine="scipy")


__all__ = [
    "EmulatorGauge",
    "GrblReference",
    "ManualGauge",
    "TraverseConfig",
    "TraverseResult",
    "analyse",
    "fit_linearity",
    "fit_trapezoid",
    "iso230_2",
    "make_reference",
    "read_readings",
    "run_traverse",
    "save_dataset",
    "trapezoid_position",
]
