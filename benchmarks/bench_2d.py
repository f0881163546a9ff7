"""Cost of 2-D figuring: per line, per case, and how it grows with map size and resolution.

Prints
- the wall time of one line optimisation (several lines of case 2, one core);
- the wall time of case 2 on the full benchmark map (process pool on all cores) and of
  its parts (programming, line optimisation, 2-D prediction);
- programming + prediction time over map sizes (1 mm cells) and cell sizes (300 mm),
  and line optimisation time over the line's grid resolution.

The cost model: lines ``~ (L + 2 margin) / (W/2n)``, per-line optimisation roughly
independent of the grid (the optimiser's forward model uses its own nodes), prediction
``~ lines x cells``.  The machine is shared, so times are noisy: run it twice.

    .venv/bin/python benchmarks/bench_2d.py [--no-case]
"""

import argparse
import time
import warnings

import numpy as np

from vsibf import figuring2d as f2
from vsibf.surface import random_rough_surface
from vsibf.trajectory import optimize_line


def surface(n, length, pv_nm=None):
    cl = 50.0 * length / 300.0
    return random_rough_surface(n, length, 12.9, cl, seed=3, pv_nm=pv_nm)


def prepared(z, spec, st=None):
    st = f2.FiguringSettings() if st is None else st
    desired, progs, piston = f2.build_programmings(z, spec, st)
    jobs = f2.line_jobs(progs, f2._speeds(progs, spec, st), st)
    return desired, progs, jobs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-case", action="store_true", help="skip the full case-2 run")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    spec = f2.CaseSpec("case 2", 4, 24.0)

    z = surface(300, 300.0, pv_nm=60.0)  # the benchmark map of notebook 07
    t0 = time.perf_counter()
    desired, progs, jobs = prepared(z, spec)
    t_prog = time.perf_counter() - t0
    times = []
    for j in jobs[10:50:10]:
        t0 = time.perf_counter()
        f2.run_line_job(optimize_line, j)
        times.append(time.perf_counter() - t0)
    print(
        f"per line (case 2, 300 mm + 2 x 30 mm, v = {jobs[0].v_scan_mm_s:.3f} mm/s, one core): "
        f"mean {np.mean(times):.2f} s, min {np.min(times):.2f} s, max {np.max(times):.2f} s over "
        f"{len(times)} lines"
    )
    print(
        f"case 2: {len(jobs)} lines; programming {t_prog:.2f} s; "
        f"line optimisation estimate {len(jobs) * np.mean(times) / 2:.0f} s on 2 cores"
    )

    if not args.no_case:
        t0 = time.perf_counter()
        res = f2.run_case(z, spec, progress=False)
        wall = time.perf_counter() - t0
        t0 = time.perf_counter()
        f2.predict_programming(res.programmings[0], res.trajectories[0], 36.0)
        t_pred = time.perf_counter() - t0
        print(
            f"case 2 full run (process pool): {wall:.1f} s wall ({wall / len(jobs):.2f} s per "
            "line), "
            f"prediction {t_pred:.2f} s; centre RMS {res.row()['rms_centre_nm']:.3f} nm"
        )

    print(
        "\nprogramming + 2-D prediction of already optimised lines vs map size (1 mm cells, case "
        "2):"
    )
    ref = None
    for L in (100, 200, 300):
        zz = surface(L, float(L))
        d, pr, jb = prepared(zz, spec)
        if ref is None:
            ref = f2.run_line_job(optimize_line, jb[len(jb) // 2])
        t0 = time.perf_counter()
        d, pr, jb = prepared(zz, spec)
        f2.predict_programming(pr[0], [ref] * len(pr[0].path.lines), 36.0)
        print(
            f"  {L:4d} mm: {len(jb):3d} lines, {L * L:6d} cells: {time.perf_counter() - t0:.2f} s"
        )

    print("programming + prediction vs cell size (300 mm map, case 2):")
    for n in (300, 150, 100):
        zz = surface(n, 300.0)
        t0 = time.perf_counter()
        d, pr, jb = prepared(zz, spec)
        f2.predict_programming(pr[0], [ref] * len(pr[0].path.lines), 36.0)
        print(f"  {300 / n:.0f} mm cells: {time.perf_counter() - t0:.2f} s")

    print("one line's optimisation vs the grid of its target (case 2, middle line):")
    for n in (300, 150, 100):
        zz = surface(n, 300.0)
        d, pr, jb = prepared(zz, spec)
        t0 = time.perf_counter()
        f2.run_line_job(optimize_line, jb[len(jb) // 2])
        print(f"  {300 / n:.0f} mm cells ({n} target points): {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
