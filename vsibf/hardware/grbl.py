"""Synchronous driver for the diaphragm motor's GRBL 1.1 controller (pyserial).

``GrblMotor(port)`` opens ``serial.serial_for_url(port)`` -- ``/dev/ttyUSB0``,
``COM3``, ``socket://host:port`` or the emulator ``emulator://?...`` -- waits for the
banner ``Grbl 1.1x ['$' for help]`` and reads the settings.  Every reply GRBL 1.1 sends
is parsed: ``ok``, ``error:N``, ``ALARM:N``, ``[MSG:...]`` and the other ``[...]``
feedback lines, ``$N=value``, ``>line:ok`` startup lines, the banner, and status
reports ``<State|MPos:...|...>`` with any of the ``WPos``, ``WCO``, ``Bf``, ``Ln``, ``F``,
``FS``, ``Pn``, ``Ov``, ``A`` fields.  Errors and alarms raise typed exceptions whose
message quotes GRBL's documented meaning (:mod:`vsibf.hardware.codes`); every wait has
a deadline on the driver's clock, so nothing blocks forever.

Units: positions in mm of the X axis (GRBL's machine coordinates; the aperture is the
axis position, ``phi = k * D`` with ``D`` in steps and ``k = 1/$100`` mm/step), feeds in
mm/min (GRBL's unit), times in s.

Protocol rules followed (GRBL ``doc/markdown/interface.md``): lines end with ``\\n``
only; one ``ok``/``error`` per line, in order; streaming by character counting against
the 128-byte receive buffer; realtime bytes ``?``, ``!``, ``~``, ``0x18``, ``0x85`` are sent
outside the count; settings are written one at a time, each waiting for its ``ok``
(EEPROM writes block the serial input); ``G4 P0`` is used to wait for the planner to
empty; status is polled while waiting, to notice alarms, holds and a dead link.
"""

from __future__ import annotations

import logging
import math
import re
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import serial

from ..motion import MotorProgram
from .clock import WallClock
from .codes import (
    INTEGER_SETTINGS,
    RT_CYCLE_START,
    RT_FEED_HOLD,
    RT_JOG_CANCEL,
    RT_SOFT_RESET,
    RT_STATUS,
    SETTING_CODES,
    alarm_text,
    error_text,
)

log = logging.getLogger(__name__)

_BANNER = re.compile(r"^Grbl (\S+) \['\$' for help\]$")
_SETTING = re.compile(r"^\$(\d+)=(-?[0-9.]+)")
_STATES = ("Idle", "Run", "Hold", "Jog", "Alarm", "Door", "Check", "Home", "Sleep")


# --------------------------------------------------------------------------------------
# Exceptions
# --------------------------------------------------------------------------------------
class GrblError(RuntimeError):
    """Base class of every error raised by the driver."""


class GrblErrorReply(GrblError):
    """GRBL answered a line with ``error:N``.

    Attributes
    ----------
    code : int
        The error code.
    line : str
        The line that was rejected.
    """

    def __init__(self, code: int, line: str) -> None:
        self.code, self.line = code, line
        super().__init__(f"GRBL error:{code} ({error_text(code)}) in reply to {line!r}")


class GrblAlarm(GrblError):
    """GRBL reported ``ALARM:N`` (motion stopped; G-code locked until reset/unlock)."""

    def __init__(self, code: int, context: str = "") -> None:
        self.code = code
        extra = f" {context}" if context else ""
        super().__init__(f"GRBL ALARM:{code} ({alarm_text(code)}){extra}")


class GrblTimeout(GrblError, TimeoutError):
    """An expected reply did not arrive in time."""


class GrblProtocolError(GrblError):
    """A reply that breaks the protocol (malformed, unexpected ``ok``, ...)."""


class GrblResetDetected(GrblProtocolError):
    """The controller restarted (banner) while a command was outstanding: position may be lost."""


class GrblDisconnected(GrblError):
    """The serial port failed (cable, power, USB): pyserial raised ``SerialException``."""


class GrblPositionError(GrblError):
    """GRBL reports a position different from the one commanded."""


class TravelLimitError(ValueError):
    """A commanded position lies outside the configured travel (nothing was sent)."""


# --------------------------------------------------------------------------------------
# Status reports
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GrblStatus:
    """One parsed status report (``<...>``); absent fields are ``None``.

    Attributes
    ----------
    state : str
        ``Idle``, ``Run``, ``Hold``, ``Jog``, ``Alarm``, ``Door``, ``Check``, ``Home`` or ``Sleep``.
    substate : int or None
        ``Hold:0`` (complete) / ``Hold:1`` (in progress), ``Door:0..3``.
    mpos_mm, wpos_mm, wco_mm : tuple of float or None
        Machine position, work position, work coordinate offset (mm, X first).
    feed_mm_min, spindle_rpm : float or None
        Realtime feed (``F``/``FS``) and spindle speed.
    planner_blocks_free, rx_bytes_free : int or None
        ``Bf`` field: free planner blocks and free receive-buffer bytes.
    line_number : int or None
        ``Ln`` field.
    pins, accessories : str
        ``Pn`` letters (e.g. ``"X"`` for the X limit switch), ``A`` letters.
    overrides_pct : tuple of int or None
        ``Ov`` field: feed, rapid, spindle overrides in percent.
    raw : str
        The report as received.
    t_s : float
        Driver clock time when it was received, s.
    """

    state: str
    substate: int | None = None
    mpos_mm: tuple[float, ...] | None = None
    wpos_mm: tuple[float, ...] | None = None
    wco_mm: tuple[float, ...] | None = None
    feed_mm_min: float | None = None
    spindle_rpm: float | None = None
    planner_blocks_free: int | None = None
    rx_bytes_free: int | None = None
    line_number: int | None = None
    pins: str = ""
    overrides_pct: tuple[int, ...] | None = None
    accessories: str = ""
    raw: str = ""
    t_s: float = math.nan

    @property
    def x_mm(self) -> float:
        """Machine X position, mm (from ``MPos``, or ``WPos + WCO``)."""
        if self.mpos_mm is not None:
            return self.mpos_mm[0]
        if self.wpos_mm is not None and self.wco_mm is not None:
            return self.wpos_mm[0] + self.wco_mm[0]
        raise GrblProtocolError(f"status {self.raw!r} has WPos but no WCO is known yet")

    @property
    def hold_complete(self) -> bool:
        return self.state == "Hold" and self.substate == 0


