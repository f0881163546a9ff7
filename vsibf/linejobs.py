"""Line jobs of a 2-D case and where they run: any ``concurrent.futures`` executor.

Every line of a case is an independent 1-D optimisation (:class:`LineJob`, picklable);
:func:`optimize_lines` submits them to an executor (default: a process pool on the
available cores), collects them as they complete, and keeps what finished when a line
fails or the run is interrupted (written atomically to ``partial_path``).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .casefiles import save_trajectories
from .motion import MachineLimits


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
            path = save_trajectories(jobs, results, partial_path)
            print(f"interrupted: {len(results)} of {len(jobs)} finished line(s) saved to {path}")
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
    return results


__all__ = [
    "LineJob",
    "LineOptimizationError",
    "default_executor",
    "default_optimizer",
    "optimize_lines",
    "run_line_job",
]
