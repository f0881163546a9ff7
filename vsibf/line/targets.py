"""1-D demonstration targets (etching-time profiles, s, over positions in mm).

The paper does not tabulate its fig. 5 target; ours is a smooth profile with four
interior extrema (5 S-curves, as in the fig. 5 caption), scaled so that eq. 6 with
Table 1's ``r = 0.9``, ``phi2 = phi0 = 36`` mm gives Table 1's ``v_scan = 1.10`` mm/s.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from ..core.etching import etching_time
from ..core.motion import MachineLimits, program_from_waypoints
from ..core.parameters import PAPER_PART_MM, TABLE1
from ..core.removal import GAUSS_AREA_PER_FWHM
from .problem import DivisionOptions, line_problem
from .solve import optimize_line


def fig5_max_etching_time_s(
    v_scan_mm_s: float = TABLE1.v_scan_mm_s, r: float = TABLE1.r, phi2_mm: float = TABLE1.phi0_mm
) -> float:
    """Largest target etching time (s) for which eq. 6 gives ``v_scan_mm_s``."""
    return r * GAUSS_AREA_PER_FWHM * phi2_mm / v_scan_mm_s


def fig5_demo_target(
    s_mm: ArrayLike, length_mm: float = PAPER_PART_MM, t_max_s: float | None = None
) -> np.ndarray:
    """Fig. 5 demo target (s): four interior extrema over ``[0, length_mm]``.

    A sum of Gaussian bumps on a base level, normalised to ``t_max_s``
    (default :func:`fig5_max_etching_time_s`), smooth enough for the Table 1 dynamics.
    """
    u = np.asarray(s_mm, dtype=float) / length_mm
    # Four interior extrema (maxima near 0.2 and 0.62, minima near 0.41 and 0.83 of
    # the length); feature widths of ~100 mm, which the largest spot (36 mm) and the
    # Table 1 dynamics can follow.
    f = 0.72 + 0.20 * np.cos(2 * np.pi * (u - 0.2) / 0.42) * np.exp(-(((u - 0.5) / 0.9) ** 2))
    f += 0.05 * np.exp(-(((u - 0.62) / 0.12) ** 2))
    tmax = fig5_max_etching_time_s() if t_max_s is None else t_max_s
    return tmax * f / f.max()


def planted_program():
    """The known feasible trapezoid chain behind :func:`planted_target` (a MotorProgram).

    It rests at 7 waypoints (0 ... 366 s) with apertures 18-33 mm and ramps at the
    Table 1 limit of 30 steps/s^2; positions in steps of ``TABLE1.limits``.
    """

    times = np.array([0, 50, 110, 160, 230, 290, 366.0])
    A = np.array([20, 33, 18, 30, 22, 32, 25.0])
    a = TABLE1.limits.a_max_steps_s2
    return program_from_waypoints(times, TABLE1.limits.mm_to_steps(A), [a] * 6, [a] * 6)


def planted_target(
    s_mm: ArrayLike,
    v_scan_mm_s: float = TABLE1.v_scan_mm_s,
    phi2_mm: float = TABLE1.phi0_mm,
    phi0_mm: float = TABLE1.phi0_mm,
):
    """Etching time (s) of a known feasible trapezoid chain (a planted solution).

    Returns ``(target_s, start_mm, end_mm)``: the beam runs from ``start_mm`` at
    ``v_scan_mm_s`` while the diaphragm runs :func:`planted_program`.
    """

    s = np.asarray(s_mm, dtype=float)
    prog = planted_program()
    t = np.linspace(0, prog.t_end_s, 3661)
    pos, _, _ = prog.sample(t)
    start = -33.0
    phi = TABLE1.limits.steps_to_mm(pos)
    T = etching_time(s, t, start + v_scan_mm_s * t, phi, phi2=phi2_mm, phi0=phi0_mm)
    return T, start, start + v_scan_mm_s * prog.t_end_s


def demo_targets(s_mm: ArrayLike) -> dict[str, np.ndarray]:
    """A few smooth 1-D targets (s) over ``s_mm`` for the quality table of notebook 05."""
    s = np.asarray(s_mm, dtype=float)
    L = float(s[-1] - s[0]) or 1.0
    u = (s - s[0]) / L
    tmax = fig5_max_etching_time_s()
    return {
        "fig5_demo": fig5_demo_target(s, length_mm=L),
        "cosine_120mm": tmax * (1 + 0.2 * np.cos(2 * np.pi * (s - 60) / 120)) / 1.2,
        "cosine_150mm": tmax * (1 + 0.25 * np.cos(2 * np.pi * (s - 20) / 150)) / 1.25,
        "gaussian_bump": tmax * (0.55 + 0.45 * np.exp(-(((u - 0.5) / 0.18) ** 2))),
        "linear_ramp": tmax * (0.5 + 0.5 * u),
        "planted_chain": planted_target(s)[0],
    }


def demo_quality_table(
    s_mm: ArrayLike,
    *,
    phi2_mm: float,
    limits: MachineLimits | None = None,
    r: float = TABLE1.r,
    division: DivisionOptions | None = None,
    **solve_kwargs: Any,
) -> pd.DataFrame:
    """Notebook 05's quality table: each of :func:`demo_targets` optimised alike.

    Every target is described by :func:`vsibf.line.problem.line_problem` with ``phi2_mm``
    (mm), ``limits``, ``r`` and ``division``, and optimised by
    :func:`vsibf.line.solve.optimize_line` with ``solve_kwargs`` (``method``, ``max_iter``,
    ``options`` ...); the planted chain is scanned as it was made (its speed and path
    ends).  Returns a DataFrame: ``target, s_curves, v_scan_mm_s, target_range_s,
    initial_rmsd_s, rmsd_s`` (s), ``rmsd_pct_of_range``, ``iterations``, ``evaluations``.
    """
    s = np.asarray(s_mm, dtype=float)
    rows = []
    for name, T in demo_targets(s).items():
        kw: dict[str, Any] = {"phi2_mm": phi2_mm, "limits": limits, "r": r, "division": division}
        if name == "planted_chain":
            _, start, end = planted_target(s)
            kw.update(v_scan_mm_s=TABLE1.v_scan_mm_s, start_mm=start, end_mm=end)
        tr = optimize_line(line_problem(s, T, **kw), **solve_kwargs)
        rows.append(
            {
                "target": name,
                "s_curves": int(
                    np.sum((tr.division_center_mm > s[0]) & (tr.division_center_mm <= s[-1]))
                ),
                "v_scan_mm_s": tr.v_scan_mm_s,
                "target_range_s": float(np.ptp(T)),
                "initial_rmsd_s": tr.initial_rmsd_s,
                "rmsd_s": tr.rmsd_s,
                "rmsd_pct_of_range": 100 * tr.relative_rmsd,
                "iterations": tr.search.n_iter,
                "evaluations": tr.search.n_evals,
            }
        )
    return pd.DataFrame(rows)
