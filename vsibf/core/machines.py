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

A whole machine is a :class:`Machine`: the diaphragm (a ``MachineLimits``), the beam (its
``phi0_mm``, the largest aperture it is used at, and the peak etch rate there) and the
stage that steps between lines and moves a conventional spot.  ``PAPER_MACHINE`` is Table
1's; ``NUDT_2025_MACHINE`` the NUDT device with its full 20 mm beam;
``Machine(diaphragm=NUDT_2025, phi0_mm=8.0)`` the same device with an 8 mm beam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .motion import MachineLimits, trapezoid_duration_s
from .parameters import TABLE1
from .validation import check_scalar

#: The stage's assumed limits (the paper gives none): a modest heavy-load IBF axis,
#: 20 mm/s and 2 mm/s^2 (as ``vsibf.conventional.StageLimits``' defaults).
DEFAULT_STAGE_V_MAX_MM_S = 20.0
DEFAULT_STAGE_A_MAX_MM_S2 = 2.0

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


@dataclass(frozen=True)
class Machine:
    """One IBF machine: diaphragm, beam and stage.

    Attributes
    ----------
    diaphragm : MachineLimits or Machine
        The variable diaphragm: aperture range (mm), motor speed and acceleration
        (steps/s, steps/s^2) and gear (mm/step).  A :class:`Machine` given here lends its
        diaphragm (so ``Machine(diaphragm=NUDT_2025_MACHINE, phi0_mm=8.0)`` works too).
    phi0_mm : float or None
        The beam's largest aperture, mm (where the etch rate peaks; the removal model's
        ``phi0``); None: the diaphragm's ``phi_max_mm``.  ``phi_min < phi0 <= phi_max``.
    peak_rate_nm_s : float
        Etch rate at ``phi0``, nm/s (Table 1: 1 nm/s).
    stage_v_max_mm_s, stage_a_max_mm_s2 : float
        The stage's speed (mm/s) and acceleration (mm/s^2) limits; ``math.inf``: none.
    name : str
        A label for tables.
    """

    diaphragm: MachineLimits
    phi0_mm: float | None = None
    peak_rate_nm_s: float = TABLE1.r_etch_max_nm_s
    stage_v_max_mm_s: float = DEFAULT_STAGE_V_MAX_MM_S
    stage_a_max_mm_s2: float = DEFAULT_STAGE_A_MAX_MM_S2
    name: str = ""

    def __post_init__(self) -> None:
        d = self.diaphragm
        if isinstance(d, Machine):
            object.__setattr__(self, "diaphragm", d.diaphragm)
            d = d.diaphragm
        if not isinstance(d, MachineLimits):
            raise ValueError(
                f"diaphragm must be a MachineLimits (or a Machine), got {type(d).__name__}"
            )
        if self.phi0_mm is not None:
            phi0 = check_scalar("phi0_mm", self.phi0_mm, lo=0, lo_open=True)
            if phi0 > d.phi_max_mm * (1 + 1e-12) or phi0 <= d.phi_min_mm:
                raise ValueError(
                    f"phi0_mm={self.phi0_mm!r} must lie in the diaphragm's range "
                    f"(phi_min_mm={d.phi_min_mm:g}, phi_max_mm={d.phi_max_mm:g}] mm"
                )
        check_scalar("peak_rate_nm_s", self.peak_rate_nm_s, lo=0, lo_open=True)
        check_scalar("stage_v_max_mm_s", self.stage_v_max_mm_s, lo=0, lo_open=True)
        check_scalar("stage_a_max_mm_s2", self.stage_a_max_mm_s2, lo=0, lo_open=True)
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a string, got {self.name!r}")

    @property
    def phi0_eff_mm(self) -> float:
        """The beam's largest aperture in use, mm (``phi0_mm`` or the diaphragm's ``phi_max``)."""
        return self.diaphragm.phi_max_mm if self.phi0_mm is None else float(self.phi0_mm)

    @property
    def line_limits(self) -> MachineLimits:
        """The diaphragm limited to the beam: apertures ``[phi_min, phi0]``."""
        if self.phi0_eff_mm >= self.diaphragm.phi_max_mm:
            return self.diaphragm
        return replace(self.diaphragm, phi_max_mm=self.phi0_eff_mm)

    def scaled(self, factor: float) -> Machine:
        """The same machine with every length times ``factor`` (apertures, gear, stage).

        Motor speeds in steps/s and steps/s^2, the etch rate and the stage's time
        constants are kept, so every time of a part scaled by ``factor`` is unchanged.
        """
        k = check_scalar("factor", factor, lo=0, lo_open=True)
        d = self.diaphragm
        dia = replace(
            d,
            phi_min_mm=d.phi_min_mm * k,
            phi_max_mm=d.phi_max_mm * k,
            mm_per_step=d.mm_per_step * k,
        )
        return replace(
            self,
            diaphragm=dia,
            phi0_mm=None if self.phi0_mm is None else self.phi0_mm * k,
            stage_v_max_mm_s=self.stage_v_max_mm_s * k,
            stage_a_max_mm_s2=self.stage_a_max_mm_s2 * k,
        )


#: The paper's diaphragm (Table 1).
TABLE1_MACHINE = MachineLimits()
#: The NUDT 2025 variable-aperture device: 1-20 mm, full range in 0.45 s (ramp assumed).
NUDT_2025 = limits_full_range_in(0.45, 1.0, 20.0)
#: Diaphragms by name (the notebooks' ``machine`` parameter).
MACHINES = {"table1": TABLE1_MACHINE, "nudt2025": NUDT_2025}
#: The paper's machine: Table 1's diaphragm and beam (phi0 = 36 mm, 1 nm/s), our stage.
PAPER_MACHINE = Machine(TABLE1.limits, name="Table 1")
#: The NUDT 2025 device with its full 20 mm beam (``Machine(diaphragm=NUDT_2025, phi0_mm=8.0)``
#: for an 8 mm beam).
NUDT_2025_MACHINE = Machine(NUDT_2025, name="NUDT 2025")


def full_range_time_s(limits: MachineLimits) -> float:
    """Duration (s) of a rest-to-rest move over the whole aperture range at the motor's limits."""
    steps = limits.mm_to_steps(limits.phi_max_mm - limits.phi_min_mm)
    return float(trapezoid_duration_s(steps, limits.v_max_steps_s, limits.a_max_steps_s2))


__all__ = [
    "DEFAULT_CRUISE_FRACTION",
    "DEFAULT_STAGE_A_MAX_MM_S2",
    "DEFAULT_STAGE_V_MAX_MM_S",
    "MACHINES",
    "Machine",
    "NUDT_2025",
    "NUDT_2025_MACHINE",
    "PAPER_MACHINE",
    "TABLE1_MACHINE",
    "full_range_time_s",
    "limits_full_range_in",
]
