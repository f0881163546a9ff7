"""Line jobs of a 2-D case and where they run: any ``concurrent.futures`` executor.

Every line of a case is an independent 1-D optimisation (:class:`LineJob`, picklable);
:func:`optimize_lines` submits them to an executor, collects them as they complete, and
keeps what finished.

Executors
---------
Anything implementing :class:`concurrent.futures.Executor` works: the default is a
process pool on the available cores (:func:`default_executor`); a
:class:`~concurrent.futures.ThreadPoolExecutor` or an inline executor serve tests; and a
``dask.distributed`` cluster runs lines (or ensemble members) on many machines through
its client's executor::

    from distributed import Client, LocalCluster   # pip install "vsibf[cluster]"

    with LocalCluster(n_workers=4, threads_per_worker=1) as cluster, Client(cluster) as client:
        results = run_case(surface, spec, settings, executor=client.get_executor())

For a real cluster, replace ``LocalCluster`` by the scheduler's address
(``Client("tcp://scheduler:8786")``); the workers need ``vsibf`` installed.  The
optimiser runs one BLAS thread per line, so give each worker one thread per core.

Nothing finished is lost
------------------------
With ``partial_path``, every finished line is written as it completes to its own small
netCDF file in the folder ``<partial_path without suffix>.lines/`` (atomically,
:func:`vsibf.pipeline.casefiles.save_trajectories`), so even a killed run keeps its lines.  When a
line fails or the run is interrupted (Ctrl-C), the finished lines are also gathered into
``partial_path`` and the error says where they are; after a complete run the per-line
folder is removed (the results are returned).
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import os
import pickle
import shutil
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.motion import MachineLimits
from ..core.parameters import TABLE1
from ..core.validation import check_int, check_scalar
from ..line.problem import DivisionOptions, line_problem
from ..line.solve import LineTrajectory, optimize_line
from .casefiles import save_trajectories


@dataclass(frozen=True)
class LineOptions:
    """How every line of a case is optimised: the optimiser's arguments beyond the line's.

    Attributes
    ----------
    limits : MachineLimits
        Motor limits and aperture range (Table 1).
    phi0_mm : float, optional
        Largest aperture of the removal model, mm (default ``limits.phi_max_mm``).
    r : float
        Eq.-6 factor (Table 1).
    max_iter : int
        Iteration limit of the optimiser (Table 1's ``N_iter,max``).
    extra : mapping
        Further keyword arguments of the optimiser (for the default,
        :func:`optimize_line_job`: ``division``, a
        :class:`vsibf.line.problem.DivisionOptions`, and ``method``, ``options`` ... of
        :func:`vsibf.line.solve.optimize_line`).
    """

    limits: MachineLimits = TABLE1.limits
    phi0_mm: float | None = None
    r: float = TABLE1.r
    max_iter: int = TABLE1.n_iter_max
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.limits, MachineLimits):
            raise ValueError(f"limits must be a MachineLimits, got {type(self.limits).__name__}")
        if self.phi0_mm is not None:
            check_scalar("phi0_mm", self.phi0_mm, lo=0, lo_open=True)
        check_scalar("r", self.r, lo=0, hi=1, lo_open=True)
        check_int("max_iter", self.max_iter, lo=0)
        own = {"limits", "phi0_mm", "r", "max_iter"} | set(LineJob.LINE_FIELDS)
        clash = sorted(own & set(self.extra))
        if clash:
            raise ValueError(f"extra must not repeat {clash}: they have their own fields")

    def kwargs(self) -> dict:
        """Keyword arguments for the optimiser."""
        phi0 = self.limits.phi_max_mm if self.phi0_mm is None else self.phi0_mm
        return {
            "phi0_mm": phi0,
            "limits": self.limits,
            "r": self.r,
            "max_iter": self.max_iter,
            **self.extra,
        }


@dataclass(frozen=True)
class LineJob:
    """One line of a case for the 1-D optimiser (picklable).

    ``key = (programming index, line index)``; ``s_mm`` are the part's cells along the
    line (mm), ``target_etching_time_s`` the programmed etching time there (s); the
    line's own scan (``phi2_mm``, ``v_scan_mm_s``, path ends in mm, ``direction``) and the
    case's :class:`LineOptions`.
    """

    #: The fields that describe the line itself (passed to the optimiser by name).
    LINE_FIELDS = ("phi2_mm", "v_scan_mm_s", "start_mm", "end_mm", "direction")

    key: tuple[int, int]
    s_mm: np.ndarray
    target_etching_time_s: np.ndarray
    phi2_mm: float
    v_scan_mm_s: float
    start_mm: float
    end_mm: float
    direction: int
    options: LineOptions = field(default_factory=LineOptions)

    def kwargs(self) -> dict:
        """Keyword arguments of the optimiser call (besides ``s_mm`` and the target)."""
        return {k: getattr(self, k) for k in self.LINE_FIELDS} | self.options.kwargs()

    def label(self, case: str = "") -> str:
        return f"{case + ' ' if case else ''}programming {self.key[0]} line {self.key[1]}"


def run_line_job(optimizer: Callable, job: LineJob) -> Any:
    """Call the line optimiser on one job (module level, so process pools can pickle it)."""
    return optimizer(job.s_mm, job.target_etching_time_s, **job.kwargs())


def _run_recording(optimizer: Callable, job: LineJob) -> tuple[Any, list[tuple]]:
    """:func:`run_line_job` and the warnings it raised (message, category, file, line).

    A pool worker's warnings would reach the notebook in the order the workers happen to
    print them; :func:`optimize_lines` shows them in job order instead, so two runs print
    the same output.
    """
    with warnings.catch_warnings(record=True) as caught:
        value = run_line_job(optimizer, job)
    return value, [(str(w.message), w.category, w.filename, w.lineno) for w in caught]


def _show(recorded: Sequence[tuple]) -> None:
    for message, category, filename, lineno in recorded:
        warnings.warn_explicit(message, category, filename, lineno)


def optimize_line_job(
    s_mm: np.ndarray,
    target_etching_time_s: np.ndarray,
    *,
    phi2_mm: float,
    v_scan_mm_s: float | None = None,
    start_mm: float | None = None,
    end_mm: float | None = None,
    direction: int = 1,
    phi0_mm: float | None = None,
    limits: MachineLimits | None = None,
    r: float = TABLE1.r,
    division: DivisionOptions | None = None,
    **solve_kwargs: Any,
) -> LineTrajectory:
    """The default line optimiser: one :func:`vsibf.line.problem.line_problem`, one
    :func:`vsibf.line.solve.optimize_line`.

    Called as ``optimizer(job.s_mm, job.target_etching_time_s, **job.kwargs())`` (module
    level, so process pools can pickle it).  The line's scan (``phi2_mm``, ``phi0_mm`` in
    mm, ``v_scan_mm_s`` in mm/s, path ends in mm, ``direction``), ``limits``, ``r`` and
    ``division`` describe the problem; ``solve_kwargs`` (``max_iter``, ``method``,
    ``options`` ...) go to :func:`vsibf.line.solve.optimize_line`.
    """
    problem = line_problem(
        s_mm,
        target_etching_time_s,
        phi2_mm=phi2_mm,
        phi0_mm=phi0_mm,
        limits=limits,
        v_scan_mm_s=v_scan_mm_s,
        r=r,
        start_mm=start_mm,
        end_mm=end_mm,
        direction=direction,
        division=division,
        stacklevel=3,
    )
    return optimize_line(problem, **solve_kwargs)


def default_optimizer() -> Callable:
    """The default line optimiser, :func:`optimize_line_job`."""

    return optimize_line_job


def default_executor(max_workers: int | None = None) -> cf.Executor:
    """A process pool on the available cores, one BLAS thread per worker.

    The workers fill the cores, so a BLAS call that starts a thread per core in each of
    them asks for workers x cores threads, and OpenBLAS's threads spin while they wait
    (``benchmarks/bench_pool_threads.py`` prints the wall time of ensemble members on a
    plain pool and on this one).
    """
    if max_workers is None:
        max_workers = default_workers()
    return cf.ProcessPoolExecutor(max_workers=max_workers, initializer=_one_blas_thread)


def default_workers() -> int:
    """The workers of :func:`default_executor`'s pool: the cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _one_blas_thread() -> None:
    """Pool initializer: one thread for the BLAS/OpenMP libraries of this worker process."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


class InlineExecutor(cf.Executor):
    """Runs every job at once in the calling process (no pool, no pickling).

    For work that is already one job of a pool: an ensemble member runs its lines here,
    one after another, while the pool runs members side by side
    (:func:`vsibf.judge.ensemble.run_ensemble`); and for tests.
    """

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - handed to the caller through the future
            fut.set_exception(exc)
        return fut


class LineOptimizationError(RuntimeError):
    """A line's optimisation failed; finished lines were kept (see ``partial_path``)."""

    def __init__(self, message: str, failed: dict, partial_path: Path | None):
        super().__init__(message)
        self.failed = failed
        self.partial_path = partial_path