def _floats(text: str, raw: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError as exc:
        raise GrblProtocolError(f"malformed numbers {text!r} in status report {raw!r}") from exc


def parse_status(
    line: str, *, t_s: float = math.nan, wco_mm: tuple[float, ...] | None = None
) -> GrblStatus:
    """Parse a GRBL 1.1 status report ``<State|Field:values|...>``.

    Parameters
    ----------
    line : str
        The report, with or without the line ending.
    t_s : float
        Time stamp to attach, s.
    wco_mm : tuple, optional
        Last known work coordinate offset (GRBL sends ``WCO`` only now and then); used
        to complete ``MPos`` from ``WPos`` and vice versa.

    Raises
    ------
    GrblProtocolError
        If the report is malformed (unknown state, missing position, bad numbers).
    """
    raw = line.strip()
    if not (raw.startswith("<") and raw.endswith(">")):
        raise GrblProtocolError(f"not a status report: {raw!r}")
    parts = raw[1:-1].split("|")
    st, _, sub = parts[0].partition(":")
    if st not in _STATES:
        raise GrblProtocolError(f"unknown machine state {parts[0]!r} in status report {raw!r}")
    kw: dict = {"state": st, "raw": raw, "t_s": t_s}
    if sub:
        if not sub.isdigit():
            raise GrblProtocolError(f"bad sub-state {parts[0]!r} in status report {raw!r}")
        kw["substate"] = int(sub)
    for p in parts[1:]:
        name, sep, val = p.partition(":")
        if not sep:
            raise GrblProtocolError(f"field {p!r} without ':' in status report {raw!r}")
        if name == "MPos":
            kw["mpos_mm"] = _floats(val, raw)
        elif name == "WPos":
            kw["wpos_mm"] = _floats(val, raw)
        elif name == "WCO":
            kw["wco_mm"] = _floats(val, raw)
        elif name == "Bf":
            v = _floats(val, raw)
            if len(v) != 2:
                raise GrblProtocolError(f"Bf needs two values in status report {raw!r}")
            kw["planner_blocks_free"], kw["rx_bytes_free"] = int(v[0]), int(v[1])
        elif name == "Ln":
            kw["line_number"] = int(_floats(val, raw)[0])
        elif name == "F":
            kw["feed_mm_min"] = _floats(val, raw)[0]
        elif name == "FS":
            v = _floats(val, raw)
            if len(v) != 2:
                raise GrblProtocolError(f"FS needs two values in status report {raw!r}")
            kw["feed_mm_min"], kw["spindle_rpm"] = v
        elif name == "Pn":
            kw["pins"] = val
        elif name == "Ov":
            kw["overrides_pct"] = tuple(int(x) for x in _floats(val, raw))
        elif name == "A":
            kw["accessories"] = val
        else:
            log.debug("ignoring unknown status field %r", p)
    if "mpos_mm" not in kw and "wpos_mm" not in kw:
        raise GrblProtocolError(f"status report without MPos/WPos: {raw!r}")
    wco = kw.get("wco_mm", wco_mm)
    if wco is not None:
        if "mpos_mm" in kw and "wpos_mm" not in kw:
            kw["wpos_mm"] = tuple(m - o for m, o in zip(kw["mpos_mm"], wco))
        elif "wpos_mm" in kw and "mpos_mm" not in kw:
            kw["mpos_mm"] = tuple(w + o for w, o in zip(kw["wpos_mm"], wco))
        kw.setdefault("wco_mm", tuple(wco))
    return GrblStatus(**kw)


# --------------------------------------------------------------------------------------
# Motor programs -> G-code
# --------------------------------------------------------------------------------------
def _fmt(x: float, decimals: int = 4) -> str:
    s = f"{x:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def grbl_block_times(
    length_mm: np.ndarray, nominal_mm_s: np.ndarray, accel_mm_s2: float, joined: np.ndarray
) -> np.ndarray:
    """Durations (s) GRBL's planner gives a chain of single-axis blocks (full look-ahead).

    ``joined[j]`` is True when block ``j`` continues block ``j-1`` in the same direction
    (junction speed ``min`` of the two nominal speeds); otherwise the junction speed is 0
    (reversal, dwell, start).  The chain starts and ends at rest.
    """
    L = np.asarray(length_mm, dtype=float)
    c = np.asarray(nominal_mm_s, dtype=float)
    a = float(accel_mm_s2)
    n = L.size
    entry = np.zeros(n + 1)
    emax = np.where(joined, np.minimum(c, np.r_[0.0, c[:-1]]), 0.0)
    nxt = 0.0
    for j in range(n - 1, -1, -1):  # backward pass: able to stop at the end
        nxt = min(emax[j], math.sqrt(nxt * nxt + 2 * a * L[j]))
        entry[j] = nxt
    entry[0] = 0.0
    for j in range(n):  # forward pass: reachable by accelerating
        entry[j + 1] = min(entry[j + 1], math.sqrt(entry[j] ** 2 + 2 * a * L[j]))
    e, x = entry[:-1], entry[1:]
    vp = np.minimum(c, np.sqrt((2 * a * L + e * e + x * x) / 2))
    cruise = np.maximum(L - (vp * vp - e * e) / (2 * a) - (vp * vp - x * x) / (2 * a), 0.0)
    return (vp - e) / a + (vp - x) / a + cruise / np.maximum(vp, 1e-300)


def _ramp_speed(L: float, dt: float, c_prev: float, a: float, vmax: float) -> float:
    """Nominal speed of a ramp block entered (or left) at ``c_prev`` lasting ``dt``.

    The block ramps at ``a`` between ``c_prev`` and ``c`` and runs at ``c`` for the rest:
    ``L = c dt - (c - c_prev)^2 / (2 a)``, smaller root.
    """
    disc = dt * dt - 2.0 * (L - c_prev * dt) / a
    delta = a * (dt - math.sqrt(max(disc, 0.0)))
    return float(min(max(c_prev + max(delta, 0.0), L / dt), vmax))


def _cruise_speed(L: float, dt: float, e: float, x: float, a: float, vmax: float) -> float:
    """Nominal speed of a block entered at ``e``, left at ``x``, lasting ``dt`` (bisection)."""

    def T(c: float) -> float:
        vp = min(c, math.sqrt((2 * a * L + e * e + x * x) / 2))
        cruise = max(L - (vp * vp - e * e) / (2 * a) - (vp * vp - x * x) / (2 * a), 0.0)
        return (vp - e) / a + (vp - x) / a + cruise / vp

    lo, hi = max(e, x, L / dt * 0.5, 1e-12), vmax if math.isfinite(vmax) else 1e6
    if T(lo) <= dt:
        return lo
    if T(hi) >= dt:
        return hi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if T(mid) > dt else (lo, mid)
    return 0.5 * (lo + hi)


def _move_time_at(m, travelled_steps: np.ndarray) -> np.ndarray:
    """Time (s) at which move ``m`` has travelled ``travelled_steps`` (inverse of its law)."""
    s = np.clip(np.asarray(travelled_steps, dtype=float), 0.0, abs(m.distance_steps))
    a, d, vc = m.accel_steps_s2, m.decel_steps_s2, m.v_cruise_steps_s
    ta, tc = m.t_accel_s, m.t_cruise_s
    sa = 0.5 * a * ta * ta
    sc = sa + vc * tc
    u_acc = np.sqrt(2 * np.minimum(s, sa) / a)
    u_cru = ta + (np.clip(s, sa, sc) - sa) / vc
    sd = np.maximum(s - sc, 0.0)
    u_dec = ta + tc + (vc - np.sqrt(np.maximum(vc * vc - 2 * d * sd, 0.0))) / d
    return m.t0_s + np.where(s <= sa, u_acc, np.where(s <= sc, u_cru, u_dec))


