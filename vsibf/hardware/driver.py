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

Power-up: opening the port resets an Arduino (DTR), so GRBL boots on every connect.
Whatever it prints before its banner is boot output, not replies: ``error:7`` there means
its EEPROM held no valid settings (a blank board, or a settings-version change) and it
restored its compiled defaults; the driver warns with :class:`GrblSettingsRestored`,
naming ``$100``, ``$110``, ``$120`` as read back, and carries on.

Positions: GRBL reads numbers as 32-bit floats and rounds a target to a step with
``lround`` (half a step away from zero; :mod:`vsibf.hardware.numerics`).  The driver
picks the step GRBL gives the requested position and sends a text that every GRBL
build reads as exactly that step, so it knows the step the axis will end on and checks
the reported position against it.

Transmission errors: a line whose ``error:N`` reply is a syntax error that line noise
can cause (a lost or flipped byte: ``TRANSMISSION_ERROR_CODES``) is re-sent, up to
``line_attempts`` times in all, if re-sending it cannot move the axis twice: absolute
moves (``G90``/``G53``), settings, ``$$``-style queries, ``$H``, ``$X``, dwells, modal-only
lines (GRBL executes nothing of a line it rejects).  Relative moves (``G91``) and lines
whose distance mode is not explicit are never re-sent; nor are lines of :meth:`stream`
(later lines are already queued behind them).  Each re-send is recorded in
:attr:`GrblMotor.recovered`.
"""

from __future__ import annotations

import logging
import math
import re
import warnings
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import serial

from ..core.motion import MotorProgram, trapezoid_duration_s, trapezoid_phases
from ..core.parameters import TABLE1
from ..core.validation import strict_flag, strict_integer, strict_pair, strict_real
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
from .gcode import TravelLimitError, program_to_gcode
from .numerics import (
    COORD_DECIMALS_MM,
    decimal_text,
    grbl_min_speed_mm_s,
    parse_number,
    step_text,
    steps_of_text,
    steps_to_mpos,
    target_steps,
)

log = logging.getLogger(__name__)

_BANNER = re.compile(r"^Grbl (\S+) \['\$' for help\]$")
_SETTING = re.compile(r"^\$(\d+)=(-?[0-9.]+)")
_STATES = ("Idle", "Run", "Hold", "Jog", "Alarm", "Door", "Check", "Home", "Sleep")

#: ``error:N`` codes a lost or corrupted byte can cause in a line that was valid when sent
#: (GRBL's parser errors: letters, numbers, '$' statements, overflow of merged lines,
#: unsupported/duplicated/conflicting words, missing values, jog syntax and jog travel).
#: State errors (``5``-``10``, ``12``-``14``, ``17``) are never taken for line noise.
TRANSMISSION_ERROR_CODES: frozenset[int] = frozenset({1, 2, 3, 11, 15, 16, *range(20, 39)})

#: The diaphragm axis's default travel, mm: closed (0) to the Table 1 machine's largest
#: aperture ``phi0`` (the driver's soft limits and the calibration traverse's).
DEFAULT_TRAVEL_MM = (0.0, TABLE1.limits.phi_max_mm)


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
    attempts : int
        How many times the line was sent (more than 1 after transmission-error retries).
    """

    def __init__(self, code: int, line: str, attempts: int = 1) -> None:
        self.code, self.line, self.attempts = code, line, attempts
        sent = f" (sent {attempts} times)" if attempts > 1 else ""
        super().__init__(f"GRBL error:{code} ({error_text(code)}) in reply to {line!r}{sent}")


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


class GrblSettingsRestored(UserWarning):
    """GRBL reported ``error:7`` at power-up: it restored its default settings.

    Attributes
    ----------
    settings : dict
        The settings read back after the restore (``$N`` -> value).
    """

    def __init__(self, message: str, settings: dict[int, float]) -> None:
        super().__init__(message)
        self.settings = dict(settings)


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
# Driver
# --------------------------------------------------------------------------------------
_DWELL = re.compile(r"G0*4(?![0-9.]).*?P([0-9.]+)")


def _dwell_s(line: str) -> float:
    """Dwell time of a ``G4 P<s>`` line, s (0 for other lines)."""
    m = _DWELL.search(line.upper().replace(" ", ""))
    return float(m.group(1)) if m else 0.0


