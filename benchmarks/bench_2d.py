"""Cost of 2-D figuring: per line, per case, and how it grows with map size and resolution.

Prints
- one line's optimisation, old (``_legacy_trajectory``, before issue 9) and new, on every
  ``--step``-th line of case 2, in the same process: time and line RMSD, and the ratio;
- the wall time of case 2 on the full benchmark map (process pool on all cores) and of
  its parts (programming, line optimisation, 2-D prediction);
- programming + prediction time over map sizes (1 mm cells) and cell sizes (300 mm),
  and line optimisation time over the line's grid resolution.

The cost model: lines ``~ (L + 2 margin) / (W/2n)``, per-line optimisation roughly
independent of the grid (the optimiser's forward model uses its own nodes), prediction
``~ lines x cells``.  The machine is shared, so the load average is printed with the
times (CPU time too, which other processes disturb less).

    .venv/bin/python benchmarks/bench_2d.py [--no-case] [--step 4]
"""

import argparse
import os
import resource
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _legacy_trajectory as legacy  # noqa: E402

from vsibf.core import TABLE1  # noqa: E402
from vsibf.maps import random_rough_surface  # noqa: E402
from vsibf.pipeline import PAPER_SURFACE, case_by_name, paper_cases, paper_surface  # noqa: E402
from vsibf.pipeline import case as f2  # noqa: E402
from vsibf.pipeline.linejobs import optimize_line_job, run_line_job  # noqa: E402
from vsibf.prediction.predict import predict_programming  # noqa: E402

#: The beam's largest aperture (Table 1's phi0), mm.
PHI0_MM = TABLE1.limits.phi_max_mm
PAPER_MM = PAPER_SURFACE["length_mm"]


def surface(n, length):
    """The paper's recipe (``PAPER_SURFACE``: RMS, seed) on ``n`` cells over ``length`` mm,
    its correlation length scaled with the part; no PV target (a given PV is not reachable
    from every size's draw)."""
    cl = PAPER_SURFACE["corr_length_mm"] * length / PAPER_MM
    return random_rough_surface(n, length, PAPER_SURFACE["rms_nm"], cl, seed=PAPER_SURFACE["seed"])


def prepared(z, spec, st=None):
    st = f2.FiguringSettings() if st is None else st
    desired, progs, piston = f2.build_programmings(z, spec, st)
    jobs = f2.line_jobs(progs, f2._speeds(progs, spec, st), st)
    return desired, progs, jobs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-case", action="store_true", help="skip the full case-2 run")
    ap.add_argument("--step", type=int, default=4, help="compare every STEP-th line of case 2")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    spec = case_by_name("case 2", paper_cases())

    z = paper_surface()  # the map of notebook 07
    t0 = time.perf_counter()
    desired, progs, jobs = prepared(z, spec)
    t_prog = time.perf_counter() - t0
    rows = []
    for j in jobs[:: args.step]:
        kw = j.kwargs()
        c0, t0 = time.process_time(), time.perf_counter()
        old = legacy.optimize_line(j.s_mm, j.target_etching_time_s, **kw)
        c1, t1 = time.process_time(), time.perf_counter()
        new = optimize_line_job(j.s_mm, j.target_etching_time_s, **kw)
        c2, t2 = time.process_time(), time.perf_counter()
        rows.append((t1 - t0, c1 - c0, old.rmsd_s, t2 - t1, c2 - c1, new.rmsd_s))
    a = np.array(rows)
    print(
        f"case 2 lines (every {args.step}th of {len(jobs)}; {PAPER_MM:g} mm + 2 x "
        f"{spec.margin_mm:g} mm at "
        f"v = {jobs[0].v_scan_mm_s:.3f} mm/s, one core; load average {os.getloadavg()[0]:.2f}):"
    )
    print(
        f"  legacy: mean {a[:, 0].mean():.3f} s wall ({a[:, 1].mean():.3f} s CPU), mean line "
        f"RMSD {a[:, 2].mean():.4f} s"
    )
    print(
        f"  new   : mean {a[:, 3].mean():.3f} s wall ({a[:, 4].mean():.3f} s CPU), mean line "
        f"RMSD {a[:, 5].mean():.4f} s"
    )
    ratio_wall, ratio_cpu = a[:, 0].sum() / a[:, 3].sum(), a[:, 1].sum() / a[:, 4].sum()
    print(
        f"  speed-up {ratio_wall:.1f} x wall, {ratio_cpu:.1f} x CPU (per line min "
        f"{np.min(a[:, 1] / a[:, 4]):.1f} x CPU); new RMSD lower on "
        f"{int(np.sum(a[:, 5] <= a[:, 2]))} of {len(a)} lines, mean "
        f"{100 * (a[:, 5].mean() / a[:, 2].mean() - 1):+.0f} %"
    )
    print(f"case 2: {len(jobs)} lines; programming {t_prog:.2f} s")

    if not args.no_case:
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        c0, t0 = time.process_time(), time.perf_counter()
        res = f2.run_case(z, spec, progress=False)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the pool's workers, reaped
        workers_cpu = after.ru_utime + after.ru_stime - kids.ru_utime - kids.ru_stime
        t0 = time.perf_counter()
        predict_programming(res.programmings[0], res.trajectories[0], PHI0_MM)
        t_pred = time.perf_counter() - t0
        print(
            f"case 2 full run (process pool, {os.cpu_count()} cores): {wall:.1f} s wall "
            f"(parent CPU {time.process_time() - c0:.1f} s, workers' CPU {workers_cpu:.1f} s), "
            f"prediction {t_pred:.2f} s; centre "
            f"RMS {res.row()['rms_centre_nm']:.3f} nm; mean line RMSD "
            f"{np.mean(res.line_rmsd_s):.4f} s; load average {os.getloadavg()[0]:.2f}"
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
            ref = run_line_job(optimize_line_job, jb[len(jb) // 2])
        t0 = time.perf_counter()
        d, pr, jb = prepared(zz, spec)
        predict_programming(pr[0], [ref] * len(pr[0].path.lines), PHI0_MM)
        print(
            f"  {L:4d} mm: {len(jb):3d} lines, {L * L:6d} cells: {time.perf_counter() - t0:.2f} s"
        )

    print("programming + prediction vs cell size (300 mm map, case 2):")
    for n in (300, 150, 100):
        zz = surface(n, PAPER_MM)
        t0 = time.perf_counter()
        d, pr, jb = prepared(zz, spec)
        predict_programming(pr[0], [ref] * len(pr[0].path.lines), PHI0_MM)
        print(f"  {PAPER_MM / n:.0f} mm cells: {time.perf_counter() - t0:.2f} s")

    print("one line's optimisation vs the grid of its target (case 2, middle line):")
    for n in (300, 150, 100):
        zz = surface(n, PAPER_MM)
        d, pr, jb = prepared(zz, spec)
        t0 = time.perf_counter()
        run_line_job(optimize_line_job, jb[len(jb) // 2])
        dt = time.perf_counter() - t0
        print(f"  {PAPER_MM / n:.0f} mm cells ({n} target points): {dt:.2f} s")


if __name__ == "__main__":
    main()
