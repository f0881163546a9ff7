"""Variable spot against conventional dwell-time figuring on the same maps (notebook 12).

Rows share the columns of :func:`vsibf.conventional.dwell1d.conventional_rows`: ``surface, process,
method, stage_v_max_mm_s, stage_a_max_mm_s2, rms_ca_nm, pv_ca_nm, process_time_min``.

The stage enters the two processes differently.  Conventional figuring *is* stage motion:
the dwell map becomes feed rates along a raster, and a stage with lower limits follows it
worse and more slowly (:func:`vsibf.conventional.dwell1d.realise_raster`).  Variable-spot figuring
scans at one constant, slow speed (eq. 6) and shapes the removal with the diaphragm; the stage
makes the steps between lines (:func:`vsibf.pipeline.process.process_time` with the stage's
limits).  Both keep the beam on between lines: conventional's turnarounds etch
(``shutter=False``), and so do variable spot's line changes
(:func:`vsibf.pipeline.process.line_change_removal`, with the stage's limits and the
diaphragm's actual moves), so a slower stage also leaves variable spot a little more
residual.  Residuals are over the clear aperture, piston removed (RMS) and PV.

:func:`median_verdicts` gives, per stage and surface family, the median over surfaces of both
ratios with a bootstrap interval (the C32 claim); the residual-time trade-off of both
processes at every stage is the figure :func:`vsibf.figures.judge.fig16_vs_conventional`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
import xarray as xr

from ..conventional.dwell2d import ROW_COLUMNS, conventional_rows, spot_peak_rate_nm_s
from ..maps.metrics import pv, rms
from ..pipeline.case import CaseResult, CaseSpec, FiguringSettings, run_cases
from ..pipeline.linejobs import InlineExecutor
from ..pipeline.process import line_change_removal, process_time
from .ensemble import bootstrap_ci

#: Columns of a head-to-head row (the conventional side's,
#: :data:`vsibf.conventional.dwell2d.ROW_COLUMNS`).
COLUMNS = ROW_COLUMNS


def variable_spot_rows(
    result: CaseResult,
    stages: Sequence,
    *,
    surface: str,
    process: str | None = None,
    beam_on: bool = True,
) -> list[dict]:
    """One row per stage for a finished variable-spot case.

    ``stages`` are :class:`vsibf.conventional.dwell1d.StageLimits`; each one's limits time the steps
    between lines (its ``v_max``, ``a_max``; an infinite limit is capped at 1e6).  The residual
    includes the removal of the beam during the line changes at that stage
    (:func:`vsibf.pipeline.process.line_change_removal`; ``beam_on=False`` leaves it out).
    """
    ok = result.aperture
    rows = []
    for st in stages:
        v = min(float(st.v_max_mm_s), 1e6)
        a = min(float(st.a_max_mm_s2), 1e6)
        err = result.error.transpose("x1", "x2").values
        if beam_on:
            rem = line_change_removal(result, step_speed_mm_s=v, step_accel_mm_s2=a)
            err = err - rem.transpose("x1", "x2").values
        r, p = rms(err[ok]), pv(err[ok])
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


def surface_rows(
    label: str,
    surface: xr.DataArray,
    specs: Sequence[CaseSpec],
    settings: FiguringSettings,
    stages: Sequence,
    *,
    method: str = "tikhonov",
    dwell_floors_s: Sequence[float] = (0.0,),
    line_executor=None,
) -> list[dict]:
    """Both processes on one map: the rows of every variable-spot case, then conventional's.

    Variable spot: every spec of ``specs`` (:func:`vsibf.pipeline.case.run_cases`, lines on
    ``line_executor``, default in this process), one row per stage
    (:func:`variable_spot_rows`).  Conventional: the dwell map of the desired removal with a
    fixed spot of the first spec's width (mm) and the peak rate (nm/s) that width gives on
    ``settings``' machine, realised by every stage (:func:`vsibf.conventional.dwell2d.
    conventional_rows` with ``method``, ``dwell_floors_s`` (s), ``select="best"``).  Module
    level, so that a process pool can run one map per job (:func:`head_to_head`).
    """
    lines = InlineExecutor() if line_executor is None else line_executor
    results = run_cases(surface, list(specs), settings, executor=lines, progress=False)
    rows = []
    for res in results:
        rows += variable_spot_rows(res, stages, surface=label)
    # the conventional spot: the variable-spot lines' width, fixed
    return rows + conventional_side(
        label,
        results[0].desired,
        specs[0].width_mm,
        settings,
        stages,
        method=method,
        dwell_floors_s=dwell_floors_s,
    )


def conventional_side(
    label: str,
    desired: xr.DataArray,
    width_mm: float,
    settings: FiguringSettings,
    stages: Sequence,
    *,
    method: str = "tikhonov",
    dwell_floors_s: Sequence[float] = (0.0,),
) -> list[dict]:
    """Conventional's rows on one map: a fixed spot of FWHM ``width_mm`` (mm).

    The dwell map of ``desired`` (nm) with the peak rate (nm/s) that width gives on
    ``settings``' machine, realised by every stage (:func:`vsibf.conventional.dwell2d.
    conventional_rows`, ``select="best"``): the conventional half of :func:`surface_rows`.
    """
    return conventional_rows(
        desired,
        fwhm_mm=width_mm,
        peak_rate_nm_s=spot_peak_rate_nm_s(width_mm, settings.r_etch_nm_s, settings.phi0_eff_mm),
        stages=stages,
        surface=label,
        method=method,
        dwell_floors_s=dwell_floors_s,
        select="best",
    )


def head_to_head(
    maps: Sequence[tuple[str, xr.DataArray, Sequence[CaseSpec], FiguringSettings]],
    stages: Sequence,
    *,
    method: str = "tikhonov",
    dwell_floors_s: Sequence[float] = (0.0,),
    executor=None,
) -> pd.DataFrame:
    """:func:`surface_rows` of every ``(label, surface, specs, settings)`` map, in their order.

    With ``executor`` each map is one job (its lines and its dwell solves in the worker):
    a map's conventional side is one long serial computation, which a pool of lines would
    leave to one core.  Without it the maps run here in turn.  A failed map raises a
    ``RuntimeError`` naming it (the other maps' rows are not returned; nothing is written).
    """
    kw = {"method": method, "dwell_floors_s": list(dwell_floors_s)}
    if executor is None:
        jobs = [surface_rows(*m, stages, **kw) for m in maps]
        return pd.DataFrame([r for rows in jobs for r in rows])[list(COLUMNS)]
    futures = [executor.submit(surface_rows, *m, stages, **kw) for m in maps]
    rows = []
    try:
        for m, fut in zip(maps, futures):
            try:
                rows += fut.result()
            except Exception as exc:
                raise RuntimeError(
                    f"head-to-head map {m[0]!r} failed ({type(exc).__name__}: {exc})"
                ) from exc
    finally:
        for fut in futures:
            fut.cancel()
    return pd.DataFrame(rows)[list(COLUMNS)]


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
                "surface_family": "power-law" if "power-law" in str(surf) else "gaussian",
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


def median_verdicts(v: pd.DataFrame, *, prefix: str = "paper surface") -> pd.DataFrame:
    """Per stage (and ``surface_family`` if present): medians over surfaces, with intervals.

    ``v`` is :func:`verdicts` output; only surfaces whose name starts with ``prefix`` count.
    Columns: ``surface_family, stage_v_max_mm_s, stage_a_max_mm_s2, n``, the median of
    ``rms_ratio`` and of ``time_ratio`` with their bootstrap 95 % intervals
    (:func:`vsibf.judge.ensemble.bootstrap_ci`), and ``wins``, the fraction of surfaces where
    variable spot leaves the smaller residual.
    """
    sel = v[v["surface"].str.startswith(prefix)]
    if sel.empty:
        raise ValueError(f"no surface in v starts with prefix={prefix!r}")
    fam = sel["surface_family"] if "surface_family" in sel else "gaussian"
    sel = sel.assign(surface_family=fam)
    out = []
    keys = ["surface_family", "stage_v_max_mm_s", "stage_a_max_mm_s2"]
    for (f, vm, am), g in sel.groupby(keys, sort=True):
        r, t = g["rms_ratio"].to_numpy(float), g["time_ratio"].to_numpy(float)
        r_lo, r_hi = bootstrap_ci(r)
        t_lo, t_hi = bootstrap_ci(t)
        out.append(
            {
                "surface_family": f,
                "stage_v_max_mm_s": float(vm),
                "stage_a_max_mm_s2": float(am),
                "n": int(r.size),
                "rms_ratio_median": float(np.median(r)),
                "rms_ratio_ci_low": r_lo,
                "rms_ratio_ci_high": r_hi,
                "time_ratio_median": float(np.median(t)),
                "time_ratio_ci_low": t_lo,
                "time_ratio_ci_high": t_hi,
                "wins": float(np.mean(r < 1.0)),
            }
        )
    return pd.DataFrame(out)
