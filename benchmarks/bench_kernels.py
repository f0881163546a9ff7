"""The compiled kernels against the numpy code they replaced: one ensemble member, same process.

A member of notebook 10's ensemble (the paper's three cases and the improved row on one
surface, paper size, one core, the line solver trf) is run twice: with today's compiled
kernels (:mod:`vsibf.core.kernels`, the numba ufuncs of :mod:`vsibf.core.motion`, the compiled
:meth:`vsibf.line.LineProblem.moves`, and the fast paths of
``benchmarks/bench_line_paths.py``) and with the numpy code of fa29521
(``benchmarks/_legacy_numpy_kernels.py`` and ``benchmarks/_legacy_line_paths.py``,
swapped in).  Prints both wall times, their
ratio and the largest relative difference of the member's rows (the optimiser amplifies
round-off: the kinematics are bit for bit the same, the Gaussian sums are not).

    .venv/bin/python benchmarks/bench_kernels.py [--family power-law] [--seed 3] [--cl 50]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _legacy_line_paths as legacy_paths  # noqa: E402
import _legacy_numpy_kernels as legacy  # noqa: E402
from _compare import largest_relative_change  # noqa: E402

from vsibf.judge import ensemble as en  # noqa: E402
from vsibf.pipeline import InlineExecutor, improved_cases, paper_cases  # noqa: E402
from vsibf.pipeline import case as f2  # noqa: E402


def member(seed: int, cl: float, family: str, method: str = "trf"):
    """``(wall s, rows)`` of one member with line solver ``method`` (default: trf, whose
    paths the legacy modules replace; the compiled ``"lm"`` calls the kernels directly)."""
    specs = paper_cases() + [s for s in improved_cases() if s.name == "deconvolution 2n=2"]
    settings = f2.FiguringSettings(optimizer_options={"method": method})
    z = en.ensemble_surface(seed, cl, family=family)
    t0 = time.perf_counter()
    results = f2.run_cases(z, specs, settings, executor=InlineExecutor(), progress=False)
    rows = en.member_rows(results, seed=seed, corr_length_mm=cl, surface_family=family)
    return time.perf_counter() - t0, rows


def member_args(doc: str) -> argparse.Namespace:
    """``--family``, ``--seed``, ``--cl`` of a one-member benchmark (warnings silenced)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--family", default="gaussian", choices=("gaussian", "power-law"))
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--cl", type=float, default=50.0, help="correlation length, mm")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    return args


def main() -> None:
    args = member_args(__doc__)
    # Compile (or load from numba's cache) before timing: a one-off cost per process.
    member(args.seed, args.cl, args.family)
    t_new, rows_new = member(args.seed, args.cl, args.family)
    # fa29521 also predates the fast paths of benchmarks/_legacy_line_paths.py (today's
    # least_squares model would bypass the numpy sums): both references go in.
    restore_paths = legacy_paths.install()
    restore = legacy.install()
    try:
        t_old, rows_old = member(args.seed, args.cl, args.family)
    finally:
        restore()
        restore_paths()
    print(f"member: {args.family}, seed {args.seed}, cl {args.cl:g} mm, 4 cases, 1 core")
    print(f"  fa29521 (numpy kernels)  {t_old:8.2f} s")
    print(f"  today (compiled, fast)   {t_new:8.2f} s")
    print(f"  ratio                    {t_old / t_new:8.2f}")
    change = largest_relative_change(rows_new, rows_old, label="case")
    print(f"  largest relative change of a row value: {change}")


if __name__ == "__main__":
    main()
