"""Close the loop: the removal a line gets from the aperture history the motor really executed.

The controller's record of the axis (grbl-sim's step log, or the driver's status log) gives the
diaphragm position ``D(t)`` in steps; the aperture is ``phi1 = D / $100`` mm (``k = 1/$100``
mm/step, paper eq. 1).  :func:`executed_etching_time` evaluates the paper's eq. 4 etching time
of one line twice, with the planned aperture and with the executed one, on the same beam path,
so the two removal profiles can be compared (removal = etch rate x etching time).
Units: s, mm, steps, steps/mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..core.etching import etching_time
from ..core.validation import as_float_array, check_increasing, check_same_length, check_scalar


@dataclass(frozen=True)
class ExecutedLine:
    """Etching time (s) of one line on ``s_mm`` from the planned and the executed apertures."""

    s_mm: np.ndarray
    planned_s: np.ndarray
    executed_s: np.ndarray
    phi1_executed_mm: np.ndarray

    @property
    def rms_difference_s(self) -> float:
        """RMS of executed minus planned etching time over ``s_mm``, s."""
        return float(np.sqrt(np.mean((self.executed_s - self.planned_s) ** 2)))


def executed_etching_time(
    step_t_s: ArrayLike,
    step_x_steps: ArrayLike,
    steps_per_mm: float,
    line_t_s: ArrayLike,
    center_mm: ArrayLike,
    phi1_mm: ArrayLike,
    s_mm: ArrayLike,
    *,
    phi2_mm: float,
    phi0_mm: float,
    t_offset_s: float = 0.0,
) -> ExecutedLine:
    """Planned and executed eq.-4 etching time of one line.

    Parameters
    ----------
    step_t_s, step_x_steps : array_like
        The executed axis: times (s, increasing) and diaphragm positions (steps) of a step or
        status log, on the plan's clock after adding ``t_offset_s``.  Between samples the
        position is interpolated linearly; outside them it is held.
    steps_per_mm : float
        ``$100`` (steps/mm): the executed aperture is ``steps / steps_per_mm`` mm.
    line_t_s, center_mm, phi1_mm : array_like
        The planned line: sample times (s), beam centre (mm) and aperture (mm).  The stage is
        assumed to follow ``center_mm`` on time (it is not the diaphragm's log).
    s_mm : array_like
        Positions along the line where the etching time is evaluated, mm.
    phi2_mm, phi0_mm : float
        Fixed transverse aperture and largest aperture, mm.
    t_offset_s : float
        Added to ``step_t_s`` to put the log on the plan's clock, s.

    Returns
    -------
    ExecutedLine
    """
    tl = as_float_array("step_t_s", step_t_s, ndim=1)
    xl = as_float_array("step_x_steps", step_x_steps, ndim=1)
    check_same_length(step_t_s=tl, step_x_steps=xl)
    if tl.size < 2:
        raise ValueError(f"step_t_s needs at least 2 samples, got {tl.size}")
    if np.any(np.diff(tl) < 0):
        raise ValueError("step_t_s must be non-decreasing (a log on one clock)")
    spm = check_scalar("steps_per_mm", steps_per_mm, lo=0, lo_open=True)
    off = check_scalar("t_offset_s", t_offset_s)
    t = as_float_array("line_t_s", line_t_s, ndim=1)
    c = as_float_array("center_mm", center_mm, ndim=1)
    p = as_float_array("phi1_mm", phi1_mm, ndim=1)
    check_same_length(line_t_s=t, center_mm=c, phi1_mm=p)
    check_increasing("line_t_s", t)
    s = as_float_array("s_mm", s_mm, ndim=1)
    phi2 = check_scalar("phi2_mm", phi2_mm, lo=0, lo_open=True)
    phi0 = check_scalar("phi0_mm", phi0_mm, lo=0, lo_open=True)
    phi_exec = np.interp(t, tl + off, xl) / spm
    if np.any(phi_exec <= 0) or np.any(phi_exec > phi0 * (1 + 1e-9)):
        raise ValueError(
            f"the executed aperture spans [{phi_exec.min():.6g}, {phi_exec.max():.6g}] mm, "
            f"outside (0, phi0_mm={phi0!r}]: wrong steps_per_mm={spm!r} or log"
        )
    planned = etching_time(s, t, c, p, phi2=phi2, phi0=phi0)
    executed = etching_time(s, t, c, np.minimum(phi_exec, phi0), phi2=phi2, phi0=phi0)
    return ExecutedLine(s, planned, executed, phi_exec)


__all__ = ["ExecutedLine", "executed_etching_time"]