def _move_speeds(
    L: np.ndarray, dt: np.ndarray, kinds: list[str], a: float, vmax: float
) -> np.ndarray:
    """Nominal speeds (mm/s) for one rest-to-rest move's blocks so each lasts ``dt``.

    Acceleration blocks are solved forward from rest, deceleration blocks backward from
    rest (each enters/leaves at its neighbour's nominal speed, GRBL's junction
    ``min`` rule), the cruise block last by bisection.  Exact when the move ramps at
    ``a`` (then every nominal speed is the program's peak speed in its segment).
    """
    n = L.size
    c = np.zeros(n)
    prev = 0.0
    for j in range(n):
        if kinds[j] == "acc":
            c[j] = prev = _ramp_speed(L[j], dt[j], prev, a, vmax)
    nxt = 0.0
    for j in range(n - 1, -1, -1):
        if kinds[j] == "dec":
            c[j] = nxt = _ramp_speed(L[j], dt[j], nxt, a, vmax)
    for j in range(n):
        if kinds[j] == "cru":
            e = c[j - 1] if j > 0 else 0.0
            x = c[j + 1] if j + 1 < n else 0.0
            c[j] = _cruise_speed(L[j], dt[j], e, x, a, vmax)
    # Gauss-Seidel refinement with GRBL's junction rule (entry min(c_prev, c), exit
    # min(c, c_next)); a block's duration decreases with its own nominal speed.
    # Kept only where the full planner model (with reachability) says it helps.
    joined = np.r_[False, np.ones(n - 1, dtype=bool)]

    def err(cc: np.ndarray) -> float:
        T = grbl_block_times(L, cc, a, joined)
        return float(np.max(np.abs(np.cumsum(T) - np.cumsum(dt))))

    best, best_err = c.copy(), err(c)
    for _ in range(30):
        if best_err < 1e-6:
            break
        for j in range(n):
            cp = c[j - 1] if j > 0 else 0.0
            cn = c[j + 1] if j + 1 < n else 0.0
            c[j] = _local_speed(L[j], dt[j], cp, cn, a, vmax)
        e = err(c)
        if e < best_err:
            best, best_err = c.copy(), e
    return best


def _local_speed(L: float, dt: float, c_prev: float, c_next: float, a: float, vmax: float) -> float:
    """Nominal speed giving duration ``dt`` between neighbours ``c_prev`` and ``c_next``."""

    def T(c: float) -> float:
        e, x = min(c_prev, c), min(c, c_next)
        vp = min(c, math.sqrt((2 * a * L + e * e + x * x) / 2))
        cruise = max(L - (vp * vp - e * e) / (2 * a) - (vp * vp - x * x) / (2 * a), 0.0)
        return (vp - e) / a + (vp - x) / a + cruise / vp

    lo, hi = 1e-9, vmax if math.isfinite(vmax) else 1e6
    if T(hi) >= dt:
        return hi
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if T(mid) > dt else (lo, mid)
    return 0.5 * (lo + hi)


