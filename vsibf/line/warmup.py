"""Compile (or load from numba's cache) every cached kernel a line solve calls.

Run once, in one process, before processes that start together (pytest-xdist workers,
notebooks side by side): numba's on-disk cache is not safe for processes that compile the
same functions at the same time (:mod:`vsibf.compendium.compiled` says why and runs this in
a child process).
"""

from __future__ import annotations

import warnings

import numpy as np

from .problem import LineModel, UnreachableTargetWarning, line_problem
from .solve import optimize_line


def warm_compiled_kernels() -> None:
    """Compile every cached kernel of the line solvers and of their core kernels.

    A 120 mm line with a bump, three iterations of the default solver (its residual,
    Jacobian and the solution's independent etching time) and one memoised evaluation (the
    per-move kernel that pattern search uses), on a writable grid and on a read-only one:
    numba compiles each kind of array apart, and a case's lines come with a read-only grid.
    ``tests/test_compiled.py`` checks that a case run afterwards compiles nothing.
    """
    for writable in (True, False):
        s_mm = np.arange(0.0, 121.0, 1.0)
        target_s = 20.0 + 5.0 * np.exp(-(((s_mm - 60.0) / 20.0) ** 2))
        problem = line_problem(s_mm, target_s, phi2_mm=24.0)
        problem.s_mm.flags.writeable = writable
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnreachableTargetWarning)  # three iterations only
            optimize_line(problem, max_iter=3)
        LineModel(problem).etching_time(problem.initial_pattern())


__all__ = ["warm_compiled_kernels"]
