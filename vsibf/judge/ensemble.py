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

Line changes with the beam on: ``*_beam_on_nm`` are the Table 2 metrics of the residual that
also carries the removal during the line changes (the paper's machine has no shutter;
:func:`vsibf.pipeline.process.line_change_removal`), ``line_change_peak_nm`` that removal's
largest value on the part.  The plain metrics are the paper's model (no such removal), the
ones Table 2 is judged on.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import replace
from io import StringIO
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr
from scipy.optimize import brentq
from scipy.stats import bootstrap

from ..core.atomic import write_text
from ..core.paper import PAPER_TABLE2
from ..core.validation import check_int, check_scalar
from ..line import solve as line_solve
from ..line.problem import UnreachableTargetWarning
from ..maps.grid import map_coords
from ..maps.metrics import pv, rms
from ..maps.surface import SURFACE_FAMILIES, power_law_surface, random_rough_surface
from ..pipeline.case import (
    TABLE2_COLUMNS,
    CaseResult,
    CaseSpec,
    FiguringSettings,
    run_cases,
)
from ..pipeline.cases import PAPER_SURFACE, cases_named
from ..pipeline.linejobs import InlineExecutor, default_executor, default_workers
from ..pipeline.process import (
    DEFAULT_STEP_ACCEL_MM_S2,
    beam_on_metrics,
    planned_scan_time_s,
    time_columns,
)
from ..prediction.etchrate import etch_rate_closed_form
from ..programming.scan import superpose_lines

#: Metric columns of Table 2 (nm): RMS and PV over the whole area, the centre, the margin.
METRICS = TABLE2_COLUMNS[4:10]
#: Error-budget columns (centre RMS, nm).
BUDGET = ("programming_rms_centre_nm", "dynamics_rms_centre_nm", "total_rms_centre_nm")
#: Version of the member rows' columns, in the log's metadata (a change starts a new log).
ROW_SCHEMA = 2
#: Columns that identify a member.
MEMBER_KEYS = ("surface_family", "corr_length_mm", "seed")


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
    n_cells: int = PAPER_SURFACE["n_cells"],
    length_mm: float = PAPER_SURFACE["length_mm"],
    rms_nm: float = PAPER_SURFACE["rms_nm"],
    pv_nm: float = PAPER_SURFACE["pv_nm"],
    family: str = "gaussian",
) -> xr.DataArray:
    """The notebook-07 surface for one seed and correlation length (nm over mm), exact RMS/PV.

    ``family``: ``"gaussian"`` (the paper's RSG recipe,
    :func:`vsibf.maps.surface.random_rough_surface`) or ``"power-law"``
    (:func:`vsibf.maps.surface.power_law_surface`, ``corr_length_mm`` its roll-off length).
    See the module docstring for how the PV is met; ``attrs["pv_method"]`` records it and
    ``attrs["surface_family"]`` the family.
    """
    if family not in SURFACE_FAMILIES:
        raise ValueError(f"family must be one of {SURFACE_FAMILIES}, got {family!r}")
    make = random_rough_surface if family == "gaussian" else power_law_surface
    try:
        z = make(n_cells, length_mm, rms_nm, corr_length_mm, seed, pv_nm=pv_nm)
        z.attrs.update({"pv_method": "cubic stretch", "surface_family": family})
        return z
    except ValueError as exc:
        if "monotone stretch" not in str(exc):
            raise
    z = make(n_cells, length_mm, rms_nm, corr_length_mm, seed)
    u = np.asarray(z.values) / rms_nm
    w, g = _asinh_to_ratio(u, pv_nm / rms_nm)
    out = z.copy(data=w * rms_nm)
    out.attrs.update(
        {"pv_nm": pv_nm, "pv_method": "asinh compression", "asinh_g": g, "surface_family": family}
    )
    return out


# --------------------------------------------------------------------------- one member


