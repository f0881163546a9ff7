"""Motor programs -> G-code that GRBL 1.1h executes as planned (the G-code compiler).

:func:`program_to_gcode` turns a :class:`vsibf.core.MotorProgram` (steps, s) into the lines a
GRBL 1.1h board runs: a move that ramps at ``$120`` both ways becomes one ``G94 G1`` block (GRBL's
own trapezoid); any other move a chain of ``G93`` inverse-time blocks whose nominal speeds GRBL's
planner joins into the move's profile (:func:`grbl_block_times` is that planner's model); a move
slower than the firmware can step (or whose chain would need a block below its floor) a staircase
of bursts at the floor rate (a quarter above the move's peak for a move that cruises above the
floor) with ``G4`` dwells between them, each centred on the plan.  The
firmware's limits are respected and compensated: no block below the slowest motion
(``MINIMUM_FEED_RATE``, AMASS's 30.52 steps/s), ``G4 P`` dwells on the 50 ms grid, and the time the
step generator's floor saves at each ramp end made up by the dwells
(:mod:`vsibf.hardware.numerics`).  Units: mm, mm/min (GRBL's), steps, s.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.motion import MotorProgram, block_duration_s, block_speed_for_duration, trapezoid_phases
from ..core.validation import strict_flag, strict_integer, strict_pair, strict_real
from .numerics import (
    GRBL_DWELL_STEP_S,
    GRBL_MIN_STEP_RATE_HZ,
    GRBL_RESTART_S,
    grbl_min_speed_mm_s,
    step_text,
)


class TravelLimitError(ValueError):
    """A commanded position lies outside the configured travel (nothing was sent)."""


# --------------------------------------------------------------------------------------
# Motor programs -> G-code
# --------------------------------------------------------------------------------------
def grbl_block_times(
    length_mm: np.ndarray, nominal_mm_s: np.ndarray, accel_mm_s2: float, joined: np.ndarray
) -> np.ndarray:
    """Durations (s) GRBL's planner gives a chain of single-axis blocks (full look-ahead).

    ``joined[j]`` is True when block ``j`` continues block ``j-1`` in the same direction
    (junction speed ``min`` of the two nominal speeds); otherwise the junction speed is 0
    (reversal, dwell, start).  The chain starts and ends at rest.  The junction speeds
    come from GRBL's backward and forward passes; each block's profile from
    :func:`vsibf.core.motion.block_duration_s`.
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
    return block_duration_s(L, entry[:-1], entry[1:], c, a)


def _ramp_speed(L: float, dt: float, c_prev: float, a: float, vmax: float) -> float:
    """Nominal speed of a ramp block entered (or left) at ``c_prev`` lasting ``dt``.

    Inside a ramp the neighbour on the far side is faster, so GRBL's junction rule makes
    the block leave (or enter) at its own nominal speed ``c``, which must be reachable
    within the block: ``c <= c_reach = sqrt(c_prev^2 + 2 a L)``.  Handing
    :func:`vsibf.core.motion.block_speed_for_duration` the exit speed ``c_reach`` and the
    limit ``min(vmax, c_reach)`` gives exactly that profile (``min(c_reach, c) = c``).
    """
    c_reach = math.sqrt(c_prev * c_prev + 2.0 * a * L)
    c = block_speed_for_duration(L, dt, c_prev, c_reach, a, min(vmax, c_reach))
    return float(min(max(c, L / dt), vmax))


