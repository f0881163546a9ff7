"""An emulated GRBL 1.1h controller driving an emulated diaphragm axis (X only).

Three layers, all deterministic for a given seed:

* :class:`Plant` -- the mechanism the controller cannot see: motor steps move the
  motor side ``u`` by ``gear * k_nominal`` mm per step (``k_nominal = 1/1000`` mm/step,
  ``gear`` = actual/nominal), lost steps drop a random fraction of a move's steps, a
  dead band of width ``backlash_mm`` sits between ``u`` and the output (aperture) ``y``,
  a homing switch closes at ``y <= switch_mm``, and an independent reference gauge
  reads ``y + gauge_offset_mm`` plus Gaussian noise, quantised to its resolution.
* :class:`MotionEngine` -- GRBL's planner for one axis: a 15-block look-ahead buffer,
  one acceleration (``$120``), nominal speed ``min(F, $110)`` (``F * length`` in G93
  inverse-time mode), junction speed ``min`` of the neighbouring nominal speeds in the
  same direction and 0 on a reversal, exit speed 0 at the end of the buffer, trapezoids
  re-planned whenever a block is added (also the one executing), feed hold decelerating
  at ``$120`` through block boundaries, abrupt stop on reset.
* :class:`Firmware` -- GRBL 1.1h's serial protocol: the 128-byte receive buffer (bytes
  beyond it are lost), realtime bytes ``?``, ``!``, ``~``, ``0x18``, ``0x85`` picked out of
  the stream, the line pre-parser (spaces, comments, upper case, 80-character limit),
  ``ok``/``error:N``/``ALARM:N``/``[MSG:...]`` replies with ``\\r\\n``, the banner after power
  up and reset, ``$$``, ``$N=value`` (EEPROM write: incoming bytes are lost meanwhile),
  ``$X``, ``$H``, ``$G``, ``$I``, ``$#``, ``$N``, ``$J=`` jogging, ``G0/G1/G4/G20/G21/G53/G90/G91/
  G93/G94``, status reports with ``$10``-dependent ``MPos``/``WPos``, ``Bf``, ``FS``, ``Pn``,
  ``WCO``, ``Ov`` fields and GRBL's refresh counters, alarms 1/2/3/6/9, soft limits
  (built as with ``HOMING_FORCE_SET_ORIGIN``: after ``$H`` towards negative the travel is
  ``[0, $130]``).  Differences from a 3-axis GRBL: ``Y``/``Z``/``A`` axis words, arcs, spindle,
  coolant, probing, ``G10``/``G92``/``G28``, ``$C``, ``$SLP`` and ``$RST`` reply ``error:20`` or
  ``error:3`` (unsupported), and the work offset is always zero.

Numbers are GRBL's: words are parsed into float32 with ``read_float``, targets become
steps with ``lround`` of a float32 product and reports are printed with ``printFloat``
(:mod:`vsibf.hardware.numerics`; ``build=avr`` for the ATmega328p, ``build=host`` for a
PC build).  Power-up follows ``main()``: with invalid EEPROM settings (``eeprom=blank`` or
``eeprom=old_version``) ``settings_init()`` prints ``error:7`` and the ``$$`` dump of the
restored defaults before the banner, and every open of the port is such a power-up
(DTR resets an Arduino).  Injected faults are listed in :attr:`Firmware.fault_log`;
:class:`TargetedFault` aims one at a known byte.

:class:`EmulatedDevice` ties a plant, a clock and the EEPROM together; the pyserial
handler (``emulator://``, :mod:`vsibf.hardware.protocol_emulator`) opens one.  A device
with a name (``emulator://bench``) outlives its port: reopening it power-cycles the
controller (position counter 0, as after a USB reconnect) while the plant stays where it
was.  See :func:`parse_url` for every URL parameter, including the injected faults.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from urllib.parse import parse_qsl, urlsplit

import numpy as np

from ..core.parameters import TABLE1
from .clock import ScaledClock, VirtualClock
from .codes import GRBL_DEFAULTS, INTEGER_SETTINGS, SETTING_CODES
from .job import grbl_settings
from .numerics import (
    BUILDS,
    GRBL_MAX_STEP_RATE_HZ,
    GRBL_MIN_FEED_MM_MIN,
    GRBL_MIN_STEP_RATE_HZ,
    GRBL_RESTART_S,
    grbl_dwell_s,
    mpos_text,
    print_float,
    read_float,
    steps_to_mpos,
    target_steps,
)

GRBL_VERSION = "1.1h"
BANNER = f"Grbl {GRBL_VERSION} ['$' for help]"
RX_BUFFER_SIZE = 128
LINE_BUFFER_SIZE = 80
BLOCK_BUFFER_SIZE = 15  # usable planner blocks (16-slot ring buffer)
#: Shortest time step between motion events, s (representable next to t ~ 1e5 s).
MIN_EVENT_S = 1e-9
MAX_STEP_RATE_HZ = GRBL_MAX_STEP_RATE_HZ
EPS = 1e-12


# --------------------------------------------------------------------------------------
# Plant
# --------------------------------------------------------------------------------------
@dataclass
class PlantConfig:
    """Physical parameters of the emulated diaphragm axis (mm, steps).

    Attributes
    ----------
    k_nominal_mm_per_step : float
        Design travel per motor step, mm/step (Table 1: 1/1000).
    gear : float
        Actual/nominal travel per step (1 = perfect gear ratio).
    backlash_mm : float
        Width of the dead band between motor and aperture, mm.
    lost_step_prob : float
        Probability that a commanded step is lost.
    noise_mm : float
        Standard deviation of the reference gauge's noise, mm.
    gauge_res_mm : float
        Resolution of the reference gauge, mm (0: not quantised).
    gauge_offset_mm : float
        Gauge reading at aperture position 0, mm.
    start_mm : float
        Aperture position at the first power-up (GRBL then reports MPos 0), mm.
    switch_mm : float
        Aperture position at which the homing switch closes, mm.
    switch_noise_mm : float
        Standard deviation of the switch's trigger point, mm.
    seed : int
        Seed of the plant's random numbers (noise, lost steps, switch).
    """

    k_nominal_mm_per_step: float = 1.0 / 1000.0
    gear: float = 1.0
    backlash_mm: float = 0.0
    lost_step_prob: float = 0.0
    noise_mm: float = 0.0
    gauge_res_mm: float = 0.0001
    gauge_offset_mm: float = 0.0
    start_mm: float = 0.0
    switch_mm: float = -1.0
    switch_noise_mm: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("k_nominal_mm_per_step", "gear"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("backlash_mm", "noise_mm", "gauge_res_mm", "switch_noise_mm"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 <= self.lost_step_prob < 1:
            raise ValueError(f"lost_step_prob must be in [0, 1), got {self.lost_step_prob!r}")


class Plant:
    """Motor, backlash, homing switch and reference gauge of the emulated axis."""

    def __init__(self, config: PlantConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.u_mm = float(config.start_mm)  # motor side
        self.y_mm = float(config.start_mm)  # output (aperture), middle of the play
        self.lost_steps = 0.0  # total steps lost so far
        self._switch_at = self._draw_switch()

    @property
    def mm_per_step(self) -> float:
        """Actual travel per motor step, mm/step."""
        return self.config.gear * self.config.k_nominal_mm_per_step

    def _draw_switch(self) -> float:
        c = self.config
        return c.switch_mm + (self.rng.normal(0.0, c.switch_noise_mm) if c.switch_noise_mm else 0.0)

    def draw_lost_fraction(self, steps: int) -> float:
        """Fraction of a move's ``steps`` that will be lost (random, seeded)."""
        p = self.config.lost_step_prob
        if p <= 0 or steps == 0:
            return 0.0
        return float(self.rng.binomial(abs(int(steps)), p)) / abs(int(steps))

    def apply_steps(self, dsteps: float, lost_fraction: float = 0.0) -> None:
        """Turn the motor by ``dsteps`` commanded steps (a fraction may be lost)."""
        if dsteps == 0:
            return
        self.lost_steps += abs(dsteps) * lost_fraction
        self.u_mm += dsteps * (1.0 - lost_fraction) * self.mm_per_step
        half = 0.5 * self.config.backlash_mm
        self.y_mm = min(max(self.y_mm, self.u_mm - half), self.u_mm + half)

    def switch_closed(self) -> bool:
        return self.y_mm <= self._switch_at + 1e-9

    def steps_to_switch(self, direction: int) -> float:
        """Commanded steps in ``direction`` until the homing switch closes (inf if never).

        A new trigger point is drawn (switch repeatability) at each call.
        """
        self._switch_at = self._draw_switch()
        half = 0.5 * self.config.backlash_mm
        if direction < 0:
            if self.y_mm <= self._switch_at:
                return 0.0
            u_needed = self._switch_at - half
            return max(0.0, (self.u_mm - u_needed) / self.mm_per_step)
        return math.inf  # the only switch is at the negative end

    def gauge_read(self) -> float:
        """What the independent reference gauge shows now, mm."""
        c = self.config
        x = self.y_mm + c.gauge_offset_mm
        if c.noise_mm:
            x += self.rng.normal(0.0, c.noise_mm)
        if c.gauge_res_mm:
            x = round(x / c.gauge_res_mm) * c.gauge_res_mm
        return float(x)


