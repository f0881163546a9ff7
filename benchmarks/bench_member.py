"""Cost of one robustness-ensemble member (notebook 10) with the line solver before and after.

One member = the paper's three cases and the improved row on one surface (seed 3, 50 mm, the
paper's recipe; ``--family power-law`` for the other family), run serially in this process
with one BLAS thread, with scipy's trf (the line solver until issue 19) and with the
compiled Levenberg-Marquardt iteration (``"lm"``, the default since), chosen through
``FiguringSettings.optimizer_options``; alternating ``--repeat`` times after a first
untimed member of each (numba's compile, the caches).  Prints every member time, the ratio
trf / lm of the best ones, and how the rows compare (the two solvers reach different
optima: lm's centre RMS over trf's, per case).  The ensemble's wall time is about
members x member time / workers.

    .venv/bin/python benchmarks/bench_member.py [--family power-law] [--seed 3] [--cl 50]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_kernels import member, member_args  # noqa: E402

METHODS = ("trf", "lm")
REPEAT = 2


def main() -> None:
    args = member_args(__doc__)
    for m in METHODS:  # untimed: compile and fill the caches
        member(args.seed, args.cl, args.family, m)
    times: dict[str, list[float]] = {m: [] for m in METHODS}
    rows = {}
    for _ in range(REPEAT):
        for m in METHODS:
            t, rows[m] = member(args.seed, args.cl, args.family, m)
            times[m].append(t)
    print(
        f"member: {args.family} surface, seed {args.seed}, cl {args.cl:g} mm, "
        f"{len(rows['lm'])} cases, 1 core"
    )
    for m in METHODS:
        print(f"  {m:4s} " + "  ".join(f"{t:7.2f} s" for t in times[m]))
    best = {m: min(times[m]) for m in METHODS}
    print(
        f"best member: trf {best['trf']:.2f} s, lm {best['lm']:.2f} s: "
        f"ratio trf / lm {best['trf'] / best['lm']:.2f}"
    )
    for a, b in zip(rows["trf"], rows["lm"]):
        print(
            f"  {a['case']:24s} centre RMS trf {a['rms_centre_nm']:.4f} nm, "
            f"lm {b['rms_centre_nm']:.4f} nm ({b['rms_centre_nm'] / a['rms_centre_nm']:.3f}x)"
        )


if __name__ == "__main__":
    main()
