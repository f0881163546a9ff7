"""Ensemble members on a process pool with and without one BLAS thread per worker.

Runs ``--members`` members (both surface families, notebook 10's five correlation lengths,
seed 0 on; the paper's three cases and the improved row; paper size) on a pool of
``--workers`` processes (default: the available cores), alternately on a plain
``ProcessPoolExecutor`` (each worker's OpenBLAS starts a thread per core) and on
:func:`vsibf.pipeline.default_executor` (one BLAS thread per worker), ``--repeats`` times
each.  Prints each wall time, the ratio of the medians, and whether the rows are the same
bits.  Unlike the other benchmarks it leaves ``OPENBLAS_NUM_THREADS`` alone: the
notebooks do not set it.

    .venv/bin/python benchmarks/bench_pool_threads.py [--members 10] [--repeats 2]
"""

import argparse
import concurrent.futures as cf
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_line_paths import identical  # noqa: E402

from vsibf.judge.ensemble import run_member  # noqa: E402
from vsibf.pipeline import PAPER_SURFACE, cases_named, default_executor  # noqa: E402
from vsibf.pipeline import case as f2  # noqa: E402
from vsibf.pipeline.cases import BEST_IMPROVED  # noqa: E402

LENGTHS_MM = (30.0, 50.0, 75.0, 100.0, 150.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    surface = {k: PAPER_SURFACE[k] for k in ("n_cells", "length_mm", "rms_nm", "pv_nm")}
    specs = cases_named(("case 1", "case 2", "case 3", BEST_IMPROVED))
    settings = f2.FiguringSettings()
    grid = [(f, c) for f in ("gaussian", "power-law") for c in LENGTHS_MM]
    todo = [(*grid[i % len(grid)], i // len(grid)) for i in range(args.members)]
    pools = {
        "plain pool": lambda: cf.ProcessPoolExecutor(max_workers=args.workers),
        "one BLAS thread": lambda: default_executor(args.workers),
    }
    walls: dict[str, list[float]] = {k: [] for k in pools}
    rows: dict[str, list] = {}
    for _ in range(args.repeats):
        for name, make in pools.items():
            ex = make()
            t0 = time.perf_counter()
            futs = [ex.submit(run_member, *m, specs, settings, surface) for m in todo]
            got = [r for f in futs for r in f.result()]
            walls[name].append(time.perf_counter() - t0)
            ex.shutdown()
            rows.setdefault(name, got)
    print(f"{args.members} members on {args.workers} workers, {args.repeats} runs each")
    for name, w in walls.items():
        print(f"  {name:16s} " + "  ".join(f"{x:7.1f} s" for x in w))
    a, b = (statistics.median(walls[k]) for k in pools)
    print(f"  ratio of medians (plain / one thread): {a / b:.2f}")
    print(f"  rows the same bits: {identical(rows['one BLAS thread'], rows['plain pool'])}")


if __name__ == "__main__":
    main()