# --------------------------------------------------------------------------------------
# Planner and step generation
# --------------------------------------------------------------------------------------
@dataclass
class Block:
    """One planner block (a straight move of the single axis)."""

    steps: int
    steps_per_mm: float
    nominal_mm_s: float
    accel_mm_s2: float
    max_entry_mm_s: float
    kind: str = "gcode"  # "gcode", "jog" or "home"
    lost_fraction: float = 0.0
    line_number: int = 0

    @property
    def length_mm(self) -> float:
        return abs(self.steps) / self.steps_per_mm

    @property
    def direction(self) -> int:
        return 1 if self.steps > 0 else -1


class MotionEngine:
    """GRBL's look-ahead planner and trapezoid generator for one axis (mm, s).

    The planner's profile is followed exactly, except where it is slower than the step
    generator can go: GRBL 1.1h's AMASS steps at no less than ``min_step_rate_hz``
    (:data:`vsibf.hardware.numerics.GRBL_MIN_STEP_RATE_HZ`, 30.52 steps/s), so a ramp from or
    to rest runs its slow part at that rate (the profile's clock runs ahead of the
    wall clock there: the same distance in less time).
    """

    def __init__(
        self,
        plant: Plant,
        capacity: int = BLOCK_BUFFER_SIZE,
        min_step_rate_hz: float = GRBL_MIN_STEP_RATE_HZ,
    ) -> None:
        self.plant = plant
        self.min_step_rate_hz = float(min_step_rate_hz)
        self.capacity = capacity
        self.blocks: deque[Block] = deque()
        self.done_mm = 0.0  # progress in blocks[0]
        self.v = 0.0  # current speed, mm/s
        self.steps = 0  # GRBL's step counter (sys_position)
        self.block_start_steps = 0
        self.hold = False
        self.phases: list[list[float]] = []  # [[duration_s, accel_mm_s2], ...]
        self.on_block_done: Callable[[Block], None] | None = None

    # -- queries ---------------------------------------------------------------------
    def full(self) -> bool:
        return len(self.blocks) >= self.capacity

    def empty(self) -> bool:
        return not self.blocks

    def stopped(self) -> bool:
        return self.v == 0.0 and not self.phases

    def time_to_event(self) -> float:
        if not self.phases:
            return math.inf
        self._classify()
        ph = self.phases[0]
        if ph[2] and ph[0] > 0:  # clamped to the step-rate floor
            te = self._phase_distance(ph[0], ph[1]) / self._floor_mm_s()
        else:
            te = ph[0]
        # A phase of a picosecond (round-off at a junction) would end at t + te == t hours
        # into a run: wait at least MIN_EVENT_S so that advance() can finish it.
        return max(te, MIN_EVENT_S)

    # -- the step generator's floor (AMASS) -------------------------------------------
    def _floor_mm_s(self) -> float:
        return self.min_step_rate_hz / self.blocks[0].steps_per_mm if self.blocks else 0.0

    def _phase_distance(self, h: float, acc: float) -> float:
        return max(self.v * h + 0.5 * acc * h * h, 0.0)

    def _classify(self) -> None:
        """Split ``phases[0]`` where its speed crosses the floor; mark it clamped or not."""
        ph = self.phases[0]
        if len(ph) > 2:
            return
        vf, v = self._floor_mm_s(), self.v
        dur, acc = ph
        v_end = v + acc * dur
        if vf <= 0 or dur <= 0 or (v >= vf and v_end >= vf - 1e-12):
            ph.append(False)
        elif acc > 0 and v < vf < v_end:
            h = (vf - v) / acc
            self.phases[0:1] = [[h, acc, True], [dur - h, acc, False]]
        elif acc < 0 and v > vf > v_end:
            h = (v - vf) / -acc
            self.phases[0:1] = [[h, acc, False], [dur - h, acc, True]]
        else:
            ph.append(True)

    # -- commands --------------------------------------------------------------------
    def append(self, block: Block) -> None:
        if (
            self.blocks
            and self.blocks[-1].direction == block.direction
            and self.blocks[-1].kind == block.kind
        ):
            block.max_entry_mm_s = min(self.blocks[-1].nominal_mm_s, block.nominal_mm_s)
        else:
            block.max_entry_mm_s = 0.0
        block.lost_fraction = self.plant.draw_lost_fraction(block.steps)
        self.blocks.append(block)
        if len(self.blocks) == 1:
            self.done_mm = 0.0
            self.block_start_steps = self.steps
        if not self.hold:
            self._plan()

    def start_hold(self) -> None:
        self.hold = True
        a = self.blocks[0].accel_mm_s2 if self.blocks else 1.0
        self.phases = [[self.v / a, -a]] if self.v > 0 else []

    def resume(self) -> None:
        self.hold = False
        if self.blocks:
            self._plan()

    def abort(self) -> None:
        """Abrupt stop (reset, alarm, power loss): the queue is gone, the counter stays."""
        self.blocks.clear()
        self.phases = []
        self.v = 0.0
        self.done_mm = 0.0
        self.hold = False
        self.block_start_steps = self.steps

    def flush(self) -> None:
        """Discard the queue after a completed stop (jog cancel)."""
        self.abort()

    # -- planning --------------------------------------------------------------------
    def _exit_speed(self) -> float:
        nxt = 0.0
        for b in list(self.blocks)[:0:-1]:
            nxt = min(b.max_entry_mm_s, math.sqrt(nxt * nxt + 2.0 * b.accel_mm_s2 * b.length_mm))
        return nxt if len(self.blocks) > 1 else 0.0

    def _plan(self) -> None:
        b = self.blocks[0]
        a = b.accel_mm_s2
        rem = max(b.length_mm - self.done_mm, 0.0)
        v = self.v
        ve = min(self._exit_speed(), math.sqrt(v * v + 2 * a * rem))
        vp = min(b.nominal_mm_s, math.sqrt(max((2 * a * rem + v * v + ve * ve) / 2.0, 0.0)))
        phases: list[list[float]] = []
        if v > vp + 1e-9:  # faster than allowed (cannot happen with consistent junctions)
            vend = max(math.sqrt(max(v * v - 2 * a * rem, 0.0)), min(ve, v))
            d_dec = (v * v - vend * vend) / (2 * a)
            phases.append([(v - vend) / a, -a])
            if rem - d_dec > EPS and vend > 0:
                phases.append([(rem - d_dec) / vend, 0.0])
        else:
            v = self.v = min(v, vp)  # round-off at the junction
            d1 = (vp * vp - v * v) / (2 * a)
            d3 = (vp * vp - ve * ve) / (2 * a)
            d2 = max(rem - d1 - d3, 0.0)
            if vp > v:
                phases.append([(vp - v) / a, a])
            if d2 > EPS and vp > 0:
                phases.append([d2 / vp, 0.0])
            if vp > ve:
                phases.append([(vp - ve) / a, -a])
        self.phases = [p for p in phases if p[0] > 0]
        if not self.phases:  # nothing left to do in this block (rounding)
            self.phases = [[0.0, 0.0]]

    # -- integration -----------------------------------------------------------------
    def _set_progress(self, done_mm: float) -> None:
        b = self.blocks[0]
        self.done_mm = done_mm
        n = int(math.floor(done_mm * b.steps_per_mm + 1e-6))
        n = min(n, abs(b.steps))
        new = self.block_start_steps + b.direction * n
        if new != self.steps:
            self.plant.apply_steps(new - self.steps, b.lost_fraction)
            self.steps = new

    def _complete_block(self) -> None:
        b = self.blocks[0]
        end = self.block_start_steps + b.steps
        if end != self.steps:
            self.plant.apply_steps(end - self.steps, b.lost_fraction)
            self.steps = end
        self.blocks.popleft()
        self.block_start_steps = self.steps
        self.done_mm = 0.0
        if self.on_block_done is not None:
            self.on_block_done(b)

    def advance(self, dt: float) -> None:
        """Integrate the motion over ``dt`` seconds."""
        while dt > EPS and self.blocks and self.phases:
            b = self.blocks[0]
            self._classify()
            ph = self.phases[0]
            acc = ph[1]
            if ph[2]:  # at the step-rate floor: distance at vf, the profile's clock ahead
                vf = self._floor_mm_s()
                r = min(dt, self._phase_distance(ph[0], acc) / vf)
                if r >= self._phase_distance(ph[0], acc) / vf - EPS:
                    h = ph[0]
                else:
                    d = vf * r
                    disc = max(self.v * self.v + 2.0 * acc * d, 0.0)
                    h = (-self.v + math.sqrt(disc)) / acc if acc else d / max(self.v, EPS)
                    h = min(max(h, 0.0), ph[0])
            else:
                h = min(dt, ph[0])
                r = h
            rem = b.length_mm - self.done_mm
            dist = self._phase_distance(h, acc)
            if self.hold and dist >= rem - EPS and rem >= 0:
                # The hold's deceleration runs past the end of this block.
                disc = self.v * self.v + 2 * acc * rem
                hc = (-self.v + math.sqrt(max(disc, 0.0))) / acc if acc else rem / max(self.v, EPS)
                hc = min(max(hc, 0.0), h)
                self.v = max(self.v + acc * hc, 0.0)
                ph[0] -= hc
                dt -= hc
                self._complete_block()
                if not self.blocks:
                    self.v, self.phases = 0.0, []
                continue
            self._set_progress(min(self.done_mm + dist, b.length_mm))
            self.v = max(self.v + acc * h, 0.0)
            ph[0] -= h
            dt -= r
            if ph[0] <= EPS:
                self.phases.pop(0)
                if self.hold:
                    if not self.phases:
                        self.v = 0.0
                elif not self.phases:
                    self._complete_block()
                    if self.blocks:
                        self._plan()
        self._drop_spent_phases()

    def _drop_spent_phases(self) -> None:
        """Phases shorter than the time resolution end without time passing."""
        while self.blocks and self.phases and self.time_to_event() <= EPS:
            ph = self.phases.pop(0)
            if ph[0] > 0:  # a clamped sliver: no time passes, but its speed change does
                b = self.blocks[0]
                self._set_progress(
                    min(self.done_mm + self._phase_distance(ph[0], ph[1]), b.length_mm)
                )
                self.v = max(self.v + ph[1] * ph[0], 0.0)
            if self.phases:
                continue
            if self.hold:
                self.v = 0.0
            else:
                self._complete_block()
                if self.blocks:
                    self._plan()
        if not self.blocks:
            self.phases = []


