"""The line optimiser's fast paths against the code they replaced: one member, same process.

A member of notebook 10's ensemble (the paper's three cases and the improved row on one
surface, paper size, one core; the line solver trf, whose paths these are) is run twice:
with today's paths (compiled moves of a pattern, the memo-free etching time of
``least_squares``, chain positions that copy the moves a Jacobian's perturbation leaves
alone, the target spline's system kept per grid, repeated line jobs optimised once) and
with those of 72cfb87
(``benchmarks/_legacy_line_paths.py``, swapped in).  Prints both wall times, their ratio,
and whether the member's rows are the same bits (they must be: every fast path repeats
the same operations in the same order).

    .venv/bin/python benchmarks/bench_line_paths.py [--family power-law] [--seed 3] [--cl 50]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _legacy_line_paths as legacy  # noqa: E402
from _compare import largest_relative_change  # noqa: E402
from bench_kernels import member, member_args  # noqa: E402


def identical(new: list[dict], old: list[dict]) -> bool:
    """Whether two runs' rows hold the same values (NaN equal to NaN)."""
    return len(new) == len(old) and all(
        a.keys() == b.keys() and all(a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]) for k in a)
        for a, b in zip(new, old)
    )


def main() -> None:
    args = member_args(__doc__)
    # Compile (or load from numba's cache) both before timing: a one-off cost per process.
    member(args.seed, args.cl, args.family)
    restore = legacy.install()
    try:
        member(args.seed, args.cl, args.family)
        t_old, rows_old = member(args.seed, args.cl, args.family)
    finally:
        restore()
    t_new, rows_new = member(args.seed, args.cl, args.family)
    print(f"member: {args.family}, seed {args.seed}, cl {args.cl:g} mm, 4 cases, 1 core")
    print(f"  paths of 72cfb87   {t_old:8.2f} s")
    print(f"  today's paths      {t_new:8.2f} s")
    print(f"  ratio              {t_old / t_new:8.2f}")
    print(f"  rows the same bits: {identical(rows_new, rows_old)}")
    change = largest_relative_change(rows_new, rows_old)
    print(f"  largest relative change of a row value: {change}")


if __name__ == "__main__":
    main()
