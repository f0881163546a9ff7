"""How far a number may move between machines: the measured noise of the optimiser.

One home for the bands used by ``python -m vsibf verify``
(:mod:`vsibf.compendium.verify`: committed tables against a run) and by the claims ledger
(:func:`vsibf.judge.claims.verdict_flips`: would a verdict flip within the noise).  A value
agrees when ``|run - committed| <= abs + rel * |committed|``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerance:
    """A band ``abs + rel * |committed|`` in the column's own unit."""

    rel: float
    abs: float
    why: str


#: The bands per kind of quantity.  Measured by ``benchmarks/measure_noise.py`` on an AMD
#: EPYC host (notebooks 05-08 pinned, against OpenBLAS Sandybridge kernels, numpy without
#: its AVX2 loops, two BLAS threads) and against the tables committed from an Intel
#: AVX-512 host before the pins (issue 16).  Each band is about twice the largest change.
TOLERANCES: dict[str, Tolerance] = {
    "exact": Tolerance(1e-9, 0.0, "inputs and deterministic results: no change measured"),
    "residual": Tolerance(
        0.08,
        0.002,
        "residual RMS/PV, line RMSDs and their ratios: largest change measured 4.4 % "
        "(PV in the margin, numpy without AVX2), RMS 1.8 %; Intel vs AMD 1.3 %",
    ),
    "time": Tolerance(
        0.002,
        0.0,
        "process times (line changes follow the trajectories): largest change 0.055 %",
    ),
    "trajectory": Tolerance(
        0.01,
        0.5,
        "an optimised motor program (steps, speeds): largest change 5e-7 relative; the "
        "band is half a motor step plus 1 %",
    ),
    "fraction": Tolerance(
        0.0,
        0.1,
        "fractions of the 50 ensemble members: 5 members flipping (a member's residuals "
        "move by the residual band)",
    ),
    "rate": Tolerance(
        0.10,
        0.3,
        "fine-tuned etch rates (nm/s): the optimum slides along its valley by up to "
        "0.13 nm/s (r1 + r2 moves 0.06 %), r1 by 7.4 %",
    ),
    "grid": Tolerance(
        0.15,
        0.0,
        "RMSD on the fine-tuning grid (centred on the optimum, so its nodes move with "
        "it): largest change 6.9 %",
    ),
}


def relative_band(kind: str) -> float:
    """The relative band of a kind of quantity (``TOLERANCES[kind].rel``)."""
    if kind not in TOLERANCES:
        raise ValueError(f"kind must be one of {sorted(TOLERANCES)}, got {kind!r}")
    return TOLERANCES[kind].rel