# --------------------------------------------------------------------------------------
# Faults and sessions
# --------------------------------------------------------------------------------------
@dataclass
class TargetedFault:
    """One fault aimed at a known byte, for tests whose outcome must be known exactly.

    Attributes
    ----------
    direction : {"in", "out"}
        ``"in"``: a host write (one ``write`` call) containing ``match``; ``"out"``: a line the
        controller sends containing ``match``.
    match : bytes
        Text that selects the write or reply (the first one containing it).
    offset : int
        Index of the hit byte, counted from the start of ``match``.
    action : {"drop", "flip"}
        Lose the byte, or flip bit ``bit`` of it.
    bit : int
        Bit flipped by ``"flip"`` (0 = least significant).
    """

    direction: str
    match: bytes
    offset: int = 0
    action: str = "drop"
    bit: int = 0

    def __post_init__(self) -> None:
        if self.direction not in ("in", "out"):
            raise ValueError(f"direction must be 'in' or 'out', got {self.direction!r}")
        if self.action not in ("drop", "flip"):
            raise ValueError(f"action must be 'drop' or 'flip', got {self.action!r}")
        if not 0 <= self.offset < len(self.match):
            raise ValueError(f"offset must index a byte of match={self.match!r}, got {self.offset}")
        if not 0 <= self.bit < 8:
            raise ValueError(f"bit must be in 0..7, got {self.bit!r}")

    def apply(self, data: bytes) -> tuple[bytes, str] | None:
        """``data`` with the fault applied and a description, or ``None`` if it does not match."""
        i = data.find(self.match)
        if i < 0:
            return None
        k = i + self.offset
        old = data[k]
        if self.action == "drop":
            return data[:k] + data[k + 1 :], f"dropped byte {bytes([old])!r} of {data!r}"
        new = old ^ (1 << self.bit)
        return (
            data[:k] + bytes([new]) + data[k + 1 :],
            f"flipped bit {self.bit} of {bytes([old])!r} -> {bytes([new])!r} in {data!r}",
        )


@dataclass
class FaultConfig:
    """Faults injected into one session (probabilities per byte or per line; times in s).

    Attributes
    ----------
    drop_in, corrupt_in : float
        Probability that a byte sent to the controller is lost / has one bit flipped.
    drop_out, corrupt_out : float
        Same for bytes coming back from the controller.
    garbage : float
        Probability that a reply line is preceded by a line of random characters.
    delay_s : float
        Extra latency of every reply, s.
    drop_ok, dup_ok : float
        Probability that an ``ok`` is lost / sent twice.
    alarm_at_s : float
        Session time of an unsolicited hard-limit alarm (``ALARM:1``), s.
    reset_at_s : float
        Session time of a reset of the controller (as if ``0x18`` arrived), s.
    disconnect_at_s : float
        Session time after which the port is dead (``SerialException``), s.
    disconnect_after_lines : int
        Disconnect once this many lines have been received (0: never).
    seed : int
        Seed of the fault generator.
    targeted : list of TargetedFault
        Faults aimed at one byte of a given write or reply (Python API only; each fires
        once).
    """

    drop_in: float = 0.0
    corrupt_in: float = 0.0
    drop_out: float = 0.0
    corrupt_out: float = 0.0
    garbage: float = 0.0
    delay_s: float = 0.0
    drop_ok: float = 0.0
    dup_ok: float = 0.0
    alarm_at_s: float = math.inf
    reset_at_s: float = math.inf
    disconnect_at_s: float = math.inf
    disconnect_after_lines: int = 0
    seed: int = 0
    targeted: list[TargetedFault] = field(default_factory=list)


@dataclass
class SessionConfig:
    """Timing of the emulated controller (s) and the faults of one session.

    ``boot_s`` is the time from the reset (DTR toggled by opening the port) to GRBL's
    ``main()`` (the Arduino bootloader waits first); ``restore_s`` the EEPROM rewrite of
    ``settings_restore(SETTINGS_RESTORE_ALL)`` at a power-up with invalid settings (about
    200 EEPROM bytes at 3.3 ms each); ``eeprom_s`` one ``$N=value`` write.
    """

    boot_s: float = 0.5
    line_s: float = 0.0005
    status_latency_s: float = 0.005
    eeprom_s: float = 0.02
    restore_s: float = 0.7
    faults: FaultConfig = field(default_factory=FaultConfig)


def table1_eeprom(homing: bool = False, travel_mm: float = 40.0) -> dict[int, float]:
    """GRBL defaults with the paper's diaphragm axis: Table 1's limits as a lab job sets them
    (:func:`vsibf.hardware.job.grbl_settings`: ``$100=1000``, ``$110=36``, ``$120=0.03``).

    With ``homing``, ``$22=1`` and ``$23=1`` (search towards the closed end), ``$24=6``,
    ``$25=30`` mm/min, ``$27=1`` mm.  ``$130`` is ``travel_mm``.
    """
    g = grbl_settings(TABLE1.limits)
    axis = {100: g.steps_per_mm, 110: g.max_rate_mm_min, 120: g.accel_mm_s2}
    s = dict(GRBL_DEFAULTS)
    s.update({**axis, 130: float(travel_mm), 1: 255})
    if homing:
        s.update({22: 1, 23: 1, 24: 6.0, 25: 30.0, 27: 1.0})
    return s