def ensemble_setup(
    cases: Sequence[str],
    *,
    margin_mm: float,
    centre_size_mm: float | None = None,
    max_iter: int | None = None,
    n_cells: int | None = None,
    length_mm: float | None = None,
) -> tuple[list[CaseSpec], FiguringSettings, dict]:
    """What every member of notebook 10 runs, from its parameters: ``(specs, settings,
    surface_kwargs)``.

    ``cases`` by name (:func:`vsibf.pipeline.cases.cases_named`, each with a ``margin_mm``
    mm margin); ``centre_size_mm`` (mm) and ``max_iter`` go to :class:`FiguringSettings`
    (None: its own defaults); ``n_cells`` and ``length_mm`` (mm) size the surfaces (None:
    the paper's recipe, :data:`vsibf.pipeline.cases.PAPER_SURFACE`, which also gives the
    RMS and PV).
    """
    specs = cases_named(cases, margin_mm)
    opt = {} if max_iter is None else {"max_iter": max_iter}
    settings = FiguringSettings(centre_size_mm=centre_size_mm, **opt)
    surface_kwargs = {
        "n_cells": n_cells or PAPER_SURFACE["n_cells"],
        "length_mm": length_mm or PAPER_SURFACE["length_mm"],
        "rms_nm": PAPER_SURFACE["rms_nm"],
        "pv_nm": PAPER_SURFACE["pv_nm"],
    }
    return specs, settings, surface_kwargs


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
        m = result.region_metrics(err)
        out[f"{name}_rms_centre_nm"] = m["rms_centre_nm"]
        out[f"{name}_rms_whole_nm"] = m["rms_whole_nm"]
    m = result.region_metrics(desired - pred)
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
    surface_family: str = "gaussian",
) -> list[dict]:
    """One Table 2 row per case of a member, with times and the error budget."""
    rows = []
    for res in results:
        row = {
            "surface_family": surface_family,
            "seed": int(seed),
            "corr_length_mm": float(corr_length_mm),
            **res.row(),
        }
        row.update(time_columns(res, step_accel_mm_s2=step_accel_mm_s2))
        row.update(error_budget_row(res))
        row.update(beam_on_metrics(res, step_accel_mm_s2=step_accel_mm_s2))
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
    if "surface_family" not in df.columns:  # a log from before the surface families
        df.insert(0, "surface_family", "gaussian")
    missing = [k for k in ROW_KEYS if k not in df.columns]
    if missing:
        raise _corrupt(path, meta_path, f"has no column(s) {missing} (columns {list(df.columns)})")
    df["surface_family"] = df["surface_family"].fillna("gaussian").astype(str)
    for k in ("corr_length_mm", "seed"):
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


def _logged_columns(path: Path) -> list[str]:
    """The header of a CSV log (its first line), ``[]`` if absent."""
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.readline().rstrip("\n").split(",")
    except (OSError, UnicodeDecodeError):
        return []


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


def complete_members(
    rows: pd.DataFrame | None, cases: Sequence[str]
) -> set[tuple[str, float, int]]:
    """``(surface_family, corr_length_mm, seed)`` of the members whose every case is logged."""
    if rows is None or rows.empty:
        return set()
    want = set(cases)
    got = rows.groupby(list(MEMBER_KEYS))["case"].agg(set)
    return {(str(f), float(c), int(s)) for (f, c, s), v in got.items() if want <= v}


def run_member(
    surface_family: str,
    corr_length_mm: float,
    seed: int,
    specs: Sequence[CaseSpec],
    settings: FiguringSettings,
    surface_kwargs: dict,
    line_executor=None,
) -> list[dict]:
    """One member's rows: its surface, every case (:func:`run_cases`), :func:`member_rows`.

    ``line_executor`` runs the member's lines (default :class:`InlineExecutor`: in this
    process, one after another, as a job of a pool of members).  Module level, so that a
    process pool can pickle it.
    """
    z = ensemble_surface(seed, corr_length_mm, family=surface_family, **surface_kwargs)
    lines = InlineExecutor() if line_executor is None else line_executor
    results = run_cases(z, list(specs), settings, executor=lines, progress=False)
    return member_rows(
        results,
        seed=seed,
        corr_length_mm=corr_length_mm,
        pv_method=z.attrs["pv_method"],
        surface_family=surface_family,
    )


