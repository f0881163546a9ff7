"""A hand-set variable-spot line, for teaching (notebook 00): turn the aperture, see the removal.

The aperture ``Phi1`` is set by hand at a few control points along the line and interpolated
with a monotone cubic (``scipy.interpolate.PchipInterpolator``: no overshoot, so it stays
inside the control values' range).  The beam scans the line at constant speed; the etching
time (paper eq. 4) is computed from that trajectory with :func:`vsibf.core.etching.etching_time`,
and the diaphragm's speed and acceleration (``dPhi1/dt = v dPhi1/ds``,
``d2Phi1/dt2 = v^2 d2Phi1/ds2``) are compared with the motor's limits.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import PchipInterpolator

from ..core.etching import etching_time, plateau_etching_time
from ..core.motion import MachineLimits
from ..core.parameters import PAPER_PART_MM, TABLE1
from ..core.validation import as_float_array, check_scalar


@dataclass(frozen=True)
class HandSetLine:
    """A line scanned at constant speed with a hand-set aperture profile.

    Attributes
    ----------
    s_mm : numpy.ndarray
        Positions of the line where the etching time is evaluated, mm.
    control_s_mm, control_phi1_mm : numpy.ndarray
        The control points of the aperture profile, mm.
    t_s, center_mm, phi1_mm : numpy.ndarray
        The trajectory: time (s), beam centre (mm), aperture (mm).
    etching_time_s : numpy.ndarray
        Eq.-4 etching time on ``s_mm``, s.
    removal_nm : numpy.ndarray
        ``r_etch * etching_time``, nm.
    aperture_speed_mm_s, aperture_accel_mm_s2 : numpy.ndarray
        The diaphragm's speed and acceleration along the trajectory.
    v_scan_mm_s, phi2_mm, r_etch_nm_s : float
        Scan speed, fixed aperture, peak etch rate.
    limits : MachineLimits
        The motor's limits.
    """

    s_mm: np.ndarray
    control_s_mm: np.ndarray
    control_phi1_mm: np.ndarray
    t_s: np.ndarray
    center_mm: np.ndarray
    phi1_mm: np.ndarray
    etching_time_s: np.ndarray
    removal_nm: np.ndarray
    aperture_speed_mm_s: np.ndarray
    aperture_accel_mm_s2: np.ndarray
    v_scan_mm_s: float
    phi2_mm: float
    r_etch_nm_s: float
    limits: MachineLimits

    @property
    def peak_speed_mm_s(self) -> float:
        return float(np.max(np.abs(self.aperture_speed_mm_s)))

    @property
    def peak_accel_mm_s2(self) -> float:
        return float(np.max(np.abs(self.aperture_accel_mm_s2)))

    @property
    def feasible(self) -> bool:
        """Whether the motor can follow the profile (speed and acceleration within limits)."""
        return (
            self.peak_speed_mm_s <= self.limits.v_max_mm_s
            and self.peak_accel_mm_s2 <= self.limits.a_max_mm_s2
        )


def hand_set_line(
    control_phi1_mm: Sequence[float],
    *,
    v_scan_mm_s: float,
    phi2_mm: float,
    r_etch_nm_s: float = TABLE1.r_etch_max_nm_s,
    length_mm: float = PAPER_PART_MM,
    limits: MachineLimits = TABLE1.limits,
    ds_mm: float = 1.0,
    dt_s: float = 0.5,
) -> HandSetLine:
    """Scan a ``length_mm`` line at ``v_scan_mm_s`` with ``Phi1`` through the control points.

    The control points are spread evenly from one end of the line to the other; the beam
    starts and ends one largest aperture outside the line (the run-in and run-out hold the
    end values).  Units: mm, s, nm/s.
    """
    phi = as_float_array("control_phi1_mm", control_phi1_mm, ndim=1)
    if phi.size < 2:
        raise ValueError(f"control_phi1_mm needs at least 2 values, got {phi.size}")
    lo, hi = limits.phi_min_mm, limits.phi_max_mm
    if np.any(phi < lo) or np.any(phi > hi):
        raise ValueError(f"control_phi1_mm must lie in [{lo:g}, {hi:g}] mm, got {phi.tolist()}")
    v = check_scalar("v_scan_mm_s", v_scan_mm_s, lo=0, lo_open=True)
    p2 = check_scalar("phi2_mm", phi2_mm, lo=0, hi=hi, lo_open=True)
    rate = check_scalar("r_etch_nm_s", r_etch_nm_s, lo=0, lo_open=True)
    length = check_scalar("length_mm", length_mm, lo=0, lo_open=True)
    ds = check_scalar("ds_mm", ds_mm, lo=0, hi=length, lo_open=True)
    dt = check_scalar("dt_s", dt_s, lo=0, lo_open=True)
    cs = np.linspace(0.0, length, phi.size)
    profile = PchipInterpolator(cs, phi, extrapolate=False)
    s = np.arange(0.0, length + ds / 2, ds)
    start, end = -hi, length + hi
    t = np.arange(0.0, (end - start) / v + dt / 2, dt)
    c = start + v * t
    p = np.nan_to_num(profile(np.clip(c, 0.0, length)), nan=phi[-1])
    T = etching_time(s, t, c, p, phi2=p2, phi0=hi)
    dp_ds = profile.derivative()(np.clip(c, 0.0, length))
    d2p_ds2 = profile.derivative(2)(np.clip(c, 0.0, length))
    inside = (c >= 0) & (c <= length)
    speed = np.where(inside, v * np.nan_to_num(dp_ds), 0.0)
    accel = np.where(inside, v * v * np.nan_to_num(d2p_ds2), 0.0)
    return HandSetLine(s, cs, phi, t, c, p, T, rate * T, speed, accel, v, p2, rate, limits)


@dataclass(frozen=True)
class FixedSpotLine:
    """The conventional way to the same removal: a fixed spot, a variable scan speed.

    Attributes
    ----------
    s_mm : numpy.ndarray
        Positions of the line where the etching time is evaluated, mm.
    t_s, center_mm : numpy.ndarray
        The trajectory: time (s) and beam centre (mm).
    speed_mm_s, accel_mm_s2 : numpy.ndarray
        The stage's speed and acceleration along the trajectory.
    phi1_mm, phi2_mm, phi0_mm, r_etch_nm_s : float
        The fixed spot and the beam (mm), the peak etch rate (nm/s).
    etching_time_s, removal_nm : numpy.ndarray
        Eq.-4 etching time (s) and removal (nm) on ``s_mm``.
    """

    s_mm: np.ndarray
    t_s: np.ndarray
    center_mm: np.ndarray
    speed_mm_s: np.ndarray
    accel_mm_s2: np.ndarray
    phi1_mm: float
    phi2_mm: float
    phi0_mm: float
    r_etch_nm_s: float
    etching_time_s: np.ndarray
    removal_nm: np.ndarray

    @property
    def phi1_profile_mm(self) -> np.ndarray:
        """The aperture along the trajectory (constant), mm."""
        return np.full(self.t_s.shape, self.phi1_mm)


def fixed_spot_line(
    s_mm: ArrayLike,
    removal_nm: ArrayLike,
    *,
    phi1_mm: float,
    phi2_mm: float,
    r_etch_nm_s: float = TABLE1.r_etch_max_nm_s,
    phi0_mm: float = TABLE1.phi0_mm,
    dt_s: float = 0.5,
) -> FixedSpotLine:
    """Scan with a fixed ``phi1_mm x phi2_mm`` spot at the speed that gives ``removal_nm``.

    The plateau law ``T = phi1 phi2 / phi0^2 * 1.0645 phi1 / v`` (eq. 4 far from the ends)
    is inverted locally: ``v(s) = T_plateau(v=1) * r_etch / R(s)``, the dwell-time idea of
    conventional IBF, and the removal is then recomputed from the trajectory with eq. 4
    (so the spot's blur shows).  Units: mm, s, nm, nm/s.
    """
    s = as_float_array("s_mm", s_mm, ndim=1)
    r = as_float_array("removal_nm", removal_nm, ndim=1)
    if r.shape != s.shape:
        raise ValueError(f"removal_nm must have the shape of s_mm {s.shape}, got {r.shape}")
    if np.any(np.diff(s) <= 0):
        raise ValueError("s_mm must increase strictly")
    if not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ValueError("removal_nm must be finite and > 0 nm everywhere (a speed 1/R)")
    p1 = check_scalar("phi1_mm", phi1_mm, lo=0, lo_open=True)
    p2 = check_scalar("phi2_mm", phi2_mm, lo=0, lo_open=True)
    rate = check_scalar("r_etch_nm_s", r_etch_nm_s, lo=0, lo_open=True)
    p0 = check_scalar("phi0_mm", phi0_mm, lo=0, lo_open=True)
    dt = check_scalar("dt_s", dt_s, lo=0, lo_open=True)
    k = plateau_etching_time(p1, p2, p0, 1.0)  # s at 1 mm/s
    v_s = k * rate / r  # mm/s along the line
    # The beam runs in and out one spot width past the ends at the end speeds.
    pad = 1.5 * p1
    sp = np.concatenate([[s[0] - pad], s, [s[-1] + pad]])
    vp = np.concatenate([[v_s[0]], v_s, [v_s[-1]]])
    arrival = np.concatenate([[0.0], np.cumsum(np.diff(sp) * 0.5 * (1 / vp[1:] + 1 / vp[:-1]))])
    t = np.arange(0.0, arrival[-1] + dt / 2, dt)
    c = np.interp(t, arrival, sp)
    v = np.interp(c, sp, vp)
    a = np.gradient(v, t) if t.size > 1 else np.zeros_like(t)
    T = etching_time(s, t, c, np.full(t.shape, p1), phi2=p2, phi0=p0)
    return FixedSpotLine(s, t, c, v, a, p1, p2, p0, rate, T, rate * T)


def removal_until(line: HandSetLine | FixedSpotLine, t_until_s: float) -> np.ndarray:
    """The removal (nm) on ``line.s_mm`` built up by time ``t_until_s`` (s) of the scan."""
    t = check_scalar("t_until_s", t_until_s, lo=0)
    k = int(np.searchsorted(line.t_s, t, side="right"))
    if k < 2:
        return np.zeros_like(line.s_mm)
    phi1 = line.phi1_mm if isinstance(line, HandSetLine) else line.phi1_profile_mm
    phi0 = line.limits.phi_max_mm if isinstance(line, HandSetLine) else line.phi0_mm
    T = etching_time(
        line.s_mm, line.t_s[:k], line.center_mm[:k], phi1[:k], phi2=line.phi2_mm, phi0=phi0
    )
    return line.r_etch_nm_s * T


def headless() -> bool:
    """True in a kernel started by ``python -m vsibf reproduce`` (no frontend shows widgets)."""
    return os.environ.get("VSIBF_HEADLESS") == "1"