#: Settings GRBL keeps as floats but prints without decimals (``N_DECIMAL_RPMVALUE = 0``).
_RPM_SETTINGS = (30, 31)
#: Acceleration settings: stored in mm/min^2 (``value*60*60``), printed divided by ``60*60``.
_ACCEL_SETTINGS = (120, 121, 122)


def stored_setting(number: int, value: float) -> float:
    """The value GRBL keeps for ``$number=value`` (``settings_store_global_setting``).

    Integer settings are truncated to ``uint8``/``uint16`` as GRBL's ``trunc(value)``; the
    others are float32 (accelerations as ``float(value*60*60)`` mm/min^2, returned here
    converted back to mm/s^2 as GRBL prints them).
    """
    if number in INTEGER_SETTINGS and number not in _RPM_SETTINGS:
        return float(math.trunc(float(value)))
    v = np.float32(value)
    if number in _ACCEL_SETTINGS:
        per_min2 = np.float32(np.float32(v * np.float32(60)) * np.float32(60))
        return float(np.float32(per_min2 / np.float32(3600)))
    return float(v)


def setting_text(number: int, value: float) -> str:
    """``$$`` text of a stored value (``report_grbl_settings``: integer, or ``printFloat``)."""
    if number in INTEGER_SETTINGS and number not in _RPM_SETTINGS:
        return str(int(value))
    return print_float(value, 0 if number in _RPM_SETTINGS else 3)


def grbl_default_settings() -> dict[int, float]:
    """What ``settings_restore`` writes: GRBL 1.1h's compiled defaults (``defaults.h``)."""
    return {n: stored_setting(n, v) for n, v in GRBL_DEFAULTS.items()}