def _move_speeds(
    L: np.ndarray, dt: np.ndarray, kinds: list[str], a: float, vmax: float
) -> np.ndarray:
    """Nominal speeds (mm/s) for one rest-to-rest move's blocks so each lasts ``dt``.

    Acceleration blocks are solved forward from rest, deceleration blocks backward from
    rest (each enters/leaves at its neighbour's nominal speed, GRBL's junction
    ``min`` rule), the cruise block last; every per-block root comes from
    :func:`vsibf.core.motion.block_speed_for_duration`.  Exact when the move ramps at ``a``
    (then every nominal speed is the program's peak speed in its segment).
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
            c[j] = block_speed_for_duration(L[j], dt[j], e, x, a, vmax)
    # Gauss-Seidel refinement with GRBL's junction rule (entry min(c_prev, c), exit
    # min(c, c_next), which block_duration_s applies); a block's duration decreases with
    # its own nominal speed.  Kept only where the full planner model (with reachability)
    # says it helps.
    joined = np.r_[False, np.ones(n - 1, dtype=bool)]

    def err(cc: np.ndarray) -> float:
        T = grbl_block_times(L, cc, a, joined)
        return float(np.max(np.abs(np.cumsum(T) - np.cumsum(dt))))

    best, best_err = c.copy(), err(c)
    stale = 0
    for _ in range(30):
        if best_err < 1e-6 or stale >= 3:  # converged, or three sweeps without progress
            break
        for j in range(n):
            cp = c[j - 1] if j > 0 else 0.0
            cn = c[j + 1] if j + 1 < n else 0.0
            c[j] = block_speed_for_duration(L[j], dt[j], cp, cn, a, vmax)
        e = err(c)
        if e < best_err * (1 - 1e-9):
            best, best_err, stale = c.copy(), e, 0
        else:
            stale += 1
    return best


class _DwellClock:
    """``G4 P`` lines on GRBL's 50 ms dwell grid, carrying the rounding to the next dwell."""

    def __init__(self) -> None:
        self.carry_s = 0.0

    def line(self, want_s: float) -> str:
        want = want_s + self.carry_s
        k = max(round(want / GRBL_DWELL_STEP_S), 0)
        self.carry_s = want - k * GRBL_DWELL_STEP_S
        if k == 0:
            return "G4 P0"  # only waits for the planner to empty
        # The middle of the step: ceil(20 * P) = k whatever float32 makes of the text.
        return f"G4 P{(k - 0.5) * GRBL_DWELL_STEP_S:.3f}"


