"""Cost of optimising one 300 mm line with 240 pattern-search iterations (Table 1).

Prints wall time per line (one core), evaluations per second, and, in the same
process, the cost of one objective evaluation through the incremental forward model
against a full recomputation with ``vsibf.etching.etching_time`` (the ratio is what
the incremental model buys).

    .venv/bin/python benchmarks/bench_line.py
"""

import time
import warnings

import numpy as np

import vsibf.trajectory as tj
from vsibf.etching import etching_time
from vsibf.targets import demo_targets


def main():
    warnings.simplefilter("ignore", tj.UnreachableTargetWarning)
    s = np.arange(0.0, 300.5, 1.0)
    rows = []
    for name, T in demo_targets(s).items():
        if name == "planted_chain":
            continue
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            tr = tj.optimize_line(s, T, phi2_mm=36.0, max_iter=240)
            best = min(best, time.perf_counter() - t0)
        rows.append((name, best, tr.search.n_iter, tr.search.n_evals, 100 * tr.relative_rmsd))
    print("one 300 mm line, 240 iterations max (Table 1 limits, v_scan from eq. 6, r = 0.9):")
    print(
        f"{'target':15s} {'time (s)':>9s} {'iters':>6s} {'evals':>7s} {'evals/s':>9s} "
        f"{'RMSD % range':>13s}"
    )
    for name, sec, it, ev, rel in rows:
        print(f"{name:15s} {sec:9.3f} {it:6d} {ev:7d} {ev / sec:9.0f} {rel:13.2f}")

    # Incremental model vs full recomputation, per evaluation (same process).
    captured = {}
    orig = tj._LineModel

    class Spy(orig):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            captured["m"] = self

    tj._LineModel = Spy
    try:
        tr = tj.optimize_line(s, demo_targets(s)["fig5_demo"], phi2_mm=36.0, max_iter=240)
    finally:
        tj._LineModel = orig
    model = captured["m"]
    x = tr.search.x.copy()
    rng = np.random.default_rng(0)
    n = 400
    steps = rng.integers(0, x.size, n)
    model(x)
    t0 = time.perf_counter()
    for j in steps:
        y = x.copy()
        y[j] += 1e-3 * (1 if j % 2 else -1)
        model(y)
        model.cache.clear()  # count real work, not cache hits
    t_inc = (time.perf_counter() - t0) / n
    A, p, q, div_t = model.split(x)
    t0 = time.perf_counter()
    for _ in range(20):
        etching_time(s, tr.t_s, tr.center_mm, tr.phi1_mm, phi2=36.0, phi0=36.0)
    t_full = (time.perf_counter() - t0) / 20
    print(
        f"\nper evaluation: incremental model {1e6 * t_inc:.0f} us, full etching_time "
        f"{1e6 * t_full:.0f} us "
        f"(ratio {t_full / t_inc:.1f} x)"
    )


if __name__ == "__main__":
    main()