def program_to_gcode(
    program: MotorProgram,
    steps_per_mm: float,
    *,
    sample_dt_s: float = 1.0,
    max_rate_mm_min: float | None = None,
    accel_mm_s2: float | None = None,
    travel_mm: tuple[float, float] | None = None,
    planner_blocks: int = 15,
    compensate: bool = True,
) -> list[str]:
    """G-code streaming a trapezoid chain as a timed position list (G93 inverse time).

    GRBL has one acceleration (``$120``) and plans every line as its own trapezoid, so a
    chain of trapezoids with their own accelerations cannot be sent as one ``G1`` per
    move.  Instead the program is sampled with :meth:`MotorProgram.sample` at every
    phase boundary of every move (start, end of acceleration, end of cruise, end) and
    every ``sample_dt_s`` inside the ramps; each sample ``x_j`` (rounded to a step)
    becomes ``G1 X<x_j> F<f_j>`` in G93 inverse-time mode, where ``F`` is 1/minutes, so
    GRBL gives the block the nominal speed ``c_j = f_j L_j / 60`` mm/s.  GRBL blends
    same-direction blocks at junction speed ``min(c_{j-1}, c_j)``, stops at reversals and
    dwells, and ramps at ``$120`` in between; it never exceeds ``$120`` or ``$110``, so the
    acceleration limit is respected by construction (``a_u`` = ``$120``).

    With ``f_j = 60/dt_j`` (``compensate=False``) GRBL makes each speed change at ``$120``
    within the segment and the motion falls behind the samples in the ramps.  With
    ``compensate=True`` the ``c_j`` are chosen with GRBL's planner rules (full look-ahead,
    :func:`grbl_block_times`) so that every block lasts exactly ``dt_j``: the axis is at
    ``x_j`` at ``t_j``.  When the program ramps at ``a = $120`` this makes ``c_j`` the
    program's peak speed in segment ``j`` and GRBL reproduces the trapezoids exactly.
    Rests inside the program become ``G4 P<s>``.

    Parameters
    ----------
    program : MotorProgram
        Moves in steps, steps/s, steps/s^2 (what the 1-D optimiser returns).
    steps_per_mm : float
        ``$100``, steps/mm (positions are sent in mm = steps / ``steps_per_mm``).
    sample_dt_s : float
        Longest segment inside a ramp, s.  A ramp is split into at most
        ``planner_blocks - 2`` segments, so that GRBL, which plans only ``planner_blocks``
        lines ahead and must be able to stop within them, always sees the whole of the
        deceleration that follows; a ``ValueError`` says so if the look-ahead would
        still be too short.
    max_rate_mm_min : float, optional
        ``$110``; a segment faster than this raises ``ValueError``.
    accel_mm_s2 : float, optional
        ``$120``; needed for ``compensate`` and for the look-ahead check.
    travel_mm : (float, float), optional
        Allowed positions, mm; samples outside raise ``TravelLimitError``.
    planner_blocks : int
        GRBL's planner size (15 on an ATmega328p).
    compensate : bool
        Match GRBL's planned block durations to the sample intervals (see above).

    Returns
    -------
    list of str
        ``["G90 G93", "G1 X.. F..", ..., "G94"]`` (no line endings).
    """
    if not isinstance(program, MotorProgram) or not program.moves:
        raise ValueError(f"program must be a non-empty MotorProgram, got {program!r}")
    if not steps_per_mm > 0:
        raise ValueError(f"steps_per_mm must be > 0, got {steps_per_mm!r}")
    if not sample_dt_s > 0:
        raise ValueError(f"sample_dt_s must be > 0, got {sample_dt_s!r}")
    if compensate and not (accel_mm_s2 and accel_mm_s2 > 0):
        raise ValueError(f"accel_mm_s2 ($120) must be > 0 to compensate, got {accel_mm_s2!r}")
    vmax = (max_rate_mm_min if max_rate_mm_min else math.inf) / 60.0
    spm = float(steps_per_mm)
    lines = ["G90 G93"]
    prev_dir = 0
    x_prev = float(np.round(program.moves[0].x0_steps)) / spm
    for i, m in enumerate(program.moves):
        if m.distance_steps != 0:
            direction = 1 if m.distance_steps > 0 else -1
            if direction == prev_dir:
                lines.append("G4 P0")  # keep the program rest-to-rest: no blending across moves
            prev_dir = direction
            bounds = [
                m.t0_s,
                m.t0_s + m.t_accel_s,
                m.t0_s + m.t_accel_s + m.t_cruise_s,
                m.t0_s + m.move_time_s,
            ]
            times, kinds = [bounds[0]], []
            for k, kind in enumerate(("acc", "cru", "dec")):
                dur = bounds[k + 1] - bounds[k]
                if dur <= 1e-9:
                    continue
                n = (
                    1
                    if kind == "cru"
                    else min(
                        max(1, math.ceil(dur / sample_dt_s - 1e-9)), max(planner_blocks - 2, 1)
                    )
                )
                times += list(bounds[k] + dur * np.arange(1, n + 1) / n)
                kinds += [kind] * n
            t = np.array(times)
            # Sample positions on the step grid; their times from the move's own law, so
            # that every segment is exactly consistent with the trapezoid.
            x_steps, _, _ = program.sample(t)
            x_steps[-1] = m.x1_steps
            x_grid = np.round(x_steps)
            x_grid[0] = round(x_prev * spm)
            keep = [0] + [j for j in range(1, len(t)) if x_grid[j] != x_grid[j - 1]]
            if keep[-1] != len(t) - 1:
                keep[-1] = len(t) - 1
            x_grid = x_grid[keep]
            kinds = [kinds[j - 1] for j in keep[1:]]
            t = _move_time_at(m, direction * (x_grid - m.x0_steps))
            t[0], t[-1] = m.t0_s, m.t0_s + m.move_time_s
            x_mm = x_grid / spm
            L = np.abs(np.diff(x_mm))
            dts = np.diff(t)
            if travel_mm is not None:
                bad = (x_mm < travel_mm[0] - 1e-9) | (x_mm > travel_mm[1] + 1e-9)
                if bad.any():
                    raise TravelLimitError(
                        f"move {i}: position {x_mm[bad][0]!r} mm outside travel {travel_mm} mm"
                    )
            v = L / dts
            if np.any(v > vmax * (1 + 1e-6)):
                j = int(np.argmax(v))
                raise ValueError(
                    f"move {i}: segment at t={t[j]:.6g} s needs {60 * v[j]:.6g} mm/min > "
                    f"max_rate_mm_min={max_rate_mm_min!r} ($110)"
                )
            if accel_mm_s2:
                stop = v * v / (2 * accel_mm_s2)
                ahead = np.array([L[j : j + planner_blocks].sum() for j in range(L.size)])
                rest = np.array([L[j:].sum() for j in range(L.size)])
                bad = np.flatnonzero((ahead < stop * (1 - 1e-6)) & (ahead < rest - 1e-12))
                if bad.size:
                    j = int(bad[0])
                    raise ValueError(
                        f"move {i}: {planner_blocks} segments cover {ahead[j]:.4g} mm, less than "
                        "the stopping "
                        f"distance {stop[j]:.4g} mm at {v[j]:.4g} mm/s: GRBL's planner would slow "
                        "down; "
                        f"increase sample_dt_s (now {sample_dt_s!r} s)"
                    )
            c = _move_speeds(L, dts, kinds, accel_mm_s2, vmax) if compensate else L / dts
            for xj, Lj, cj in zip(x_mm[1:], L, c):
                lines.append(f"G1 X{_fmt(xj)} F{60.0 * cj / Lj:.6g}")
            x_prev = float(x_mm[-1])
        hold = m.hold_s if m.distance_steps != 0 else m.duration_s
        if hold > 1e-6:
            lines.append(f"G4 P{_fmt(hold, 3)}")
            prev_dir = 0
    lines.append("G94")
    return lines


# --------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------
_DWELL = re.compile(r"G0*4(?![0-9.]).*?P([0-9.]+)")


def _dwell_s(line: str) -> float:
    """Dwell time of a ``G4 P<s>`` line, s (0 for other lines)."""
    m = _DWELL.search(line.upper().replace(" ", ""))
    return float(m.group(1)) if m else 0.0


@dataclass
class _Pending:
    line: str
    nbytes: int
    done: bool = False
    code: int | None = None
    extra: list[str] = field(default_factory=list)


