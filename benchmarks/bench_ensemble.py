"""Wall time of ensemble members on two cores: a pool of members against a pool of lines.

Runs the same ``--members`` members (Gaussian family, 50 mm, seeds 0, 1, ...; the paper's
three cases and the improved row; notebook 10's settings) twice through
:func:`vsibf.judge.run_ensemble`, in this process, each into its own scratch log:

* ``lines``: members one after another, every member's lines on a process pool on the
  available cores (how the ensemble ran before issue 19's member pool; still what
  ``executor=None`` does);
* ``members``: whole members on a process pool of ``--workers`` processes (default: the
  available cores), each member's lines in its worker.

Prints both wall times, per member, and their ratio, and checks that the rows agree to the
bit.

    .venv/bin/python benchmarks/bench_ensemble.py [--members 4] [--workers 2] [--quick]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import pandas as pd  # noqa: E402

from vsibf.compendium.manifest import entry  # noqa: E402
from vsibf.judge import run_ensemble  # noqa: E402
from vsibf.pipeline import (  # noqa: E402
    PAPER_SURFACE,
    cases_named,
    default_executor,
)
from vsibf.pipeline import case as f2  # noqa: E402
from vsibf.pipeline.cases import BEST_IMPROVED  # noqa: E402
from vsibf.programming import DEFAULT_MARGIN_MM  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=4)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument(
        "--quick", action="store_true", help="notebook 10's quick run (a 96 mm map at 3 mm cells)"
    )
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    surface = {k: PAPER_SURFACE[k] for k in ("n_cells", "length_mm", "rms_nm", "pv_nm")}
    if args.quick:
        # Notebook 10's quick run (the manifest's configuration, not a copy of it).
        q = entry("10_robustness").quick
        surface.update(n_cells=q["n_cells"], length_mm=q["length_mm"])
        margin, centre, cl = q["margin_mm"], q["centre_size_mm"], q["reference_corr_length_mm"]
    else:
        margin, centre, cl = DEFAULT_MARGIN_MM, None, 50.0  # None: the map's own centre
    specs = cases_named(("case 1", "case 2", "case 3", BEST_IMPROVED), margin)
    settings = f2.FiguringSettings(centre_size_mm=centre)
    seeds = list(range(args.members))
    times, rows = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for how in ("lines", "members"):
            # "lines": no executor, so every member's run_cases uses its own pool of lines.
            ex = default_executor(args.workers) if how == "members" else None
            t0 = time.perf_counter()
            try:
                rows[how] = run_ensemble(
                    seeds,
                    [cl],
                    specs,
                    settings,
                    log_path=Path(tmp) / f"{how}.csv",
                    surface_kwargs=surface,
                    executor=ex,
                    progress=None,
                )
            finally:
                if ex is not None:
                    ex.shutdown()
            times[how] = time.perf_counter() - t0
    n = len(seeds)
    cores = len(os.sched_getaffinity(0))
    print(f"{n} members (gaussian, cl {cl:g} mm, {len(specs)} cases), {cores} cores")
    for how, t in times.items():
        print(f"  pool of {how:8s} {t:8.1f} s   {t / n:6.1f} s per member")
    print(f"  ratio lines / members: {times['lines'] / times['members']:.2f}")
    pd.testing.assert_frame_equal(rows["members"], rows["lines"], check_exact=True)
    print("  rows identical to the bit: yes")


if __name__ == "__main__":
    main()
