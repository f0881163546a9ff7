"""Variable spot against conventional dwell-time figuring on the same maps (notebook 12).

Rows share the columns of :func:`vsibf.conventional.dwell1d.conventional_rows`: ``surface, process,
method, stage_v_max_mm_s, stage_a_max_mm_s2, rms_ca_nm, pv_ca_nm, process_time_min``.

The stage enters the two processes differently.  Conventional figuring *is* stage motion:
the dwell map becomes feed rates along a raster, and a stage with lower limits follows it
worse and more slowly (:func:`vsibf.conventional.dwell1d.realise_raster`).  Variable-spot figuring
scans at one constant, slow speed (eq. 6) and shapes the removal with the diaphragm, so its
residual does not depend on the stage; the stage only makes the steps between lines
(:func:`vsibf.pipeline.process.process_time` with the stage's limits).  Residuals are over the clear
aperture, piston removed (RMS) and PV.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pandas as pd

from ..conventional.dwell2d import ROW_COLUMNS
from ..maps.metrics import pv, rms
from ..pipeline.case import CaseResult
from ..pipeline.process import process_time

#: Columns of a head-to-head row (the conventional side's,
#: :data:`vsibf.conventional.dwell2d.ROW_COLUMNS`).
COLUMNS = ROW_COLUMNS


def variable_spot_rows(
    result: CaseResult, stages: Sequence, *, surface: str, process: str | None = None
) -> list[dict]:
    """One row per stage for a finished variable-spot case (residual independent of the stage).

    ``stages`` are :class:`vsibf.conventional.dwell1d.StageLimits`; each one's limits time the steps
    between lines (its ``v_max``, ``a_max``; an infinite limit is capped at 1e6).
    """
    err = result.error.values
    ok = result.aperture
    r, p = rms(err[ok]), pv(err[ok])
    rows = []
    for st in stages:
        v = min(float(st.v_max_mm_s), 1e6)
        a = min(float(st.a_max_mm_s2), 1e6)
        t = process_time(result, step_speed_mm_s=v, step_accel_mm_s2=a)
        rows.append(
            {
                "surface": surface,
                "process": process or f"variable spot, {result.spec.name}",
                "method": result.spec.method,
                "stage_v_max_mm_s": float(st.v_max_mm_s),
                "stage_a_max_mm_s2": float(st.a_max_mm_s2),
                "rms_ca_nm": r,
                "pv_ca_nm": p,
                "process_time_min": t.process_min,
            }
        )
    return rows


def verdicts(rows: pd.DataFrame) -> pd.DataFrame:
    """Per surface and stage: the best variable-spot and the conventional row, who wins.

    ``rms_ratio`` = variable spot / conventional (< 1: variable spot leaves less),
    ``time_ratio`` likewise; ``winner`` by residual, with the time ratio beside it.
    """
    out = []
    real = rows[rows["stage_v_max_mm_s"].apply(math.isfinite)]
    for (surf, v, a), g in real.groupby(["surface", "stage_v_max_mm_s", "stage_a_max_mm_s2"]):
        vs = g[g["process"].str.startswith("variable spot")]
        cv = g[g["process"].str.startswith("conventional")]
        if vs.empty or cv.empty:
            continue
        b_vs = vs.loc[vs["rms_ca_nm"].idxmin()]
        b_cv = cv.loc[cv["rms_ca_nm"].idxmin()]
        ratio = float(b_vs["rms_ca_nm"] / b_cv["rms_ca_nm"])
        out.append(
            {
                "surface": surf,
                "stage_v_max_mm_s": v,
                "stage_a_max_mm_s2": a,
                "variable_spot": b_vs["process"],
                "variable_spot_rms_nm": float(b_vs["rms_ca_nm"]),
                "conventional_rms_nm": float(b_cv["rms_ca_nm"]),
                "rms_ratio": ratio,
                "time_ratio": float(b_vs["process_time_min"] / b_cv["process_time_min"]),
                "winner": "variable spot" if ratio < 1 else "conventional",
            }
        )
    return pd.DataFrame(out)
