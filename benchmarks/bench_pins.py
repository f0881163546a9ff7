"""What the floating-point pins (:mod:`vsibf.platform_pins`) cost in time.

The pins are process-wide (they act when numpy loads), so each setting runs a fixed
workload in a fresh subprocess: case 2 on a 2 mm grid, its 61 lines on the process pool
(the hot path of notebooks 07 and 10), a 2-D conventional dwell solve (sparse LSMR and FFTs,
notebook 12), and a 600 x 600 matrix product (BLAS).  Settings, alternated over
``--repeats`` rounds so that load drifts hit them alike:

- ``pinned``: every pin (what the runner and the tests use);
- ``unpinned``: none (the machine's own kernels and thread counts);
- one row per pin left out (``no <name>``).

Prints the median CPU and wall time of each part per setting and the ratio to
``unpinned``.  Usage: ``python benchmarks/bench_pins.py [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from vsibf.platform_pins import pinned_values

WORKLOAD = r"""
import json, time
import numpy as np

def timed(f):
    c, w = time.process_time(), time.perf_counter()
    f()
    return time.process_time() - c, time.perf_counter() - w

from vsibf.core import TABLE1
from vsibf.pipeline import case_by_name, paper_cases, paper_surface
from vsibf.pipeline import case as f2
from vsibf.conventional import dwell_time_2d, rough_strip

surface = paper_surface(n_cells=150)  # the paper's recipe on a 2 mm grid
settings = f2.FiguringSettings(limits=TABLE1.limits)
spec = case_by_name("case 2", paper_cases())

def lines():
    # case 2 on a 2 mm grid: programming, 61 line optimisations on the process pool
    f2.run_case(surface, spec, settings, progress=False)

strip = rough_strip((92.3, 15.7), 0.5, 6.32, 4.0, seed=0)
def dwell():
    dwell_time_2d(strip, fwhm_mm=4.0, peak_rate_nm_s=8.1)

a = np.random.default_rng(0).standard_normal((600, 600))
def blas():
    for _ in range(20):
        a @ a

print(json.dumps({"lines": timed(lines), "dwell2d": timed(dwell), "blas": timed(blas)}))
"""


def settings() -> dict[str, dict[str, str]]:
    pins = pinned_values()
    out = {"pinned": dict(pins), "unpinned": {}}
    for name in pins:
        if name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            continue  # no OpenMP/MKL in numpy's or scipy's wheels: same as the thread pin
        out[f"no {name}"] = {k: v for k, v in pins.items() if k != name}
    return out


def run(env_pins: dict[str, str]) -> dict[str, tuple[float, float]]:
    env = {k: v for k, v in os.environ.items() if k not in pinned_values()}
    env.update(env_pins)
    out = subprocess.run(
        [sys.executable, "-c", WORKLOAD], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cases = settings()
    times: dict[str, list[dict]] = {k: [] for k in cases}
    for _ in range(args.repeats):
        for name, pins in cases.items():
            times[name].append(run(pins))
    parts = ("lines", "dwell2d", "blas")
    med = {
        name: {p: [statistics.median(r[p][i] for r in rs) for i in (0, 1)] for p in parts}
        for name, rs in times.items()
    }
    ref = med["unpinned"]
    print(f"median of {args.repeats} runs; CPU s (this process) / wall s; ratio: wall / unpinned")
    print(f"{'setting':34s}" + "".join(f"{p:>28s}" for p in parts))
    for name in cases:
        cells = [
            f"{med[name][p][0]:7.2f} /{med[name][p][1]:6.2f} ({med[name][p][1] / ref[p][1]:4.2f}x)"
            for p in parts
        ]
        print(f"{name:34s}" + "".join(f"{c:>28s}" for c in cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
