"""Cost of one robustness-ensemble member (notebook 10), and what issue 19 added to it.

One member = the paper's three cases and the improved row on one surface (seed 3, 50 mm, the
paper's recipe; ``--family power-law`` for the other family), run serially in this process
with one BLAS thread.  Prints the wall time of each part:

* ``run_cases``: programming, the line optimisations, the prediction (today's member);
* ``member_rows`` without the line-change removal (times, error budget, fine tuning);
* the line-change removal with the beam on (:func:`vsibf.pipeline.process.line_change_removal`);

and the ratio of the new member (all of it) to today's (everything but the line-change
removal).  The ensemble's wall time is about members x member time / workers.

    .venv/bin/python benchmarks/bench_member.py [--family power-law] [--quick]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

from vsibf.judge import ensemble as en  # noqa: E402
from vsibf.pipeline import InlineExecutor, improved_cases, paper_cases  # noqa: E402
from vsibf.pipeline import case as f2  # noqa: E402
from vsibf.pipeline.process import line_change_removal  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="gaussian", choices=("gaussian", "power-law"))
    ap.add_argument("--quick", action="store_true", help="a 96 mm map at 3 mm cells")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    if args.quick:
        kw, margin, centre, it = {"n_cells": 32, "length_mm": 96.0}, 15.0, 72.0, 4
        cl = 16.0
    else:
        kw, margin, centre, it = {}, 30.0, 240.0, None
        cl = 50.0
    settings = f2.FiguringSettings(
        centre_size_mm=centre, **({} if it is None else {"max_iter": it})
    )
    specs = paper_cases(margin) + [
        s for s in improved_cases(margin) if s.name == "deconvolution 2n=2"
    ]
    t0 = time.perf_counter()
    z = en.ensemble_surface(3, cl, family=args.family, **kw)
    t1 = time.perf_counter()
    results = f2.run_cases(z, specs, settings, executor=InlineExecutor(), progress=False)
    t2 = time.perf_counter()
    for r in results:
        line_change_removal(r)
    t3 = time.perf_counter()
    en.member_rows(results, seed=3, corr_length_mm=cl, surface_family=args.family)
    t4 = time.perf_counter()
    # member_rows computes the line-change removal once more; today's rows are the rest.
    rows_today = (t4 - t3) - (t3 - t2)
    today = (t1 - t0) + (t2 - t1) + rows_today
    new = (t1 - t0) + (t2 - t1) + (t4 - t3)
    print(f"member: {args.family} surface, seed 3, cl {cl:g} mm, {len(specs)} cases, 1 core")
    print(f"  surface                 {t1 - t0:8.2f} s")
    print(f"  run_cases               {t2 - t1:8.2f} s")
    print(f"  line-change removal     {t3 - t2:8.2f} s")
    print(f"  rest of member_rows     {rows_today:8.2f} s")
    print(
        f"today's member {today:.1f} s, with the beam-on removal {new:.1f} s: "
        f"ratio {new / today:.3f}"
    )


if __name__ == "__main__":
    main()