class GrblMotor:
    """A GRBL 1.1 controller driving the diaphragm's X axis over a serial line.

    Parameters
    ----------
    port : str
        Anything ``serial.serial_for_url`` opens: ``"/dev/ttyUSB0"``, ``"COM3"``,
        ``"socket://host:23"``, ``"emulator://?seed=1"``.
    baudrate : int
        GRBL 1.1's default is 115200.
    timeout_s : float
        Longest wait for the reply to a command that does not wait for motion, s.
    clock : object, optional
        ``now()``/``sleep(dt)`` in s; default: the port's ``clock`` if it has one (the
        emulator's virtual clock), else the wall clock.
    travel_mm : (float, float)
        Soft limits enforced by the driver (mm); nothing outside is ever sent.  Default:
        the paper's aperture range ``[0, phi0 = 36]`` mm.
    rx_buffer_bytes : int
        GRBL's serial receive buffer (128 on an ATmega328p).
    poll_interval_s : float
        Status polling period while waiting for motion, s.
    startup_timeout_s : float
        Longest wait for the banner after opening (an Arduino resets on open), s.
    strict : bool
        Raise ``GrblProtocolError`` on an unrecognised line instead of logging it.

    Examples
    --------
    >>> import vsibf.hardware as hw
    >>> with hw.GrblMotor("emulator://") as m:
    ...     m.move_to(1.5, feed_mm_min=36).x_mm
    1.5
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115200,
        timeout_s: float = 2.0,
        clock=None,
        travel_mm: tuple[float, float] = (0.0, 36.0),
        rx_buffer_bytes: int = 128,
        poll_interval_s: float = 0.1,
        startup_timeout_s: float = 5.0,
        strict: bool = False,
    ) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        if not poll_interval_s > 0:
            raise ValueError(f"poll_interval_s must be > 0, got {poll_interval_s!r}")
        lo, hi = (float(v) for v in travel_mm)
        if not lo < hi:
            raise ValueError(f"travel_mm must be (low, high) with low < high, got {travel_mm!r}")
        self.port = port
        self.timeout_s = float(timeout_s)
        self.travel_mm = (lo, hi)
        self.rx_buffer_bytes = int(rx_buffer_bytes)
        self.poll_interval_s = float(poll_interval_s)
        self.strict = strict
        self.version: str | None = None
        self.messages: list[str] = []
        self.feedback: list[str] = []
        self.unparsed: list[str] = []
        self.alarm_locked = False
        self.alarm_code: int | None = None
        self.last_status: GrblStatus | None = None
        #: Set to a list to record every status report parsed (any command, any wait).
        self.status_log: list[GrblStatus] | None = None
        self._status_seq = 0
        self._wco: tuple[float, ...] | None = None
        self._pending: deque[_Pending] = deque()
        self._lines: deque[str] = deque()
        self._rx = bytearray()
        self._expect_banner = True
        self._banners = 0
        self._jogging = False
        self._settings: dict[int, float] = {}
        self._setting_lines: list[tuple[int, float]] = []
        try:
            self.serial = serial.serial_for_url(
                port, baudrate=baudrate, timeout=0.05, write_timeout=timeout_s
            )
        except serial.SerialException as exc:
            raise GrblDisconnected(f"cannot open {port!r}: {exc}") from exc
        self.clock = (
            clock if clock is not None else getattr(self.serial, "clock", None) or WallClock()
        )
        try:
            self._connect(startup_timeout_s)
        except BaseException:
            self.serial.close()
            raise

    # ---------------------------------------------------------------- context manager
    def __enter__(self) -> GrblMotor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the serial port (motion already queued in GRBL carries on)."""
        try:
            self.serial.close()
        except serial.SerialException:  # pragma: no cover - closing a dead port
            pass

    # ---------------------------------------------------------------- low level I/O
    def _write(self, data: bytes) -> None:
        try:
            self.serial.write(data)
        except serial.SerialTimeoutException as exc:
            raise GrblTimeout(f"write to {self.port!r} timed out: {exc}") from exc
        except serial.SerialException as exc:
            raise GrblDisconnected(
                f"serial port {self.port!r} failed while writing: {exc}"
            ) from exc

    def _poll(self, max_wait_s: float) -> int:
        """Read what arrives within ``max_wait_s``, handle complete lines; returns their count."""
        if not self._lines:
            try:
                self.serial.timeout = max(0.0, max_wait_s)
                n = self.serial.in_waiting
                data = self.serial.read(n if n else 1)
                if data:
                    n2 = self.serial.in_waiting
                    if n2:
                        data += self.serial.read(n2)
            except serial.SerialException as exc:
                raise GrblDisconnected(
                    f"serial port {self.port!r} failed while reading: {exc}"
                ) from exc
            self._rx += data
            while b"\n" in self._rx:
                i = self._rx.index(b"\n")
                raw = bytes(self._rx[:i]).rstrip(b"\r")
                del self._rx[: i + 1]
                self._lines.append(raw.decode("ascii", errors="replace"))
        count = 0
        while self._lines:
            line = self._lines.popleft()
            count += 1
            self._handle_line(line)
        return count

    def _drain(self) -> None:
        """Handle whatever has already arrived (stale replies surface before a new command)."""
        self._poll(0.0)

    def _handle_line(self, line: str) -> None:
        line = line.strip()
        if not line:
            return
        if line == "ok":
            self._ack(None, line)
        elif line.startswith("error:"):
            code = line[6:].strip()
            if not code.isdigit():
                return self._garbage(line)
            self._ack(int(code), line)
        elif line.startswith("ALARM:"):
            code = line[6:].strip()
            if not code.isdigit():
                return self._garbage(line)
            self.alarm_code = int(code)
            self.alarm_locked = True
            self._jogging = False
            outstanding = [p.line for p in self._pending]
            self._pending.clear()
            raise GrblAlarm(
                int(code), f"(lines not executed: {outstanding})" if outstanding else ""
            )
        elif line.startswith("<"):
            try:
                st = parse_status(line, t_s=self.clock.now(), wco_mm=self._wco)
            except GrblProtocolError:
                return self._garbage(line)
            if st.wco_mm is not None:
                self._wco = st.wco_mm
            self.last_status = st
            self._status_seq += 1
            if self.status_log is not None:
                self.status_log.append(st)
            if st.state == "Alarm":
                self.alarm_locked = True
        elif _BANNER.match(line):
            self._on_banner(_BANNER.match(line).group(1))
        elif line.startswith("[MSG:"):
            msg = line[5:-1] if line.endswith("]") else line[5:]
            self.messages.append(msg)
            if "to unlock" in msg:
                self.alarm_locked = True
            elif msg.startswith("Caution: Unlocked"):
                self.alarm_locked = False
        elif line.startswith("[") and line.endswith("]"):
            self.feedback.append(line)
            if self._pending:
                self._pending[0].extra.append(line)
        elif _SETTING.match(line):
            m = _SETTING.match(line)
            self._setting_lines.append((int(m.group(1)), float(m.group(2))))
        elif line.startswith("$N"):
            self.feedback.append(line)
        elif line.startswith(">"):
            self.feedback.append(line)
            if ":error:" in line:
                log.warning("GRBL startup line failed: %s", line)
        else:
            self._garbage(line)

    def _garbage(self, line: str) -> None:
        self.unparsed.append(line)
        if self.strict:
            raise GrblProtocolError(f"unrecognised reply from GRBL: {line!r}")
        log.warning("ignoring unrecognised reply from GRBL: %r", line)

    def _ack(self, code: int | None, line: str) -> None:
        if not self._pending:
            raise GrblProtocolError(
                f"unexpected {line!r} with no command outstanding (duplicated reply, or a reply "
                "to a line "
                "sent before a reset); the stream is out of step"
            )
        p = self._pending.popleft()
        p.done, p.code = True, code

    def _on_banner(self, version: str) -> None:
        self.version = version
        self._banners += 1
        self._jogging = False
        outstanding = [p.line for p in self._pending]
        self._pending.clear()
        if self._expect_banner or self.alarm_code is not None:
            self._expect_banner = False
            return
        raise GrblResetDetected(
            f"GRBL restarted unexpectedly (banner 'Grbl {version}'); machine position may be lost; "
            f"lines not executed: {outstanding}"
        )

    # ---------------------------------------------------------------- connect
    def _wait_banner(self, timeout_s: float) -> bool:
        deadline = self.clock.now() + timeout_s
        n0 = self._banners
        while self._banners == n0:
            left = deadline - self.clock.now()
            if left <= 0:
                return False
            self._poll(min(left, 0.1))
        return True

    def _settle(self, quiet_s: float = 0.05) -> None:
        """Read until the line has been quiet for ``quiet_s`` (the messages after a banner)."""
        deadline = self.clock.now() + max(self.timeout_s, quiet_s)
        while self.clock.now() < deadline and self._poll(quiet_s):
            pass

    def _connect(self, startup_timeout_s: float) -> None:
        self._expect_banner = True
        if not self._wait_banner(startup_timeout_s):
            # Some boards do not reset when the port opens: ask for a banner.
            self._expect_banner = True
            self._write(RT_SOFT_RESET)
            if not self._wait_banner(startup_timeout_s):
                raise GrblTimeout(
                    f"no GRBL banner from {self.port!r} within {startup_timeout_s} s after "
                    "opening and a "
                    f"soft reset (wrong port or baud rate? unparsed: {self.unparsed[-3:]})"
                )
        if not self.version.startswith("1.1"):
            log.warning("GRBL %s: this driver targets GRBL 1.1", self.version)
        self._settle()
        self.status()
        self.settings()

    # ---------------------------------------------------------------- commands
    def _send(self, line: str) -> _Pending:
        if "\n" in line or "\r" in line:
            raise ValueError(f"line must not contain line endings, got {line!r}")
        try:
            data = (line + "\n").encode("ascii")
        except UnicodeEncodeError as exc:
            raise ValueError(f"line must be ASCII, got {line!r}") from exc
        if len(data) > 80:
            raise ValueError(
                f"line must be at most 79 characters (GRBL's line buffer), got {len(line)}: "
                f"{line!r}"
            )
        p = _Pending(line, len(data))
        self._pending.append(p)
        self._write(data)
        return p

    def _wait_ack(self, p: _Pending, timeout_s: float) -> _Pending:
        deadline = self.clock.now() + timeout_s
        while not p.done:
            left = deadline - self.clock.now()
            if left <= 0:
                raise GrblTimeout(f"no reply to {p.line!r} within {timeout_s:g} s")
            self._poll(min(left, 0.25))
        if p.code is not None:
            raise GrblErrorReply(p.code, p.line)
        return p

    def command(self, line: str, *, timeout_s: float | None = None) -> list[str]:
        """Send one line, wait for its ``ok``; returns the ``[...]`` lines that came with it.

        Raises ``GrblErrorReply`` on ``error:N``, ``GrblTimeout`` without a reply.
        """
        self._drain()
        while sum(q.nbytes for q in self._pending) + len(line) + 1 > self.rx_buffer_bytes - 1:
            self._wait_ack(self._pending[0], self.timeout_s)
        p = self._send(line)
        return self._wait_ack(p, self.timeout_s if timeout_s is None else timeout_s).extra

    def status(self, *, timeout_s: float | None = None, retries: int = 2) -> GrblStatus:
        """Ask for a status report (``?``) and return it (re-asks ``retries`` times)."""
        per_try = min(self.timeout_s, 0.5) if timeout_s is None else timeout_s
        self._drain()
        for _ in range(retries + 1):
            seq = self._status_seq
            self._write(RT_STATUS)
            deadline = self.clock.now() + per_try
            while self._status_seq == seq:
                left = deadline - self.clock.now()
                if left <= 0:
                    break
                self._poll(min(left, 0.05))
            if self._status_seq != seq:
                return self.last_status
        raise GrblTimeout(
            f"no status report from {self.port!r} after {retries + 1} requests of {per_try:g} s"
        )

    def position_mm(self) -> float:
        """Machine X position reported by GRBL now, mm."""
        return self.status().x_mm

    def settings(self, *, attempts: int = 4) -> dict[int, float]:
        """All settings (``$$``) as ``{number: value}``.

        The listing is read until two consecutive ones agree and contain ``$100``,
        ``$110`` and ``$120`` (a garbled digit would otherwise go unnoticed).
        """
        previous = None
        for _ in range(attempts):
            self._setting_lines = []
            self.command("$$")
            out = dict(self._setting_lines)
            if {100, 110, 120} <= set(out) and out == previous:
                self._settings = out
                return dict(out)
            previous = out
        raise GrblProtocolError(
            f"'$$' listings disagree or lack $100/$110/$120 after {attempts} reads (noisy line?)"
        )

    def set_setting(self, number: int, value: float) -> None:
        """Write one setting ``$number=value`` and wait for its ``ok`` (EEPROM write).

        Raises ``ValueError`` for an unknown number or a negative value (before sending).
        """
        if (
            isinstance(number, bool)
            or not isinstance(number, (int, np.integer))
            or int(number) not in SETTING_CODES
        ):
            raise ValueError(
                f"number must be a GRBL 1.1 setting in {sorted(SETTING_CODES)}, got {number!r}"
            )
        number = int(number)
        if isinstance(value, bool) or not np.isfinite(value) or value < 0:
            raise ValueError(
                f"value for ${number} ({SETTING_CODES[number][0]}) must be finite and >= 0, got "
                f"{value!r}"
            )
        if number in (100, 101, 102, 110, 111, 112, 120, 121, 122) and value <= 0:
            raise ValueError(
                f"value for ${number} ({SETTING_CODES[number][0]}) must be > 0, got {value!r}"
            )
        text = str(int(value)) if number in INTEGER_SETTINGS else _fmt(float(value), 6)
        self.command(f"${number}={text}", timeout_s=max(self.timeout_s, 1.0))
        self._settings[number] = float(int(value)) if number in INTEGER_SETTINGS else float(text)

    @property
    def steps_per_mm(self) -> float:
        """``$100``, steps/mm (``k = 1/$100`` mm/step)."""
        return self._settings[100]

    @property
    def max_rate_mm_min(self) -> float:
        """``$110``, mm/min."""
        return self._settings[110]

    @property
    def accel_mm_s2(self) -> float:
        """``$120``, mm/s^2."""
        return self._settings[120]

    # ---------------------------------------------------------------- motion
    def check_target(self, x_mm: float, name: str = "x_mm") -> float:
        """``x_mm`` as float if inside ``travel_mm``; else ``TravelLimitError``."""
        if isinstance(x_mm, bool) or not np.isscalar(x_mm) or not np.isfinite(x_mm):
            raise ValueError(f"{name} must be a finite number (mm), got {x_mm!r}")
        lo, hi = self.travel_mm
        if not lo - 1e-9 <= x_mm <= hi + 1e-9:
            raise TravelLimitError(
                f"{name}={x_mm!r} mm is outside the configured travel [{lo}, {hi}] mm"
            )
        return float(x_mm)

    def _check_feed(self, feed_mm_min: float | None) -> float | None:
        if feed_mm_min is None:
            return None
        if isinstance(feed_mm_min, bool) or not np.isfinite(feed_mm_min) or feed_mm_min <= 0:
            raise ValueError(f"feed_mm_min must be > 0 mm/min, got {feed_mm_min!r}")
        if feed_mm_min > self.max_rate_mm_min * (1 + 1e-9):
            raise ValueError(
                f"feed_mm_min={feed_mm_min!r} exceeds the axis' maximum rate "
                f"$110={self.max_rate_mm_min:g} mm/min"
            )
        return float(feed_mm_min)

    def move_time_s(self, distance_mm: float, feed_mm_min: float | None = None) -> float:
        """Rest-to-rest duration GRBL needs for ``distance_mm`` at ``feed`` and ``$120``, s."""
        v = (feed_mm_min or self.max_rate_mm_min) / 60.0
        a = self.accel_mm_s2
        d = abs(distance_mm)
        return 2 * math.sqrt(d / a) if d <= v * v / a else d / v + v / a

    def _motion_timeout(self, distance_mm: float, feed: float | None) -> float:
        return 1.25 * self.move_time_s(distance_mm, feed) + 2 * self.timeout_s + 1.0

    def _snap(self, x_mm: float) -> float:
        spm = self.steps_per_mm
        return round(x_mm * spm) / spm

    def _verify(self, st: GrblStatus, target_mm: float) -> GrblStatus:
        if abs(st.x_mm - self._snap(target_mm)) > 0.5 / self.steps_per_mm:
            raise GrblPositionError(
                f"GRBL reports X={st.x_mm:.4f} mm after a move to {target_mm:.4f} mm (raw "
                f"{st.raw!r})"
            )
        return st

    def move_to(
        self,
        x_mm: float,
        *,
        feed_mm_min: float | None = None,
        wait: bool = True,
        timeout_s: float | None = None,
    ) -> GrblStatus | None:
        """Absolute move (``G90 G1 X.. F..``, or ``G0`` at ``$110`` without a feed), mm and mm/min.

        With ``wait``, returns the status once GRBL is idle, after checking that it
        reports the commanded position (``GrblPositionError`` otherwise).
        """
        x = self.check_target(x_mm)
        feed = self._check_feed(feed_mm_min)
        start = self.last_status.x_mm if self.last_status is not None else x
        motion = f"G1 X{_fmt(x)} F{_fmt(feed)}" if feed else f"G0 X{_fmt(x)}"
        self.command(f"G90 G94 {motion}")
        if not wait:
            return None
        tout = self._motion_timeout(x - start, feed) if timeout_s is None else timeout_s
        return self._verify(self.wait_until_idle(tout), x)

    def move_by(
        self,
        dx_mm: float,
        *,
        feed_mm_min: float | None = None,
        wait: bool = True,
        timeout_s: float | None = None,
    ) -> GrblStatus | None:
        """Relative move (``G91 G1 X.. F..`` then back to ``G90``), mm and mm/min."""
        if isinstance(dx_mm, bool) or not np.isscalar(dx_mm) or not np.isfinite(dx_mm):
            raise ValueError(f"dx_mm must be a finite number (mm), got {dx_mm!r}")
        here = self.status().x_mm
        target = self.check_target(here + dx_mm, name="position + dx_mm")
        feed = self._check_feed(feed_mm_min)
        motion = f"G1 X{_fmt(dx_mm)} F{_fmt(feed)}" if feed else f"G0 X{_fmt(dx_mm)}"
        self.command(f"G91 G94 {motion}")
        self.command("G90")
        if not wait:
            return None
        tout = self._motion_timeout(dx_mm, feed) if timeout_s is None else timeout_s
        return self._verify(self.wait_until_idle(tout), target)

    def jog_to(
        self, x_mm: float, *, feed_mm_min: float, wait: bool = True, timeout_s: float | None = None
    ) -> GrblStatus | None:
        """Jog (``$J=G90 X.. F..``; cancel with :meth:`jog_cancel`), mm and mm/min."""
        x = self.check_target(x_mm)
        feed = self._check_feed(feed_mm_min)
        if feed is None:
            raise ValueError("feed_mm_min is required for a jog (GRBL's $J= needs F)")
        start = self.last_status.x_mm if self.last_status is not None else x
        self.command(f"$J=G90 G21 X{_fmt(x)} F{_fmt(feed)}")
        self._jogging = True
        if not wait:
            return None
        tout = self._motion_timeout(x - start, feed) if timeout_s is None else timeout_s
        return self._verify(self.wait_until_idle(tout), x)

    def wait_until_idle(self, timeout_s: float) -> GrblStatus:
        """Block until the planner is empty and GRBL is ``Idle``; returns the final status.

        Sends ``G4 P0`` (answered once all motion is done; not during a jog, where
        G-code is locked) and polls ``?`` every ``poll_interval_s`` meanwhile, so an
        alarm raises at once and a dead link is noticed.  Raises ``GrblTimeout`` after
        ``timeout_s`` (motion is not stopped here; :meth:`stop` does that).
        """
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        self._drain()
        deadline = self.clock.now() + timeout_s
        sync = None if self._jogging else self._send("G4 P0")
        next_poll = self.clock.now()
        last_seen = self.clock.now()
        seq = self._status_seq
        while True:
            now = self.clock.now()
            if self._status_seq != seq:
                seq, last_seen = self._status_seq, now
                st = self.last_status
                if sync is None and st.state == "Idle":
                    self._jogging = False
                    return st
            if sync is not None and sync.done:
                if sync.code is not None:
                    raise GrblErrorReply(sync.code, sync.line)
                st = self.status()
                if st.state != "Idle":
                    raise GrblProtocolError(f"'G4 P0' acknowledged but GRBL reports {st.raw!r}")
                return st
            if now >= deadline:
                state = self.last_status.raw if self.last_status else "unknown"
                raise GrblTimeout(
                    f"motion not finished within {timeout_s:g} s (last status {state})"
                )
            if now - last_seen > max(3 * self.poll_interval_s, self.timeout_s) + 1e-9:
                raise GrblTimeout(
                    f"no status report from {self.port!r} for {now - last_seen:.3g} s while "
                    "waiting for motion"
                )
            if now >= next_poll:
                self._write(RT_STATUS)
                next_poll = now + self.poll_interval_s
            self._poll(max(0.0, min(next_poll, deadline) - now))

    def sample_motion(self, duration_s: float, interval_s: float = 0.02) -> list[GrblStatus]:
        """Poll ``?`` each ``interval_s`` for ``duration_s`` (or until Idle); return the reports."""
        out: list[GrblStatus] = []
        t_end = self.clock.now() + duration_s
        while self.clock.now() < t_end:
            t_next = self.clock.now() + interval_s
            st = self.status()
            out.append(st)
            if st.state == "Idle" and len(out) > 1 and out[-2].state == "Idle":
                break
            left = t_next - self.clock.now()
            if left > 0:
                self._poll(0.0)
                self.clock.sleep(left)
        return out

    # ---------------------------------------------------------------- realtime
    def feed_hold(self) -> None:
        """Realtime ``!``: decelerate to a stop and hold (a jog is cancelled)."""
        self._write(RT_FEED_HOLD)

    def resume(self) -> None:
        """Realtime ``~``: resume after a feed hold."""
        self._write(RT_CYCLE_START)

    def jog_cancel(self) -> None:
        """Realtime ``0x85``: stop a jog and flush the queued jog motions."""
        self._write(RT_JOG_CANCEL)

    def soft_reset(self, *, timeout_s: float | None = None) -> GrblStatus:
        """Realtime ``0x18``: reset GRBL (``ALARM:3`` if it was moving), wait for the banner."""
        self._expect_banner = True
        self._write(RT_SOFT_RESET)
        try:
            ok = self._wait_banner(self.timeout_s if timeout_s is None else timeout_s)
        except GrblAlarm:
            ok = self._wait_banner(self.timeout_s if timeout_s is None else timeout_s)
        if not ok:
            raise GrblTimeout(
                f"no banner within {timeout_s or self.timeout_s:g} s after a soft reset"
            )
        self._settle()
        self.alarm_code = None
        return self.status()

    def unlock(self) -> None:
        """``$X``: leave the alarm state without homing (position is not re-referenced)."""
        self.command("$X")
        self.alarm_locked = False
        self.alarm_code = None

    def home(self, *, timeout_s: float | None = None) -> GrblStatus:
        """``$H``: homing cycle (GRBL does not answer ``?`` meanwhile); return the status after."""
        if timeout_s is None:
            s = self._settings
            seek = min(s.get(25, 500.0), s.get(110, 500.0)) / 60.0
            travel = 1.5 * s.get(130, 200.0) + 12 * s.get(27, 1.0)
            timeout_s = 2.0 * (travel / seek + 4 * seek / s.get(120, 10.0)) + 10.0 + self.timeout_s
        self.command("$H", timeout_s=timeout_s)
        self.alarm_locked = False
        self.alarm_code = None
        return self.status()

    def stop(self, *, timeout_s: float | None = None) -> GrblStatus:
        """Stop all motion safely: feed hold (and jog cancel), wait for the stop, flush.

        Once the hold is complete (``Hold:0``) a soft reset empties the planner without an
        alarm and keeps the position.  Returns the final status.
        """
        self._write(RT_FEED_HOLD + RT_JOG_CANCEL)
        self._jogging = False
        a = self._settings.get(120, 10.0)
        v = self._settings.get(110, 500.0) / 60.0
        deadline = self.clock.now() + (
            timeout_s if timeout_s is not None else 1.5 * v / a + 2 * self.timeout_s
        )
        while True:
            st = self.status()
            if st.state in ("Idle", "Alarm") or st.hold_complete:
                break
            if self.clock.now() >= deadline:
                raise GrblTimeout(f"axis did not stop within the deadline (last status {st.raw!r})")
            self._poll(0.0)
            self.clock.sleep(self.poll_interval_s)
        self._pending.clear()
        if st.hold_complete or st.state == "Idle":
            st = self.soft_reset()
        return st

    # ---------------------------------------------------------------- streaming
    def stream(self, lines: Iterable[str], *, timeout_s: float) -> int:
        """Stream G-code lines with character counting; returns the number of lines sent.

        Lines are sent while the unacknowledged bytes fit in GRBL's receive buffer
        (``rx_buffer_bytes - 1``); each ``ok`` frees its line's bytes.  An ``error:N``
        stops the motion (:meth:`stop`) and raises ``GrblErrorReply``.  ``timeout_s``
        bounds the whole stream; a link that stops answering status polls raises
        ``GrblTimeout`` sooner.
        """
        queue = deque(str(x) for x in lines)
        for ln in queue:
            if len(ln) + 1 > 80 or "\n" in ln:
                raise ValueError(f"stream line too long or contains a line ending: {ln!r}")
        self._drain()
        deadline = self.clock.now() + timeout_s
        inflight: deque[_Pending] = deque()
        sent = 0
        next_poll = self.clock.now()
        last_progress = self.clock.now()
        seq = self._status_seq
        last_x = None
        try:
            while queue or inflight:
                budget = self.rx_buffer_bytes - 1 - sum(p.nbytes for p in inflight)
                while queue and len(queue[0]) + 1 <= budget:
                    p = self._send(queue.popleft())
                    inflight.append(p)
                    budget -= p.nbytes
                    sent += 1
                now = self.clock.now()
                if now >= next_poll:
                    self._write(RT_STATUS)
                    next_poll = now + self.poll_interval_s
                self._poll(max(0.0, min(next_poll, deadline) - now))
                while inflight and inflight[0].done:
                    p = inflight.popleft()
                    last_progress = self.clock.now()
                    if p.code is not None:
                        raise GrblErrorReply(p.code, p.line)
                if self._status_seq != seq:
                    seq = self._status_seq
                    x = self.last_status.x_mm
                    if x != last_x or self.last_status.state in ("Run", "Jog"):
                        last_progress = self.clock.now()
                    last_x = x
                now = self.clock.now()
                if now >= deadline:
                    raise GrblTimeout(
                        f"stream not finished within {timeout_s:g} s ({len(queue)} lines unsent)"
                    )
                allowed = max(self.timeout_s, 3 * self.poll_interval_s) + sum(
                    _dwell_s(p.line) for p in inflight
                )
                if now - last_progress > allowed:
                    raise GrblTimeout(
                        f"stream stalled: no 'ok' and no motion for {now - last_progress:.3g} s "
                        f"(waiting for {inflight[0].line!r})"
                        if inflight
                        else "stream stalled"
                    )
        except (GrblErrorReply, GrblTimeout):
            try:
                self.stop()
            except GrblError as exc:  # pragma: no cover - report the original error
                log.error("stop after a stream error failed: %s", exc)
            raise
        return sent

    def run_program(
        self,
        program: MotorProgram,
        *,
        sample_dt_s: float = 1.0,
        wait: bool = True,
        timeout_s: float | None = None,
    ) -> list[str]:
        """Stream a motor program (steps) as a G93 timed position list (:func:`program_to_gcode`).

        The axis first moves (``G0``) to the program's start.  Returns the lines sent.
        """
        lines = program_to_gcode(
            program,
            self.steps_per_mm,
            sample_dt_s=sample_dt_s,
            max_rate_mm_min=self.max_rate_mm_min,
            accel_mm_s2=self.accel_mm_s2,
            travel_mm=self.travel_mm,
        )
        x0 = program.moves[0].x0_steps / self.steps_per_mm
        self.move_to(x0)
        duration = program.t_end_s - program.t_start_s
        tout = 1.25 * duration + 4 * self.timeout_s + 5.0 if timeout_s is None else timeout_s
        t0 = self.clock.now()
        self.stream(lines, timeout_s=tout)
        if wait:
            left = max(tout - (self.clock.now() - t0), self.timeout_s)
            x1 = program.moves[-1].x1_steps / self.steps_per_mm
            self._verify(self.wait_until_idle(left), x1)
        return lines


__all__ = [
    "GrblAlarm",
    "GrblDisconnected",
    "GrblError",
    "GrblErrorReply",
    "GrblMotor",
    "GrblPositionError",
    "GrblProtocolError",
    "GrblResetDetected",
    "GrblStatus",
    "GrblTimeout",
    "TravelLimitError",
    "parse_status",
    "program_to_gcode",
]
