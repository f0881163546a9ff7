"""One 300 mm line: the paper's pattern search, the new default and scipy peers, side by side.

Every method optimises the same :class:`vsibf.line.problem.LineProblem` of each 1-D quality
target (notebook 05's targets, Table 1 limits, eq.-6 speed with r = 0.9); ``legacy`` is
the optimiser as it was before issue 9 (``benchmarks/_legacy_trajectory.py``, 240
pattern-search iterations), timed in the same process, and every time is also given as
a ratio to it.  Peers at the default's evaluation budget: pattern search, Powell,
Nelder-Mead and least squares with scipy's own finite differences (``trf 2-point``); and
scipy's trf with the model's Jacobian, the default until issue 19 (the compiled ``lm`` took
its place).
Times are the best CPU time of ``--repeat`` calls of the whole one-line optimisation
(problem set-up, optimisation, the returned trajectory; single-threaded), with that
call's wall time; ratios use CPU time, which other processes on the shared machine
disturb less than wall time (the load average is printed too).

    .venv/bin/python benchmarks/bench_line.py [--repeat 3]
"""

import argparse
import os
import sys
import time
import warnings
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _legacy_trajectory as legacy  # noqa: E402

from vsibf.core import PAPER_PART_MM, TABLE1  # noqa: E402
from vsibf.line import demo_targets, line_problem, planted_target  # noqa: E402
from vsibf.line import solve as tj  # noqa: E402


def ours(s_mm, target_s, line_kw, **solve_kw):
    """The whole one-line optimisation of today's API: the problem, then the solve."""
    return tj.optimize_line(line_problem(s_mm, target_s, **line_kw), **solve_kw)


def best(fn, repeat):
    """``((cpu_s, wall_s), result)``: the best CPU time (and its call's wall time)."""
    out, best_t = None, (np.inf, np.inf)
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        best_t = min(best_t, (time.process_time() - c0, time.perf_counter() - t0))
    return best_t, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3, help="calls per method (best time)")
    args = ap.parse_args()
    warnings.simplefilter("ignore", tj.UnreachableTargetWarning)
    warnings.simplefilter("ignore", legacy.UnreachableTargetWarning)
    s = np.arange(0.0, PAPER_PART_MM + 0.5, 1.0)  # the paper's part at 1 mm cells
    rows = []
    for name, T in demo_targets(s).items():
        kw = dict(phi2_mm=TABLE1.limits.phi_max_mm)  # the full beam, phi2 = phi0
        if name == "planted_chain":
            _, start, end = planted_target(s)
            kw.update(v_scan_mm_s=1.1, start_mm=start, end_mm=end)
        span = float(np.ptp(T))
        t_leg, r_leg = best(partial(legacy.optimize_line, s, T, **kw), args.repeat)
        t_def, r_def = best(partial(ours, s, T, kw), args.repeat)
        budget = int(r_def.search.n_evals)
        found = [
            ("legacy (before issue 9)", t_leg, r_leg.search.n_evals, r_leg.rmsd_s),
            (f"{tj.DEFAULT_METHOD} (default)", t_def, budget, r_def.rmsd_s),
        ]
        peers = [
            ("trf (default before issue 19)", "trf", {}),
            ("gps (paper, 240 iterations)", "gps", {}),
            ("gps, same budget", "gps", {"max_evals": budget}),
            ("powell, same budget", "powell", {"max_evals": budget}),
            ("nelder-mead, same budget", "nelder-mead", {"max_evals": budget}),
            ("trf 2-point, same budget", "trf", {"max_evals": budget, "jacobian": "2-point"}),
        ]
        for label, method, opts in peers:
            t, r = best(partial(ours, s, T, kw, method=method, options=opts), 1)
            found.append((label, t, r.search.n_evals, r.rmsd_s))
        rows += [(name, *f, span, t_leg) for f in found]
    print(
        f"one {PAPER_PART_MM:g} mm line, Table 1 limits, v_scan from eq. 6 (r = 0.9); "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    head = f"{'target':14s} {'method':30s} {'CPU (s)':>8s} {'wall (s)':>8s} {'x faster':>9s} "
    print(head + f"{'evals':>7s} {'RMSD (s)':>9s} {'% range':>8s}")
    for name, label, (cpu, wall), ev, rmsd, span, (cpu_leg, _) in rows:
        print(
            f"{name:14s} {label:30s} {cpu:8.3f} {wall:8.3f} {cpu_leg / cpu:9.1f} {ev:7d} "
            f"{rmsd:9.4f} {100 * rmsd / span:8.3f}"
        )
    d = [r for r in rows if r[1].endswith("(default)")]
    g = [r for r in rows if r[1].startswith("legacy")]
    ratio = [b[2][0] / a[2][0] for a, b in zip(d, g)]
    print(
        f"\ndefault vs legacy (CPU time): speed-up per line min {min(ratio):.1f} x, total "
        f"{sum(b[2][0] for b in g) / sum(a[2][0] for a in d):.1f} x; RMSD lower on "
        f"{sum(a[4] <= b[4] for a, b in zip(d, g))} of {len(d)} targets"
    )


if __name__ == "__main__":
    main()