class Firmware:
    """GRBL 1.1h's protocol and state machine for one power-on session."""

    def __init__(self, device: EmulatedDevice, cfg: SessionConfig, t_s: float) -> None:
        self.dev = device
        self.plant = device.plant
        self.settings = device.eeprom
        self.cfg = cfg
        self.faults = cfg.faults
        self.frng = np.random.default_rng(cfg.faults.seed + 7919)
        self.t = t_s
        self.t_open = t_s
        self.out: deque[tuple[float, bytes]] = deque()
        self.engine = MotionEngine(self.plant)
        self.engine.on_block_done = self._block_done
        self.lines_received = 0
        self.disconnected = False
        #: Every injected fault: ``(session time s, kind, what happened)``.
        self.fault_log: list[tuple[float, str, str]] = []
        #: ``error:7`` was reported at this power-up (settings restored to defaults).
        self.settings_restored = False
        self._fired: set[str] = set()
        self._faults_pending: list[tuple[float, str]] | None = None
        self._power_up(t_s)

    # ---------------------------------------------------------------- state helpers
    def _power_up(self, t: float) -> None:
        """``main()`` after a reset: ``settings_init()`` first, then the banner.

        With invalid EEPROM settings (a blank board, or a settings-version change)
        ``settings_init`` reports ``error:7``, restores the defaults
        (``settings_restore``) and prints them (``report_grbl_settings``), all before
        ``report_init_message`` prints the banner.  Bytes that arrive before the banner
        are lost: interrupts are still off, then ``serial_reset_read_buffer`` empties the
        receive buffer.
        """
        self.engine.steps = 0
        self.engine.block_start_steps = 0
        t_main = t + self.cfg.boot_s
        t_banner = t_main
        if not self.dev.eeprom_valid:
            self._emit("error:7", t_main)
            self.settings.clear()
            self.settings.update(grbl_default_settings())
            self.dev.eeprom_valid = True
            self.settings_restored = True
            t_banner = t_main + self.cfg.restore_s
            for n in SETTING_CODES:
                self._emit(f"${n}={setting_text(n, self.settings[n])}", t_banner)
        # HOMING_INIT_LOCK (config.h default): power up in alarm if homing is enabled
        self.state = "Alarm" if int(self.settings[22]) else "Idle"
        self._reset_runtime(t)
        self.busy_until = t_banner
        self.boot_until = t_banner
        self._emit("\r\n" + BANNER, t_banner)
        if self.state == "Alarm":
            self._emit("[MSG:'$H'|'$X' to unlock]", t_banner)

    def _reset_runtime(self, t: float) -> None:
        self.rx = bytearray()
        self.term_times: deque[float] = deque()
        self.waiting: tuple | None = None
        self.idle_lock_until = 0.0  # end of the $1 stepper lock after the last motion, s
        self.status_due: float | None = None
        self.critical = False
        self.hold_complete = False
        self.jog_cancel = False
        self.soft_alarm_pending = False
        self.home_phases: list | None = None
        self.wco_counter = 0
        self.ovr_counter = 0
        self.busy_until = t
        self.busy_drops = False
        self.modal = {"motion": 0, "distance": 90, "feed_mode": 94, "units": 21}
        self.feed = 0.0
        self.modal_prev_feed_mode = 94
        self.boot_until = t
        self.plan_steps = self.engine.steps
        # gc_sync_position(): the parser's position is the step counter in mm (float32)
        self.gc_pos_mm = steps_to_mpos(self.engine.steps, self.settings[100])

    @property
    def spm(self) -> float:
        return float(self.settings[100])

    def _log_fault(self, kind: str, detail: str) -> None:
        self.fault_log.append((self.t, kind, detail))

    def _targeted(self, direction: str, data: bytes) -> bytes:
        for k, tf in enumerate(self.faults.targeted):
            if tf.direction == direction:
                hit = tf.apply(data)
                if hit is not None:
                    del self.faults.targeted[k]
                    self._log_fault(f"targeted_{direction}", hit[1])
                    return hit[0]
        return data

    def _emit(self, text: str, t: float) -> None:
        f = self.faults
        lines = [text]
        if text == "ok":
            if f.drop_ok and self.frng.random() < f.drop_ok:
                self._log_fault("drop_ok", "an 'ok' was not sent")
                return
            if f.dup_ok and self.frng.random() < f.dup_ok:
                self._log_fault("dup_ok", "an 'ok' was sent twice")
                lines.append("ok")
        for line in lines:
            if f.garbage and self.frng.random() < f.garbage:
                n = int(self.frng.integers(3, 20))
                junk = bytes(self.frng.integers(33, 127, n).astype(np.uint8))
                self._log_fault("garbage", f"{junk!r} before {line!r}")
                self._emit_bytes(junk + b"\r\n", t)
            self._emit_bytes(line.encode("ascii") + b"\r\n", t)

    def _emit_bytes(self, data: bytes, t: float) -> None:
        f = self.faults
        if f.targeted:
            data = self._targeted("out", data)
        if f.drop_out or f.corrupt_out:
            buf = bytearray()
            for byte in data:
                if f.drop_out and self.frng.random() < f.drop_out:
                    self._log_fault("drop_out", f"lost {bytes([byte])!r} of {data!r}")
                    continue
                if f.corrupt_out and self.frng.random() < f.corrupt_out:
                    new = byte ^ (1 << int(self.frng.integers(0, 8)))
                    self._log_fault(
                        "corrupt_out", f"{bytes([byte])!r} -> {bytes([new])!r} in {data!r}"
                    )
                    byte = new
                buf.append(byte)
            data = bytes(buf)
        t_out = t + f.delay_s
        if self.out and self.out[-1][0] > t_out:
            t_out = self.out[-1][0]
        self.out.append((t_out, data))

    def take_output(self, t: float, limit: int | None = None) -> bytes:
        """Bytes the controller has sent by time ``t`` (at most ``limit``)."""
        buf = bytearray()
        while self.out and self.out[0][0] <= t + EPS:
            tt, data = self.out[0]
            if limit is not None and len(buf) + len(data) > limit:
                k = limit - len(buf)
                buf += data[:k]
                self.out[0] = (tt, data[k:])
                break
            buf += data
            self.out.popleft()
        return bytes(buf)

    def pending_output(self, t: float) -> int:
        return sum(len(d) for tt, d in self.out if tt <= t + EPS)

    def next_output_time(self) -> float:
        return self.out[0][0] if self.out else math.inf

    # ---------------------------------------------------------------- event loop
    def _fault_times(self) -> list[tuple[float, str]]:
        if self._faults_pending is None:
            f = self.faults
            self._faults_pending = [
                (self.t_open + dt, name)
                for name, dt in (
                    ("alarm", f.alarm_at_s),
                    ("reset", f.reset_at_s),
                    ("disconnect", f.disconnect_at_s),
                )
                if math.isfinite(dt)
            ]
        if self._fired:
            self._faults_pending = [x for x in self._faults_pending if x[1] not in self._fired]
        return self._faults_pending

    def _line_ready_time(self) -> float:
        if not self.term_times or self.critical or self.waiting is not None or self.state == "Home":
            return math.inf
        return max(self.term_times[0], self.busy_until) + self.cfg.line_s

    def next_event_time(self) -> float:
        """Earliest time at which something happens inside the controller."""
        if self.disconnected:
            return math.inf
        te = self.t + self.engine.time_to_event()
        tl = self._line_ready_time()
        if tl < te:
            te = tl
        if self.status_due is not None and self.status_due < te:
            te = self.status_due
        if self.waiting and self.waiting[0] == "dwell_timer" and self.waiting[1] < te:
            te = self.waiting[1]
        for t, _ in self._fault_times():
            if t < te:
                te = t
        return te

    def advance_to(self, t: float) -> None:
        """Run the controller up to time ``t`` (s), handling every event on the way."""
        for _ in range(10_000_000):
            if self.disconnected:
                return
            te = self.next_event_time()
            if te > t:
                break
            te = max(te, self.t)
            self._move_to_time(te)
            self._handle_events()
        self._move_to_time(max(t, self.t))

    def _move_to_time(self, t: float) -> None:
        dt = t - self.t
        self.engine.advance(max(dt, 0.0))
        if dt > 0:
            self.t = t
        self._after_motion()

    def _after_motion(self) -> None:
        eng = self.engine
        if self.state in ("Run", "Jog") and eng.empty():
            self.state = "Idle"
            # st_go_idle(): as the last segment ends the stepper ISR holds the motor locked
            # for $1 ms (unless $1=255) before the cycle stops, so what waits for the stop (a
            # dwell, the next line) starts that late, and the next block a little later still
            # (GRBL_RESTART_S: parsing and planning it; measured on grbl-sim).
            lock_ms = float(self.settings.get(1, 25.0))
            lock_s = (0.0 if lock_ms == 255 else lock_ms / 1000.0) + GRBL_RESTART_S
            self.idle_lock_until = self.t + lock_s
        if self.state == "Hold" and eng.stopped() and not self.hold_complete:
            self.hold_complete = True
            if self.jog_cancel:
                eng.flush()
                self._sync_positions()
                self.state = "Idle"
                self.jog_cancel = False
            elif self.soft_alarm_pending:
                eng.flush()
                self._sync_positions()
                self._critical_alarm(2)
            elif eng.empty():
                pass
        if self.state == "Home" and eng.empty() and self.home_phases is not None:
            self._next_home_phase()
        # protocol_buffer_synchronize(): a dwell waits for an empty planner and no cycle
        if (
            self.waiting
            and self.waiting[0] == "dwell"
            and eng.empty()
            and self.state
            in (
                "Idle",
                "Hold",
            )
        ):
            self.waiting = ("dwell_timer", max(self.t, self.idle_lock_until) + self.waiting[1])

    def _handle_events(self) -> None:
        t = self.t
        for tf, name in self._fault_times():
            if tf <= t + EPS:
                self._fired.add(name)
                if name == "alarm":
                    self._critical_alarm(1)
                elif name == "reset":
                    self._soft_reset()
                elif name == "disconnect":
                    self._disconnect()
                    return
        if self.status_due is not None and self.status_due <= t + EPS:
            self.status_due = None
            if not self.critical and self.state != "Home":
                self._emit(self._status_report(), t)
        if self.waiting and self.waiting[0] == "dwell_timer" and self.waiting[1] <= t + EPS:
            self.waiting = None
            self._emit("ok", t)
        if self._line_ready_time() <= t + EPS:
            self._process_line()

    def _disconnect(self) -> None:
        self.engine.abort()
        self.disconnected = True
        self.dev.disconnected = True

    # ---------------------------------------------------------------- input
    def receive(self, data: bytes, t: float) -> None:
        """Bytes arriving from the host at time ``t``."""
        self.advance_to(t)
        f = self.faults
        if f.targeted:
            data = self._targeted("in", bytes(data))
        for byte in data:
            if self.disconnected:
                return
            if t < self.boot_until - EPS:
                continue  # still booting: interrupts off, then the buffer is reset
            if self.busy_drops and t < self.busy_until:
                continue  # EEPROM write: interrupts off, the byte is lost
            if f.drop_in and self.frng.random() < f.drop_in:
                self._log_fault("drop_in", f"lost {bytes([byte])!r} of {bytes(data)!r}")
                continue
            if f.corrupt_in and self.frng.random() < f.corrupt_in:
                new = byte ^ (1 << int(self.frng.integers(0, 8)))
                self._log_fault(
                    "corrupt_in", f"{bytes([byte])!r} -> {bytes([new])!r} in {bytes(data)!r}"
                )
                byte = new
            self._receive_byte(byte, t)

    def _receive_byte(self, byte: int, t: float) -> None:
        if byte == 0x3F:  # '?'
            if self.status_due is None:
                self.status_due = t + self.cfg.status_latency_s
        elif byte == 0x21:  # '!'
            self._feed_hold()
        elif byte == 0x7E:  # '~'
            self._cycle_start()
        elif byte == 0x18:
            self._soft_reset()
        elif byte == 0x85:
            if self.state == "Jog":
                self._feed_hold()
        elif byte > 0x7F:
            pass  # other extended realtime commands (overrides, door) are ignored
        else:
            if len(self.rx) >= RX_BUFFER_SIZE - 1:
                return  # receive buffer full: byte lost
            self.rx.append(byte)
            if byte in (0x0A, 0x0D):
                self.term_times.append(t)
                self.lines_received += 1
                fa = self.faults.disconnect_after_lines
                if fa and self.lines_received >= fa:
                    self._fired.add("disconnect")
                    self._disconnect()

    def _feed_hold(self) -> None:
        if self.state in ("Run", "Jog"):
            self.jog_cancel = self.state == "Jog"
            self.state = "Hold"
            self.hold_complete = False
            self.engine.start_hold()
            self._after_motion()
        elif self.state == "Idle":
            # protocol_exec_rt_system(): "If IDLE, Grbl is not in motion. Simply indicate
            # suspend state and hold is complete." -- moves sent now wait for '~'.
            self.state = "Hold"
            self.hold_complete = True
            self.jog_cancel = False
            self.engine.start_hold()

    def _cycle_start(self) -> None:
        if self.state == "Hold" and self.hold_complete and not self.jog_cancel:
            self.hold_complete = False
            if self.engine.empty():
                self.state = "Idle"
            else:
                self.state = "Run"
                self.engine.resume()

    def _soft_reset(self) -> None:
        t = self.t
        eng = self.engine
        alarm = 0
        if self.state == "Home":
            alarm = 6
        elif self.state in ("Run", "Jog") or (self.state == "Hold" and not self.hold_complete):
            alarm = 3
        eng.abort()
        if alarm:
            self.state = "Alarm"
            self._emit(f"ALARM:{alarm}", t)
        elif self.state != "Alarm":
            self.state = "Idle"
        self.home_phases = None
        self._reset_runtime(t)
        self._emit("\r\n" + BANNER, t)
        if self.state == "Alarm":
            self._emit("[MSG:'$H'|'$X' to unlock]", t)

    def _critical_alarm(self, code: int) -> None:
        self.engine.abort()
        self._sync_positions()
        self.state = "Alarm"
        self.critical = True
        self.waiting = None
        self.home_phases = None
        self.soft_alarm_pending = False
        self._emit(f"ALARM:{code}", self.t)
        self._emit("[MSG:Reset to continue]", self.t)

    def _sync_positions(self) -> None:
        self.plan_steps = self.engine.steps
        self.gc_pos_mm = steps_to_mpos(self.engine.steps, self.spm)

    def _block_done(self, block: Block) -> None:
        if self.waiting and self.waiting[0] == "planner" and not self.engine.full():
            self.waiting = None

    # ---------------------------------------------------------------- status
    def _status_report(self) -> str:
        st = self.state
        if st == "Hold":
            st = "Jog" if self.jog_cancel else f"Hold:{0 if self.hold_complete else 1}"
        mask = int(self.settings[10])
        # report_realtime_status(): steps / $100 as a float, printFloat with 3 decimals
        pos = f"{mpos_text(self.engine.steps, self.spm)},0.000,0.000"
        parts = [st, ("MPos:" if mask & 1 else "WPos:") + pos]
        if mask & 2:
            parts.append(
                f"Bf:{BLOCK_BUFFER_SIZE - len(self.engine.blocks)},{RX_BUFFER_SIZE - len(self.rx)}"
            )
        rate = self.engine.v * 60.0
        parts.append(f"FS:{print_float(rate, 0)},0")
        if self.plant.switch_closed():
            parts.append("Pn:X")
        busy = self.state in ("Home", "Run", "Hold", "Jog")
        if self.wco_counter > 0:
            self.wco_counter -= 1
        else:
            self.wco_counter = 29 if busy else 9
            if self.ovr_counter == 0:
                self.ovr_counter = 1
            parts.append("WCO:0.000,0.000,0.000")
        if self.ovr_counter > 0:
            self.ovr_counter -= 1
        else:
            self.ovr_counter = 19 if busy else 9
            parts.append("Ov:100,100,100")
        return "<" + "|".join(parts) + ">"

    # ---------------------------------------------------------------- lines
    def _pop_line(self) -> tuple[str, bool]:
        """Remove the first line from the receive buffer; pre-parse it like GRBL."""
        i = next(k for k, b in enumerate(self.rx) if b in (0x0A, 0x0D))
        raw = bytes(self.rx[:i])
        del self.rx[: i + 1]
        self.term_times.popleft()
        out = []
        comment = None
        overflow = False
        for b in raw:
            c = chr(b)
            if comment == "(":
                if c == ")":
                    comment = None
                continue
            if comment == ";":
                continue
            if c == "(":
                comment = "("
            elif c == ";":
                comment = ";"
            elif c <= " " or c == "/":
                continue
            else:
                if len(out) >= LINE_BUFFER_SIZE - 1:
                    overflow = True
                else:
                    out.append(c.upper())
        return "".join(out), overflow

    def _process_line(self) -> None:
        t = self.t
        # peek: motion lines wait for a free planner block
        if self.engine.full() and self._head_needs_block():
            self.waiting = ("planner",)
            return
        line, overflow = self._pop_line()
        self.busy_until = t
        self.busy_drops = False
        if overflow:
            status = 11
        elif line == "":
            status = 0
        elif line[0] == "$":
            status = self._system_command(line)
        elif self.state in ("Alarm", "Jog"):
            status = 9
        else:
            status = self._gcode(line)
        if status is None:
            return  # reply comes later (dwell, homing)
        self._emit("ok" if status == 0 else f"error:{status}", self.busy_until)

    def _head_needs_block(self) -> bool:
        i = next(k for k, b in enumerate(self.rx) if b in (0x0A, 0x0D))
        text = bytes(self.rx[:i]).decode("ascii", "replace").upper().replace(" ", "")
        if text.startswith("$"):
            return text.startswith("$J")
        return any(c in text for c in "XYZ")

    # ---------------------------------------------------------------- $ commands
    def _system_command(self, line: str) -> int | None:
        st = self.state
        if line == "$":
            self._emit(
                "[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]", self.t
            )
            return 0
        if line.startswith("$J"):
            if st not in ("Idle", "Jog"):
                return 8
            if len(line) < 3 or line[2] != "=":
                return 3
            return self._gcode(line[3:], jog=True)
        if line in ("$$", "$G", "$C", "$X") or (
            len(line) > 2 and line[1] in "$GCX" and not line[1:2].isdigit()
        ):
            if len(line) != 2:
                return 3
            cmd = line[1]
            if cmd == "$":
                if st in ("Run", "Hold"):
                    return 8
                for n in SETTING_CODES:
                    self._emit(f"${n}={setting_text(n, self.settings[n])}", self.t)
                return 0
            if cmd == "G":
                m = self.modal
                self._emit(
                    f"[GC:G{m['motion']} G54 G17 G{m['units']} G{m['distance']} G{m['feed_mode']} "
                    f"M5 M9 T0 F{self.feed:g} S0]",
                    self.t,
                )
                return 0
            if cmd == "X":
                if st == "Alarm":
                    self._emit("[MSG:Caution: Unlocked]", self.t)
                    self.state = "Idle"
                return 0
            return 3  # $C check mode: not emulated
        if st not in ("Idle", "Alarm"):
            return 8
        cmd = line[1]
        if cmd == "#":
            for name in ("G54", "G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"):
                self._emit(f"[{name}:0.000,0.000,0.000]", self.t)
            self._emit("[TLO:0.000]", self.t)
            self._emit("[PRB:0.000,0.000,0.000:0]", self.t)
            return 0
        if cmd == "H":
            if len(line) != 2:
                return 3
            if not int(self.settings[22]):
                return 5
            self._start_homing()
            return None
        if cmd == "I":
            if len(line) == 2:
                self._emit(f"[VER:{GRBL_VERSION}.20190830:vsibf emulator]", self.t)
                self._emit(f"[OPT:VZ,{BLOCK_BUFFER_SIZE},{RX_BUFFER_SIZE}]", self.t)
                return 0
            return 3
        if cmd == "N":
            if len(line) == 2:
                self._emit("$N0=", self.t)
                self._emit("$N1=", self.t)
                return 0
            return 3
        if cmd in "SR":
            return 3  # $SLP, $RST=: not emulated
        # $<number>=<value>
        num, k = read_float(line, 1, build=self.dev.build)
        if num is None:
            return 3  # not a '$' command GRBL knows
        if k >= len(line) or line[k] != "=":
            return 3
        val, k2 = read_float(line, k + 1, build=self.dev.build)
        if val is None:
            return 2
        if k2 != len(line) or num > 255:
            return 3
        return self._store_setting(int(num), val)

    def _store_setting(self, n: int, value: float) -> int:
        if value < 0:
            return 4
        s = self.settings
        if n not in SETTING_CODES:
            return 3
        value = stored_setting(n, value)
        if n == 0 and value < 3:
            return 6
        if n == 20 and value and not int(s[22]):
            return 10
        if n in (100, 101, 102) and value * s[n + 10] > MAX_STEP_RATE_HZ * 60:
            return 12
        if n in (110, 111, 112) and value * s[n - 10] > MAX_STEP_RATE_HZ * 60:
            return 12
        s[n] = value
        if n == 22 and not value:
            s[20] = 0
        # EEPROM write: serial input is blocked (bytes arriving meanwhile are lost)
        self.busy_until = self.t + self.cfg.eeprom_s
        self.busy_drops = True
        return 0

    # ---------------------------------------------------------------- homing
    def _start_homing(self) -> None:
        s = self.settings
        self.state = "Home"
        self.waiting = ("home",)
        direction = -1 if int(s[23]) & 1 else 1
        seek = min(s[25], s[110]) / 60.0
        locate = min(s[24], s[110]) / 60.0
        pull = s[27]
        self.home_phases = [
            ("seek", direction, seek, 1.5 * s[130]),
            ("pull", -direction, seek, pull),
            ("locate", direction, locate, 5.0 * pull),
            ("pull", -direction, locate, pull),
        ]
        self._next_home_phase()

    def _next_home_phase(self) -> None:
        if not self.home_phases:
            # homing done: machine origin here (HOMING_FORCE_SET_ORIGIN)
            self.home_phases = None
            self.engine.steps = 0
            self.engine.block_start_steps = 0
            self._sync_positions()
            self.state = "Idle"
            self.waiting = None
            self._emit("ok", self.t)
            return
        kind, direction, speed, limit_mm = self.home_phases.pop(0)
        spm = self.spm
        if kind in ("seek", "locate"):
            need = self.plant.steps_to_switch(direction)  # commanded steps until the switch closes
            if need > limit_mm * spm:
                self.home_phases = None
                self._alarm_homing(9)
                return
            steps = direction * max(int(math.ceil(need)), 0)
        else:
            steps = direction * int(round(limit_mm * spm))
        if steps == 0:
            self._next_home_phase()
            return
        self.engine.append(Block(steps, spm, speed, s_accel(self.settings), 0.0, kind="home"))

    def _alarm_homing(self, code: int) -> None:
        self.engine.abort()
        self.state = "Alarm"
        self.waiting = None
        self._emit(f"ALARM:{code}", self.t)
        self._emit("[MSG:Reset to continue]", self.t)
        self.critical = True

    # ---------------------------------------------------------------- G-code
    def _gcode(self, line: str, jog: bool = False) -> int | None:
        words, err = _parse_words(line, self.dev.build)
        if err:
            return err
        modal = dict(self.modal)
        gwords = [v for k, v in words if k == "G"]
        mwords = [v for k, v in words if k == "M"]
        vals: dict[str, float] = {}
        for k, v in words:
            if k in ("G", "M"):
                continue
            if k in vals:
                return 25
            vals[k] = v
        if mwords:
            return 20
        groups: dict[str, int] = {}
        dwell = False
        g53 = False
        for g in gwords:
            if g != int(g):
                return 20
            g = int(g)
            grp = {
                0: "motion",
                1: "motion",
                4: "nonmodal",
                53: "nonmodal",
                90: "distance",
                91: "distance",
                93: "feed_mode",
                94: "feed_mode",
                20: "units",
                21: "units",
            }.get(g)
            if grp is None:
                return 20
            if grp in groups:
                return 21
            groups[grp] = g
            if g == 4:
                dwell = True
            elif g == 53:
                g53 = True
            else:
                modal[grp] = g
        for k in vals:
            if k not in ("X", "F", "P", "N"):
                return 20  # Y/Z/A..., S, T, I/J/K, R, L: not emulated on this single axis
        if "N" in vals and not (0 <= vals["N"] <= 9999999):
            return 27
        if jog:
            if any(g not in (20, 21, 90, 91, 53) for g in map(int, gwords)) or "P" in vals:
                return 16
            if "F" not in vals:
                return 22
            if "X" not in vals:
                return 26
        if "F" in vals and vals["F"] < 0:
            return 4
        if dwell:
            if "P" not in vals:
                return 28
            if vals["P"] < 0:
                return 4
            if "X" in vals and not g53:
                return 24
        elif "P" in vals:
            return 36
        if g53 and modal["motion"] not in (0, 1):
            return 30
        inch = modal["units"] == 20
        unit = 25.4 if inch else 1.0
        inverse = modal["feed_mode"] == 93 and not jog
        motion = 1 if jog else modal["motion"]
        feed = self.feed
        if "F" in vals:
            feed = float(vals["F"]) * (1.0 if inverse else unit)
        target = None
        if "X" in vals and not dwell:
            # gc_execute_line(): float32 arithmetic throughout (MM_PER_INCH = 25.40f; the
            # work offset, always zero here, adds nothing); relative moves add to the
            # parser's position, which is the last target, not the step counter.
            x = np.float32(vals["X"] * np.float32(25.4)) if inch else vals["X"]
            absolute = modal["distance"] == 90 or g53
            target = x if absolute else np.float32(self.gc_pos_mm + x)
            if motion == 1:
                if inverse and "F" not in vals:
                    return 22
                if not inverse and feed <= 0:
                    return 22
        s = self.settings
        if target is not None and int(s[20]):
            lo, hi = (0.0, s[130]) if int(s[23]) & 1 else (-s[130], 0.0)
            if not lo - 1e-9 <= target <= hi + 1e-9:
                if jog:
                    return 15
                if self.engine.stopped() or self.engine.empty():
                    self._critical_alarm(2)
                else:  # decelerate first (position kept), then alarm
                    self.soft_alarm_pending = True
                    self._feed_hold()
                    self.waiting = ("softlimit",)
                return None
        # -- execute (the line is valid) --
        if not jog:
            self.modal = modal
            if inverse or (
                modal["feed_mode"] == 94 and self.modal_prev_feed_mode == 93 and "F" not in vals
            ):
                self.feed = 0.0  # G93: F is not modal (and undefined again after G94)
            elif "F" in vals:
                self.feed = feed
            self.modal_prev_feed_mode = modal["feed_mode"]
        if dwell:
            self.waiting = ("dwell", grbl_dwell_s(float(vals["P"])))  # 50 ms steps
            self._after_motion()
            return None
        if target is None:
            return 0
        tsteps = target_steps(target, self.spm)  # planner.c: lround(target*steps_per_mm)
        d = tsteps - self.plan_steps
        self.gc_pos_mm = target
        if d == 0:
            return 0
        length = abs(d) / self.spm
        if motion == 0:
            rate = s[110]
        else:
            rate = feed * length if inverse else feed
            rate = min(rate, s[110])
        rate = max(rate, GRBL_MIN_FEED_MM_MIN)  # plan_compute_profile_nominal_speed()
        kind = "jog" if jog else "gcode"
        self.engine.append(
            Block(
                d,
                self.spm,
                rate / 60.0,
                s_accel(s),
                0.0,
                kind=kind,
                line_number=int(vals.get("N", 0)),
            )
        )
        self.plan_steps = tsteps
        if self.state == "Idle":
            self.state = "Jog" if jog else "Run"
        return 0