def timed_rounds(
    surface_family: str,
    corr_length_mm: float,
    seed: int,
    cases: Sequence[str],
    *,
    repeat: int,
    workers: int | None = None,
    **setup: Any,
) -> dict:
    """Wall times (s) of ``repeat`` rounds of one member run on every worker of a pool at
    once, as notebook 10 runs its members, after one untimed round (each worker loads
    numba's kernels and fills its caches).

    ``cases`` by name and ``setup`` (the keywords of :func:`ensemble_setup`) as notebook 10
    takes them; ``workers`` the pool's (None: :func:`vsibf.pipeline.linejobs.default_workers`,
    notebook 10's default).  Returns ``{"workers": n, "round_s": [s, ...]}``: the
    calibration of ``python -m vsibf reproduce --estimate`` (:mod:`vsibf.compendium.calibrate`).
    """
    repeat = check_int("repeat", repeat, lo=1)
    n = default_workers() if workers is None else check_int("workers", workers, lo=1)
    specs, settings, surface_kwargs = ensemble_setup(cases, **setup)
    args = (surface_family, float(corr_length_mm), int(seed), specs, settings, surface_kwargs)
    times = []
    executor = default_executor(n)
    try:
        for i in range(repeat + 1):
            t0 = time.perf_counter()
            for fut in [executor.submit(_quiet_member, *args) for _ in range(n)]:
                fut.result()
            if i:
                times.append(time.perf_counter() - t0)
    finally:
        executor.shutdown()
    return {"workers": n, "round_s": times}


