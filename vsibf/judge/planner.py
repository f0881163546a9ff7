"""A part planner: which case suits this part on this machine, and how far is conventional.

:func:`plan_part` takes a measured map (nm over ``x1, x2`` in mm, NaN outside the clear
aperture) and a :class:`vsibf.core.machines.Machine`, and searches the variable-spot
cases an engineer would choose between:

* removal width ``W`` from the beam's size down (``phi0``, ``phi0/2``, ``phi0/4``, kept
  inside the diaphragm's range);
* ``2n`` (2 and 4 layers), crossed or not, and the programming (the paper's belt
  averaging or the bounded deconvolution).

Pruning, before any line is optimised: each candidate is programmed first (cheap), which
gives its exact scan time (``sum path / v``, the eq.-6 speed does not depend on the
optimiser) and the residual of its programming alone (the desired map minus what the
lines would remove if every 1-D target were met exactly).  A candidate whose scan time
exceeds the cap is dropped; the rest run in the order of their programming residual, and
a candidate is skipped when a finished one has a CA RMS at most its programming residual
and a process time at most its scan time (its realised residual and process time can only
be larger: it can neither win nor lie on the Pareto front); ``prune="best"`` skips it as
soon as a finished one within the time cap has a CA RMS at most its programming residual
(it cannot be the best; faster, worse plans are then not run).  Lines run on any
``concurrent.futures`` executor.

The conventional raster is added with the same beam (a fixed spot of FWHM ``W`` for each
``W`` searched, its peak rate from the machine's, :func:`vsibf.conventional.spot_peak_rate_nm_s`)
and the machine's stage (:func:`vsibf.conventional.realise_raster`: realised motion and
process time).  ``rms_centre_nm`` of a conventional row is that of its realised residual
over the same centre region.

Every residual is over the clear aperture after piston and tilt are removed (a shop aligns
tilt away); ``pareto`` marks the rows no other row beats in both CA RMS and process time.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
import xarray as xr

from ..conventional import StageLimits, dwell_time_2d, realise_raster, spot_peak_rate_nm_s
from ..core.machines import Machine
from ..core.removal import GAUSS_AREA_PER_FWHM
from ..core.validation import check_choice, check_scalar
from ..maps.aperture import APERTURE_COORD, remove_piston_tilt
from ..maps.grid import map_coords
from ..maps.metrics import surface_metrics
from ..pipeline.case import (
    CaseResult,
    CaseSpec,
    FiguringSettings,
    build_programmings,
    centre_region,
    check_case,
    default_margin_mm,
    run_case,
)
from ..pipeline.linejobs import default_executor
from ..pipeline.process import process_time
from ..programming.scan import superpose_lines

#: Columns of :attr:`PartPlan.table`.
PLAN_COLUMNS = (
    "process",
    "width_mm",
    "layers",
    "crossed",
    "method",
    "rms_ca_nm",
    "pv_ca_nm",
    "rms_centre_nm",
    "process_time_min",
    "scan_time_min",
    "programming_rms_ca_nm",
    "status",
    "pareto",
)
#: Widths searched, as fractions of the beam's ``phi0`` (from the beam's size down).
WIDTH_FRACTIONS = (1.0, 0.5, 0.25)
#: Layers searched.
LAYERS = (2, 4)
#: Programmings searched.
METHODS = ("belt", "deconvolution")


@dataclass
class PartPlan:
    """What :func:`plan_part` found.

    Attributes
    ----------
    initial : dict
        ``rms_ca_nm``, ``pv_ca_nm``, ``rms_centre_nm`` of the map after piston/tilt removal.
    table : pandas.DataFrame
        One row per candidate (:data:`PLAN_COLUMNS`); ``status`` says whether it was run,
        or why it was pruned (then its residuals are NaN); ``scan_time_min`` and
        ``programming_rms_ca_nm`` are the variable-spot bounds known before running.
    best : CaseResult or None
        The variable-spot candidate with the lowest CA RMS within the time cap (None when
        no candidate fits the cap).
    results : dict
        The finished :class:`CaseResult` of every run candidate, by its table index.
    """

    initial: dict
    table: pd.DataFrame
    best: CaseResult | None
    results: dict


def candidate_widths_mm(machine: Machine, pixel_mm: float = 0.0) -> list[float]:
    """Removal widths searched (mm): ``phi0 x`` :data:`WIDTH_FRACTIONS` within the diaphragm.

    A width must also span at least two of the part's pixels (``pixel_mm``, the larger
    pitch), or its bands would not be resolved.
    """
    lim = machine.diaphragm
    px = check_scalar("pixel_mm", pixel_mm, lo=0)
    out = []
    for f in WIDTH_FRACTIONS:
        w = machine.phi0_eff_mm * f
        if lim.phi_min_mm <= w <= lim.phi_max_mm and w >= 2 * px and w not in out:
            out.append(w)
    return out


def candidate_specs(
    machine: Machine, pixel_mm: float = 0.0, layers: Sequence[int] = LAYERS
) -> list[CaseSpec]:
    """Every variable-spot case searched (W from the beam's size down, 2n, crossed, method)."""
    specs = []
    for w in candidate_widths_mm(machine, pixel_mm):
        for n in layers:
            for crossed in (False, True):
                for method in METHODS:
                    name = f"{method}, W={w:g}, 2n={n}" + (", crossed" if crossed else "")
                    specs.append(CaseSpec(name, n, w, crossed=crossed, method=method))
    return specs


def _settings(machine: Machine) -> FiguringSettings:
    # The programmed grid: the aperture's bounding box grown by the (derived) margin.
    return FiguringSettings.for_machine(
        machine, remove_piston_tilt=True, pad_mm=default_margin_mm(machine.phi0_eff_mm)
    )


def _metrics(err: xr.DataArray, size: float | None, margin: float | None) -> dict[str, float]:
    m = surface_metrics(err, size, centre_margin_mm=margin)  # one of them is None (centre_region)
    return {
        "rms_ca_nm": m["rms_whole_nm"],
        "pv_ca_nm": m["pv_whole_nm"],
        "rms_centre_nm": m["rms_centre_nm"],
    }


def pareto_mask(rms_nm: np.ndarray, time_min: np.ndarray) -> np.ndarray:
    """True where no other finite row is at least as good in both and better in one."""
    r, t = np.asarray(rms_nm, float), np.asarray(time_min, float)
    ok = np.isfinite(r) & np.isfinite(t)
    out = np.zeros(r.size, bool)
    for i in np.flatnonzero(ok):
        dominated = ok & (r <= r[i]) & (t <= t[i]) & ((r < r[i]) | (t < t[i]))
        out[i] = not dominated.any()
    return out


def plan_part(
    surface: xr.DataArray,
    machine: Machine,
    *,
    max_process_time_min: float | None = None,
    executor: cf.Executor | None = None,
    specs: list[CaseSpec] | None = None,
    layers: Sequence[int] = LAYERS,
    max_iter: int | None = None,
    optimizer: Callable | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    prune: str = "pareto",
) -> PartPlan:
    """Search the variable-spot cases for a part, add the conventional raster, pick the best.

    Parameters
    ----------
    surface : xarray.DataArray
        Height map (nm) over ``x1, x2`` (mm); NaN outside the clear aperture.
    machine : Machine
        Diaphragm, beam and stage (e.g. ``Machine(diaphragm=NUDT_2025, phi0_mm=8.0)``).
    max_process_time_min : float, optional
        Longest acceptable process time, min (None: no cap).  Candidates whose scan time
        alone exceeds it are not run.
    executor : concurrent.futures.Executor, optional
        Where lines run (default: a process pool on the available cores).
    specs : list of CaseSpec, optional
        Candidates (default :func:`candidate_specs` with ``layers``).
    layers : sequence of int
        The ``2n`` searched when ``specs`` is not given.
    max_iter : int, optional
        Iteration limit of the line optimiser (default Table 1's).
    optimizer : callable, optional
        Line optimiser (default ``vsibf.pipeline.linejobs.optimize_line_job``; see
        :func:`vsibf.pipeline.case.run_case`).
    progress : bool
        Show a progress bar per candidate.
    log : callable, optional
        Called with one line per candidate as it finishes (e.g. ``print``).
    prune : {"pareto", "best"}
        ``"pareto"``: skip a candidate only when a finished one has a CA RMS at most its
        programming residual and a process time at most its scan time (the front stays
        complete); ``"best"``: skip it as soon as its programming residual reaches the
        best CA RMS within the cap (it cannot be the best; faster, worse plans are not run).

    Returns
    -------
    PartPlan
    """
    if not isinstance(surface, xr.DataArray):
        raise ValueError(f"surface must be an xarray.DataArray, got {type(surface).__name__}")
    if not isinstance(machine, Machine):
        raise ValueError(f"machine must be a vsibf.core.machines.Machine, got {machine!r:.80}")
    cap = (
        math.inf
        if max_process_time_min is None
        else check_scalar("max_process_time_min", max_process_time_min, lo=0, lo_open=True)
    )
    check_choice("prune", prune, ("pareto", "best"))
    settings = _settings(machine)
    if max_iter is not None:
        settings = replace(settings, max_iter=max_iter)
    x1, x2 = map_coords(surface, "surface")
    pixel = float(max(np.median(np.diff(x1)), np.median(np.diff(x2))))
    cands = candidate_specs(machine, pixel, layers) if specs is None else list(specs)
    if not cands or not all(isinstance(s, CaseSpec) for s in cands):
        raise ValueError(f"specs must be a non-empty list of CaseSpec, got {specs!r:.120}")
    # Everything that can be wrong, before any work.
    ok_specs = []
    for s in cands:
        check_case(surface, s, settings)
        ok_specs.append(s)

    flat, _ = remove_piston_tilt(surface, tilt=True)
    size, margin = centre_region(surface, settings)
    initial = _metrics(flat, size, margin)

    # Programme every candidate (cheap): scan time and the programming's own residual.
    rows, built = [], []
    for s in ok_specs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            desired, progs, _ = build_programmings(surface, s, settings)
        scan_min = _scan_time_min(progs, s, settings)
        prog_err = desired - _superposed(progs, desired)
        if APERTURE_COORD in desired.coords:
            prog_err = prog_err.assign_coords({APERTURE_COORD: desired.coords[APERTURE_COORD]})
        p_rms = _metrics(prog_err, size, margin)["rms_ca_nm"]
        rows.append(
            {
                "process": "variable spot",
                "width_mm": float(s.width_mm),
                "layers": int(s.layers),
                "crossed": bool(s.crossed),
                "method": s.method,
                "rms_ca_nm": math.nan,
                "pv_ca_nm": math.nan,
                "rms_centre_nm": math.nan,
                "process_time_min": math.nan,
                "scan_time_min": scan_min,
                "programming_rms_ca_nm": p_rms,
                "status": "pruned: scan time over the cap" if scan_min > cap else "pending",
            }
        )
        built.append(desired)

    own = executor is None
    ex = default_executor() if own else executor
    results: dict[int, CaseResult] = {}
    try:
        order = sorted(
            (i for i, r in enumerate(rows) if r["status"] == "pending"),
            key=lambda i: rows[i]["programming_rms_ca_nm"],
        )
        for i in order:
            # Realised residual >= the programming's own, process time >= scan time: a
            # candidate some finished row beats on both bounds cannot win nor be on the front.
            p_rms, scan = rows[i]["programming_rms_ca_nm"], rows[i]["scan_time_min"]
            done = [rows[j] for j in results]
            if prune == "pareto" and any(
                r["rms_ca_nm"] <= p_rms and r["process_time_min"] <= scan for r in done
            ):
                rows[i]["status"] = "pruned: dominated by a finished candidate"
                continue
            if prune == "best" and any(
                r["rms_ca_nm"] <= p_rms and r["process_time_min"] <= cap for r in done
            ):
                rows[i]["status"] = "pruned: cannot beat the best within the cap"
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = run_case(
                    surface,
                    ok_specs[i],
                    settings,
                    optimizer=optimizer,
                    executor=ex,
                    progress=progress,
                )
            t = process_time(
                res,
                step_speed_mm_s=machine.stage_v_max_mm_s,
                step_accel_mm_s2=machine.stage_a_max_mm_s2,
            )
            m = _metrics(res.error, size, margin)
            rows[i].update(m, process_time_min=t.process_min, status="run")
            results[i] = res
            if log is not None:
                log(
                    f"{ok_specs[i].name}: CA RMS {m['rms_ca_nm']:.3f} nm, centre "
                    f"{m['rms_centre_nm']:.3f} nm, {t.process_min:.1f} min"
                )
    finally:
        if own:
            ex.shutdown()

    # The conventional raster: same beam (a fixed spot of FWHM W), the machine's stage.
    stage = StageLimits(machine.stage_v_max_mm_s, machine.stage_a_max_mm_s2)
    ref = built[0]
    for w in sorted({float(s.width_mm) for s in ok_specs}, reverse=True):
        rows.append(_conventional_row(ref, w, machine, stage, size, margin))

    table = pd.DataFrame(rows)
    table["pareto"] = pareto_mask(table["rms_ca_nm"].values, table["process_time_min"].values)
    table = table[list(PLAN_COLUMNS)]
    vs = table[
        (table["process"] == "variable spot")
        & (table["status"] == "run")
        & (table["process_time_min"] <= cap)
    ]
    best = results[int(vs["rms_ca_nm"].idxmin())] if len(vs) else None
    return PartPlan(initial=initial, table=table, best=best, results=results)


def _scan_time_min(progs, spec: CaseSpec, settings: FiguringSettings) -> float:
    """``sum path / v`` (min) of the programmings at the eq.-6 speed (as :func:`run_case`)."""
    r = settings.r if spec.r is None else spec.r
    k = r * GAUSS_AREA_PER_FWHM * spec.width_mm
    tmax = [np.max(p.target_etching_time_s.values, axis=1) for p in progs]
    if spec.speed == "global":
        g = max(float(t.max()) for t in tmax)
        v = [np.full(t.size, k / g) for t in tmax]
    else:
        v = [k / t for t in tmax]
    return float(sum(np.sum(p.path.path_lengths_mm / vv) for p, vv in zip(progs, v))) / 60.0


def _superposed(progs, desired: xr.DataArray) -> xr.DataArray:
    """What the lines remove if every 1-D target is met exactly (nm, workpiece frame)."""
    total = None
    for p in progs:
        _, x2 = map_coords(p.depth)
        m = p.to_workpiece(
            superpose_lines(p.target_etching_time_s.values, x2, p.path, p.r_etch_nm_s), "sup_nm"
        )
        total = m if total is None else total + m.transpose(*total.dims)
    return total.transpose("x1", "x2").reindex_like(desired.transpose("x1", "x2"))


def _conventional_row(desired, fwhm_mm, machine, stage, size, margin) -> dict:
    rate = spot_peak_rate_nm_s(fwhm_mm, machine.peak_rate_nm_s, machine.phi0_eff_mm)
    row = {
        "process": "conventional",
        "width_mm": float(fwhm_mm),
        "layers": 0,
        "crossed": False,
        "method": "raster",
        "rms_ca_nm": math.nan,
        "pv_ca_nm": math.nan,
        "rms_centre_nm": math.nan,
        "process_time_min": math.nan,
        "scan_time_min": math.nan,
        "programming_rms_ca_nm": math.nan,
    }
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = dwell_time_2d(desired, fwhm_mm=fwhm_mm, peak_rate_nm_s=rate)
            real = realise_raster(sol, stage)
    except ValueError as exc:  # e.g. a spot too small for the map's pixel
        row["status"] = f"not run: {exc}"[:160]
        return row
    res = getattr(real, "residual_nm", None)
    centre = math.nan
    if isinstance(res, xr.DataArray):
        try:
            centre = _metrics(res, size, margin)["rms_centre_nm"]
        except ValueError:
            centre = math.nan
    row.update(
        rms_ca_nm=float(real.rms_ca_nm),
        pv_ca_nm=float(real.pv_ca_nm),
        rms_centre_nm=centre,
        process_time_min=float(real.process_time_s) / 60.0,
        status="run",
    )
    return row


__all__ = [
    "LAYERS",
    "METHODS",
    "PLAN_COLUMNS",
    "PartPlan",
    "WIDTH_FRACTIONS",
    "candidate_specs",
    "candidate_widths_mm",
    "pareto_mask",
    "plan_part",
]