def s_accel(settings: dict[int, float]) -> float:
    return float(settings[120])


def _parse_words(line: str, build: str) -> tuple[list[tuple[str, np.float32]], int]:
    """Letter/value words of a pre-parsed line; values are GRBL's float32 (``read_float``)."""
    words = []
    i = 0
    while i < len(line):
        c = line[i]
        if not ("A" <= c <= "Z"):
            return [], 1
        v, j = read_float(line, i + 1, build=build)
        if v is None:
            return [], 2
        words.append((c, v))
        i = j
    return words, 0


# --------------------------------------------------------------------------------------
# Devices and URLs
# --------------------------------------------------------------------------------------
class DeviceDisconnected(Exception):
    """The emulated device's port is dead (raised as ``SerialException`` by the handler)."""


class EmulatedDevice:
    """A plant, its clock, its EEPROM and (while a port is open) a firmware session.

    Parameters
    ----------
    plant : PlantConfig
        The mechanism.
    eeprom : dict
        Initial GRBL settings (``$N`` -> value).
    speedup : float or None
        ``None``: virtual clock (time advances only when the host waits); otherwise
        emulated seconds per real second.
    build : {"avr", "host"}
        Float arithmetic of the firmware (:mod:`vsibf.hardware.numerics`): the
        ATmega328p board, or GRBL compiled for a PC.
    eeprom_valid : bool
        False for a blank EEPROM or one written by another settings version: the next
        power-up reports ``error:7`` and restores GRBL's defaults.
    """

    def __init__(
        self,
        plant: PlantConfig,
        eeprom: dict[int, float],
        speedup: float | None = None,
        *,
        build: str = "avr",
        eeprom_valid: bool = True,
    ) -> None:
        if build not in BUILDS:
            raise ValueError(f"build must be one of {BUILDS}, got {build!r}")
        self.plant = Plant(plant)
        self.eeprom = {n: stored_setting(n, v) for n, v in eeprom.items()}
        self.build = build
        self.eeprom_valid = bool(eeprom_valid)
        self.clock = VirtualClock() if speedup is None else ScaledClock(speedup)
        self.firmware: Firmware | None = None
        self.disconnected = False
        self.sessions = 0

    def power_on(self, session: SessionConfig) -> Firmware:
        """Open the port: the controller resets (as GRBL does when DTR toggles)."""
        if self.firmware is not None and not self.firmware.disconnected:
            # finish the previous session's motion up to now (the motor keeps running)
            self.firmware.advance_to(self.clock.now())
            self.firmware.engine.abort()
        self.disconnected = False
        self.sessions += 1
        self.firmware = Firmware(self, session, self.clock.now())
        return self.firmware

    def gauge_mm(self) -> float:
        """Reading of the independent reference gauge now, mm."""
        if self.firmware is not None and not self.firmware.disconnected:
            self.firmware.advance_to(self.clock.now())
        return self.plant.gauge_read()


