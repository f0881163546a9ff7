"""The one parser of length units (lateral coordinates and heights) used by every module.

A unit is given by name: ``nm``, ``um`` (``µm``, ``μm``, ``micron``), ``mm``, ``m``,
``in``/``inch``, with the usual long spellings in either British or American form
(``NanoMeters``, ``micrometres``, ``millimeter``, ``metres``, ``inches`` ...).  Case,
spaces, underscores and hyphens are ignored (``"Nano Meters"``, ``"milli-metre"``); the
Zygo/HDF5 habit of byte strings is accepted.  Anything else is refused with a
``ValueError`` naming the parameter, the unit given and the units allowed.

Functions
---------
:func:`length_scale_nm`
    Length of one unit in nm (heights: ``nm = value * length_scale_nm(unit)``).
:func:`length_scale_mm`
    Length of one unit in mm (coordinates: ``mm = value * length_scale_mm(unit)``).
:func:`is_millimetres`
    Whether a unit is mm (a map's coordinates must be).
"""

from __future__ import annotations

from typing import Any

#: Length of one unit, nm, for each canonical unit.
_CANONICAL_NM: dict[str, float] = {
    "nm": 1.0,
    "um": 1e3,
    "mm": 1e6,
    "m": 1e9,
    "inch": 25.4e6,
}
#: Every accepted spelling (lower case, no spaces) and its canonical unit.
_SPELLINGS: dict[str, str] = {}
for _canon, _names in {
    "nm": ("nm", "nanometer", "nanometre"),
    "um": ("um", "µm", "μm", "micron", "micrometer", "micrometre"),
    "mm": ("mm", "millimeter", "millimetre"),
    "m": ("m", "meter", "metre"),
    "inch": ("in", "inch", "inches"),
}.items():
    for _n in _names:
        _SPELLINGS[_n] = _canon
        if len(_n) > 3 and _n != "inch":
            _SPELLINGS[_n + "s"] = _canon  # plurals: nanometers, microns, metres ...
#: The canonical names, in the order error messages list them.
LENGTH_UNITS: tuple[str, ...] = tuple(_CANONICAL_NM)
#: Longest unit name accepted (a guard against pasting a whole file into ``units=``).
_MAX_LEN = 32


def canonical_length_unit(unit: Any, name: str = "units") -> str:
    """The canonical name (``nm``, ``um``, ``mm``, ``m``, ``inch``) of a length unit.

    Parameters
    ----------
    unit : str or bytes
        The unit as written (any accepted spelling, see the module docstring).
    name : str
        The parameter's name, for the error message.

    Raises
    ------
    ValueError
        ``unit`` is not text or not a length unit known here (the message names ``name``,
        the unit and the units allowed).
    """
    if isinstance(unit, bytes):
        unit = unit.decode("utf-8", "replace")
    if not isinstance(unit, str):
        raise ValueError(
            f"{name}={unit!r} is not a unit name (a string); allowed: {', '.join(LENGTH_UNITS)}"
        )
    key = unit.strip().lower()
    for ch in " _-\t":
        key = key.replace(ch, "")
    if len(key) > _MAX_LEN or key not in _SPELLINGS:
        shown = unit if len(unit) <= 60 else unit[:60] + "..."
        raise ValueError(
            f"{name}={shown!r} is not a length unit known here; allowed: "
            f"{', '.join(LENGTH_UNITS)} (or their long spellings, e.g. 'NanoMeters', "
            "'micron', 'millimetres')"
        )
    return _SPELLINGS[key]


def length_scale_nm(unit: Any, name: str = "units") -> float:
    """Length of one ``unit`` in nm (``ValueError`` naming ``name`` for an unknown unit)."""
    return _CANONICAL_NM[canonical_length_unit(unit, name)]


def length_scale_mm(unit: Any, name: str = "units") -> float:
    """Length of one ``unit`` in mm (``ValueError`` naming ``name`` for an unknown unit)."""
    return _CANONICAL_NM[canonical_length_unit(unit, name)] * 1e-6


def is_millimetres(unit: Any, name: str = "units") -> bool:
    """Whether ``unit`` is millimetres (``ValueError`` naming ``name`` for an unknown unit)."""
    return canonical_length_unit(unit, name) == "mm"


__all__ = [
    "LENGTH_UNITS",
    "canonical_length_unit",
    "is_millimetres",
    "length_scale_mm",
    "length_scale_nm",
]
