"""Argument checks of the hardware API: a clear ``ValueError`` naming the parameter.

Stricter than :func:`vsibf.core.validation.check_scalar` in one respect that matters at a
serial port: text is never taken for a number (``numpy`` would turn ``"5"`` into 5.0, and
``np.isfinite("x")`` raises a bare ``TypeError``).
"""

from __future__ import annotations

import math
import numbers
from typing import Any


def real(
    name: str,
    value: Any,
    *,
    unit: str = "",
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
) -> float:
    """``value`` as a finite float (an int or float, not bool/str/complex) within bounds."""
    u = f" ({unit})" if unit else ""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number{u}, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite{u}, got {value!r}")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise ValueError(f"{name} must be {'>' if lo_open else '>='} {lo:g}{u}, got {value!r}")
    if hi is not None and x > hi:
        raise ValueError(f"{name} must be <= {hi:g}{u}, got {value!r}")
    return x


def integer(name: str, value: Any, *, lo: int | None = None) -> int:
    """``value`` as an int (not bool, not a float with a fractional part or not) >= ``lo``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if lo is not None and v < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v}")
    return v


def flag(name: str, value: Any) -> bool:
    """``value`` if it is a bool (``"no"`` is not False)."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return value


def pair(name: str, value: Any, *, unit: str = "") -> tuple[float, float]:
    """``(low, high)`` real numbers with ``low < high``."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{name} must be (low, high), got {value!r}")
    lo = real(f"{name}[0]", value[0], unit=unit)
    hi = real(f"{name}[1]", value[1], unit=unit)
    if not lo < hi:
        raise ValueError(f"{name} must be (low, high) with low < high, got {value!r}")
    return lo, hi
