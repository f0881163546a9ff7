"""Where a head-to-head map's time goes, and a pool of maps against maps in turn (notebook 12).

For ``--maps`` maps of the paper's recipe (seeds 3, 0, ...; notebook 12's cases, stages and
dwell floors) prints, per map, the variable-spot side (both cases, lines in this process)
and the conventional side (the dwell solves and the stages' realisations), then the wall
time of all maps through :func:`vsibf.judge.head_to_head` with maps in turn (each map's
lines on a pool of the cores: how notebook 12 ran before) and with a pool of maps, their
ratio, and whether the rows agree to the bit.

    .venv/bin/python benchmarks/bench_headtohead.py [--maps 2]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import pandas as pd  # noqa: E402

from vsibf.conventional import StageLimits  # noqa: E402
from vsibf.core import PAPER_MACHINE  # noqa: E402
from vsibf.judge import ensemble_surface, head_to_head, surface_rows, variable_spot_rows  # noqa: E402
from vsibf.judge.headtohead import COLUMNS, conventional_side  # noqa: E402
from vsibf.pipeline import (  # noqa: E402
    PAPER_SURFACE,
    InlineExecutor,
    cases_named,
    default_executor,
)
from vsibf.pipeline import case as f2  # noqa: E402

STAGES = [StageLimits(v, a) for v, a in ((2.0, 0.2), (20.0, 2.0), (200.0, 20.0))]
FLOORS = [0.0, 0.1, 0.2, 0.4]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=2)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    st = f2.FiguringSettings.for_machine(PAPER_MACHINE)
    specs = cases_named(("case 2", "improved"))
    seeds = [3, 0, 1, 2, 4, 5][: args.maps]
    maps = [
        (f"seed {s}", ensemble_surface(s, PAPER_SURFACE["corr_length_mm"]), specs, st)
        for s in seeds
    ]
    print(f"{len(maps)} maps (paper recipe, {len(specs)} cases, {len(STAGES)} stages)")
    kw = {"dwell_floors_s": FLOORS}
    for label, z, sp, settings in maps:
        t0 = time.perf_counter()
        res = f2.run_cases(z, sp, settings, executor=InlineExecutor(), progress=False)
        for r in res:
            variable_spot_rows(r, STAGES, surface=label)
        t1 = time.perf_counter()
        conventional_side(label, res[0].desired, sp[0].width_mm, settings, STAGES, **kw)
        t2 = time.perf_counter()
        print(f"  {label}: variable spot {t1 - t0:6.1f} s, conventional {t2 - t1:6.1f} s (1 core)")
    t0 = time.perf_counter()
    rows = []
    for m in maps:  # maps in turn, each map's lines on a pool (notebook 12 before issue 19)
        ex = default_executor()
        try:
            rows += surface_rows(*m, STAGES, line_executor=ex, **kw)
        finally:
            ex.shutdown()
    turn = pd.DataFrame(rows)[list(COLUMNS)]
    t1 = time.perf_counter()
    ex = default_executor()
    try:
        pooled = head_to_head(maps, STAGES, executor=ex, **kw)
    finally:
        ex.shutdown()
    t2 = time.perf_counter()
    print(f"  maps in turn (pool of lines) {t1 - t0:7.1f} s")
    print(f"  pool of maps                 {t2 - t1:7.1f} s")
    print(f"  ratio: {(t1 - t0) / (t2 - t1):.2f}")
    pd.testing.assert_frame_equal(pooled, turn, check_exact=True)
    print("  rows identical to the bit: yes")


if __name__ == "__main__":
    main()