_DEVICES: dict[str, EmulatedDevice] = {}

#: URL parameter -> (target, attribute, type).
URL_PARAMS: dict[str, tuple[str, str, type]] = {
    "gear": ("plant", "gear", float),
    "backlash": ("plant", "backlash_mm", float),
    "lost": ("plant", "lost_step_prob", float),
    "noise": ("plant", "noise_mm", float),
    "gauge_res": ("plant", "gauge_res_mm", float),
    "gauge_offset": ("plant", "gauge_offset_mm", float),
    "start": ("plant", "start_mm", float),
    "switch": ("plant", "switch_mm", float),
    "switch_noise": ("plant", "switch_noise_mm", float),
    "seed": ("plant", "seed", int),
    "boot": ("session", "boot_s", float),
    "status_latency": ("session", "status_latency_s", float),
    "eeprom_time": ("session", "eeprom_s", float),
    "restore_time": ("session", "restore_s", float),
    "drop_in": ("fault", "drop_in", float),
    "corrupt_in": ("fault", "corrupt_in", float),
    "drop_out": ("fault", "drop_out", float),
    "corrupt_out": ("fault", "corrupt_out", float),
    "garbage": ("fault", "garbage", float),
    "delay": ("fault", "delay_s", float),
    "drop_ok": ("fault", "drop_ok", float),
    "dup_ok": ("fault", "dup_ok", float),
    "alarm_at": ("fault", "alarm_at_s", float),
    "reset_at": ("fault", "reset_at_s", float),
    "disconnect_at": ("fault", "disconnect_at_s", float),
    "disconnect_after": ("fault", "disconnect_after_lines", int),
    "fault_seed": ("fault", "seed", int),
    "speedup": ("device", "speedup", float),
    "homing": ("device", "homing", int),
    "travel": ("device", "travel_mm", float),
    "build": ("firmware", "build", str),
    "eeprom": ("firmware", "eeprom", str),
}

