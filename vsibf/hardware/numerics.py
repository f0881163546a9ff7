"""How GRBL 1.1 turns the numbers it receives into motor steps, and steps into reports.

GRBL keeps every number as a 32-bit float.  Three routines decide which step a target
ends on and what the status report prints; the driver predicts them and the emulator
runs them (both through this module), and ``tests/test_hardware_numerics.py`` checks
them against the same arithmetic compiled in C:

* ``read_float`` (``nuts_bolts.c``): an optional sign, then at most 8 significant digits
  (``MAX_INT_DIGITS``) gathered into a ``uint32`` with the decimal point tracked as a
  power of ten; the integer becomes a float, multiplied by ``0.01`` while the exponent is
  ``<= -2``, by ``0.1`` once more for an odd exponent, or by ``10`` per dropped integer
  digit.  No exponent notation.  This is *not* a correctly rounded decimal conversion:
  ``"26.17"`` is ``2617 * 0.01`` in float arithmetic.  The constants are written
  ``0.01``, ``0.1``, ``10.0`` (doubles): avr-gcc, the compiler of the real board, makes
  ``double`` a 32-bit float, so on an ATmega328p every step is float32
  (``build="avr"``); the same source compiled for a PC (``build="host"``, as the
  simulator builds do) multiplies in double precision and rounds back to float once.
* the planner (``planner.c``, ``plan_buffer_line``): ``target_steps =
  lround(target[idx] * settings.steps_per_mm[idx])`` -- a float times a float is a float
  product, and ``lround`` rounds half a step *away from zero* (Python's ``round`` rounds
  half to even).
* the status report (``system.c`` ``system_convert_axis_steps_to_mpos`` and ``print.c``
  ``printFloat``): ``MPos = steps / steps_per_mm`` as a float, printed with 3 decimals
  (mm) by scaling with ``*100``, ``*10``, adding ``0.5`` and truncating to an integer.

Units: mm (GRBL's machine coordinates in mm mode), steps, steps/mm.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

Build = Literal["avr", "host"]
BUILDS: tuple[str, ...] = ("avr", "host")

#: ``nuts_bolts.c``: digits beyond this many are not accumulated.
MAX_INT_DIGITS = 8
#: ``config.h``: ``N_DECIMAL_COORDVALUE_MM``, ``N_DECIMAL_SETTINGVALUE``.
COORD_DECIMALS_MM = 3
SETTING_DECIMALS = 3

_F32 = np.float32


def _scale(fval: np.float32, factor: float, build: str) -> np.float32:
    """``fval *= factor`` as the given build computes it (see the module docstring)."""
    if build == "avr":
        return _F32(fval * _F32(factor))  # float * float, float32 constant
    return _F32(np.float64(fval) * factor)  # float promoted to double, rounded back once


def read_float(text: str, start: int = 0, *, build: Build = "avr") -> tuple[np.float32 | None, int]:
    """GRBL's ``read_float``: parse a number at ``text[start:]``.

    Parameters
    ----------
    text : str
        A pre-parsed GRBL line (upper case, no spaces).
    start : int
        Index of the number's first character (sign or digit or point).
    build : {"avr", "host"}
        Float arithmetic of the firmware build (see the module docstring).

    Returns
    -------
    (numpy.float32 or None, int)
        The value (``None`` if no digit was read, like GRBL's ``false``) and the index
        of the first character after the number.
    """
    if build not in BUILDS:
        raise ValueError(f"build must be one of {BUILDS}, got {build!r}")
    i = start
    negative = False
    if i < len(text) and text[i] in "+-":
        negative = text[i] == "-"
        i += 1
    intval = 0
    exp = 0
    ndigit = 0
    point = False
    while i < len(text):
        c = text[i]
        if "0" <= c <= "9":
            ndigit += 1
            if ndigit <= MAX_INT_DIGITS:
                if point:
                    exp -= 1
                intval = intval * 10 + (ord(c) - 48)
            elif not point:
                exp += 1  # an integer digit beyond the 8th: dropped, value scaled by 10
        elif c == "." and not point:
            point = True
        else:
            break
        i += 1
    if ndigit == 0:
        return None, start
    fval = _F32(intval)  # (float)intval: uint32 -> float32, round to nearest
    if fval != 0:
        while exp <= -2:
            fval = _scale(fval, 0.01, build)
            exp += 2
        if exp < 0:
            fval = _scale(fval, 0.1, build)
        elif exp > 0:
            while exp > 0:
                fval = _scale(fval, 10.0, build)
                exp -= 1
    return (_F32(-fval) if negative else fval), i


def parse_number(text: str, *, build: Build = "avr") -> np.float32:
    """The float32 GRBL makes of ``text`` (a whole number word, e.g. ``"26.17"``)."""
    value, end = read_float(text, 0, build=build)
    if value is None or end != len(text):
        raise ValueError(f"text must be a number as GRBL reads it (no exponent), got {text!r}")
    return value


def lround(x: float) -> int:
    """C's ``lround``: nearest integer, halves away from zero (exact for a float32 ``x``)."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"x must be finite, got {x!r}")
    r = math.floor(abs(x) + 0.5)  # abs(x) + 0.5 is exact in double for a float32 x
    return int(r) if x >= 0 else -int(r)


def target_steps(target_mm: float, steps_per_mm: float) -> int:
    """``lround(target * steps_per_mm)`` with a float32 product (``planner.c``), steps."""
    return lround(_F32(_F32(target_mm) * _F32(steps_per_mm)))


def steps_of_text(text: str, steps_per_mm: float, *, build: Build = "avr") -> int:
    """Step an absolute ``X<text>`` move ends on (mm mode, no work offset), steps."""
    return target_steps(parse_number(text, build=build), steps_per_mm)


def steps_to_mpos(steps: int, steps_per_mm: float) -> np.float32:
    """``steps / steps_per_mm`` as GRBL computes the reported machine position (float32), mm."""
    return _F32(_F32(int(steps)) / _F32(steps_per_mm))


def print_float(value: float, decimals: int) -> str:
    """GRBL's ``printFloat`` (``print.c``): the text GRBL prints for a float32 ``value``.

    The value is scaled by ``100`` per pair of decimals and ``10`` for an odd one (float
    arithmetic), ``0.5`` is added and the result truncated to an integer whose digits
    are printed with the point inserted; a negative value gets a ``-``.
    """
    n = _F32(value)
    sign = ""
    if n < 0:
        sign = "-"
        n = _F32(-n)
    d = decimals
    while d >= 2:
        n = _F32(n * _F32(100))
        d -= 2
    if d:
        n = _F32(n * _F32(10))
    n = _F32(np.float64(n) + 0.5)  # ``n += 0.5``: exact sum rounded to float once
    a = int(n) % 2**32  # ``uint32_t a = (long)n``: wraps beyond 4294967295 (never for positions)
    digits = str(a) if a > 0 else ""
    digits = digits.rjust(decimals, "0")
    if len(digits) == decimals:
        digits = "0" + digits
    if decimals:
        digits = digits[:-decimals] + "." + digits[-decimals:]
    return sign + digits


def mpos_text(steps: int, steps_per_mm: float) -> str:
    """What GRBL prints as the machine position of ``steps`` (mm mode, 3 decimals)."""
    return print_float(steps_to_mpos(steps, steps_per_mm), COORD_DECIMALS_MM)


def step_text(steps: int, steps_per_mm: float, *, max_decimals: int = 6) -> str:
    """Shortest decimal text that every GRBL build reads as exactly step ``steps``.

    The text of ``steps / steps_per_mm`` with the fewest decimals whose parse lands on
    ``steps`` under both ``build="avr"`` and ``build="host"`` and lies within a quarter
    step of it, so that neither the float32 parse nor ``lround`` can tip it to a
    neighbouring step.

    Raises
    ------
    ValueError
        If no such text has at most ``max_decimals`` decimals and 8 digits (GRBL's
        ``MAX_INT_DIGITS``).
    """
    spm = float(steps_per_mm)
    if not (math.isfinite(spm) and spm > 0):
        raise ValueError(f"steps_per_mm must be finite and > 0, got {steps_per_mm!r}")
    x = int(steps) / spm
    for d in range(max_decimals + 1):
        text = f"{x:.{d}f}"
        if text.startswith("-") and float(text) == 0:
            text = text[1:]
        if sum(ch.isdigit() for ch in text.lstrip("-0.")) > MAX_INT_DIGITS:
            break
        if abs(float(text) * spm - steps) > 0.25:
            continue
        if all(steps_of_text(text, spm, build=b) == steps for b in BUILDS):
            return text
    raise ValueError(
        f"no decimal text of at most {max_decimals} decimals reads as step {steps} at "
        f"steps_per_mm={steps_per_mm!r} in GRBL"
    )


__all__ = [
    "GRBL_DWELL_STEP_S",
    "GRBL_F_CPU_HZ",
    "GRBL_MIN_FEED_MM_MIN",
    "GRBL_MIN_STEP_RATE_HZ",
    "GRBL_RESTART_S",
    "decimal_text",
    "grbl_dwell_s",
    "grbl_min_speed_mm_s",
    "BUILDS",
    "COORD_DECIMALS_MM",
    "MAX_INT_DIGITS",
    "lround",
    "mpos_text",
    "parse_number",
    "print_float",
    "read_float",
    "step_text",
    "steps_of_text",
    "steps_to_mpos",
    "target_steps",
]


# -- the stepper's and the protocol's time limits (stepper.c, config.h) ----------------
#: GRBL 1.1h on an ATmega328p: CPU clock (Hz).
GRBL_F_CPU_HZ = 16e6
#: Slowest step rate GRBL 1.1h generates (steps/s): AMASS level 3 steps once per 8 timer-1
#: ticks and a tick is at most 0xffff CPU cycles (stepper.c, ``st_prep_buffer``); a segment
#: planned slower runs at this rate.
GRBL_MIN_STEP_RATE_HZ = GRBL_F_CPU_HZ / (8 * 0xFFFF)
#: ``MAX_STEP_RATE_HZ`` (config.h): the fastest step rate a ``$100 x $110`` setting may ask for
#: (steps/s); a faster one is refused with ``error:11`` (settings.c).
GRBL_MAX_STEP_RATE_HZ = 30000.0
#: ``MINIMUM_FEED_RATE`` (config.h), mm/min: no block's nominal speed is slower.
GRBL_MIN_FEED_MM_MIN = 1.0
#: ``DWELL_TIME_STEP`` (config.h), s: ``G4 P<s>`` waits ``ceil(s / 0.05)`` steps of 50 ms.
GRBL_DWELL_STEP_S = 0.05
#: What a synchronised stop costs beyond ``$1`` (s): the stepper ISR stops as the last segment
#: ends (no step period after it: AMASS steps at the half count, stepper.c), holds ``$1`` ms in
#: ``st_go_idle``, and the next line is parsed and planned before its block starts.  Measured
#: on GRBL 1.1h (grbl-sim, streamed by :class:`vsibf.hardware.GrblMotor`, character counting):
#: block-to-block intervals exceed the blocks' own time plus ``$1`` by 2.1-2.4 ms with
#: ``$1=25`` (30.5, 80 and 300 steps/s) and 1.3-3.9 ms with ``$1=255`` or ``0`` (80 and 300
#: steps/s).
GRBL_RESTART_S = 0.0025


def decimal_text(x: float, decimals: int = 4) -> str:
    """``x`` with at most ``decimals`` decimals, trailing zeros dropped (``"0"`` for -0)."""
    s = f"{x:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def grbl_min_speed_mm_s(steps_per_mm: float) -> float:
    """Slowest speed (mm/s) GRBL 1.1h runs a block at: the larger of its two floors.

    ``MINIMUM_FEED_RATE`` (1 mm/min) bounds a block's nominal speed; AMASS bounds the step
    rate at :data:`GRBL_MIN_STEP_RATE_HZ` (30.52 steps/s), i.e. 0.0305 mm/s at ``$100=1000``.
    """
    spm = float(steps_per_mm)
    if not (math.isfinite(spm) and spm > 0):
        raise ValueError(f"steps_per_mm must be finite and > 0 (steps/mm), got {steps_per_mm!r}")
    return max(GRBL_MIN_FEED_MM_MIN / 60.0, GRBL_MIN_STEP_RATE_HZ / spm)


def grbl_dwell_s(p_s: float) -> float:
    """How long GRBL 1.1h's ``G4 P<p_s>`` dwells, s (``ceil`` to 50 ms, float32 arithmetic)."""
    n = math.ceil(float(np.float32(1000 / 50) * np.float32(p_s)))
    return max(n, 0) * GRBL_DWELL_STEP_S
