"""Input checks shared by the models.

Every public function validates its input *before* any long computation and raises a
``ValueError`` that names the parameter, the offending value and what is allowed.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np


def show_map(value: Any) -> str:
    arr = np.asarray(value)
    if arr.ndim == 0:
        return repr(value)
    with np.printoptions(threshold=6, edgeitems=3, precision=6):
        return f"array(shape={arr.shape}, values={arr})"


#: numpy dtype kinds that are not real numbers (text, bytes, bool, complex, dates).
_NOT_REAL = {"U": "text", "S": "bytes", "b": "bool", "c": "complex", "M": "dates", "m": "times"}


def as_float_array(name: str, value: Any, *, ndim: int | None = None) -> np.ndarray:
    """Return ``value`` as a float array, rejecting NaN/inf and wrong dimensionality.

    Text (even ``"600"``), booleans, complex numbers and dates are rejected rather than
    converted: numpy would turn ``"600"`` into 600.0 and ``True`` into 1.0 silently.
    """
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    kind = _NOT_REAL.get(raw.dtype.kind)
    if kind is None and raw.dtype.kind == "O":
        for v in raw.ravel()[:10_000]:
            if isinstance(v, (str, bytes, bool, np.bool_, complex)):
                kind = type(v).__name__
                break
    if kind is not None:
        raise ValueError(f"{name} must be a real number (not {kind}), got {show_map(value)}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {show_map(value)}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr.ravel()))[:5]
        raise ValueError(
            f"{name} must be finite (no NaN or inf); non-finite entries at flat indices "
            f"{bad.tolist()} in {show_map(value)}"
        )
    return arr


def check_positive(name: str, value: Any, *, allow_zero: bool = False) -> np.ndarray:
    """Finite and > 0 (or >= 0 with ``allow_zero``); returns the float array."""
    arr = as_float_array(name, value)
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        rule = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {rule}, got {show_map(value)}")
    return arr


#: Integers up to this magnitude are exact floats (larger ones take the general path).
_EXACT_INT = 2**53


def check_scalar(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """A finite real scalar within the given (optionally open) bounds."""
    # Fast path for the common case, a finite Python or numpy float or a Python int (the
    # general path below costs ~20 us, and the motion model checks every move it builds).
    if (isinstance(value, float) and math.isfinite(value)) or (
        type(value) is int and -_EXACT_INT <= value <= _EXACT_INT
    ):
        x = float(value)
    else:
        if isinstance(value, bool) or np.ndim(value) != 0:
            raise ValueError(f"{name} must be a real scalar, got {value!r}")
        x = float(as_float_array(name, value))
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise ValueError(f"{name} must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise ValueError(f"{name} must be {'<' if hi_open else '<='} {hi}, got {value!r}")
    return x


def check_int(name: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    """An integer (not bool) within bounds."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if lo is not None and v < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v}")
    if hi is not None and v > hi:
        raise ValueError(f"{name} must be <= {hi}, got {v}")
    return v


def check_increasing(name: str, arr: np.ndarray, *, strict: bool = True) -> None:
    """1-D array that increases (strictly by default)."""
    d = np.diff(arr)
    bad = d <= 0 if strict else d < 0
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{name} must be {'strictly ' if strict else ''}increasing; "
            f"{name}[{i}]={arr[i]!r} is followed by {name}[{i + 1}]={arr[i + 1]!r}"
        )


def check_same_length(**arrays: np.ndarray) -> None:
    """All given 1-D arrays have equal length."""
    lengths = {k: int(np.size(v)) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"{k} has {n}" for k, n in lengths.items())
        raise ValueError(f"mismatched array lengths: {desc} (they must be equal)")


def check_choice(name: str, value: Any, choices: tuple) -> Any:
    """``value`` must be one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


# -- strict checks for APIs at a serial port or a file (hardware): text is never a number --------
# Stricter than :func:`check_scalar` in one respect that matters there: ``numpy`` would turn
# ``"5"`` into 5.0, and ``np.isfinite("x")`` raises a bare ``TypeError``; these accept only an
# int or float (not bool, str, complex).


def strict_real(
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


def strict_integer(name: str, value: Any, *, lo: int | None = None) -> int:
    """``value`` as an int (not bool, not a float with a fractional part or not) >= ``lo``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if lo is not None and v < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v}")
    return v


def strict_flag(name: str, value: Any) -> bool:
    """``value`` if it is a bool (``"no"`` is not False)."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return value


def strict_pair(name: str, value: Any, *, unit: str = "") -> tuple[float, float]:
    """``(low, high)`` real numbers with ``low < high``."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"{name} must be (low, high), got {value!r}")
    lo = strict_real(f"{name}[0]", value[0], unit=unit)
    hi = strict_real(f"{name}[1]", value[1], unit=unit)
    if not lo < hi:
        raise ValueError(f"{name} must be (low, high) with low < high, got {value!r}")
    return lo, hi