#: Allowed values of the text URL parameters.
_URL_CHOICES: dict[str, tuple[str, ...]] = {
    "build": BUILDS,
    "eeprom": ("valid", "blank", "old_version"),
}


@dataclass
class EmulatorURL:
    """A parsed ``emulator://[name][?key=value&...]`` URL."""

    name: str
    plant: PlantConfig
    session: SessionConfig
    speedup: float | None
    homing: bool
    travel_mm: float
    build: str | None = None
    eeprom: str | None = None


#: Allowed ``speedup`` (emulated s per real s) of an emulator URL.
SPEEDUP_RANGE = (1e-2, 1e6)


def parse_url(url: str) -> EmulatorURL:
    """Parse an ``emulator://`` URL (raises ``ValueError`` naming a bad parameter).

    Parameters (all optional)
    -------------------------
    Plant: ``gear`` (actual/nominal), ``backlash`` (mm), ``lost`` (probability per step),
    ``noise`` (gauge sd, mm), ``gauge_res`` (mm), ``gauge_offset`` (mm), ``start`` (mm),
    ``switch`` (mm), ``switch_noise`` (mm), ``seed``.
    Controller: ``homing=1`` (``$22=1``, power-up in alarm until ``$H``), ``travel`` (``$130``,
    mm), ``boot`` (s until GRBL's ``main()``), ``status_latency`` (s), ``eeprom_time`` (s),
    ``restore_time`` (s, the EEPROM rewrite after ``error:7``).
    Firmware (applied at every open, also of a named device): ``build=avr`` (default, the
    ATmega328p's float32 arithmetic) or ``build=host`` (GRBL compiled for a PC);
    ``eeprom=blank`` (a freshly flashed board) or ``eeprom=old_version`` (settings written
    by another settings version): this power-up prints ``error:7`` and the ``$$`` dump of
    GRBL's defaults (``$100=250``, ``$110=500``, ``$120=10``, ...) before the banner, and
    those defaults replace the Table 1 settings; ``eeprom=valid`` (default) boots normally.
    Clock: ``speedup`` (emulated s per real s; absent = virtual clock).
    Faults: ``drop_in``, ``corrupt_in``, ``drop_out``, ``corrupt_out``, ``garbage``,
    ``drop_ok``, ``dup_ok`` (probabilities), ``delay`` (s), ``alarm_at``, ``reset_at``,
    ``disconnect_at`` (session s), ``disconnect_after`` (lines), ``fault_seed``.
    """
    parts = urlsplit(url)
    if parts.scheme.lower() != "emulator":
        raise ValueError(f"url must start with 'emulator://', got {url!r}")
    name = parts.netloc + parts.path.strip("/")
    kw: dict[str, dict] = {"plant": {}, "session": {}, "fault": {}, "device": {}, "firmware": {}}
    for key, raw in parse_qsl(parts.query, keep_blank_values=True):
        if key not in URL_PARAMS:
            raise ValueError(
                f"unknown emulator URL parameter {key!r} in {url!r}; known: {sorted(URL_PARAMS)}"
            )
        target, attr, typ = URL_PARAMS[key]
        if typ is str:
            if raw not in _URL_CHOICES[key]:
                raise ValueError(
                    f"emulator URL parameter {key}={raw!r} must be one of {_URL_CHOICES[key]}"
                )
            kw[target][attr] = raw
            continue
        try:
            value = float(raw)
        except ValueError as exc:
            raise ValueError(f"emulator URL parameter {key}={raw!r} must be a number") from exc
        if typ is int:
            if not (math.isfinite(value) and value == int(value)):
                raise ValueError(
                    f"emulator URL parameter {key}={raw!r} must be a finite integer"
                ) from None
            value = int(value)
        else:
            value = typ(value)
        if (
            typ is float
            and not math.isfinite(value)
            and not (attr.endswith("_at_s") and value == math.inf)
        ):
            raise ValueError(f"emulator URL parameter {key}={raw!r} must be finite")
        if value < 0 and attr not in ("gauge_offset_mm", "start_mm", "switch_mm"):
            raise ValueError(f"emulator URL parameter {key}={raw!r} must be >= 0")
        kw[target][attr] = value
    for key in ("drop_in", "corrupt_in", "drop_out", "corrupt_out", "garbage", "drop_ok", "dup_ok"):
        if kw["fault"].get(key, 0) > 1:
            raise ValueError(
                f"emulator URL parameter {key} is a probability in [0, 1], got {kw['fault'][key]!r}"
            )
    speedup = kw["device"].get("speedup")
    if speedup is not None and not SPEEDUP_RANGE[0] <= speedup <= SPEEDUP_RANGE[1]:
        # Below the range an emulated second takes hours of real time: every deadline of the
        # driver (on the emulated clock) would be days away.
        raise ValueError(
            f"emulator URL parameter speedup must be in [{SPEEDUP_RANGE[0]:g}, "
            f"{SPEEDUP_RANGE[1]:g}] (emulated s per real s), got {speedup!r}"
        )
    session = SessionConfig(**kw["session"], faults=FaultConfig(**kw["fault"]))
    return EmulatorURL(
        name=name,
        plant=PlantConfig(**kw["plant"]),
        session=session,
        speedup=speedup,
        homing=bool(kw["device"].get("homing", 0)),
        travel_mm=float(kw["device"].get("travel_mm", 40.0)),
        build=kw["firmware"].get("build"),
        eeprom=kw["firmware"].get("eeprom"),
    )


def open_device(url: str) -> tuple[EmulatedDevice, Firmware]:
    """Device for ``url`` (a named one is reused) and a freshly powered-up session."""
    u = parse_url(url)
    dev = _DEVICES.get(u.name) if u.name else None
    if dev is None:
        dev = EmulatedDevice(u.plant, table1_eeprom(u.homing, u.travel_mm), u.speedup)
        if u.name:
            _DEVICES[u.name] = dev
    if u.build is not None:
        dev.build = u.build  # (re)flashed with this build
    if u.eeprom is not None and u.eeprom != "valid":
        dev.eeprom_valid = False
    return dev, dev.power_on(u.session)


def forget_device(name: str) -> None:
    """Drop the named emulated device (its plant, clock and EEPROM)."""
    _DEVICES.pop(name, None)


def device(name: str) -> EmulatedDevice:
    """The named emulated device (``KeyError`` if it was never opened)."""
    return _DEVICES[name]


__all__ = [
    "BANNER",
    "Block",
    "TargetedFault",
    "grbl_default_settings",
    "setting_text",
    "stored_setting",
    "EmulatedDevice",
    "EmulatorURL",
    "FaultConfig",
    "Firmware",
    "MotionEngine",
    "Plant",
    "PlantConfig",
    "SessionConfig",
    "forget_device",
    "device",
    "open_device",
    "parse_url",
    "table1_eeprom",
]
