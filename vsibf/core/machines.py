"""Variable-diaphragm machines: the paper's (Table 1) and a small fast device.

A machine is a :class:`vsibf.core.motion.MachineLimits` (aperture range in mm, motor speed
and acceleration in steps/s and steps/s^2, gear ratio in mm/step).  A datasheet often
gives only "the full aperture range in ``t`` seconds"; :func:`limits_full_range_in`
turns that into motor limits with a stated ramp shape, and checks the result with the
one trapezoid model of the package (:func:`vsibf.core.motion.trapezoid_duration_s`).

Machines
--------
``TABLE1_MACHINE``
    The paper's Table 1: 3-36 mm (``phi_min`` 3 mm is the compendium's choice, see
    :class:`~vsibf.core.motion.MachineLimits`), 600 steps/s, 30 steps/s^2, 1 um/step
    (a full-range move takes about 75 s).
``NUDT_2025``
    The NUDT 2025 variable-aperture device as issue 11 quotes it: apertures 1-20 mm,
    the full range in 0.45 s.  The ramp shape is not given; we assume a symmetric
    trapezoid that spends a third of the move in each of its three phases
    (``cruise_fraction = 1/3``), and 1 um/step like Table 1.
"""

from __future__ import annotations

import math

from .motion import MachineLimits, trapezoid_duration_s
from .validation import check_scalar

#: Share of a full-range move spent cruising in :func:`limits_full_range_in` (assumption).
DEFAULT_CRUISE_FRACTION = 1.0 / 3.0


def limits_full_range_in(
    full_range_s: float,
    phi_min_mm: float,
    phi_max_mm: float,
    *,
    mm_per_step: float = 1.0 / 1000.0,
    cruise_fraction: float = DEFAULT_CRUISE_FRACTION,
) -> MachineLimits:
    """Motor limits of a diaphragm that opens over ``[phi_min_mm, phi_max_mm]`` in ``full_range_s``.

    The full-range move ``D = phi_max - phi_min`` (mm) is a symmetric rest-to-rest
    trapezoid that cruises for ``f = cruise_fraction`` of the time ``t`` and ramps for
    ``(1 - f) t / 2`` at each end, so ``D = v t (1 + f) / 2``: ``v = 2 D / ((1 + f) t)``
    (mm/s) and ``a = 2 v / ((1 - f) t)`` (mm/s^2), converted to steps with
    ``mm_per_step``.  ``f = 0`` is the triangular profile (lowest peak speed).

    Returns
    -------
    MachineLimits
        Whose full-range trapezoid takes ``full_range_s`` (checked to 1e-9 relative).
    """
    t = check_scalar("full_range_s", full_range_s, lo=0, lo_open=True)
    f = check_scalar("cruise_fraction", cruise_fraction, lo=0, hi=1, hi_open=True)
    lo = check_scalar("phi_min_mm", phi_min_mm, lo=0, lo_open=True)
    hi = check_scalar("phi_max_mm", phi_max_mm, lo=0, lo_open=True)
    k = check_scalar("mm_per_step", mm_per_step, lo=0, lo_open=True)
    if hi <= lo:
        raise ValueError(f"phi_max_mm must be > phi_min_mm={lo!r}, got {phi_max_mm!r}")
    D = hi - lo
    v = 2.0 * D / ((1.0 + f) * t)
    a = 2.0 * v / ((1.0 - f) * t)
    lim = MachineLimits(
        v_max_steps_s=v / k, a_max_steps_s2=a / k, mm_per_step=k, phi_min_mm=lo, phi_max_mm=hi
    )
    got = float(trapezoid_duration_s(D / k, lim.v_max_steps_s, lim.a_max_steps_s2))
    if not math.isclose(got, t, rel_tol=1e-9):  # pragma: no cover - guards the algebra
        raise AssertionError(f"full-range move takes {got} s, asked for {t} s")
    return lim


#: The paper's machine (Table 1).
TABLE1_MACHINE = MachineLimits()
#: The NUDT 2025 variable-aperture device: 1-20 mm, full range in 0.45 s (ramp assumed).
NUDT_2025 = limits_full_range_in(0.45, 1.0, 20.0)
#: Machines by name (the notebooks' ``machine`` parameter).
MACHINES = {"table1": TABLE1_MACHINE, "nudt2025": NUDT_2025}


def full_range_time_s(limits: MachineLimits) -> float:
    """Duration (s) of a rest-to-rest move over the whole aperture range at the motor's limits."""
    steps = limits.mm_to_steps(limits.phi_max_mm - limits.phi_min_mm)
    return float(trapezoid_duration_s(steps, limits.v_max_steps_s, limits.a_max_steps_s2))


__all__ = [
    "DEFAULT_CRUISE_FRACTION",
    "MACHINES",
    "NUDT_2025",
    "TABLE1_MACHINE",
    "full_range_time_s",
    "limits_full_range_in",
]