def _quiet_member(*args: Any) -> list[dict]:
    """:func:`run_member` without its lines' warnings (a timing wants only the time)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnreachableTargetWarning)
        return run_member(*args)


class EnsembleMemberError(RuntimeError):
    """A member failed; the members that finished are in the log (a rerun resumes there)."""


def _members_on(executor, todo, specs, settings, surface_kwargs, log, log_member) -> None:
    """Whole members on ``executor``, each logged as it finishes (in completion order)."""
    futures = {executor.submit(run_member, *m, specs, settings, surface_kwargs): m for m in todo}
    done, failed = 0, None
    try:
        for fut in cf.as_completed(futures):
            if fut.cancelled():
                continue
            exc = fut.exception()
            if exc is not None:
                if failed is None:
                    failed = (futures[fut], exc)
                    # Stop what has not started; what runs still finishes and is logged.
                    for other in futures:
                        other.cancel()
                continue
            done += 1
            log_member(done, futures[fut], fut.result())
    except KeyboardInterrupt:
        for other in futures:
            other.cancel()
        raise
    if failed is not None:
        (f, c, s), exc = failed
        raise EnsembleMemberError(
            f"ensemble member {f} cl {c:g} mm seed {s} failed ({type(exc).__name__}: {exc}); "
            f"the {done} member(s) that finished are in {log}, and a rerun with the same "
            "parameters resumes from them"
        ) from exc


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
    surface_families: Sequence[str] = ("gaussian",),
) -> pd.DataFrame:
    """Run every ``(family, corr_length, seed)`` member; rows are appended to ``log_path``.

    ``surface_families``: any of :data:`vsibf.maps.surface.SURFACE_FAMILIES`.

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
    fams = list(dict.fromkeys(surface_families))
    bad = [f for f in fams if f not in SURFACE_FAMILIES]
    if bad or not fams:
        raise ValueError(
            f"surface_families must hold values of {SURFACE_FAMILIES}, got {surface_families!r}"
        )
    surface_kwargs = dict(surface_kwargs or {})
    # every surface must be constructible before any work (ensemble_surface's defaults)
    shape = {**PAPER_SURFACE, **surface_kwargs}
    cell_mm = float(shape["length_mm"]) / float(shape["n_cells"])
    for c in cls:
        if c < cell_mm:
            raise ValueError(f"corr_lengths_mm holds {c!r}, below the cell size ({cell_mm:g} mm)")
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
        # Rows gained the beam-on columns (issue 19): an older log cannot be appended to.
        "row_columns": ROW_SCHEMA,
        # The line solver a member's lines fall back to (issue 19 changed it: trf -> lm);
        # rows from another solver are other numbers.
        "line_solver": {
            "method": line_solve.DEFAULT_METHOD,
            "options": dict(line_solve.METHOD_OPTIONS[line_solve.DEFAULT_METHOD]),
        },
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
    if done is not None and _logged_columns(log)[:1] != ["surface_family"]:
        # a log from before the families (read as gaussian): rewritten with the column, so
        # that the rows appended below line up with its header
        write_text(log, done.to_csv(index=False, lineterminator="\n"))
    have = complete_members(done, [sp.name for sp in specs])
    todo = [
        (f, c, s) for f in fams for c in cls for s in seeds if (f, float(c), int(s)) not in have
    ]
    if progress and done is not None:
        partial = set(
            zip(done["surface_family"], done["corr_length_mm"].astype(float), done["seed"])
        )
        partial -= have
        again = f" ({len(partial)} partial member(s) run again)" if partial else ""
        progress(f"resuming {log}: {len(have)} member(s) done, {len(todo)} to go{again}")

    def log_member(k: int, member: tuple[str, float, int], rows: list[dict]) -> None:
        frame = pd.DataFrame(rows)
        header = not log.exists() or log.stat().st_size == 0
        with open(log, "a", encoding="utf-8") as fh:  # the write-as-you-go log
            frame.to_csv(fh, header=header, index=False, lineterminator="\n")
            fh.flush()
        if progress:
            f, c, s = member
            c2 = {r["case"]: r["rms_centre_nm"] for r in rows}
            shown = ", ".join(f"{k2} {v:.3f}" for k2, v in c2.items())
            progress(f"[{k}/{len(todo)}] {f} cl {c:g} mm seed {s}: centre RMS {shown} nm")

    if executor is None:
        # Members here, one after another; each member's lines on run_cases' own pool.
        for k, member in enumerate(todo, 1):
            log_member(k, member, run_member(*member, specs, settings, surface_kwargs, None))
    else:
        _members_on(executor, todo, specs, settings, surface_kwargs, log, log_member)
    out = _read_log(log, meta_path)
    out["surface_family"] = out["surface_family"].fillna("gaussian")
    keep = out[
        out["surface_family"].isin(fams) & out["corr_length_mm"].isin(cls) & out["seed"].isin(seeds)
    ].copy()
    order = {s.name: i for i, s in enumerate(specs)}
    keep["_o"] = keep["case"].map(order)
    keep["_f"] = keep["surface_family"].map({f: i for i, f in enumerate(fams)})
    keep = keep.sort_values(["_f", "_o", "corr_length_mm", "seed"], kind="stable")
    keep = keep.drop(columns=["_o", "_f"])
    return keep.reset_index(drop=True)


# --------------------------------------------------------------------------- summaries

#: Confidence level of the bootstrap intervals.
CONFIDENCE = 0.95
#: Bootstrap resamples (seeded: ``BOOTSTRAP_SEED``).
N_RESAMPLES = 4000
BOOTSTRAP_SEED = 20260101


