"""Cost of the etching-time evaluation for one line (the optimiser's inner loop).

Prints the time of ``vsibf.core.etching.etching_time`` (banded, truncated kernel) and of a
dense reference (every time sample against every position, no truncation) in the
same process, and their ratio; checks that both agree.  The line crosses the paper's part
(1 mm cells) with Table 1's beam and case 2's removal width.

    .venv/bin/python benchmarks/bench_etching.py
"""

import time

import numpy as np

from vsibf.core import PAPER_PART_MM, TABLE1, etching_time, normalized_removal_1d
from vsibf.pipeline import case_by_name, paper_cases


def best_of(fn, n=7):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


#: Table 1's beam (phi0: the diaphragm's largest aperture, mm) and case 2's removal width
#: ``W = phi2`` (mm).
PHI0_MM = TABLE1.limits.phi_max_mm
PHI2_MM = case_by_name("case 2", paper_cases()).width_mm


def main():
    v = 1.1
    s = np.arange(0.0, PAPER_PART_MM + 0.5, 1.0)  # the paper's part at 1 mm cells
    # The path overruns the part by one phi0 at each end, as a scan line does.
    path_mm = PAPER_PART_MM + 2 * PHI0_MM
    t = np.arange(0.0, path_mm / v, 0.1)  # 0.1 s samples, as optimize_line returns
    c = -PHI0_MM + v * t
    phi = 20 + 12 * np.sin(c / 40.0) ** 2
    tb, Tb = best_of(lambda: etching_time(s, t, c, phi, phi2=PHI2_MM, phi0=PHI0_MM))

    def dense():
        B = normalized_removal_1d(s[None, :], c[:, None], phi[:, None], PHI2_MM, PHI0_MM)
        w = np.gradient(t)
        w[[0, -1]] = np.diff(t)[[0, -1]] / 2
        return w @ B

    td, Td = best_of(dense)
    print(
        f"line: {s.size} positions, {t.size} time samples ({PAPER_PART_MM:g} mm part, "
        f"{path_mm:g} mm path, v = {v} mm/s)"
    )
    print(f"etching_time (banded, cutoff 3 FWHM): {1e3 * tb:8.2f} ms")
    print(f"dense reference (all pairs)          : {1e3 * td:8.2f} ms")
    print(f"speed-up                             : {td / tb:8.1f} x")
    print(f"max relative difference               : {np.max(np.abs(Tb - Td) / Td.max()):.2e}")


if __name__ == "__main__":
    main()
