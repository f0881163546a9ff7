"""Cost of the etching-time evaluation for one 300 mm line (the optimiser's inner loop).

Prints the time of ``vsibf.core.etching.etching_time`` (banded, truncated kernel) and of a
dense reference (every time sample against every position, no truncation) in the
same process, and their ratio; checks that both agree.

    .venv/bin/python benchmarks/bench_etching.py
"""

import time

import numpy as np

from vsibf.core import etching_time, normalized_removal_1d


def best_of(fn, n=7):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def main():
    v = 1.1
    s = np.arange(0.0, 300.5, 1.0)
    t = np.arange(0.0, 372.0 / v, 0.1)  # 0.1 s samples, as optimize_line returns
    c = -36.0 + v * t
    phi = 20 + 12 * np.sin(c / 40.0) ** 2
    tb, Tb = best_of(lambda: etching_time(s, t, c, phi, phi2=24.0, phi0=36.0))

    def dense():
        B = normalized_removal_1d(s[None, :], c[:, None], phi[:, None], 24.0, 36.0)
        w = np.gradient(t)
        w[[0, -1]] = np.diff(t)[[0, -1]] / 2
        return w @ B

    td, Td = best_of(dense)
    print(
        f"line: {s.size} positions, {t.size} time samples (300 mm part, 372 mm path, v = {v} mm/s)"
    )
    print(f"etching_time (banded, cutoff 3 FWHM): {1e3 * tb:8.2f} ms")
    print(f"dense reference (all pairs)          : {1e3 * td:8.2f} ms")
    print(f"speed-up                             : {td / tb:8.1f} x")
    print(f"max relative difference               : {np.max(np.abs(Tb - Td) / Td.max()):.2e}")


if __name__ == "__main__":
    main()
