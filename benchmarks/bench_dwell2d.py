"""Conventional 2-D dwell-time solvers on the UDO-like strip, and their realisation by stages.

The anchor (Wang et al., Opt. Express 29, 38737, 2021, UDO): a simulated 6.32 nm -> 0.20 nm
RMS on a 92.3 x 15.7 mm X-ray mirror with a 4 mm FWHM IBF beam (peak about 8.1 nm/s).
Our strip has the same size and RMS: :func:`vsibf.conventional.dwell2d.rough_strip` (a crop
of the RSG surface of :mod:`vsibf.maps.surface`), 0.5 mm cells (8 per FWHM), correlation
length 4 mm = one beam FWHM.  Why 4 mm: a Gaussian-correlated map's spectrum falls as
``exp(-k^2 cl^2/8)`` and the beam's as ``exp(-k^2 sigma^2/2)``, so an exact dwell exists
only for ``cl > 2 sigma = 0.85 FWHM`` (3.4 mm); 1 FWHM is the hardest round value above
that limit, harder relative to its beam than the paper's own map (50 mm for a 36 mm
spot, 1.39 FWHM).  Part 2 shows how the result moves with ``cl``.

Prints (ratios against the default method, ``tikhonov``, run in the same process):

1. the solvers over seeds: wall time, residual RMS/PV on the CA, its edge band (one FWHM)
   and interior, total dwell, piston (mean and spread over the seeds);
2. sensitivity on seed 1: dwell pitch, extension, ``eps``, cell size, correlation length,
   and ``scipy.optimize.lsq_linear`` (TRF) as the bounded solver, measured and rejected;
3. the stage realisation on seed 1: realised residual and real process time for stages
   from fast to slow and dwell floors (``min_dwell_s``), with the peaks of speed and
   acceleration against the limits.

BLAS threads are set to 1 (unless set by the caller): the solvers' vectors are a few
thousand long, where OpenBLAS threads only contend for the machine's cores (measured
here: a 23 000-element norm 130 us with the default threads on a loaded 2-core machine,
3 us with one).

    .venv/bin/python benchmarks/bench_dwell2d.py [--seeds 5] [--quick]
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy.optimize import lsq_linear  # noqa: E402
from scipy.sparse.linalg import LinearOperator  # noqa: E402

from vsibf.conventional import (  # noqa: E402
    DwellClippedWarning,
    StageLimits,  # noqa: E402
    dwell_time_2d,
    realise_raster,
    removal_operator,
    residual_metrics,
    rough_strip,
)

SIZE_MM = (92.3, 15.7)
RMS_NM = 6.32
FWHM_MM = 4.0
PEAK_NM_S = 8.1
CELL_MM = 0.5
CORR_MM = 4.0
ANCHOR_NM = 0.20

METHODS = {
    "tikhonov": {"method": "tikhonov"},
    "tikhonov, bounded (L-BFGS-B)": {"method": "tikhonov", "bounded": True},
    "rifta": {"method": "rifta"},
    "rl (1000 it)": {"method": "rl"},
}


def strip(seed, cell=CELL_MM, cl=CORR_MM):
    return rough_strip(SIZE_MM, cell, RMS_NM, cl, seed)


def solve(z, **kw):
    t0 = time.perf_counter()
    sol = dwell_time_2d(z, fwhm_mm=FWHM_MM, peak_rate_nm_s=PEAK_NM_S, **kw)
    return sol, time.perf_counter() - t0


def row(label, sol, wall):
    m = sol.metrics()
    return {
        "method": label,
        "time_s": wall,
        "rms_ca_nm": m["rms_ca_nm"],
        "pv_ca_nm": m["pv_ca_nm"],
        "rms_edge_nm": m["rms_edge_nm"],
        "pv_edge_nm": m["pv_edge_nm"],
        "rms_int_nm": m["rms_interior_nm"],
        "pv_int_nm": m["pv_interior_nm"],
        "dwell_min": m["total_dwell_s"] / 60.0,
        "piston_nm": m["piston_nm"],
    }


def lsq_linear_trf(z, max_iter):
    """The bounded problem of method='tikhonov' solved by scipy.optimize.lsq_linear (TRF)."""
    base, _ = solve(z)
    op = removal_operator(z, fwhm_mm=FWHM_MM, peak_rate_nm_s=PEAK_NM_S)
    lam = base.info["lambda"]
    n, m = op.n_unknowns, op.n_rows
    zc = z.transpose("x1", "x2").values[op.ca]
    sc = base.info["sigma_max"]  # piston column scaled like the removal matrix
    A = LinearOperator(
        (m + n, n + 1),
        matvec=lambda v: np.r_[op.matvec(v[:n]) - sc * v[n], lam * v[:n]],
        rmatvec=lambda u: np.r_[op.rmatvec(u[:m]) + lam * u[m:], -sc * u[:m].sum()],
        dtype=float,
    )
    t0 = time.perf_counter()
    res = lsq_linear(
        A,
        np.r_[zc, np.zeros(n)],
        bounds=(np.r_[np.zeros(n), -np.inf], np.inf),
        method="trf",
        lsq_solver="lsmr",
        lsmr_tol="auto",
        max_iter=max_iter,
    )
    wall = time.perf_counter() - t0
    t, p = res.x[:n], res.x[n] * sc
    resid = np.where(op.ca, z.transpose("x1", "x2").values + p - op.apply(op.scatter(t)), np.nan)
    met = residual_metrics(base.residual_nm.copy(data=resid), base.edge)
    return {
        "method": f"lsq_linear trf ({res.nit} it)",
        "time_s": wall,
        "rms_ca_nm": met["rms_ca_nm"],
        "pv_ca_nm": met["pv_ca_nm"],
        "rms_edge_nm": met["rms_edge_nm"],
        "pv_edge_nm": met["pv_edge_nm"],
        "rms_int_nm": met["rms_interior_nm"],
        "pv_int_nm": met["pv_interior_nm"],
        "dwell_min": float(t.sum()) / 60.0,
        "piston_nm": p,
    }


def show(df, ref="tikhonov"):
    out = df.copy()
    r = out[out["method"] == ref].iloc[0]
    out["time_x"] = out["time_s"] / r["time_s"]
    out["rms_x"] = out["rms_ca_nm"] / r["rms_ca_nm"]
    out["dwell_x"] = out["dwell_min"] / r["dwell_min"]
    print(out.to_markdown(index=False, floatfmt=".4g"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5, help="number of strips (seeds 1..N)")
    ap.add_argument("--quick", action="store_true", help="2 seeds, fewer sensitivity rows")
    args = ap.parse_args()
    # The clip warning of the short-extension row is the point of that row.
    warnings.simplefilter("ignore", DwellClippedWarning)
    seeds = list(range(1, (2 if args.quick else args.seeds) + 1))
    print(
        f"UDO-like strip {SIZE_MM[0]} x {SIZE_MM[1]} mm, {RMS_NM} nm RMS, cl {CORR_MM} mm, "
        f"{CELL_MM} mm cells; spot {FWHM_MM} mm FWHM, {PEAK_NM_S} nm/s; anchor {ANCHOR_NM} nm"
    )

    # 1. Solvers over seeds.
    rows = []
    for seed in seeds:
        z = strip(seed)
        for label, kw in METHODS.items():
            sol, wall = solve(z, **kw)
            rows.append({"seed": seed, **row(label, sol, wall)})
    per = pd.DataFrame(rows)
    print(f"\n## 1. Solvers, seeds {seeds[0]}..{seeds[-1]} (mean over seeds)\n")
    mean = per.drop(columns="seed").groupby("method", sort=False).mean().reset_index()
    show(mean)
    print("\nspread over seeds (min - max):\n")
    spread = per.groupby("method", sort=False).agg(
        rms_ca_min=("rms_ca_nm", "min"),
        rms_ca_max=("rms_ca_nm", "max"),
        pv_ca_max=("pv_ca_nm", "max"),
        pv_edge_max=("pv_edge_nm", "max"),
        time_s_max=("time_s", "max"),
    )
    print(spread.reset_index().to_markdown(index=False, floatfmt=".4g"))
    best = per[per["method"] == "tikhonov"]
    print(
        f"\ntikhonov vs the {ANCHOR_NM} nm anchor: worst seed {best['rms_ca_nm'].max():.4f} nm RMS "
        f"(PV {best['pv_ca_nm'].max():.3f} nm), slowest {best['time_s'].max():.1f} s; "
        f"all seeds <= anchor: {bool((best['rms_ca_nm'] <= ANCHOR_NM).all())}"
    )

    # 2. Sensitivity on seed 1.
    z = strip(1)
    sens = []
    ref, wall = solve(z)
    sens.append(row("tikhonov", ref, wall))
    variants = [
        ("dwell pitch 0.5 mm", z, {"dwell_pitch_mm": 0.5}),
        ("extension 2 mm (clip warned)", z, {"extension_mm": 2.0}),
        ("extension 2 mm, bounded", z, {"extension_mm": 2.0, "bounded": True}),
        ("extension 8 mm", z, {"extension_mm": 8.0}),
        ("eps 1e-2", z, {"eps": 1e-2}),
        ("eps 1e-4", z, {"eps": 1e-4}),
        ("spot model point", z, {"spot_model": "point"}),
    ]
    if not args.quick:
        variants += [
            ("cells 0.25 mm (other field)", strip(1, cell=0.25), {}),
            ("cl 3.4 mm = 2 sigma", strip(1, cl=3.4), {}),
            ("cl 5.6 mm (paper's 1.39 FWHM)", strip(1, cl=5.6), {}),
            ("cl 8 mm", strip(1, cl=8.0), {}),
        ]
    for label, zz, kw in variants:
        sol, wall = solve(zz, **kw)
        sens.append(row(label, sol, wall))
    sens.append(lsq_linear_trf(z, 1000))
    print("\n## 2. Sensitivity (seed 1; 'tikhonov' is the default)\n")
    show(pd.DataFrame(sens))

    # 3. Stage realisation on seed 1.
    stages = [
        StageLimits(1e4, math.inf),
        StageLimits(200.0, 20.0),
        StageLimits(20.0, 2.0),
        StageLimits(5.0, 0.5),
    ]
    floors = (0.0, 0.05, 0.2) if args.quick else (0.0, 0.05, 0.1, 0.2, 0.4)
    real_rows = []
    cache = {}
    for bounded in (False, True):
        for floor in floors:
            for lim in stages:
                t_min = max(1.0 / lim.v_max_mm_s, floor)  # 1 mm dwell pitch
                if (bounded, t_min) not in cache:
                    cache[bounded, t_min] = solve(z, bounded=bounded, min_dwell_s=t_min)[0]
                sol = cache[bounded, t_min]
                t0 = time.perf_counter()
                r = realise_raster(sol, lim)
                wall = time.perf_counter() - t0
                m = r.metrics()
                real_rows.append(
                    {
                        "dwell": "tikhonov" + (", bounded" if bounded else ""),
                        "floor_s": floor,
                        "v_max": lim.v_max_mm_s,
                        "a_max": lim.a_max_mm_s2,
                        "ideal_rms_nm": sol.rms_ca_nm,
                        "rms_ca_nm": m["rms_ca_nm"],
                        "pv_ca_nm": m["pv_ca_nm"],
                        "rms_edge_nm": m["rms_edge_nm"],
                        "dwell_min": sol.total_dwell_s / 60,
                        "process_min": m["process_time_s"] / 60,
                        "turn_min": m["turnaround_time_s"] / 60,
                        "v_peak": r.v_peak_mm_s,
                        "a_peak": r.a_peak_mm_s2,
                        "ok": r.respects_limits,
                        "realise_s": wall,
                    }
                )
    print("\n## 3. Realisation by a stage (seed 1, serpentine raster, beam on in turnarounds)\n")
    print(pd.DataFrame(real_rows).to_markdown(index=False, floatfmt=".4g"))


if __name__ == "__main__":
    main()
