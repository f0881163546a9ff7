"""This stop's trims of a member against the code they replaced: one member, same process.

A member of notebook 10's ensemble (the paper's three cases and the improved row on one
surface, paper size, one core, the default line solver ``"lm"``) is run alternately
``--repeat`` times with today's paths (region masks combined in numpy, the shoulder search
on arrays, each derivative spline built once per line, decision vectors filled in place)
and with those of 4988839 (``benchmarks/_legacy_member_paths.py``, swapped in), after one
untimed member of each.  Prints every member time, the ratio of the best ones, and whether
the rows are the same bits (they must be: the trims repeat the same floating-point
operations).  This host's speed drifts by tens of per cent within minutes, more than the
gain: the ratio of the sums over the alternating pairs is the steadier figure (rerun to
see its spread).

    .venv/bin/python benchmarks/bench_member_paths.py [--family power-law] [--seed 3] [--cl 50]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _legacy_member_paths as legacy  # noqa: E402
from _compare import largest_relative_change  # noqa: E402
from bench_kernels import member, member_args  # noqa: E402
from bench_line_paths import identical  # noqa: E402

REPEAT = 4


def _legacy_member(args):
    restore = legacy.install()
    try:
        return member(args.seed, args.cl, args.family, "lm")
    finally:
        restore()


def main() -> None:
    args = member_args(__doc__)
    _legacy_member(args)  # untimed: numba's compile and the caches
    member(args.seed, args.cl, args.family, "lm")
    old, new = [], []
    for _ in range(REPEAT):
        t_old, rows_old = _legacy_member(args)
        t_new, rows_new = member(args.seed, args.cl, args.family, "lm")
        old.append(t_old)
        new.append(t_new)
    print(f"member: {args.family}, seed {args.seed}, cl {args.cl:g} mm, 4 cases, lm, 1 core")
    print("  paths of 4988839  " + "  ".join(f"{t:6.2f} s" for t in old))
    print("  today's paths     " + "  ".join(f"{t:6.2f} s" for t in new))
    print(f"  ratio of the best {min(old) / min(new):8.3f}")
    print(f"  ratio of the sums {sum(old) / sum(new):8.3f}")
    print(f"  rows the same bits: {identical(rows_new, rows_old)}")
    print(
        f"  largest relative change of a row value: {largest_relative_change(rows_new, rows_old)}"
    )


if __name__ == "__main__":
    main()