def lines_folder(partial_path: str | Path) -> Path:
    """Folder where :func:`optimize_lines` streams the finished lines of ``partial_path``."""
    p = Path(partial_path)
    return p.with_name(p.stem + ".lines")


def _same_lines(jobs: Sequence[LineJob]) -> list[list[LineJob]]:
    """The jobs in groups of a kind, in the jobs' order (each group's first job leads it).

    Two jobs are of a kind when they pickle to the same bytes but for their keys: the
    same arrays, scan and options, bit for bit.
    """
    groups: dict[bytes, list[LineJob]] = {}
    for j in jobs:
        groups.setdefault(pickle.dumps(dataclasses.replace(j, key=(0, 0))), []).append(j)
    return list(groups.values())


def optimize_lines(
    jobs: Sequence[LineJob],
    *,
    optimizer: Callable | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    desc: str = "lines",
    partial_path: str | Path | None = None,
) -> dict:
    """Optimise every line on an executor; returns ``{job.key: trajectory}``.

    Results are collected as they complete (tqdm progress bar); the warnings the lines
    raise are shown after, in job order (not in the order pool workers print them).  Jobs
    that describe the
    same line (equal but for their key: the mirrored lines of a map's padding, say) are
    optimised once and share the result (the optimiser must be a pure function of the
    job, as the default is).  If lines fail, the others still finish.  With
    ``partial_path`` (netCDF), finished lines are streamed to :func:`lines_folder` as they
    complete, and gathered into ``partial_path`` when a line fails or the run is
    interrupted; :class:`LineOptimizationError` names the failed lines and the file (see
    the module doc).
    """
    from tqdm import tqdm

    optimizer = optimizer or default_optimizer()
    folder = lines_folder(partial_path) if partial_path is not None else None
    own = executor is None
    ex = default_executor() if own else executor
    results: dict = {}
    failed: dict = {}
    futures: dict = {}

    def stream(job: LineJob) -> None:
        if folder is not None:
            save_trajectories([job], results, folder / f"p{job.key[0]}_l{job.key[1]}.nc")

    groups = _same_lines(jobs)
    recorded: list[list[tuple]] = [[] for _ in groups]
    try:
        futures = {ex.submit(_run_recording, optimizer, g[0]): i for i, g in enumerate(groups)}
        with tqdm(total=len(jobs), desc=desc, disable=not progress, mininterval=2.0) as bar:
            for fut in cf.as_completed(futures):
                group = groups[futures[fut]]
                try:
                    value, recorded[futures[fut]] = fut.result()
                except Exception as exc:  # noqa: BLE001 - report every failed line, keep the rest
                    failed |= {j.key: f"{type(exc).__name__}: {exc}" for j in group}
                else:
                    for j in group:
                        results[j.key] = value
                        stream(j)
                bar.update(len(group))
        _show([w for ws in recorded for w in ws])
    except KeyboardInterrupt:
        # Ctrl-C: keep what finished, say where, then stop.
        for f in futures:
            f.cancel()
        if partial_path is not None and results:
            path = save_trajectories(jobs, results, partial_path)
            print(
                f"interrupted: {len(results)} of {len(jobs)} finished line(s) saved to {path} "
                f"(and one file per line in {folder})"
            )
        raise
    finally:
        if own:
            ex.shutdown(cancel_futures=True)
    if failed:
        path = None
        if partial_path is not None:
            path = save_trajectories(jobs, results, partial_path)
        first = sorted(failed)[:5]
        detail = "; ".join(f"{desc} programming {k[0]} line {k[1]}: {failed[k]}" for k in first)
        raise LineOptimizationError(
            f"{len(failed)} of {len(jobs)} line(s) failed ({detail}); {len(results)} finished "
            "line(s) " + (f"saved to {path}" if path else "not saved (no partial_path)"),
            failed,
            path,
        )
    if folder is not None:  # complete: the results are returned, the stream is scratch
        shutil.rmtree(folder, ignore_errors=True)
    return results


__all__ = [
    "InlineExecutor",
    "LineJob",
    "LineOptimizationError",
    "LineOptions",
    "default_executor",
    "default_optimizer",
    "default_workers",
    "lines_folder",
    "optimize_line_job",
    "optimize_lines",
    "run_line_job",
]
