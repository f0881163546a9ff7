"""2-D variable-spot figuring (paper sec. 5.2): line jobs, prediction, Table 2, etch-rate tuning.

Data flow of one case (:func:`run_case`)
---------------------------------------
1. Desired etch-depth map ``D = surface - min(surface) + piston`` (:func:`desired_depth`).
   The piston makes the smallest target reachable with the smallest aperture: at the
   eq.-6 speed a line's largest aperture delivers ``T_max / r`` and the smallest
   ``(phi_min/phi0)**2`` of that, so targets must not fall below
   ``c = safety * (phi_min/phi0)**2 / r`` times the largest one (:func:`auto_piston_nm`).
2. Scan path programming (:mod:`vsibf.programming`): belt averaging (paper) or the
   bounded deconvolution (improved), once or crossed.
3. Scanning speed (eq. 6, ``v = r * 1.0645 * W / max(T)``).  Decision: ``"global"``
   (the paper's "constant scanning velocity": one speed for every line of the case,
   from the largest target of all lines) is the default; ``"per_line"`` gives each line
   the eq.-6 speed of its own largest target, which cuts the time of lines with little
   to remove.
4. Every line's programmed etching time is optimised with the 1-D optimiser
   (``vsibf.trajectory.optimize_line`` unless another callable is injected); lines are
   independent and run in parallel (:func:`optimize_lines`).
5. Prediction: a line at ``x2 = c`` scanned along ``x1`` with ``phi1(t)`` and fixed
   ``phi2 = W`` removes ``r_etch * T(x1) * exp(-4 ln2 ((x2-c)/W)**2)``, where ``T`` is
   the line's eq.-4 etching time computed from its trajectory on the part's cells.
   Eq. 2 factorises at every instant and ``s2`` is constant along a line, so this
   separable form is the exact time integral of eq. 2 (a test checks it against a
   brute-force 2-D quadrature).  Crossed lines are predicted in the turned frame and
   turned back (they run along ``x2`` and spread along ``x1``).
6. Error map ``desired - predicted``; RMS (piston removed) and PV over the whole part,
   its centre (240 x 240 mm of 300 x 300 mm) and the margin; total time
   ``sum(path_length / v_scan)``.

Etch-rate fine tuning (sec. 5.2.2): with the trajectories fixed the prediction is
``sum_p rate_p * M_p`` (``M_p``: programming ``p``'s map at unit rate), so
``RMSD(rates)`` (no piston removed: it measures the overall shift) is quadratic in the
rates and its optimum is the least-squares solution (:func:`etch_rate_closed_form`).
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from ._validation import check_choice, check_int, check_scalar
from .etching import etching_time
from .metrics import surface_metrics
from .motion import MachineLimits
from .programming import (
    DEFAULT_MARGIN_MM,
    Programming,
    check_layers,
    make_map,
    map_coords,
    part_extent,
    program,
    program_deconvolution,
    programmed_map,
    raster,
    superpose_lines,
    unrotate_quarter,
)
from .removal import GAUSS_AREA_PER_FWHM

#: Table 2 columns (in order).
TABLE2_COLUMNS = (
    "case",
    "layers",
    "width_mm",
    "crossed",
    "rms_whole_nm",
    "pv_whole_nm",
    "rms_centre_nm",
    "pv_centre_nm",
    "rms_margin_nm",
    "pv_margin_nm",
    "total_time_min",
)

#: The paper's Table 2 (RMS/PV in nm, time in min).
PAPER_TABLE2 = {
    "case 1": {
        "layers": 2,
        "width_mm": 24.0,
        "crossed": True,
        "rms_whole_nm": 0.91,
        "pv_whole_nm": 11.47,
        "rms_centre_nm": 0.66,
        "pv_centre_nm": 4.91,
        "rms_margin_nm": 1.23,
        "pv_margin_nm": 11.42,
        "total_time_min": 220.6,
    },
    "case 2": {
        "layers": 4,
        "width_mm": 24.0,
        "crossed": False,
        "rms_whole_nm": 0.74,
        "pv_whole_nm": 9.17,
        "rms_centre_nm": 0.40,
        "pv_centre_nm": 2.78,
        "rms_margin_nm": 1.10,
        "pv_margin_nm": 9.17,
        "total_time_min": 221.0,
    },
    "case 3": {
        "layers": 2,
        "width_mm": 12.0,
        "crossed": False,
        "rms_whole_nm": 1.54,
        "pv_whole_nm": 19.04,
        "rms_centre_nm": 1.24,
        "pv_centre_nm": 7.44,
        "rms_margin_nm": 1.98,
        "pv_margin_nm": 19.04,
        "total_time_min": 791.2,
    },
}

#: The paper's etch-rate optimum (fig. 11), nm/s, and its RMSD, nm.
PAPER_ETCH_RATE_OPTIMUM = {"rate1_nm_s": 1.6, "rate2_nm_s": 1.3, "rmsd_nm": 0.9}


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class CaseSpec:
    """One row of Table 2.

    Attributes
    ----------
    name : str
        Row label (the ``case`` column).
    layers : int
        ``2n`` (positive even).
    width_mm : float
        Removal width ``W = phi2``, mm.
    crossed : bool
        Program twice, the second time a quarter turn on (each takes half the depth).
    method : str
        ``"belt"`` (the paper's belt averaging) or ``"deconvolution"`` (improved).
    speed : str
        ``"global"`` (one eq.-6 speed per case) or ``"per_line"``.
    fine_tune : bool
        Use the closed-form etch rates (sec. 5.2.2) of its programmings for the
        prediction (otherwise the programmed rate).
    margin_mm : float
        Preallocated margin, mm.
    regularization : float
        Ridge weight of the deconvolution (see :func:`vsibf.programming.deconvolve_lines`).
    r : float or None
        Eq.-6 factor for this case (``None``: the settings').  A smaller ``r`` scans more
        slowly, which gives the diaphragm, whose speed and acceleration are limited,
        more time per mm of line, at the cost of total time (``~ 1/r``).
    extra_piston_nm : float
        Added to the piston (auto or given), nm: it raises every target, so the apertures
        are wider and the relative change the diaphragm must make smaller, and the speed
        lower; costs time ``~ (max + P) / max``.
    """

    name: str
    layers: int
    width_mm: float
    crossed: bool = False
    method: str = "belt"
    speed: str = "global"
    fine_tune: bool = False
    margin_mm: float = DEFAULT_MARGIN_MM
    regularization: float = 1e-4
    r: float | None = None
    extra_piston_nm: float = 0.0

    def __post_init__(self) -> None:
        check_scalar("extra_piston_nm", self.extra_piston_nm, lo=0)
        check_layers(self.layers)
        if self.r is not None:
            check_scalar("r", self.r, lo=0, hi=1, lo_open=True)
        check_scalar("width_mm", self.width_mm, lo=0, lo_open=True)
        check_choice("method", self.method, ("belt", "deconvolution"))
        check_choice("speed", self.speed, ("global", "per_line"))
        check_scalar("margin_mm", self.margin_mm, lo=0)


@dataclass(frozen=True)
class FiguringSettings:
    """Machine and optimiser settings shared by all cases (defaults: paper Table 1).

    Attributes
    ----------
    limits : MachineLimits
        Diaphragm motor limits and aperture range (``phi0 = limits.phi_max_mm``).
    r : float
        Empirical factor of eq. 6.
    max_iter : int
        Iteration limit of the 1-D optimiser.
    r_etch_nm_s : float
        Maximum etch rate the times are programmed for, nm/s.
    piston_nm : float or None
        Piston added to ``surface - min``, nm; ``None``: :func:`auto_piston_nm`.
    floor_safety : float
        Factor on the reachable floor ``(phi_min/phi0)**2 / r`` (>= 1).
    centre_size_mm : float or None
        Side of the centre square, mm; ``None``: 80 % of the part (240 of 300 mm).
    optimizer_options : dict
        Extra keyword arguments for the line optimiser.
    """

    limits: MachineLimits = MachineLimits()
    r: float = 0.9
    max_iter: int = 240
    r_etch_nm_s: float = 1.0
    piston_nm: float | None = None
    floor_safety: float = 1.5
    centre_size_mm: float | None = None
    optimizer_options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_scalar("r", self.r, lo=0, hi=1, lo_open=True)
        check_int("max_iter", self.max_iter, lo=1)
        check_scalar("r_etch_nm_s", self.r_etch_nm_s, lo=0, lo_open=True)
        if self.piston_nm is not None:
            check_scalar("piston_nm", self.piston_nm, lo=0)
        check_scalar("floor_safety", self.floor_safety, lo=1)
        if self.centre_size_mm is not None:
            check_scalar("centre_size_mm", self.centre_size_mm, lo=0, lo_open=True)

    @property
    def phi0_mm(self) -> float:
        return self.limits.phi_max_mm

    @property
    def floor_ratio(self) -> float:
        """Smallest reachable target over the line's largest: ``safety (phi_min/phi0)^2 / r``."""
        return self.floor_safety * (self.limits.phi_min_mm / self.limits.phi_max_mm) ** 2 / self.r


# --------------------------------------------------------------------------- desired map


def desired_depth(surface: xr.DataArray, piston_nm: float = 0.0) -> xr.DataArray:
    """Desired etch-depth map (nm): ``surface - min(surface) + piston_nm``."""
    map_coords(surface)
    p = check_scalar("piston_nm", piston_nm, lo=0)
    d = surface.transpose("x1", "x2") - float(surface.min()) + p
    d.name, d.attrs = "desired_nm", {"units": "nm", "piston_nm": p}
    return d


def auto_piston_nm(depth: xr.DataArray, spec: CaseSpec, settings: FiguringSettings) -> float:
    """Smallest piston (nm) that keeps every programmed target above the reachable floor.

    With floor ratio ``c`` (:attr:`FiguringSettings.floor_ratio`) a line needs
    ``min + P >= c (max + P)``, i.e. ``P >= (c max - min) / (1 - c)``, over the
    relevant maximum: the case's largest belt profile for a global speed, each line's
    own for per-line speeds (profiles of the belt programming of ``depth``).
    """
    c = settings.floor_ratio
    if c >= 1:
        raise ValueError(f"floor ratio {c!r} >= 1: phi_min too close to phi0 for r={settings.r!r}")
    progs = program(
        depth, spec.width_mm, spec.layers, crossed=spec.crossed, margin_mm=spec.margin_mm
    )
    prof = np.concatenate([p.profiles_nm.values for p in progs])
    lo, hi = prof.min(axis=1), prof.max(axis=1)
    top = hi.max() if spec.speed == "global" else hi
    # Crossed programmings each take half of depth + P: the condition scales, P does not change.
    need = (c * top - lo) * (1.0 if not spec.crossed else 2.0) / (1 - c)
    return float(max(0.0, np.max(need)))


# --------------------------------------------------------------------------- line jobs


@dataclass(frozen=True)
class LineJob:
    """Everything the 1-D optimiser needs for one line (picklable).

    ``key = (programming index, line index)``; ``s_mm`` are the part's cells along the
    line, ``target_etching_time_s`` the programmed etching time there.
    """

    key: tuple[int, int]
    s_mm: np.ndarray
    target_etching_time_s: np.ndarray
    phi2_mm: float
    phi0_mm: float
    limits: MachineLimits
    v_scan_mm_s: float
    r: float
    max_iter: int
    start_mm: float
    end_mm: float
    direction: int
    options: dict = field(default_factory=dict)

    def label(self, case: str = "") -> str:
        return f"{case + ' ' if case else ''}programming {self.key[0]} line {self.key[1]}"


def run_line_job(optimizer: Callable, job: LineJob) -> Any:
    """Call the line optimiser on one job (module level, so process pools can pickle it)."""
    return optimizer(
        job.s_mm,
        job.target_etching_time_s,
        phi2_mm=job.phi2_mm,
        phi0_mm=job.phi0_mm,
        limits=job.limits,
        v_scan_mm_s=job.v_scan_mm_s,
        r=job.r,
        max_iter=job.max_iter,
        start_mm=job.start_mm,
        end_mm=job.end_mm,
        direction=job.direction,
        **job.options,
    )


def default_optimizer() -> Callable:
    """``vsibf.trajectory.optimize_line`` (imported lazily)."""
    from .trajectory import optimize_line

    return optimize_line


def default_executor(max_workers: int | None = None) -> cf.Executor:
    """A process pool on the available cores."""
    if max_workers is None:
        max_workers = (
            len(os.sched_getaffinity(0))
            if hasattr(os, "sched_getaffinity")
            else (os.cpu_count() or 1)
        )
    return cf.ProcessPoolExecutor(max_workers=max_workers)


class LineOptimizationError(RuntimeError):
    """A line's optimisation failed; finished lines were kept (see ``partial_path``)."""

    def __init__(self, message: str, failed: dict, partial_path: Path | None):
        super().__init__(message)
        self.failed = failed
        self.partial_path = partial_path


def trajectories_dataset(jobs: Sequence[LineJob], results: dict) -> xr.Dataset:
    """Finished trajectories as a dataset (ragged samples padded with NaN)."""
    done = [j for j in jobs if j.key in results]
    n = max((np.size(results[j.key].t_s) for j in done), default=0)
    ns = max((j.s_mm.size for j in jobs), default=0)

    def pad(a, m):
        out = np.full(m, np.nan)
        out[: np.size(a)] = a
        return out

    data = {}
    for name in ("t_s", "center_mm", "phi1_mm"):
        data[name] = (
            ("line", "sample"),
            np.array([pad(getattr(results[j.key], name), n) for j in done]).reshape(len(done), n),
        )
    data["target_etching_time_s"] = (
        ("line", "s"),
        np.array([pad(j.target_etching_time_s, ns) for j in done]).reshape(len(done), ns),
    )
    return xr.Dataset(
        data,
        coords={
            "programming": ("line", [j.key[0] for j in done]),
            "line_index": ("line", [j.key[1] for j in done]),
        },
    )


def optimize_lines(
    jobs: Sequence[LineJob],
    *,
    optimizer: Callable | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    desc: str = "lines",
    partial_path: str | Path | None = None,
) -> dict:
    """Optimise every line in parallel; returns ``{job.key: trajectory}``.

    Results are collected as they complete (tqdm progress bar).  If lines fail, the
    others still finish; the finished ones are written to ``partial_path`` (netCDF)
    when given, and :class:`LineOptimizationError` names the failed lines and the file.
    """
    from tqdm import tqdm

    optimizer = optimizer or default_optimizer()
    own = executor is None
    ex = default_executor() if own else executor
    results: dict = {}
    failed: dict = {}
    futures: dict = {}
    try:
        futures = {ex.submit(run_line_job, optimizer, j): j for j in jobs}
        with tqdm(total=len(futures), desc=desc, disable=not progress, mininterval=2.0) as bar:
            for fut in cf.as_completed(futures):
                j = futures[fut]
                try:
                    results[j.key] = fut.result()
                except Exception as exc:  # noqa: BLE001 - report every failed line, keep the rest
                    failed[j.key] = f"{type(exc).__name__}: {exc}"
                bar.update(1)
    except KeyboardInterrupt:
        # Ctrl-C: keep what finished, say where, then stop.
        for f in futures:
            f.cancel()
        if partial_path is not None and results:
            path = Path(partial_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            trajectories_dataset(jobs, results).to_netcdf(path, engine="scipy")
            print(f"interrupted: {len(results)} of {len(jobs)} finished line(s) saved to {path}")
        raise
    finally:
        if own:
            ex.shutdown(cancel_futures=True)
    if failed:
        path = None
        if partial_path is not None:
            path = Path(partial_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            trajectories_dataset(jobs, results).to_netcdf(path, engine="scipy")
        first = sorted(failed)[:5]
        detail = "; ".join(f"{desc} programming {k[0]} line {k[1]}: {failed[k]}" for k in first)
        raise LineOptimizationError(
            f"{len(failed)} of {len(jobs)} line(s) failed ({detail}); {len(results)} finished "
            "line(s) " + (f"saved to {path}" if path else "not saved (no partial_path)"),
            failed,
            path,
        )
    return results


# --------------------------------------------------------------------------- prediction


def line_etching_profile(traj: Any, s_mm: np.ndarray, phi2_mm: float, phi0_mm: float) -> np.ndarray:
    """Eq.-4 etching time (s) of a line's trajectory on ``s_mm``."""
    return etching_time(s_mm, traj.t_s, traj.center_mm, traj.phi1_mm, phi2=phi2_mm, phi0=phi0_mm)


def predict_programming(
    prog: Programming, trajectories: Sequence[Any], phi0_mm: float
) -> xr.DataArray:
    """Removal (nm) of one programming's lines at unit etch rate (1 nm/s), workpiece frame.

    ``sum_j T_j(x1) exp(-4 ln2 ((x2-c_j)/W)^2)`` with ``T_j`` from each trajectory.
    """
    if len(trajectories) != len(prog.path.lines):
        raise ValueError(
            f"need one trajectory per line ({len(prog.path.lines)}), got {len(trajectories)}"
        )
    x1, x2 = map_coords(prog.depth)
    T = np.array([line_etching_profile(tr, x1, prog.path.width_mm, phi0_mm) for tr in trajectories])
    m = make_map(superpose_lines(T, x2, prog.path, 1.0), x1, x2, "removal_unit_rate_nm")
    return unrotate_quarter(m) if prog.rotated else m


def etch_rate_closed_form(
    desired: xr.DataArray, unit_maps: Sequence[xr.DataArray], *, nonnegative: bool = False
) -> tuple[np.ndarray, float]:
    """Least-squares etch rates (nm/s) of the programmings and the RMSD (nm) they give.

    Minimises ``mean((desired - sum_p rate_p M_p)^2)`` (no piston removed): the normal
    equations of a ``len(unit_maps)``-parameter linear fit.  The two crossed maps are
    nearly collinear (each is about half the desired map), so the optimum along the
    lowlands ``r1 + r2 = const`` is set by the small differences of the two
    programmings' errors and may fall at a negative (unphysical) rate;
    ``nonnegative=True`` solves with ``rates >= 0`` instead.
    """
    d = np.asarray(desired.transpose("x1", "x2").values, float).ravel()
    A = np.stack(
        [np.asarray(m.transpose("x1", "x2").values, float).ravel() for m in unit_maps], axis=1
    )
    G = A.T @ A
    if nonnegative:
        from scipy.optimize import nnls

        # Same normal equations, via the Cholesky factor (a 2 x 2 problem, exact).
        L = np.linalg.cholesky(G)
        rates = nnls(L.T, np.linalg.solve(L, A.T @ d))[0]
    else:
        rates = np.linalg.solve(G, A.T @ d)
    res = d - A @ rates
    return rates, float(np.sqrt(np.mean(res * res)))


def etch_rate_grid(
    desired: xr.DataArray,
    m1: xr.DataArray,
    m2: xr.DataArray,
    rate1_nm_s: np.ndarray,
    rate2_nm_s: np.ndarray,
) -> xr.DataArray:
    """RMSD (nm) of ``desired - (r1 M1 + r2 M2)`` on a grid of rates (direct evaluation)."""
    d = np.asarray(desired.transpose("x1", "x2").values, float).ravel()
    a = np.asarray(m1.transpose("x1", "x2").values, float).ravel()
    b = np.asarray(m2.transpose("x1", "x2").values, float).ravel()
    r1 = np.asarray(rate1_nm_s, float)
    r2 = np.asarray(rate2_nm_s, float)
    out = np.empty((r1.size, r2.size))
    for i, x in enumerate(r1):
        base = d - x * a
        # (n_r2, n_cells) residuals, row by row of the grid to bound memory.
        res = base[None, :] - r2[:, None] * b[None, :]
        out[i] = np.sqrt(np.mean(res * res, axis=1))
    return xr.DataArray(
        out,
        dims=("rate1_nm_s", "rate2_nm_s"),
        coords={
            "rate1_nm_s": ("rate1_nm_s", r1, {"units": "nm/s"}),
            "rate2_nm_s": ("rate2_nm_s", r2, {"units": "nm/s"}),
        },
        name="rmsd_nm",
        attrs={
            "units": "nm",
            "long_name": "RMSD of desired and predicted maps (no piston removed)",
        },
    )


def etch_rate_axes(
    optimum_nm_s: Sequence[float],
    *,
    pad_nm_s: float = 0.5,
    n: int = 41,
    include: Sequence[float] = (1.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Grid axes (nm/s) spanning ``optimum`` and ``include`` with ``pad_nm_s`` on every side.

    Both axes get the same span (the larger one), so the lowlands keep their true slope.
    """
    n = check_int("n", n, lo=20)
    pad = check_scalar("pad_nm_s", pad_nm_s, lo=0, lo_open=True)
    pts = np.array([optimum_nm_s, include], dtype=float)
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    span = float(np.max(hi - lo))
    mid = 0.5 * (lo + hi)
    return (
        np.linspace(mid[0] - span / 2, mid[0] + span / 2, n),
        np.linspace(mid[1] - span / 2, mid[1] + span / 2, n),
    )


def grid_quadratic_optimum(grid: xr.DataArray) -> tuple[float, float, float]:
    """Optimum of the quadratic fitted to ``RMSD**2`` on the grid: ``(rate1, rate2, rmsd)``.

    ``RMSD**2`` is exactly quadratic in the rates, so the fit is exact and its optimum
    must equal the closed form; the grid's own argmin is within a step or so of it
    (the lowlands are long and flat).
    """
    r1, r2 = np.meshgrid(grid.rate1_nm_s.values, grid.rate2_nm_s.values, indexing="ij")
    x, y, z = r1.ravel(), r2.ravel(), grid.values.ravel() ** 2
    A = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)
    c = np.linalg.lstsq(A, z, rcond=None)[0]
    H = np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]])
    opt = np.linalg.solve(H, -c[1:3])
    val = (
        c[0]
        + c[1] * opt[0]
        + c[2] * opt[1]
        + c[3] * opt[0] ** 2
        + c[4] * opt[0] * opt[1]
        + c[5] * opt[1] ** 2
    )
    return float(opt[0]), float(opt[1]), float(math.sqrt(max(val, 0.0)))


# --------------------------------------------------------------------------- cases


@dataclass
class CaseResult:
    """Everything one case produced (maps in nm on the part, workpiece frame)."""

    spec: CaseSpec
    desired: xr.DataArray
    programmed: xr.DataArray
    predicted: xr.DataArray
    unit_maps: list[xr.DataArray]
    rates_nm_s: np.ndarray
    programmings: list[Programming]
    trajectories: list[list[Any]]
    v_scan_mm_s: list[np.ndarray]
    piston_nm: float
    centre_size_mm: float

    @property
    def error(self) -> xr.DataArray:
        """Error map ``desired - predicted``, nm."""
        e = self.desired - self.predicted
        e.name, e.attrs = "error_nm", {"units": "nm"}
        return e

    @property
    def path_length_mm(self) -> float:
        return float(sum(p.path.path_length_mm for p in self.programmings))

    @property
    def n_lines(self) -> int:
        return sum(len(p.path.lines) for p in self.programmings)

    @property
    def total_time_s(self) -> float:
        """``sum over lines of path_length / v_scan``, s."""
        return float(
            sum(
                np.sum(p.path.path_lengths_mm / v)
                for p, v in zip(self.programmings, self.v_scan_mm_s)
            )
        )

    @property
    def line_rmsd_s(self) -> np.ndarray:
        """Each line's RMSD of achieved vs programmed etching time, s."""
        return np.concatenate([[float(t.rmsd_s) for t in ts] for ts in self.trajectories])

    def metrics(self) -> dict[str, float]:
        return surface_metrics(self.error, self.centre_size_mm)

    def row(self) -> dict:
        """Table 2 row (:data:`TABLE2_COLUMNS`)."""
        m = self.metrics()
        return {
            "case": self.spec.name,
            "layers": self.spec.layers,
            "width_mm": float(self.spec.width_mm),
            "crossed": bool(self.spec.crossed),
            **m,
            "total_time_min": self.total_time_s / 60.0,
        }

    def to_dataset(self, *, float32: bool = True) -> xr.Dataset:
        """Maps and per-line data for netCDF (``engine="scipy"``)."""
        dt = np.float32 if float32 else np.float64
        ds = xr.Dataset(
            {
                "desired_nm": self.desired.astype(dt),
                "programmed_nm": self.programmed.astype(dt),
                "predicted_nm": self.predicted.astype(dt),
            }
        )
        for i, m in enumerate(self.unit_maps, 1):
            ds[f"unit_map_{i}_nm"] = m.transpose("x1", "x2").astype(dt)
            ds[f"unit_map_{i}_nm"].attrs = {
                "units": "nm",
                "long_name": f"removal of programming {i} at 1 nm/s",
            }
        for v in ds.data_vars:
            ds[v].attrs.setdefault("units", "nm")
        ds.attrs = {
            "case": self.spec.name,
            "layers": self.spec.layers,
            "width_mm": float(self.spec.width_mm),
            "crossed": int(self.spec.crossed),
            "method": self.spec.method,
            "speed": self.spec.speed,
            "margin_mm": float(self.spec.margin_mm),
            "piston_nm": self.piston_nm,
            "rates_nm_s": np.asarray(self.rates_nm_s, float),
            "total_time_s": self.total_time_s,
            "path_length_mm": self.path_length_mm,
        }
        return ds


def _speeds(
    progs: Sequence[Programming], spec: CaseSpec, settings: FiguringSettings
) -> list[np.ndarray]:
    """Eq.-6 scanning speed of every line, mm/s (global or per line)."""
    k = settings.r * GAUSS_AREA_PER_FWHM * spec.width_mm
    tmax = [np.max(p.target_etching_time_s.values, axis=1) for p in progs]
    if np.min(np.concatenate(tmax)) <= 0:
        raise ValueError("a line has no positive target etching time; add a piston (piston_nm > 0)")
    if spec.speed == "global":
        g = max(float(t.max()) for t in tmax)
        return [np.full(t.size, k / g) for t in tmax]
    return [k / t for t in tmax]


def build_programmings(
    surface: xr.DataArray, spec: CaseSpec, settings: FiguringSettings
) -> tuple[xr.DataArray, list[Programming], float]:
    """Desired map (with piston) and the case's programmings: ``(desired, progs, piston_nm)``."""
    base = desired_depth(surface, 0.0)
    raster(
        base, spec.width_mm, spec.layers, spec.margin_mm
    )  # validates W and margin before any work
    piston = (
        settings.piston_nm
        if settings.piston_nm is not None
        else auto_piston_nm(base, spec, settings)
    )
    piston += spec.extra_piston_nm
    desired = desired_depth(surface, piston)
    if spec.method == "belt":
        progs = program(
            desired,
            spec.width_mm,
            spec.layers,
            crossed=spec.crossed,
            margin_mm=spec.margin_mm,
            r_etch_nm_s=settings.r_etch_nm_s,
        )
    else:
        # Floor of each line = floor ratio x the largest target (the case's or the line's);
        # the largest comes from the previous solve (first unbounded), repeated twice.
        share = 0.5 if spec.crossed else 1.0
        turns = (False, True) if spec.crossed else (False,)

        def solve(floors):
            return [
                program_deconvolution(
                    desired * share,
                    spec.width_mm,
                    spec.layers,
                    margin_mm=spec.margin_mm,
                    r_etch_nm_s=settings.r_etch_nm_s,
                    floor_s=f,
                    regularization=spec.regularization,
                    rotated=t,
                )
                for t, f in zip(turns, floors)
            ]

        progs = solve([0.0] * len(turns))
        for _ in range(2):
            tmax = [np.max(p.target_etching_time_s.values, axis=1) for p in progs]
            top = max(float(t.max()) for t in tmax)
            progs = solve(
                [
                    settings.floor_ratio * (np.full(t.size, top) if spec.speed == "global" else t)
                    for t in tmax
                ]
            )
    return desired, progs, piston


def line_jobs(
    progs: Sequence[Programming], speeds: Sequence[np.ndarray], settings: FiguringSettings
) -> list[LineJob]:
    """One :class:`LineJob` per line of every programming."""
    jobs = []
    for pi, (p, v) in enumerate(zip(progs, speeds)):
        x1, _ = map_coords(p.depth)
        T = p.target_etching_time_s.values
        for ln in p.path.lines:
            jobs.append(
                LineJob(
                    key=(pi, ln.index),
                    s_mm=x1,
                    target_etching_time_s=np.array(T[ln.index]),
                    phi2_mm=p.path.width_mm,
                    phi0_mm=settings.phi0_mm,
                    limits=settings.limits,
                    v_scan_mm_s=float(v[ln.index]),
                    r=settings.r,
                    max_iter=settings.max_iter,
                    start_mm=ln.start_mm,
                    end_mm=ln.end_mm,
                    direction=ln.direction,
                    options=dict(settings.optimizer_options),
                )
            )
    return jobs


def run_case(
    surface: xr.DataArray,
    spec: CaseSpec,
    settings: FiguringSettings = FiguringSettings(),
    *,
    optimizer: Callable | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    partial_dir: str | Path | None = None,
) -> CaseResult:
    """Program, optimise every line, predict and measure one case (see the module docstring).

    Parameters
    ----------
    surface : xarray.DataArray
        Surface height map (nm) over ``x1, x2`` (mm); the desired depth is derived from it.
    spec : CaseSpec
    settings : FiguringSettings
    optimizer : callable, optional
        Line optimiser with the signature of ``vsibf.trajectory.optimize_line``.
    executor : concurrent.futures.Executor, optional
        Where lines run (default: a process pool on the available cores).
    progress : bool
        Show a tqdm progress bar.
    partial_dir : path, optional
        Folder for ``partial_<case>.nc`` if a line fails.
    """
    if spec.r is not None:
        settings = replace(settings, r=spec.r)
    desired, progs, piston = build_programmings(surface, spec, settings)
    speeds = _speeds(progs, spec, settings)
    jobs = line_jobs(progs, speeds, settings)
    safe = "".join(ch if ch.isalnum() else "_" for ch in spec.name)
    partial = Path(partial_dir) / f"partial_{safe}.nc" if partial_dir is not None else None
    res = optimize_lines(
        jobs,
        optimizer=optimizer,
        executor=executor,
        progress=progress,
        desc=spec.name,
        partial_path=partial,
    )
    trajs = [[res[(pi, ln.index)] for ln in p.path.lines] for pi, p in enumerate(progs)]
    unit = [
        predict_programming(p, t, settings.phi0_mm).transpose("x1", "x2")
        for p, t in zip(progs, trajs)
    ]
    if spec.fine_tune:
        rates, _ = etch_rate_closed_form(desired, unit, nonnegative=True)
    else:
        rates = np.full(len(unit), settings.r_etch_nm_s)
    pred = sum((r * m for r, m in zip(rates[1:], unit[1:])), rates[0] * unit[0])
    pred.name, pred.attrs = "predicted_nm", {"units": "nm"}
    x1, _ = map_coords(desired)
    lo, hi = part_extent(x1)
    centre = settings.centre_size_mm if settings.centre_size_mm is not None else 0.8 * (hi - lo)
    return CaseResult(
        spec,
        desired,
        programmed_map(progs),
        pred,
        unit,
        np.asarray(rates, float),
        progs,
        trajs,
        speeds,
        piston,
        centre,
    )


def run_cases(
    surface: xr.DataArray,
    specs: Sequence[CaseSpec],
    settings: FiguringSettings = FiguringSettings(),
    *,
    optimizer: Callable | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    partial_dir: str | Path | None = None,
) -> list[CaseResult]:
    """:func:`run_case` for several cases, sharing one executor (validated up front)."""
    for s in specs:
        raster(desired_depth(surface), s.width_mm, s.layers, s.margin_mm)
    own = executor is None
    ex = default_executor() if own else executor
    try:
        return [
            run_case(
                surface,
                s,
                settings,
                optimizer=optimizer,
                executor=ex,
                progress=progress,
                partial_dir=partial_dir,
            )
            for s in specs
        ]
    finally:
        if own:
            ex.shutdown()


def fine_tuned(
    result: CaseResult, name: str | None = None, *, nonnegative: bool = True
) -> CaseResult:
    """The same case with its programmings' etch rates set to the closed-form optimum.

    The trajectories stay as they are (sec. 5.2.2: only the source-workpiece distance
    changes), so the total time is unchanged; the rates are kept non-negative.
    """
    rates, _ = etch_rate_closed_form(result.desired, result.unit_maps, nonnegative=nonnegative)
    pred = sum(
        (r * m for r, m in zip(rates[1:], result.unit_maps[1:])), rates[0] * result.unit_maps[0]
    )
    pred.name, pred.attrs = "predicted_nm", {"units": "nm"}
    spec = replace(result.spec, name=name or f"{result.spec.name} fine-tuned", fine_tune=True)
    return replace(result, spec=spec, predicted=pred, rates_nm_s=np.asarray(rates, float))


def table2(results: Sequence[CaseResult]) -> pd.DataFrame:
    """Table 2 (one row per case, :data:`TABLE2_COLUMNS`)."""
    return pd.DataFrame([r.row() for r in results], columns=list(TABLE2_COLUMNS))


def compare_with_paper(table: pd.DataFrame) -> pd.DataFrame:
    """Side-by-side table of the paper's three cases: ``case, quantity, ours, paper, ratio``."""
    rows = []
    for name, ref in PAPER_TABLE2.items():
        ours = table[table["case"] == name]
        if ours.empty:
            continue
        o = ours.iloc[0]
        for q in TABLE2_COLUMNS[4:]:
            rows.append(
                {
                    "case": name,
                    "quantity": q,
                    "ours": float(o[q]),
                    "paper": float(ref[q]),
                    "ratio": float(o[q]) / float(ref[q]),
                }
            )
    return pd.DataFrame(rows, columns=["case", "quantity", "ours", "paper", "ratio"])


def programming_rmsd_grid(
    surface: xr.DataArray,
    widths_mm: Sequence[float],
    layers: Sequence[int],
    *,
    margin_mm: float = DEFAULT_MARGIN_MM,
) -> pd.DataFrame:
    """Fig. 9 data: RMSD (nm) of desired and programmed maps over ``W`` and ``2n``, crossed or not.

    Columns ``width_mm, layers, crossed, rmsd_programmed_nm, rmsd_superposed_nm`` (see
    :func:`vsibf.programming.programming_rmsd`).
    """
    from .programming import programming_rmsd

    d = desired_depth(surface)
    for w in widths_mm:
        for n in layers:
            raster(d, w, n, margin_mm)
    rows = []
    for w in widths_mm:
        for n in layers:
            for crossed in (False, True):
                rows.append(
                    {
                        "width_mm": float(w),
                        "layers": int(n),
                        "crossed": crossed,
                        "rmsd_programmed_nm": programming_rmsd(
                            d, w, n, crossed=crossed, margin_mm=margin_mm
                        ),
                        "rmsd_superposed_nm": programming_rmsd(
                            d, w, n, crossed=crossed, margin_mm=margin_mm, superposed=True
                        ),
                    }
                )
    return pd.DataFrame(rows)


def case_details(results: Sequence[CaseResult], reference: str | None = None) -> pd.DataFrame:
    """Per-case details: method, lines, path length, speeds, piston, rates, line fits, time ratio.

    ``time_ratio`` is the total time over that of the case named ``reference``.
    """
    ref = next((r.total_time_s for r in results if r.spec.name == reference), None)
    rows = []
    for r in results:
        v = np.concatenate(r.v_scan_mm_s)
        rates = list(np.asarray(r.rates_nm_s, float)) + [float("nan")]
        rows.append(
            {
                "case": r.spec.name,
                "method": r.spec.method,
                "speed": r.spec.speed,
                "fine_tune": bool(r.spec.fine_tune),
                "lines": r.n_lines,
                "path_length_mm": r.path_length_mm,
                "v_scan_min_mm_s": float(v.min()),
                "v_scan_max_mm_s": float(v.max()),
                "piston_nm": r.piston_nm,
                "rate1_nm_s": rates[0],
                "rate2_nm_s": rates[1],
                "line_rmsd_mean_s": float(np.mean(r.line_rmsd_s)),
                "line_rmsd_max_s": float(np.max(r.line_rmsd_s)),
                "time_ratio": r.total_time_s / ref if ref else float("nan"),
            }
        )
    return pd.DataFrame(rows)


def save_case_maps(result: CaseResult, path: str | Path) -> Path:
    """Write a case's maps (float32) to netCDF with ``engine="scipy"``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    result.to_dataset().to_netcdf(p, engine="scipy")
    return p


def load_unit_maps(path: str | Path) -> tuple[xr.DataArray, list[xr.DataArray]]:
    """``(desired, [unit maps])`` (float64) from a file written by :func:`save_case_maps`."""
    with xr.open_dataset(path, engine="scipy") as ds:
        names = sorted(v for v in ds.data_vars if v.startswith("unit_map_"))
        desired = ds["desired_nm"].astype(float).load()
        maps = [ds[v].astype(float).load() for v in names]
    return desired, maps


__all__ = [
    "CaseResult",
    "CaseSpec",
    "FiguringSettings",
    "LineJob",
    "LineOptimizationError",
    "PAPER_ETCH_RATE_OPTIMUM",
    "PAPER_TABLE2",
    "TABLE2_COLUMNS",
    "auto_piston_nm",
    "build_programmings",
    "case_details",
    "compare_with_paper",
    "default_executor",
    "default_optimizer",
    "desired_depth",
    "etch_rate_axes",
    "fine_tuned",
    "etch_rate_closed_form",
    "etch_rate_grid",
    "grid_quadratic_optimum",
    "line_etching_profile",
    "line_jobs",
    "load_unit_maps",
    "optimize_lines",
    "predict_programming",
    "programming_rmsd_grid",
    "run_case",
    "run_cases",
    "run_line_job",
    "save_case_maps",
    "table2",
    "trajectories_dataset",
]