_G_WORD = re.compile(r"G0*(\d+)(?:\.\d+)?")
#: ``$`` commands that change nothing when repeated (queries, unlock, homing, jog cancel-free).
_SAFE_SYSTEM = {"$", "$$", "$G", "$I", "$#", "$N", "$X", "$H", "$C"}


def resendable(line: str) -> bool:
    """True if sending ``line`` again cannot move the axis further than sending it once.

    GRBL executes nothing of a line it rejects, so after an ``error:N`` reply a line may
    be re-sent if a second execution would be harmless anyway: queries and ``$X``/``$H``,
    ``$N=value`` settings, absolute jogs (``$J=`` with ``G90``/``G53``), and G-code lines
    that are absolute (``G90``/``G53`` in the line itself), dwells or modal-only.  Relative
    moves (``G91``), lines whose distance mode is not in the line, and coordinate-setting
    words (``G10``, ``G28``, ``G30``, ``G92``) are not.
    """
    text = line.upper().replace(" ", "")
    if text.startswith("$J="):
        body = text[3:]
        gs = {int(g) for g in _G_WORD.findall(body)}
        return (90 in gs or 53 in gs) and 91 not in gs
    if text.startswith("$"):
        return text in _SAFE_SYSTEM or bool(re.fullmatch(r"\$\d+=[-+0-9.]+", text))
    gs = {int(g) for g in _G_WORD.findall(text)}
    if gs & {10, 28, 30, 91, 92}:
        return False
    has_axis = bool(re.search(r"[XYZABC]", text))
    return not has_axis or bool(gs & {90, 53})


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
        Soft limits enforced by the driver (mm); nothing outside is ever sent.  Default
        :data:`DEFAULT_TRAVEL_MM` (the paper's ``[0, phi0 = 36]`` mm).
    rx_buffer_bytes : int
        GRBL's serial receive buffer (128 on an ATmega328p).
    poll_interval_s : float
        Status polling period while waiting for motion, s.
    startup_timeout_s : float
        Longest wait for the banner after opening (an Arduino resets on open), s.
    strict : bool
        Raise ``GrblProtocolError`` on an unrecognised line instead of logging it.
    line_attempts : int
        Sends of a re-sendable line whose reply is a transmission error (see the module
        docstring), in all.

    Attributes
    ----------
    settings_restored : bool
        GRBL reported ``error:7`` while booting: its settings are its compiled defaults
        (a :class:`GrblSettingsRestored` warning was issued).
    boot_output : list of str
        ``ok``/``error:N`` lines GRBL printed before a banner (boot output, not replies).
    recovered : list of str
        Every transmission error the driver recovered from (re-sent lines, a status
        report contradicted by a fresh one).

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
        travel_mm: tuple[float, float] = DEFAULT_TRAVEL_MM,
        rx_buffer_bytes: int = 128,
        poll_interval_s: float = 0.1,
        startup_timeout_s: float = 5.0,
        strict: bool = False,
        line_attempts: int = 3,
    ) -> None:
        # every argument is checked before the port is opened (which resets the board)
        if not isinstance(port, str) or not port:
            raise ValueError(f"port must be a non-empty serial port name or URL, got {port!r}")
        baudrate = strict_integer("baudrate", baudrate, lo=1)
        timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        poll_interval_s = strict_real(
            "poll_interval_s", poll_interval_s, unit="s", lo=0, lo_open=True
        )
        startup_timeout_s = strict_real(
            "startup_timeout_s", startup_timeout_s, unit="s", lo=0, lo_open=True
        )
        lo, hi = strict_pair("travel_mm", travel_mm, unit="mm")
        rx_buffer_bytes = strict_integer("rx_buffer_bytes", rx_buffer_bytes, lo=82)
        self.line_attempts = strict_integer("line_attempts", line_attempts, lo=1)
        self.strict = strict_flag("strict", strict)
        if clock is not None and not (hasattr(clock, "now") and hasattr(clock, "sleep")):
            raise ValueError(f"clock must have now() and sleep(dt_s), got {clock!r}")
        self.port = port
        self.timeout_s = timeout_s
        self.travel_mm = (lo, hi)
        self.rx_buffer_bytes = rx_buffer_bytes
        self.poll_interval_s = poll_interval_s
        self.settings_restored = False
        self.boot_output: list[str] = []
        self.recovered: list[str] = []
        #: GRBL's G-code parser position (float32 mm) when the driver knows it, else None.
        self._gc_mm: np.float32 | None = None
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
            self._gc_mm = None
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
        if not self._pending and self._expect_banner:
            # Printed while booting, before the banner that follows our own reset (an
            # Arduino resets when the port opens): GRBL's settings_init() reports
            # error:7 and dumps $$ when the EEPROM held no valid settings.
            self.boot_output.append(line)
            if code == 7:
                self.settings_restored = True
            log.info("GRBL boot output before the banner: %s", line)
            return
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
        self._gc_mm = None  # gc_sync_position(): the parser restarts at the step counter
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
        s = self.settings()
        if self.settings_restored:
            msg = (
                "GRBL reported error:7 while booting (EEPROM read failed: a blank board or "
                "a settings-version change) and restored its default settings; read back: "
                f"$100={s[100]:g} steps/mm, $110={s[110]:g} mm/min, $120={s[120]:g} mm/s^2"
                f"{f', $130={s[130]:g} mm' if 130 in s else ''}. Write the axis' settings "
                "(set_setting) before relying on positions, speeds or travel."
            )
            warnings.warn(GrblSettingsRestored(msg, s), stacklevel=3)

    # ---------------------------------------------------------------- commands
    def _send(self, line: str) -> _Pending:
        if not isinstance(line, str):
            raise ValueError(f"line must be a str (one G-code or '$' line), got {line!r}")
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

    def _recover(self, what: str) -> None:
        self.recovered.append(what)
        log.warning("recovered from a transmission error: %s", what)

    def command(
        self, line: str, *, timeout_s: float | None = None, retry: bool | None = None
    ) -> list[str]:
        """Send one line, wait for its ``ok``; returns the ``[...]`` lines that came with it.

        A reply that is a transmission error (``TRANSMISSION_ERROR_CODES``, or GRBL's
        help text for a line that reached it as a bare ``$``) makes the driver send the
        line again, up to ``line_attempts`` sends, if the line is :func:`resendable`
        (``retry=None``) or ``retry`` is True; ``retry=False`` sends it once.

        Raises
        ------
        GrblErrorReply
            On ``error:N`` (after the allowed re-sends).
        GrblTimeout
            Without a reply within ``timeout_s`` (default ``self.timeout_s``).
        """
        if not isinstance(line, str):
            raise ValueError(f"line must be a str (one G-code or '$' line), got {line!r}")
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        if retry is not None:
            strict_flag("retry", retry)
        nbytes = len(line.encode("utf-8", "replace")) + 1
        if nbytes > self.rx_buffer_bytes - 1:
            raise ValueError(
                f"line must be at most {self.rx_buffer_bytes - 2} characters "
                f"(GRBL's {self.rx_buffer_bytes}-byte receive buffer holds it with its line end), "
                f"got {nbytes - 1} characters: {line[:60]!r}..."
            )
        self._check_travel_of(line)
        again = resendable(line) if retry is None else retry
        attempts = self.line_attempts if again else 1
        if re.search(r"[XYZ]", line.upper()):
            self._gc_mm = None  # a move the driver did not plan: GRBL's parser position unknown
        garbled_help = line.replace(" ", "") != "$"
        for attempt in range(1, attempts + 1):
            self._drain()
            while sum(q.nbytes for q in self._pending) + len(line) + 1 > self.rx_buffer_bytes - 1:
                self._wait_ack(self._pending[0], self.timeout_s)
            p = self._send(line)
            try:
                extra = self._wait_ack(p, self.timeout_s if timeout_s is None else timeout_s).extra
            except GrblErrorReply as exc:
                if exc.code in TRANSMISSION_ERROR_CODES and attempt < attempts:
                    self._recover(f"{exc}; sent again ({attempt + 1} of {attempts})")
                    continue
                raise GrblErrorReply(exc.code, line, attempt) from None
            if garbled_help and any(x.startswith("[HLP:") for x in extra):
                # GRBL printed its help: the line arrived as a bare '$' (bytes lost)
                if attempt < attempts:
                    self._recover(
                        f"GRBL answered {line!r} with its help text; sent again "
                        f"({attempt + 1} of {attempts})"
                    )
                    continue
                raise GrblProtocolError(
                    f"GRBL answered {line!r} with its help text {attempt} times (the line "
                    "reaches it garbled)"
                )
            return extra
        raise AssertionError("unreachable")  # pragma: no cover

    def _check_travel_of(self, line: str) -> None:
        """Refuse a raw motion line whose X target is outside ``travel_mm``, before sending.

        The target is the X word for absolute lines (``G90``, ``G53``, or no distance word:
        the driver keeps GRBL in ``G90``) and the current position plus X for ``G91``.
        """
        text = line.upper().replace(" ", "")
        body = text[3:] if text.startswith("$J=") else text
        if body.startswith("$") or "X" not in body:
            return
        gs = {int(g) for g in _G_WORD.findall(body)}
        if gs & {4, 10, 28, 30, 92}:
            return  # dwell or coordinate setting: X is not a target of the axis
        m = re.search(r"X([-+]?[0-9]*\.?[0-9]*)", body)
        try:
            x = float(m.group(1)) if m else math.nan
        except ValueError:
            return  # not a number: GRBL rejects it (error:2) without moving
        if 20 in gs:
            x *= 25.4
        target = self.position_mm() + x if 91 in gs else x
        if not math.isfinite(target) or self._outside_travel(target):
            raise TravelLimitError(
                f"line {line!r} targets X={target:.4f} mm, outside the configured travel "
                f"[{self.travel_mm[0]}, {self.travel_mm[1]}] mm; not sent"
            )

    def status(self, *, timeout_s: float | None = None, retries: int = 2) -> GrblStatus:
        """Ask for a status report (``?``) and return it (re-asks ``retries`` times)."""
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        retries = strict_integer("retries", retries, lo=0)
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
        attempts = strict_integer("attempts", attempts, lo=2)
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
        The line is re-sent after a transmission error (a setting is idempotent).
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
        value = strict_real(f"value for ${number} ({SETTING_CODES[number][0]})", value, lo=0)
        if number in (100, 101, 102, 110, 111, 112, 120, 121, 122) and value <= 0:
            raise ValueError(
                f"value for ${number} ({SETTING_CODES[number][0]}) must be > 0, got {value!r}"
            )
        text = str(int(value)) if number in INTEGER_SETTINGS else decimal_text(float(value), 6)
        self.command(f"${number}={text}", timeout_s=max(self.timeout_s, 1.0))
        # what GRBL now holds: the integer, or its float32 reading of the text
        self._settings[number] = (
            float(int(value)) if number in INTEGER_SETTINGS else float(parse_number(text))
        )
        if number == 100:
            self._gc_mm = None  # GRBL keeps its step counter: the mm position changes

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

    @property
    def idle_lock_s(self) -> float:
        """``$1`` in s: how long the stepper holds after a stop (255: always on, 0 s)."""
        ms = float(self._settings.get(1, 25.0))
        return 0.0 if ms == 255 else ms / 1000.0

    # ---------------------------------------------------------------- motion
    def check_target(self, x_mm: float, name: str = "x_mm") -> float:
        """``x_mm`` as float if inside ``travel_mm``; else ``TravelLimitError``."""
        x_mm = strict_real(name, x_mm, unit="mm")
        lo, hi = self.travel_mm
        if not lo - 1e-9 <= x_mm <= hi + 1e-9:
            raise TravelLimitError(
                f"{name}={x_mm!r} mm is outside the configured travel [{lo}, {hi}] mm"
            )
        return float(x_mm)

    def _check_feed(self, feed_mm_min: float | None) -> float | None:
        if feed_mm_min is None:
            return None
        strict_real("feed_mm_min", feed_mm_min, unit="mm/min", lo=0, lo_open=True)
        if feed_mm_min > self.max_rate_mm_min * (1 + 1e-9):
            raise ValueError(
                f"feed_mm_min={feed_mm_min!r} exceeds the axis' maximum rate "
                f"$110={self.max_rate_mm_min:g} mm/min"
            )
        return float(feed_mm_min)

    def move_time_s(self, distance_mm: float, feed_mm_min: float | None = None) -> float:
        """Rest-to-rest duration GRBL needs for ``distance_mm`` at ``feed`` and ``$120``, s.

        The ``$120`` trapezoid, less what the step generator's floor saves: GRBL steps no
        slower than :data:`~vsibf.hardware.numerics.GRBL_MIN_STEP_RATE_HZ`, so each ramp's
        part below it takes half its planned time (``v_floor / (2 a)`` saved per ramp).
        """
        distance_mm = strict_real("distance_mm", distance_mm, unit="mm")
        feed = self._check_feed(feed_mm_min) or self.max_rate_mm_min
        a = self.accel_mm_s2
        v, _, _, _ = trapezoid_phases(distance_mm, feed / 60.0, a)
        vf = max(grbl_min_speed_mm_s(self.steps_per_mm), 0.0)
        if distance_mm == 0:
            return 0.0
        if float(v) < vf:
            return abs(distance_mm) / vf
        return float(trapezoid_duration_s(distance_mm, feed / 60.0, a)) - vf / a

    def _motion_timeout(self, distance_mm: float, feed: float | None) -> float:
        return 1.25 * self.move_time_s(distance_mm, feed) + 2 * self.timeout_s + 1.0

    def target_step(self, x_mm: float) -> int:
        """Step GRBL gives the absolute target ``x_mm`` (mm -> steps).

        GRBL's rule (:mod:`vsibf.hardware.numerics`) applied to ``x_mm`` written with up to
        6 decimals, as the board (``build="avr"``) reads it: float32 ``read_float``, the
        float32 product with ``$100``, ``lround`` (half a step away from zero).  A step just
        outside ``travel_mm`` (a travel end between two steps) is moved one step inwards.
        """
        x = strict_real("x_mm", x_mm, unit="mm")
        spm = self.steps_per_mm
        n = steps_of_text(decimal_text(x, 6), spm, build="avr")
        lo, hi = self.travel_mm
        if n / spm > hi + 1e-9:
            n -= 1
        elif n / spm < lo - 1e-9:
            n += 1
        return n

    def _plan_absolute(self, x_mm: float) -> tuple[str, int]:
        """Text to send for the target ``x_mm`` and the step GRBL will make of it.

        The prediction is GRBL's own reading of the text sent (float32 ``read_float``,
        then ``lround``), for the board's build; :func:`~vsibf.hardware.numerics.step_text`
        chose a text on which every build agrees.
        """
        text = step_text(self.target_step(x_mm), self.steps_per_mm)
        return text, steps_of_text(text, self.steps_per_mm)

    def check_position(self, x_mm: float, status: GrblStatus | None = None) -> GrblStatus:
        """Check that GRBL is at :meth:`target_step` ``(x_mm)`` (``GrblPositionError`` if not).

        ``status`` is a report to check (default: a fresh one); returns the report that
        agreed.
        """
        x = strict_real("x_mm", x_mm, unit="mm")
        return self._verify(self.status() if status is None else status, self.target_step(x), x)

    def _verify(self, st: GrblStatus, steps: int, target_mm: float) -> GrblStatus:
        """Check that GRBL reports step ``steps``; one fresh report settles a disagreement.

        The tolerance is half a step, or half the report's last digit (3 decimals in mm)
        where that is coarser.  A report that disagrees is asked again: a corrupted
        report does not repeat, a wrong position does (``GrblPositionError``).
        """
        spm = self.steps_per_mm
        expected = float(steps_to_mpos(steps, spm))
        tol = 0.5 * max(1.0 / spm, 10.0**-COORD_DECIMALS_MM) + 1e-9
        if abs(st.x_mm - expected) <= tol:
            return st
        st2 = self.status()
        if abs(st2.x_mm - expected) <= tol:
            self._recover(f"status report {st.raw!r} contradicted by a fresh one {st2.raw!r}")
            return st2
        raise GrblPositionError(
            f"GRBL reports X={st2.x_mm:.4f} mm after a move to {target_mm:.4f} mm, which "
            f"GRBL's rounding puts at step {steps} = {expected:.4f} mm "
            f"($100={spm:g} steps/mm; raw {st2.raw!r})"
        )

    def move_to(
        self,
        x_mm: float,
        *,
        feed_mm_min: float | None = None,
        wait: bool = True,
        timeout_s: float | None = None,
    ) -> GrblStatus | None:
        """Absolute move (``G90 G1 X.. F..``, or ``G0`` at ``$110`` without a feed), mm and mm/min.

        The axis goes to :meth:`target_step` ``(x_mm)``, GRBL's own rounding of ``x_mm``
        to a step; the line carries that step's position as a text every GRBL build reads
        as exactly that step.  A transmission-error reply re-sends the line (it is
        absolute).  With ``wait``, returns the status once GRBL is idle, after checking
        that it reports that step (``GrblPositionError`` otherwise).
        """
        x = self.check_target(x_mm)
        feed = self._check_feed(feed_mm_min)
        wait = strict_flag("wait", wait)
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        text, n = self._plan_absolute(x)
        start = self.status().x_mm if wait else x
        motion = f"G1 X{text} F{decimal_text(feed)}" if feed else f"G0 X{text}"
        self.command(f"G90 G94 {motion}", retry=True)
        self._gc_mm = parse_number(text)
        if not wait:
            return None
        tout = self._motion_timeout(x - start, feed) if timeout_s is None else timeout_s
        return self._verify(self._wait(tout, (start, n / self.steps_per_mm)), n, x)

    def move_by(
        self,
        dx_mm: float,
        *,
        feed_mm_min: float | None = None,
        wait: bool = True,
        timeout_s: float | None = None,
    ) -> GrblStatus | None:
        """Relative move (``G91 G1 X.. F..`` then back to ``G90``), mm and mm/min.

        ``dx_mm`` is rounded to whole steps with GRBL's rule; GRBL adds it to its parser
        position (the last target, float32), and the step that sum rounds to is checked
        after the move.  The relative line is sent once: it is never re-sent after an
        error reply (only the following ``G90`` is).
        """
        dx_mm = strict_real("dx_mm", dx_mm, unit="mm")
        feed = self._check_feed(feed_mm_min)
        wait = strict_flag("wait", wait)
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        spm = self.steps_per_mm
        st = self.status()
        gc = self._gc_mm
        if gc is None:  # GRBL synced its parser to the step counter (reset, homing, alarm)
            gc = steps_to_mpos(round(st.x_mm * spm), spm)
        dn = steps_of_text(decimal_text(dx_mm, 6), spm, build="avr")
        dtext = step_text(dn, spm)
        gc_new = np.float32(gc + parse_number(dtext))
        n = target_steps(gc_new, spm)
        self.check_target(n / spm, name="position + dx_mm")
        motion = f"G1 X{dtext} F{decimal_text(feed)}" if feed else f"G0 X{dtext}"
        self.command(f"G91 G94 {motion}", retry=False)
        self._gc_mm = gc_new
        self.command("G90")
        if not wait:
            return None
        tout = self._motion_timeout(dx_mm, feed) if timeout_s is None else timeout_s
        return self._verify(self._wait(tout, (st.x_mm, n / spm)), n, st.x_mm + dx_mm)

    def jog_to(
        self, x_mm: float, *, feed_mm_min: float, wait: bool = True, timeout_s: float | None = None
    ) -> GrblStatus | None:
        """Jog (``$J=G90 X.. F..``; cancel with :meth:`jog_cancel`), mm and mm/min.

        The target step is chosen as in :meth:`move_to`; the jog line is absolute and is
        re-sent after a transmission-error reply.
        """
        x = self.check_target(x_mm)
        if feed_mm_min is None:
            raise ValueError("feed_mm_min is required for a jog (GRBL's $J= needs F), got None")
        feed = self._check_feed(feed_mm_min)
        wait = strict_flag("wait", wait)
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        text, n = self._plan_absolute(x)
        start = self.status().x_mm if wait else x
        self.command(f"$J=G90 G21 X{text} F{decimal_text(feed)}", retry=True)
        self._gc_mm = parse_number(text)
        self._jogging = True
        if not wait:
            return None
        tout = self._motion_timeout(x - start, feed) if timeout_s is None else timeout_s
        return self._verify(self._wait(tout, (start, n / self.steps_per_mm)), n, x)

    def wait_until_idle(self, timeout_s: float) -> GrblStatus:
        """Block until the planner is empty and GRBL is ``Idle``; returns the final status.

        Sends ``G4 P0`` (answered once all motion is done; not during a jog, where
        G-code is locked) and polls ``?`` every ``poll_interval_s`` meanwhile, so an
        alarm raises at once and a dead link is noticed.  Raises ``GrblTimeout`` after
        ``timeout_s`` (motion is not stopped here; :meth:`stop` does that), or sooner when
        GRBL has reported ``Idle`` for ``self.timeout_s`` without answering the ``G4 P0``
        (its ``ok`` or its line ending was lost).  The ``G4 P0`` is re-sent after a
        transmission-error reply, or when an ``ok`` for it comes while the axis still
        moves (a garbled line GRBL accepted as something else); a dwell is idempotent.
        An axis that moves on beyond ``travel_mm`` (a corrupted line GRBL took for another
        valid target) is stopped (:meth:`stop`: it coasts to rest within the braking
        distance ``v^2 / (2 $120)``) and ``GrblPositionError`` raised; :meth:`move_to`,
        :meth:`move_by` and :meth:`jog_to` also stop it once it runs past their own target.
        End switches remain the machine's real protection.
        """
        return self._wait(timeout_s, None)

    def _wait(self, timeout_s: float, move: tuple[float, float] | None) -> GrblStatus:
        """:meth:`wait_until_idle`; with ``move = (start_mm, end_mm)`` of the one move the
        driver just sent, an axis that runs on past ``end_mm`` is stopped as a runaway."""
        timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        self._drain()
        deadline = self.clock.now() + timeout_s
        sync = None if self._jogging else self._send("G4 P0")
        sends = 1
        next_poll = self.clock.now()
        last_seen = self.clock.now()
        idle_since: float | None = None
        outside_prev = 0.0
        seq = self._status_seq
        while True:
            now = self.clock.now()
            if self._status_seq != seq:
                seq, last_seen = self._status_seq, now
                st = self.last_status
                outside = self._outside_travel(st.x_mm)
                if move is not None:
                    outside = max(outside, self._past_end(st.x_mm, *move))
                if st.state in ("Run", "Jog") and outside > outside_prev > 0:
                    self._runaway(st, move)
                outside_prev = outside
                if sync is None and st.state == "Idle":
                    self._jogging = False
                    return st
                if st.state == "Idle":
                    idle_since = now if idle_since is None else idle_since
                else:
                    idle_since = None
            if sync is not None and sync.done:
                if sync.code is not None:
                    if sync.code in TRANSMISSION_ERROR_CODES and sends < self.line_attempts:
                        self._recover(
                            f"{GrblErrorReply(sync.code, sync.line)}; sent again "
                            f"({sends + 1} of {self.line_attempts})"
                        )
                        sync, sends = self._send("G4 P0"), sends + 1
                        continue
                    raise GrblErrorReply(sync.code, sync.line, sends)
                st = self.status()
                if st.state != "Idle":
                    if st.state in ("Run", "Hold") and sends < self.line_attempts:
                        self._recover(
                            f"'G4 P0' acknowledged while GRBL reports {st.raw!r} (the line "
                            f"arrived garbled); sent again ({sends + 1} of {self.line_attempts})"
                        )
                        sync, sends = self._send("G4 P0"), sends + 1
                        continue
                    raise GrblProtocolError(f"'G4 P0' acknowledged but GRBL reports {st.raw!r}")
                return st
            if sync is not None and idle_since is not None and now - idle_since > self.timeout_s:
                raise GrblTimeout(
                    f"no reply to 'G4 P0' although GRBL has reported Idle for "
                    f"{now - idle_since:.3g} s (a lost 'ok' or line ending)"
                )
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

    def _outside_travel(self, x_mm: float) -> float:
        """How far ``x_mm`` lies outside ``travel_mm`` beyond a step's tolerance, mm (0 inside)."""
        lo, hi = self.travel_mm
        tol = max(1.0 / self.steps_per_mm, 10.0**-COORD_DECIMALS_MM)
        return max(lo - tol - x_mm, x_mm - hi - tol, 0.0)

    def _past_end(self, x_mm: float, start_mm: float, end_mm: float) -> float:
        """How far ``x_mm`` lies beyond ``end_mm`` seen from ``start_mm`` (tolerance off), mm."""
        tol = max(1.0 / self.steps_per_mm, 10.0**-COORD_DECIMALS_MM)
        if abs(end_mm - start_mm) <= tol:
            return max(abs(x_mm - end_mm) - tol, 0.0)
        return max((x_mm - end_mm) * math.copysign(1.0, end_mm - start_mm) - tol, 0.0)

    def _runaway(self, st: GrblStatus, move: tuple[float, float] | None) -> None:
        where = (
            f"past the commanded end {move[1]:.4f} mm of the move from {move[0]:.4f} mm"
            if move is not None and self._past_end(st.x_mm, *move) > 0
            else f"beyond travel_mm={self.travel_mm}"
        )
        try:
            stopped = self.stop()
        except GrblError as exc:  # pragma: no cover - report the runaway first
            raise GrblPositionError(
                f"the axis moves {where} (GRBL reports {st.raw!r}) and could not be stopped: {exc}"
            ) from exc
        raise GrblPositionError(
            f"the axis moved {where} (GRBL reported {st.raw!r}): GRBL executes a target the "
            f"driver never sent (a line corrupted on the way); stopped at X={stopped.x_mm:.4f} mm"
        )

    def sample_motion(self, duration_s: float, interval_s: float = 0.02) -> list[GrblStatus]:
        """Poll ``?`` each ``interval_s`` for ``duration_s`` (or until Idle); return the reports."""
        duration_s = strict_real("duration_s", duration_s, unit="s", lo=0, lo_open=True)
        interval_s = strict_real("interval_s", interval_s, unit="s", lo=0, lo_open=True)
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
        self._gc_mm = None  # GRBL re-syncs its parser to where the jog stopped

    def soft_reset(self, *, timeout_s: float | None = None) -> GrblStatus:
        """Realtime ``0x18``: reset GRBL (``ALARM:3`` if it was moving), wait for the banner."""
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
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
        """``$H``: homing cycle (GRBL does not answer ``?`` meanwhile); return the status after.

        ``$H`` is re-sent after a transmission-error reply (GRBL did not start homing).
        """
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        if timeout_s is None:
            s = self._settings
            seek = min(s.get(25, 500.0), s.get(110, 500.0)) / 60.0
            travel = 1.5 * s.get(130, 200.0) + 12 * s.get(27, 1.0)
            timeout_s = 2.0 * (travel / seek + 4 * seek / s.get(120, 10.0)) + 10.0 + self.timeout_s
        self.command("$H", timeout_s=timeout_s)
        self.alarm_locked = False
        self.alarm_code = None
        self._gc_mm = None  # homing re-syncs the parser to the new origin
        return self.status()

    def stop(self, *, timeout_s: float | None = None) -> GrblStatus:
        """Stop all motion safely: feed hold (and jog cancel), wait for the stop, flush.

        Once the hold is complete (``Hold:0``) a soft reset empties the planner without an
        alarm and keeps the position.  Returns the final status.
        """
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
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
        ``GrblTimeout`` sooner.  Lines are never re-sent: the lines after a rejected one
        are already queued in GRBL.
        """
        if isinstance(lines, (str, bytes)) or not isinstance(lines, Iterable):
            raise ValueError(f"lines must be an iterable of str lines, got {lines!r}")
        queue = deque(lines)
        timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        for ln in queue:
            if not isinstance(ln, str):
                raise ValueError(f"lines must contain str lines, got {ln!r}")
            if len(ln) + 1 > 80 or "\n" in ln or "\r" in ln:
                raise ValueError(f"stream line too long or contains a line ending: {ln!r}")
        self._gc_mm = None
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
        if not isinstance(program, MotorProgram) or not program.moves:
            raise ValueError(f"program must be a non-empty MotorProgram, got {program!r}")
        sample_dt_s = strict_real("sample_dt_s", sample_dt_s, unit="s", lo=0, lo_open=True)
        wait = strict_flag("wait", wait)
        if timeout_s is not None:
            timeout_s = strict_real("timeout_s", timeout_s, unit="s", lo=0, lo_open=True)
        lines = program_to_gcode(
            program,
            self.steps_per_mm,
            sample_dt_s=sample_dt_s,
            max_rate_mm_min=self.max_rate_mm_min,
            accel_mm_s2=self.accel_mm_s2,
            travel_mm=self.travel_mm,
            idle_lock_s=self.idle_lock_s,
        )
        x0 = program.moves[0].x0_steps / self.steps_per_mm
        self.move_to(x0)
        duration = program.t_end_s - program.t_start_s
        tout = 1.25 * duration + 4 * self.timeout_s + 5.0 if timeout_s is None else timeout_s
        t0 = self.clock.now()
        self.stream(lines, timeout_s=tout)
        if wait:
            left = max(tout - (self.clock.now() - t0), self.timeout_s)
            n1 = int(round(program.moves[-1].x1_steps))  # the program's last sample
            self._verify(self.wait_until_idle(left), n1, n1 / self.steps_per_mm)
        return lines


__all__ = [
    "TRANSMISSION_ERROR_CODES",
    "GrblAlarm",
    "GrblDisconnected",
    "GrblError",
    "GrblErrorReply",
    "GrblMotor",
    "GrblPositionError",
    "GrblProtocolError",
    "GrblResetDetected",
    "GrblSettingsRestored",
    "GrblStatus",
    "GrblTimeout",
    "parse_status",
    "resendable",
]
