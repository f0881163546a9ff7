"""Robustness ensemble: Table 2 over many random surfaces and correlation lengths (notebook 10).

Every member is the surface recipe of notebook 07 (RSG surface, 300 x 300 mm at 1 mm, RMS
12.9 nm, PV 60 nm) for one ``(seed, corr_length_mm)`` and the same pipeline
(:func:`vsibf.pipeline.case.run_cases`).  Members are appended to a CSV log as they finish, so
a long run that is interrupted keeps what it did and resumes where it stopped.

PV for seeds other than 3: the RMS is set exactly and a monotone cubic tail stretch makes
PV/RMS exact (:func:`vsibf.maps.surface.random_rough_surface`).  When a seed's natural PV/RMS is
too far above 60/12.9 for a monotone cubic (at short correlation lengths), the standardized
heights are compressed instead with the monotone ``asinh(g u)/g`` (``g`` found by
``brentq``); the ``pv_method`` column says which was used.

Error budget (per member and case, nm): ``programming`` = desired minus what the lines would
remove if every 1-D target were met exactly (the Gaussian superposition of the programmed
line times), ``dynamics`` = that superposition minus the prediction from the optimised
trajectories, ``total`` = desired minus predicted (= programming + dynamics as maps; their
RMS do not add).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from io import StringIO
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr
from scipy.optimize import brentq

from ..core.atomic import write_text
from ..core.paper import PAPER_TABLE2
from ..core.validation import check_int, check_scalar
from ..maps.grid import map_coords
from ..maps.metrics import pv, rms, surface_metrics
from ..maps.surface import random_rough_surface
from ..pipeline.case import (
    TABLE2_COLUMNS,
    CaseResult,
    CaseSpec,
    FiguringSettings,
    run_cases,
)
from ..pipeline.process import DEFAULT_STEP_ACCEL_MM_S2, time_columns
from ..prediction.etchrate import etch_rate_closed_form
from ..programming.scan import superpose_lines

#: Metric columns of Table 2 (nm): RMS and PV over the whole area, the centre, the margin.
METRICS = TABLE2_COLUMNS[4:10]
#: Error-budget columns (centre RMS, nm).
BUDGET = ("programming_rms_centre_nm", "dynamics_rms_centre_nm", "total_rms_centre_nm")
#: Columns that identify a member.
MEMBER_KEYS = ("corr_length_mm", "seed")


# --------------------------------------------------------------------------- surfaces


def _asinh_to_ratio(u: np.ndarray, ratio: float) -> tuple[np.ndarray, float]:
    """Monotone compression ``asinh(g u)/g`` (re-standardized) with PV/RMS = ``ratio``."""

    def excess(g: float) -> float:
        w = np.arcsinh(g * u) / g
        return pv(w) / rms(w) - ratio

    g = brentq(excess, 1e-6, 1e3, xtol=1e-12, rtol=1e-12, maxiter=200)
    w = np.arcsinh(g * u) / g
    return (w - w.mean()) / w.std(), float(g)


def ensemble_surface(
    seed: int,
    corr_length_mm: float,
    *,
    n_cells: int = 300,
    length_mm: float = 300.0,
    rms_nm: float = 12.9,
    pv_nm: float = 60.0,
) -> xr.DataArray:
    """The notebook-07 surface for one seed and correlation length (nm over mm), exact RMS/PV.

    See the module docstring for how the PV is met; ``attrs["pv_method"]`` records it.
    """
    try:
        z = random_rough_surface(n_cells, length_mm, rms_nm, corr_length_mm, seed, pv_nm=pv_nm)
        z.attrs["pv_method"] = "cubic stretch"
        return z
    except ValueError as exc:
        if "monotone stretch" not in str(exc):
            raise
    z = random_rough_surface(n_cells, length_mm, rms_nm, corr_length_mm, seed)
    u = np.asarray(z.values) / rms_nm
    w, g = _asinh_to_ratio(u, pv_nm / rms_nm)
    out = z.copy(data=w * rms_nm)
    out.attrs.update({"pv_nm": pv_nm, "pv_method": "asinh compression", "asinh_g": g})
    return out


# --------------------------------------------------------------------------- one member


def _superposed_targets(result: CaseResult) -> xr.DataArray:
    """What the lines remove if every 1-D target is met exactly (nm, workpiece frame)."""
    total = None
    for p in result.programmings:
        _, x2 = map_coords(p.depth)
        T = p.target_etching_time_s.values
        m = p.to_workpiece(superpose_lines(T, x2, p.path, p.r_etch_nm_s), "superposed_nm")
        total = m if total is None else total + m.transpose(*total.dims)
    return total.transpose("x1", "x2")


def error_budget_row(result: CaseResult) -> dict[str, float]:
    """Centre and whole-area RMS (nm) of the programming, dynamics and total errors."""
    desired = result.desired.transpose("x1", "x2")
    sup = _superposed_targets(result)
    pred = result.predicted.transpose("x1", "x2")
    out = {}
    for name, err in (("programming", desired - sup), ("dynamics", sup - pred)):
        m = surface_metrics(err, result.centre_size_mm)
        out[f"{name}_rms_centre_nm"] = m["rms_centre_nm"]
        out[f"{name}_rms_whole_nm"] = m["rms_whole_nm"]
    m = surface_metrics(desired - pred, result.centre_size_mm)
    out["total_rms_centre_nm"] = m["rms_centre_nm"]
    out["total_rms_whole_nm"] = m["rms_whole_nm"]
    return out


def member_rows(
    results: Sequence[CaseResult],
    *,
    seed: int,
    corr_length_mm: float,
    pv_method: str = "",
    step_accel_mm_s2: float = DEFAULT_STEP_ACCEL_MM_S2,
) -> list[dict]:
    """One Table 2 row per case of a member, with times and the error budget."""
    rows = []
    for res in results:
        row = {"seed": int(seed), "corr_length_mm": float(corr_length_mm), **res.row()}
        row.update(time_columns(res, step_accel_mm_s2=step_accel_mm_s2))
        row.update(error_budget_row(res))
        # Sec. 5.2.2's fine tuning, for crossed cases: the closed-form rates and their RMSD.
        if len(res.unit_maps) == 2:
            rates, rmsd = etch_rate_closed_form(res.desired, res.unit_maps)
            row["tuned_rate_sum_nm_s"], row["tuned_rmsd_nm"] = float(np.sum(rates)), rmsd
        else:
            row["tuned_rate_sum_nm_s"] = row["tuned_rmsd_nm"] = float("nan")
        row["pv_method"] = pv_method
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- the ensemble


#: Columns that identify one row of the ensemble log (a member's case).
ROW_KEYS = (*MEMBER_KEYS, "case")


class EnsembleLogError(ValueError):
    """An ensemble log (CSV rows or its JSON parameters) that cannot be read; nothing is lost."""


def _corrupt(path: Path, meta_path: Path, what: str) -> EnsembleLogError:
    kept = [str(p) for p in (path, meta_path) if p.exists()]
    return EnsembleLogError(
        f"ensemble log {path.name}: {what}; nothing was changed or deleted: kept as they are: "
        f"{', '.join(kept) or 'none'}; move them aside (or delete them) to start a new log, or "
        "repair them to resume"
    )


def _read_log(path: Path, meta_path: Path | None = None) -> pd.DataFrame | None:
    """Rows logged so far, one per (member, case): a torn last line (a kill mid-write) is
    dropped, a row logged twice is kept once (the last).

    Raises :class:`EnsembleLogError` (saying what was kept and where) for a log that is not
    the ensemble's CSV: unreadable bytes, ragged rows, missing key columns, non-numeric keys.
    """
    meta_path = path.with_suffix(".json") if meta_path is None else meta_path
    if not path.exists() or path.stat().st_size == 0:
        return None
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise _corrupt(
            path, meta_path, f"not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    torn = not text.endswith("\n")
    if torn:
        text = text[: text.rfind("\n") + 1]
    if text.count("\n") <= 1:
        if torn:
            write_text(path, text)
        return None
    try:
        df = pd.read_csv(StringIO(text))
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise _corrupt(path, meta_path, f"not a readable CSV log ({first})") from None
    missing = [k for k in ROW_KEYS if k not in df.columns]
    if missing:
        raise _corrupt(path, meta_path, f"has no column(s) {missing} (columns {list(df.columns)})")
    for k in MEMBER_KEYS:
        v = pd.to_numeric(df[k], errors="coerce")
        if v.isna().any() or not np.isfinite(v.to_numpy(float)).all():
            line = int(np.flatnonzero(v.isna() | ~np.isfinite(v.to_numpy(float)))[0]) + 2
            raise _corrupt(path, meta_path, f"column {k!r} is not numeric at line {line}")
        df[k] = v
    if not (df["seed"] == df["seed"].round()).all():
        raise _corrupt(path, meta_path, "column 'seed' holds non-integer values")
    df["seed"] = df["seed"].astype(int)
    df["corr_length_mm"] = df["corr_length_mm"].astype(float)
    if torn:  # only a log that reads as the ensemble's is rewritten (without the torn line)
        write_text(path, text)
    return df.drop_duplicates(subset=list(ROW_KEYS), keep="last").reset_index(drop=True)


def _read_meta(meta_path: Path, log: Path) -> Any:
    """The parameters a log was written with (None if absent); clear error if corrupt."""
    if not meta_path.exists():
        return None
    try:
        return json.loads(meta_path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise _corrupt(
            log, meta_path, f"its parameters {meta_path.name} are not JSON ({first})"
        ) from None


def _keep_aside(log: Path, meta_path: Path) -> Path:
    """Rename a stale log (and its parameters) to the first free ``NAME.stale[-N].csv``."""
    n = 1
    while True:
        tag = "stale" if n == 1 else f"stale-{n}"
        csv, js = log.with_suffix(f".{tag}.csv"), log.with_suffix(f".{tag}.json")
        if not (csv.exists() or js.exists() or csv.is_symlink() or js.is_symlink()):
            break
        n += 1
    log.replace(csv)
    if meta_path.exists():
        meta_path.replace(js)
    return csv


def complete_members(rows: pd.DataFrame | None, cases: Sequence[str]) -> set[tuple[float, int]]:
    """``(corr_length_mm, seed)`` of the members whose every case in ``cases`` is logged."""
    if rows is None or rows.empty:
        return set()
    want = set(cases)
    got = rows.groupby(list(MEMBER_KEYS))["case"].agg(set)
    return {(float(c), int(s)) for (c, s), v in got.items() if want <= v}


def run_ensemble(
    seeds: Sequence[int],
    corr_lengths_mm: Sequence[float],
    specs: Sequence[CaseSpec],
    settings: FiguringSettings,
    *,
    log_path: str | Path,
    surface_kwargs: dict | None = None,
    executor=None,
    progress: Callable[[str], None] | None = print,
) -> pd.DataFrame:
    """Run every ``(corr_length, seed)`` member; rows are appended to ``log_path`` as they finish.

    A log written with the same parameters (``<log_path>.json``) is resumed: members whose
    every case row is in it are not rerun; a member with only some of its rows (killed
    between rows) is run again, and a row logged twice counts once.  A log from other
    parameters is kept: renamed ``*.stale.csv`` (``*.stale-2.csv``, ... when taken, with its
    ``.json``) and a new one started.  A corrupt log raises :class:`EnsembleLogError` and is
    left as it is.  Returns all rows (``member_rows`` columns), sorted by case order, then
    correlation length and seed.
    """
    seeds = [check_int("seeds[i]", s, lo=0) for s in seeds]
    cls = [check_scalar("corr_lengths_mm[i]", c, lo=0, lo_open=True) for c in corr_lengths_mm]
    if not seeds or not cls or not specs:
        raise ValueError("seeds, corr_lengths_mm and specs must each hold at least one value")
    surface_kwargs = dict(surface_kwargs or {})
    for c in cls:  # every surface must be constructible before any work
        if c < surface_kwargs.get("length_mm", 300.0) / surface_kwargs.get("n_cells", 300):
            raise ValueError(f"corr_lengths_mm holds {c!r}, below the cell size")
    log = Path(log_path)
    meta_path = log.with_suffix(".json")
    for p in (log, meta_path):
        if p.is_symlink():
            raise EnsembleLogError(
                f"ensemble log {p}: is a symbolic link (to {os.readlink(p)!r}); the log is "
                "appended to and replaced, so it must be a real file: nothing was changed"
            )
    meta = {
        "specs": [repr(s) for s in specs],
        "settings": repr(settings),
        "surface": {k: surface_kwargs[k] for k in sorted(surface_kwargs)},
    }
    done = None
    if log.exists():
        old = _read_meta(meta_path, log)
        if old == meta:
            done = _read_log(log, meta_path)
        else:
            aside = _keep_aside(log, meta_path)
            if progress:
                progress(f"{log} was written with other parameters: kept as {aside.name}")
    write_text(meta_path, json.dumps(meta, indent=1, sort_keys=True) + "\n")
    have = complete_members(done, [sp.name for sp in specs])
    todo = [(c, s) for c in cls for s in seeds if (float(c), int(s)) not in have]
    if progress and done is not None:
        partial = {(float(c), int(s)) for c, s in zip(done["corr_length_mm"], done["seed"])}
        partial -= have
        again = f" ({len(partial)} partial member(s) run again)" if partial else ""
        progress(f"resuming {log}: {len(have)} member(s) done, {len(todo)} to go{again}")
    for k, (c, s) in enumerate(todo, 1):
        z = ensemble_surface(s, c, **surface_kwargs)
        results = run_cases(z, list(specs), settings, executor=executor, progress=False)
        rows = member_rows(results, seed=s, corr_length_mm=c, pv_method=z.attrs["pv_method"])
        frame = pd.DataFrame(rows)
        header = not log.exists() or log.stat().st_size == 0
        with open(log, "a", encoding="utf-8") as fh:  # the write-as-you-go log
            frame.to_csv(fh, header=header, index=False, lineterminator="\n")
            fh.flush()
        if progress:
            c2 = {r["case"]: r["rms_centre_nm"] for r in rows}
            shown = ", ".join(f"{k2} {v:.3f}" for k2, v in c2.items())
            progress(f"[{k}/{len(todo)}] cl {c:g} mm seed {s}: centre RMS {shown} nm")
    out = _read_log(log, meta_path)
    keep = out[out["corr_length_mm"].isin(cls) & out["seed"].isin(seeds)].copy()
    order = {s.name: i for i, s in enumerate(specs)}
    keep["_o"] = keep["case"].map(order)
    keep = keep.sort_values(["_o", "corr_length_mm", "seed"], kind="stable").drop(columns="_o")
    return keep.reset_index(drop=True)


# --------------------------------------------------------------------------- summaries

SUMMARY_QUANTITIES = (*METRICS, "scan_time_min", "process_time_min", *BUDGET)


def summarise(rows: pd.DataFrame) -> pd.DataFrame:
    """Per case and correlation length: n, mean, sd, p10, p50, p90 of every quantity.

    A row given twice (same case, correlation length and seed) counts once: ``n`` is the
    number of members.
    """
    if all(k in rows.columns for k in ROW_KEYS):
        rows = rows.drop_duplicates(subset=list(ROW_KEYS), keep="last")
    out = []
    cases = list(dict.fromkeys(rows["case"]))
    for case in cases:
        for cl in sorted(rows["corr_length_mm"].unique()):
            g = rows[(rows["case"] == case) & (rows["corr_length_mm"] == cl)]
            if g.empty:
                continue
            for q in SUMMARY_QUANTITIES:
                v = g[q].to_numpy(float)
                out.append(
                    {
                        "case": case,
                        "corr_length_mm": float(cl),
                        "quantity": q,
                        "n": int(v.size),
                        "mean": float(v.mean()),
                        "sd": float(v.std(ddof=1)) if v.size > 1 else float("nan"),
                        "p10": float(np.percentile(v, 10)),
                        "p50": float(np.percentile(v, 50)),
                        "p90": float(np.percentile(v, 90)),
                    }
                )
    return pd.DataFrame(out)


def paper_consistency(rows: pd.DataFrame, *, tolerance: float = 0.25) -> pd.DataFrame:
    """How consistent the paper's Table 2 is with each correlation length's members.

    For each correlation length and each of the paper's RMS/PV numbers (3 cases x 3 regions
    x RMS/PV): the fraction of members within ``tolerance`` (relative) of it; the fraction of
    members where the paper's ordering of centre RMS, case 2 < case 1 < case 3, holds; and
    ``score``, the mean of the per-number fractions.  Rows: one per (correlation length,
    quantity), with ``quantity = "score"`` and ``"ordering"`` rows as summaries.
    """
    check_scalar("tolerance", tolerance, lo=0, lo_open=True)
    out = []
    for cl in sorted(rows["corr_length_mm"].unique()):
        g = rows[rows["corr_length_mm"] == cl]
        fracs = []
        for case, ref in PAPER_TABLE2.items():
            gc = g[g["case"] == case]
            if gc.empty:
                continue
            for q in METRICS:
                v = gc[q].to_numpy(float)
                f = float(np.mean(np.abs(v - ref[q]) <= tolerance * ref[q]))
                fracs.append(f)
                out.append(
                    {
                        "corr_length_mm": float(cl),
                        "quantity": f"{case} {q}",
                        "paper": float(ref[q]),
                        "ours_p50": float(np.median(v)),
                        "fraction_within": f,
                    }
                )
        wide = g.pivot_table(index="seed", columns="case", values="rms_centre_nm")
        if {"case 1", "case 2", "case 3"} <= set(wide.columns):
            holds = (wide["case 2"] < wide["case 1"]) & (wide["case 1"] < wide["case 3"])
            out.append(
                {
                    "corr_length_mm": float(cl),
                    "quantity": "ordering case 2 < case 1 < case 3 (centre RMS)",
                    "paper": float("nan"),
                    "ours_p50": float("nan"),
                    "fraction_within": float(holds.mean()),
                }
            )
        out.append(
            {
                "corr_length_mm": float(cl),
                "quantity": "score (mean fraction within)",
                "paper": float("nan"),
                "ours_p50": float("nan"),
                "fraction_within": float(np.mean(fracs)) if fracs else float("nan"),
            }
        )
    return pd.DataFrame(out)


def best_matching(consistency: pd.DataFrame) -> tuple[float, float, str, float]:
    """``(corr_length_mm, score, resisting_quantity, its_best_fraction)`` of a consistency table.

    The best matching correlation length has the highest score; the resisting number is the
    paper's number whose best fraction over all correlation lengths is the lowest.
    """
    sc = consistency[consistency["quantity"].str.startswith("score")]
    i = int(np.argmax(sc["fraction_within"].to_numpy()))
    best_cl, score = float(sc["corr_length_mm"].iloc[i]), float(sc["fraction_within"].iloc[i])
    nums = consistency[consistency["paper"].notna()]
    per_q = nums.groupby("quantity")["fraction_within"].max()
    worst = str(per_q.idxmin())
    return best_cl, score, worst, float(per_q.min())


def error_budget_table(rows: pd.DataFrame, *, seed: int, corr_length_mm: float) -> pd.DataFrame:
    """Per case: the error budget (centre RMS, nm) of one member and the ensemble mean."""
    out = []
    for case in dict.fromkeys(rows["case"]):
        g = rows[rows["case"] == case]
        one = g[(g["seed"] == seed) & (g["corr_length_mm"] == corr_length_mm)]
        at_cl = g[g["corr_length_mm"] == corr_length_mm]
        for label, sel in (
            (f"seed {seed}, cl {corr_length_mm:g} mm", one),
            (f"ensemble mean, cl {corr_length_mm:g} mm", at_cl),
            ("ensemble mean, all cl", g),
        ):
            if sel.empty:
                continue
            row = {"case": case, "surfaces": label, "n": len(sel)}
            for q in BUDGET:
                row[q] = float(sel[q].mean())
            out.append(row)
    return pd.DataFrame(out)


def same_surface_ratio(rows: pd.DataFrame, improved: str, reference: str = "case 2") -> dict:
    """Improved row vs the paper's method on the same surfaces: ratios of centre RMS and time.

    Returns the median and the 10-90 % range of ``rms_centre(improved) / rms_centre(reference)``
    and of the scan-time ratio over all members, and the fraction of members where the
    improved row's centre RMS is below the paper's reported 0.40 nm.
    """
    a = rows[rows["case"] == improved].set_index(list(MEMBER_KEYS))
    b = rows[rows["case"] == reference].set_index(list(MEMBER_KEYS))
    common = a.index.intersection(b.index)
    if common.empty:
        raise ValueError(f"no member has both {improved!r} and {reference!r}")
    r = (a.loc[common, "rms_centre_nm"] / b.loc[common, "rms_centre_nm"]).to_numpy()
    t = (a.loc[common, "scan_time_min"] / b.loc[common, "scan_time_min"]).to_numpy()
    paper = PAPER_TABLE2.get(reference, {}).get("rms_centre_nm", math.nan)
    return {
        "members": int(common.size),
        "rms_ratio_p50": float(np.median(r)),
        "rms_ratio_p10": float(np.percentile(r, 10)),
        "rms_ratio_p90": float(np.percentile(r, 90)),
        "time_ratio_p50": float(np.median(t)),
        "below_paper_fraction": float(np.mean(a.loc[common, "rms_centre_nm"] < paper)),
    }