def _sample_move(
    program: MotorProgram,
    m,
    direction: int,
    spm: float,
    x_prev: float,
    sample_dt_s: float,
    cap: int,
    floor_steps_s: float = 0.0,
    slow_factor: float = 1.02,
    chord_steps: float = math.inf,
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Step-grid samples of one move: positions (steps), segment kinds, times (s).

    Sampled at its phase boundaries and inside the ramps every ``sample_dt_s``, or more
    often where a ramp at ``a`` steps/s^2 would leave its chord more than ``chord_steps``
    off the parabola (``a h^2 / 8``), at most ``cap`` segments per ramp; the times come from
    the move's own law at the rounded steps.
    """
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
        if kind == "cru":
            times.append(bounds[k + 1])
            kinds.append(kind)
            continue
        # The ramp's slow end (from or to rest) is one segment long enough that its block's
        # mean speed is above the firmware's floor; the rest every sample_dt_s.
        a = m.accel_steps_s2 if kind == "acc" else m.decel_steps_s2
        slow = min(dur, slow_factor * 2.0 * floor_steps_s / a) if floor_steps_s > 0 else 0.0
        fast = dur - slow
        h = min(sample_dt_s, math.sqrt(8.0 * chord_steps / a)) if a > 0 else sample_dt_s
        n = min(max(1, math.ceil(fast / h - 1e-9)), max(cap - 1, 1)) if fast > 1e-9 else 0
        inner = list(dur * np.arange(1, n + 1) / max(n, 1) * (fast / dur)) if n else []
        if kind == "acc":
            rel = ([slow] if slow > 1e-9 else []) + [slow + u for u in inner]
        else:
            rel = inner + ([dur] if slow > 1e-9 else [])
        rel[-1] = dur
        times += [bounds[k] + u for u in rel]
        kinds += [kind] * len(rel)
    t = np.array(times)
    # Sample positions on the step grid; their times from the move's own law, so that
    # every segment is exactly consistent with the trapezoid.
    x_steps, _, _ = program.sample(t)
    x_steps[-1] = m.x1_steps
    x_grid = np.round(x_steps)
    x_grid[0] = round(x_prev * spm)
    keep = [0] + [j for j in range(1, len(t)) if x_grid[j] != x_grid[j - 1]]
    if keep[-1] != len(t) - 1:
        keep[-1] = len(t) - 1
    x_grid = x_grid[keep]
    kinds = [kinds[j - 1] for j in keep[1:]]
    t = m.time_at_s(direction * (x_grid - m.x0_steps))
    t[0], t[-1] = m.t0_s, m.t0_s + m.move_time_s
    return x_grid, kinds, t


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
    single_block: bool = True,
    idle_lock_s: float = 0.025,
    stair_step_mm: float = 0.1,
    chord_mm: float = 0.02,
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
        Longest segment inside a ramp, s (shorter where ``chord_mm`` asks).  A ramp is split
        into at most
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
    single_block : bool
        Send a move that ramps at ``$120`` both ways as one ``G94`` block (GRBL's own
        trapezoid, exact on the firmware) rather than as ``G93`` blocks.
    idle_lock_s : float
        ``$1`` in s (GRBL's default 25 ms; 0 for ``$1=255``): after a move the stepper ISR
        holds this long before the cycle stops, so each dwell between moves (and between
        bursts, below) is that much shorter, and shorter again by the next block's start
        (:data:`vsibf.hardware.numerics.GRBL_RESTART_S`, measured).
    stair_step_mm : float
        A move slower than the firmware's floor (``MINIMUM_FEED_RATE``, AMASS's 30.52
        steps/s: GRBL would run it faster than planned), or whose ``G93`` chain would need a
        block below it, is sent as a staircase: bursts of ``stair_step_mm`` (mm, rounded to
        whole steps; more where the plan leaves no room for the stop between bursts) at the
        floor rate (for a move that cruises above the floor, only its ramps below it: 1.25x
        its peak speed, else it would fall behind), each centred on the plan's time at its
        middle step, with ``G4`` dwells between them.  The axis stays within half a burst of
        the plan (0.05 mm by default, about 0.03 mm RMS) with few lines, so the per-burst
        timing residue stays small.
    chord_mm : float
        Largest gap (mm) between a ramp's parabola and the straight segments that sample it
        (``a h^2 / 8`` for segments of ``h`` s at ``a``): fast ramps get shorter segments
        than ``sample_dt_s`` (0.02 mm by default, a seventh of the 0.15 mm the executed
        motion may be off the plan).

    Returns
    -------
    list of str
        ``["G90 G93", "G1 X.. F..", ..., "G94"]`` (no line endings).
    """
    if not isinstance(program, MotorProgram) or not program.moves:
        raise ValueError(f"program must be a non-empty MotorProgram, got {program!r}")
    steps_per_mm = strict_real("steps_per_mm", steps_per_mm, unit="steps/mm", lo=0, lo_open=True)
    sample_dt_s = strict_real("sample_dt_s", sample_dt_s, unit="s", lo=0, lo_open=True)
    if max_rate_mm_min is not None:
        strict_real("max_rate_mm_min", max_rate_mm_min, unit="mm/min", lo=0, lo_open=True)
    if accel_mm_s2 is not None:
        strict_real("accel_mm_s2", accel_mm_s2, unit="mm/s^2", lo=0, lo_open=True)
    if travel_mm is not None:
        travel_mm = strict_pair("travel_mm", travel_mm, unit="mm")
    planner_blocks = strict_integer("planner_blocks", planner_blocks, lo=3)
    compensate = strict_flag("compensate", compensate)
    if compensate and accel_mm_s2 is None:
        raise ValueError("accel_mm_s2 ($120) must be given (> 0 mm/s^2) to compensate, got None")
    vmax = (max_rate_mm_min if max_rate_mm_min else math.inf) / 60.0
    spm = float(steps_per_mm)
    # The firmware's slowest motion: no block slower than MINIMUM_FEED_RATE, no step slower
    # than AMASS allows.  Every block must be at least this fast, else it runs faster than
    # planned; below it only the ramps from and to rest, whose time saving is compensated.
    floor_mm_s = grbl_min_speed_mm_s(spm) if compensate else 0.0
    a_fw = float(accel_mm_s2) if accel_mm_s2 else math.inf
    # Time GRBL saves on each ramp from or to rest ($120 ramp run at the minimum step rate).
    saved_s = GRBL_MIN_STEP_RATE_HZ / spm / (2.0 * a_fw) if compensate else 0.0
    single_block = strict_flag("single_block", single_block)
    idle_lock_s = strict_real("idle_lock_s", idle_lock_s, unit="s", lo=0, hi=0.255)
    stair_step_mm = strict_real("stair_step_mm", stair_step_mm, unit="mm", lo=0, lo_open=True)
    chord_mm = strict_real("chord_mm", chord_mm, unit="mm", lo=0, lo_open=True)
    # What a stop costs beyond the blocks' own time: $1 (the stepper ISR holds it as the last
    # segment ends) and the next block's parsing and planning (GRBL_RESTART_S; measured on
    # grbl-sim streamed by GrblMotor).  Where no dwell can absorb it (back-to-back moves),
    # it is owed (debt_s) and made up by running the next G93 chains up to 15 % faster, or by
    # later dwells.
    stop_s = idle_lock_s + GRBL_RESTART_S if compensate else 0.0
    debt_s = 0.0
    burst_steps = max(1, round(stair_step_mm * steps_per_mm))
    lines = ["G90 G93"]
    mode = 93
    dwell = _DwellClock()
    prev_dir = 0
    x_prev = float(np.round(program.moves[0].x0_steps)) / spm
    pending_s = 0.0  # rest owed before the next move (s)
    moved = False  # a move already ran (its end holds the stepper for $1)
    for i, m in enumerate(program.moves):
        if m.distance_steps != 0:
            direction = 1 if m.distance_steps > 0 else -1
            peak_steps_s = trapezoid_phases(
                m.distance_steps, m.v_cruise_steps_s, m.accel_steps_s2, m.decel_steps_s2
            )[0]
            peak_mm_s = float(peak_steps_s) / spm
            late = stop_s if (compensate and i > 0 and moved) else 0.0
            slow = compensate and peak_mm_s < floor_mm_s * (1 + 1e-9)
            # the dwell before this move (the rest owed, less the stop), and what stays owed
            want = pending_s + saved_s - late
            debt_after = debt_s + max(-want, 0.0)
            want = max(want, 0.0)
            absorbed = min(debt_after, want)
            want, debt_after = want - absorbed, debt_after - absorbed
            # a G93 chain's lines, end (mm) and last block's speed (mm/s)
            chain: tuple[list[str], float, float] | None = None
            if not slow and not (compensate and _at_120(m, spm, a_fw, single_block)):
                # A G93 chain whose ramps cannot stay above the floor runs as a staircase.
                squeeze = min(debt_after, 0.15 * m.move_time_s) if compensate else 0.0
                for sq in (squeeze, 0.0) if squeeze > 0 else (0.0,):
                    trial: list[str] = []
                    try:
                        end_mm, c_last = _multi_block_move(
                            trial, program, m, i, direction, spm, x_prev, sample_dt_s,
                            planner_blocks, compensate, floor_mm_s, accel_mm_s2, vmax,
                            max_rate_mm_min, travel_mm, sq, chord_mm * spm,
                        )  # fmt: skip
                        chain = (trial, end_mm, c_last)
                        debt_after -= sq
                        break
                    except _BelowFloor:
                        slow = True
                        break
                    except ValueError:
                        if sq == 0.0:
                            raise
            if slow:
                x_prev, pending_s = _staircase_move(
                    lines, dwell, m, i, direction, spm, x_prev, pending_s, late + debt_s,
                    floor_mm_s, stop_s, burst_steps, travel_mm,
                )  # fmt: skip
                debt_s = 0.0  # the bursts' dwells took it up (or pending_s < 0 carries it)
                mode, prev_dir, moved = 94, direction, True
                hold = m.hold_s
                if hold > 1e-6:
                    pending_s += hold
                    prev_dir = 0
                continue
            if compensate or direction == prev_dir or pending_s > 0:
                # after a move GRBL's dwell starts late by $1 (st_go_idle() holds the
                # stepper ISR that long before the cycle stops), the next block by its start
                lines.append(dwell.line(want))
                debt_s = debt_after
            pending_s = 0.0
            prev_dir = direction
            if compensate and _at_120(m, spm, a_fw, single_block):
                # GRBL's own trapezoid: one G94 block at the move's peak speed ramps at $120
                # both ways, exactly the move (the planner has nothing to join it with).
                x1 = round(m.x1_steps)
                x1_mm = x1 / spm
                if travel_mm is not None and not (
                    travel_mm[0] - 1e-9 <= x1_mm <= travel_mm[1] + 1e-9
                ):
                    raise TravelLimitError(
                        f"move {i}: position {x1_mm!r} mm outside travel {travel_mm} mm"
                    )
                if peak_mm_s > vmax * (1 + 1e-6):
                    raise ValueError(
                        f"move {i}: needs {60 * peak_mm_s:.6g} mm/min > "
                        f"max_rate_mm_min={max_rate_mm_min!r} ($110)"
                    )
                lines.append(f"G94 G1 X{step_text(int(x1), spm)} F{60.0 * peak_mm_s:.7g}")
                mode = 94
                x_prev = x1_mm
                pending_s = saved_s
                moved = True
            else:
                if mode != 93:
                    lines.append("G93")
                    mode = 93
                moved = True
                assert chain is not None  # compiled above
                lines.extend(chain[0])
                x_prev = chain[1]
                pending_s = saved_s
        hold = m.hold_s if m.distance_steps != 0 else m.duration_s
        if hold > 1e-6:
            pending_s += hold
            prev_dir = 0
    if pending_s > 1e-6:
        lines.append(dwell.line(pending_s))
    lines.append("G94")
    return lines


class _BelowFloor(ValueError):
    """A G93 chain of this move would need a block slower than the firmware's floor."""


#: Bursts of a staircase that cruises above the floor run this much faster than its peak.
_STAIR_HEADROOM = 1.25


def _staircase_bursts(
    m,
    direction: int,
    x_start_steps: float,
    rate_steps_s: float,
    overhead_s: float,
    burst_steps: int,
) -> list[tuple[float, int]]:
    """Bursts ``(start_s, target_steps)`` that follow a move slower than the firmware's floor.

    GRBL cannot step slower than ``rate_steps_s`` (AMASS's 30.52 steps/s, or
    ``MINIMUM_FEED_RATE``), so a slower move runs as bursts at that rate with dwells between
    them: ``n`` steps every ``n / v`` s at the local planned speed ``v``.  A burst's ``k``-th
    step comes ``k / rate`` after its start; the cycle stops as it ends, holds ``$1`` and the
    next block starts a little later: ``overhead_s`` (s) for the stop.  Each burst is centred on the
    plan's time at its middle step, so the axis leads the plan by at most ``n / 2`` steps
    before and lags as much after; the last burst ends with the move (it lags by at most
    ``n`` steps).  ``n = burst_steps``, or more where the plan is too fast
    to leave room for the overhead (``n (1/v - 1/rate) >= overhead_s``).  Times absolute (s).
    """
    total = abs(float(m.distance_steps))
    x0 = float(m.x0_steps)
    end = round(float(m.x1_steps))
    bursts: list[tuple[float, int]] = []
    pos = round(x_start_steps)
    one = MotorProgram((m,))
    while pos != end:
        done = min(abs(pos - x0), total)
        t_here = float(m.time_at_s(done))
        # the fastest planned speed over the next burst decides the room it leaves
        t_next = float(m.time_at_s(min(done + burst_steps, total)))
        v = max(float(np.max(np.abs(one.sample(np.linspace(t_here, t_next, 5))[1]))), 1e-9)
        gap = 1.0 / v - 1.0 / rate_steps_s
        n = burst_steps if gap <= 0 else max(burst_steps, math.ceil(overhead_s / gap))
        target = pos + direction * n
        if direction * (end - target) <= 0:
            target = end
        n = abs(target - pos)
        if target == end:  # the last burst's last step lands at the move's end
            start = m.t0_s + m.move_time_s - n / rate_steps_s
        else:
            mid = abs((pos + target) / 2.0 - x0)
            start = float(m.time_at_s(min(mid, total))) - 0.5 * (n + 1) / rate_steps_s
        bursts.append((start, int(target)))
        pos = target
    return bursts


def _at_120(m, spm: float, a_fw: float, single_block: bool) -> bool:
    """The move ramps at ``$120`` both ways: one ``G94`` block is GRBL's own trapezoid."""
    return (
        single_block
        and math.isclose(m.accel_steps_s2 / spm, a_fw, rel_tol=1e-6)
        and math.isclose(m.decel_steps_s2 / spm, a_fw, rel_tol=1e-6)
    )


def _staircase_move(
    lines: list[str],
    dwell: _DwellClock,
    m,
    i: int,
    direction: int,
    spm: float,
    x_prev: float,
    pending_s: float,
    late_s: float,
    floor_mm_s: float,
    stop_s: float,
    burst_steps: int,
    travel_mm: tuple[float, float] | None,
) -> tuple[float, float]:
    """Append a slow move as bursts and dwells; its end position (mm) and the rest owed (s).

    The firmware's clock is modelled as measured on GRBL 1.1h (grbl-sim): a burst of ``n``
    steps at the floor rate ``r`` lasts ``n / r``, the stop then costs ``stop_s`` ($1 and the
    next block's start) before the next ``G4`` counts, and each dwell's 50 ms rounding is
    carried to the next one.  The rest owed is counted from the burst's end (the next dwell
    allows for the stop itself).
    """
    # Bursts at the floor; for a move that cruises above it (only its ramps dip below) a
    # quarter faster than its peak: at the floor rate it would fall behind (275 steps in
    # 7.75 s need 35.5 steps/s on average, more than AMASS's 30.52), and bursts at the peak
    # itself would leave no room for the stops between them.
    rate = floor_mm_s * spm
    peak = abs(float(m.v_cruise_steps_s))
    if peak > rate:
        rate = _STAIR_HEADROOM * peak
    feed = 60.0 * rate / spm
    bursts = _staircase_bursts(m, direction, x_prev * spm, rate, stop_s, burst_steps)
    end_fw = None  # modelled firmware time when the last burst's cycle stopped (before $1)
    pos = round(x_prev * spm)
    for start, target in bursts:
        x_mm = target / spm
        if travel_mm is not None and not (travel_mm[0] - 1e-9 <= x_mm <= travel_mm[1] + 1e-9):
            raise TravelLimitError(f"move {i}: position {x_mm!r} mm outside travel {travel_mm} mm")
        if end_fw is None:  # from the move's start, where the rest owed ends
            begin = m.t0_s - pending_s + late_s
        else:
            begin = end_fw + stop_s
        want = max(start - begin, 0.0)
        carry = dwell.carry_s
        lines.append(dwell.line(want))
        actual = want + carry - dwell.carry_s  # the dwell the firmware runs (50 ms grid)
        lines.append(f"G94 G1 X{step_text(int(target), spm)} F{feed:.7g}")
        end_fw = begin + actual + abs(target - pos) / rate
        pos = target
    if end_fw is None:
        return x_prev, pending_s + m.move_time_s
    # Counted from the burst's end: the next dwell subtracts the stop ($1 and the restart).
    return pos / spm, (m.t0_s + m.move_time_s) - end_fw


def _multi_block_move(
    lines: list[str],
    program: MotorProgram,
    m,
    i: int,
    direction: int,
    spm: float,
    x_prev: float,
    sample_dt_s: float,
    planner_blocks: int,
    compensate: bool,
    floor_mm_s: float,
    accel_mm_s2: float | None,
    vmax: float,
    max_rate_mm_min: float | None,
    travel_mm: tuple[float, float] | None,
    squeeze_s: float = 0.0,
    chord_steps: float = math.inf,
) -> tuple[float, float]:
    """Append one move as G93 blocks; its end position (mm) and last block's speed (mm/s).

    ``squeeze_s`` (s): finish that much sooner (every block proportionally shorter), to make
    up time the firmware lost at earlier stops; ``chord_steps``: see :func:`_sample_move`.
    """
    # The slow end of each ramp is one block whose mean speed is above the floor; how
    # long it is decides whether GRBL's $120 transitions can meet every later sample.
    # Try a few lengths (and fewer, longer segments) and keep the closest plan.
    best = None
    for cap in range(planner_blocks - 2, 0, -1):
        for factor in (1.02, 1.25, 1.5, 2.0, 3.0) if compensate else (1.02,):
            x_grid, kinds, t = _sample_move(
                program,
                m,
                direction,
                spm,
                x_prev,
                sample_dt_s,
                cap,
                floor_mm_s * spm,
                factor,
                chord_steps,
            )
            if squeeze_s > 0:
                t = m.t0_s + (t - m.t0_s) * (1.0 - squeeze_s / m.move_time_s)
            x_mm = x_grid / spm
            L = np.abs(np.diff(x_mm))
            dts = np.diff(t)
            if not compensate:
                best = (0.0, x_grid, kinds, t, L / dts)
                break
            c = _move_speeds(L, dts, kinds, accel_mm_s2, vmax)
            joined = np.r_[False, np.ones(L.size - 1, dtype=bool)]
            T = grbl_block_times(L, c, accel_mm_s2, joined)
            err = float(np.max(np.abs(np.cumsum(T) - np.cumsum(dts))))
            if float(np.min(c)) < floor_mm_s * (1 + 1e-9):
                err = math.inf
            if best is None or err < best[0]:
                best = (err, x_grid, kinds, t, c)
            if err < 1e-3:
                break
        if best is not None and best[0] < 1e-3:
            break
    _, x_grid, kinds, t, c = best
    x_mm = x_grid / spm
    L = np.abs(np.diff(x_mm))
    dts = np.diff(t)
    if compensate and float(np.min(c)) < floor_mm_s * (1 + 1e-9):
        j = int(np.argmin(c))
        raise _BelowFloor(
            f"move {i}: segment at t={t[j]:.6g} s needs {60 * c[j]:.6g} mm/min, below "
            f"GRBL's slowest motion {60 * floor_mm_s:.6g} mm/min at steps_per_mm={spm!r}"
        )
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
    for nj, Lj, cj in zip(x_grid[1:], L, c):
        lines.append(f"G1 X{step_text(int(nj), spm)} F{60.0 * cj / Lj:.6g}")
    return float(x_mm[-1]), float(c[-1])


__all__ = [
    "TravelLimitError",
    "grbl_block_times",
    "program_to_gcode",
]