def bootstrap_ci(
    values, statistic: str = "median", *, confidence: float = CONFIDENCE, seed: int = BOOTSTRAP_SEED
) -> tuple[float, float]:
    """Percentile bootstrap interval of the median or mean of per-seed values (seeded).

    Returns ``(nan, nan)`` for fewer than two values.
    """
    if statistic not in ("median", "mean"):
        raise ValueError(f"statistic must be 'median' or 'mean', got {statistic!r}")
    check_scalar("confidence", confidence, lo=0, hi=1, lo_open=True, hi_open=True)
    check_int("seed", seed, lo=0)
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return float("nan"), float("nan")
    fn = np.median if statistic == "median" else np.mean
    res = bootstrap(
        (v,),
        lambda x, axis=-1: fn(x, axis=axis),
        vectorized=True,
        n_resamples=N_RESAMPLES,
        confidence_level=confidence,
        method="percentile",
        random_state=np.random.default_rng(seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


SUMMARY_QUANTITIES = (*METRICS, "scan_time_min", "process_time_min", *BUDGET)


def _with_family(rows: pd.DataFrame) -> pd.DataFrame:
    """``rows`` with a ``surface_family`` column (tables from before the families: gaussian)."""
    return rows if "surface_family" in rows else rows.assign(surface_family="gaussian")


def summarise(rows: pd.DataFrame) -> pd.DataFrame:
    """Per surface family, case and correlation length: n, mean, sd, p10, p50, p90.

    A row given twice (same family, case, correlation length and seed) counts once: ``n``
    is the number of members.
    """
    rows = _with_family(rows)
    if all(k in rows.columns for k in ROW_KEYS):
        rows = rows.drop_duplicates(subset=list(ROW_KEYS), keep="last")
    out = []
    cases = list(dict.fromkeys(rows["case"]))
    for fam, case in ((f, c) for f in dict.fromkeys(rows["surface_family"]) for c in cases):
        for cl in sorted(rows["corr_length_mm"].unique()):
            g = rows[
                (rows["surface_family"] == fam)
                & (rows["case"] == case)
                & (rows["corr_length_mm"] == cl)
            ]
            if g.empty:
                continue
            for q in SUMMARY_QUANTITIES:
                v = g[q].to_numpy(float)
                out.append(
                    {
                        "surface_family": fam,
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
    rows = _with_family(rows)
    keys = rows[["surface_family", "corr_length_mm"]].drop_duplicates()
    fam_order = {f: i for i, f in enumerate(dict.fromkeys(rows["surface_family"]))}
    keys = keys.assign(_f=keys["surface_family"].map(fam_order))
    keys = keys.sort_values(["_f", "corr_length_mm"])
    for fam, cl in zip(keys["surface_family"], keys["corr_length_mm"]):
        g = rows[(rows["surface_family"] == fam) & (rows["corr_length_mm"] == cl)]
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
                        "surface_family": fam,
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
                    "surface_family": fam,
                    "corr_length_mm": float(cl),
                    "quantity": "ordering case 2 < case 1 < case 3 (centre RMS)",
                    "paper": float("nan"),
                    "ours_p50": float("nan"),
                    "fraction_within": float(holds.mean()),
                }
            )
        out.append(
            {
                "surface_family": fam,
                "corr_length_mm": float(cl),
                "quantity": "score (mean fraction within)",
                "paper": float("nan"),
                "ours_p50": float("nan"),
                "fraction_within": float(np.mean(fracs)) if fracs else float("nan"),
            }
        )
    return pd.DataFrame(out)


def best_matching(
    consistency: pd.DataFrame, family: str | None = None
) -> tuple[float, float, str, float]:
    """``(corr_length_mm, score, resisting_quantity, its_best_fraction)`` of a consistency table.

    The best matching correlation length has the highest score; the resisting number is the
    paper's number whose best fraction over all correlation lengths is the lowest.
    ``family``: only that surface family's rows (``None``: all rows).
    """
    if family is not None:
        if "surface_family" not in consistency or family not in set(consistency["surface_family"]):
            raise ValueError(f"family={family!r} is not in the consistency table")
        consistency = consistency[consistency["surface_family"] == family]
    sc = consistency[consistency["quantity"].str.startswith("score")]
    i = int(np.argmax(sc["fraction_within"].to_numpy()))
    best_cl, score = float(sc["corr_length_mm"].iloc[i]), float(sc["fraction_within"].iloc[i])
    nums = consistency[consistency["paper"].notna()]
    per_q = nums.groupby("quantity")["fraction_within"].max()
    worst = str(per_q.idxmin())
    return best_cl, score, worst, float(per_q.min())


def error_budget_table(
    rows: pd.DataFrame, *, seed: int, corr_length_mm: float, family: str = "gaussian"
) -> pd.DataFrame:
    """Per case: the error budget (centre RMS, nm) of one member and the ensemble mean.

    Only the members of surface family ``family``.
    """
    out = []
    rows = _with_family(rows)
    rows = rows[rows["surface_family"] == family]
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
    rows = _with_family(rows)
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


def _scan_times(
    seed: int,
    corr_length_mm: float,
    family: str,
    surface_kwargs: dict,
    specs: Sequence[CaseSpec],
    settings: FiguringSettings,
) -> list[float]:
    """Planned scan times (s) of ``specs`` on one ensemble surface (a job of a pool)."""
    z = ensemble_surface(seed, corr_length_mm, family=family, **surface_kwargs)
    return [planned_scan_time_s(z, sp, settings) for sp in specs]


def margin_time_table(
    seeds: Sequence[int],
    corr_lengths_mm: Sequence[float],
    spec: CaseSpec,
    reference: CaseSpec,
    settings: FiguringSettings,
    margins_mm: Sequence[float],
    *,
    surface_kwargs: dict | None = None,
    family: str = "gaussian",
    executor=None,
) -> pd.DataFrame:
    """The margin's effect on a case's scan time, over the ensemble's surfaces.

    For every margin (mm) in ``margins_mm``: ``spec`` with that margin is programmed on every
    ``(seed, corr_length_mm)`` surface of ``family`` and timed without optimising
    (:func:`vsibf.pipeline.process.planned_scan_time_s`); ``reference`` (its own margin) too.
    ``executor`` (any ``concurrent.futures`` executor; default: this process) runs one
    surface per job: the times are the same wherever they run.  Columns: ``case,
    margin_mm, n``, the median scan time (min) and the median ratio to the reference's, each
    with a bootstrap 95 % interval over the surfaces.
    """
    margins = [check_scalar("margins_mm[i]", m, lo=0) for m in margins_mm]
    if not margins:
        raise ValueError("margins_mm must hold at least one margin")
    seeds = [check_int("seeds[i]", s, lo=0) for s in seeds]
    kw = dict(surface_kwargs or {})
    specs = [reference] + [replace(spec, margin_mm=float(m)) for m in margins]
    jobs = [(s, float(c)) for c in corr_lengths_mm for s in seeds]
    run = InlineExecutor() if executor is None else executor
    futures = [run.submit(_scan_times, s, c, family, kw, specs, settings) for s, c in jobs]
    times = np.array([f.result() for f in futures]).reshape(len(jobs), len(specs))
    ref_t = times[:, 0]
    out = []
    for i, m in enumerate(margins, start=1):
        t = times[:, i]
        lo, hi = bootstrap_ci(t / 60.0)
        rlo, rhi = bootstrap_ci(t / ref_t)
        out.append(
            {
                "case": spec.name,
                "margin_mm": float(m),
                "reference": reference.name,
                "n": int(t.size),
                "scan_time_min": float(np.median(t) / 60.0),
                "scan_time_ci_low": lo,
                "scan_time_ci_high": hi,
                "ratio_to_reference": float(np.median(t / ref_t)),
                "ratio_ci_low": rlo,
                "ratio_ci_high": rhi,
            }
        )
    return pd.DataFrame(out)
