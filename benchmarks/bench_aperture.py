"""Programming a round clear aperture: extension methods and deconvolution weights.

A 50 x 50 mm grid at 0.5 mm, a 48 mm disc, removal width W = 8 mm, 2n = 2, margin 8 mm,
random rough desired maps (RMS 10 nm, correlation length 16 mm, piston 5 nm), four
seeds.  For every method it prints the RMSD (nm, over the disc's cells, mean +- std over
the seeds) of the desired map and

- ``belt``: the programmed map of the paper (mean of the belt-like surfaces);
- ``superposed``: the lines' Gaussian cross-profiles with the programmed times;
- ``smoothed``: the same after smoothing each line's times along ``x1`` with a Gaussian
  of FWHM W, a proxy for what a beam that wide can follow along the line (what the
  extension past the edge is for).

``square`` programs the full map (no mask) and is measured on the same disc cells.

    .venv/bin/python benchmarks/bench_aperture.py [--seeds 4]
"""

import argparse

import numpy as np
from scipy import ndimage

from vsibf.maps import circular_mask, random_rough_surface
from vsibf.programming import scan as pg

W, N, L, MARGIN = 8.0, 100, 50.0, 8.0


def rmsds(progs, depth, ap):
    out = [np.asarray(pg.programmed_map(progs).values)]
    for smooth in (False, True):
        maps = []
        for p in progs:
            x1, x2 = pg.map_coords(p.depth)
            T = p.target_etching_time_s.values
            if smooth:
                T = ndimage.gaussian_filter1d(
                    T, W / 2.3548 / float(x1[1] - x1[0]), axis=1, mode="nearest"
                )
            m = pg.make_map(pg.superpose_lines(T, x2, p.path, p.r_etch_nm_s), x1, x2, "m")
            maps.append((pg.unrotate_quarter(m) if p.rotated else m).values)
        out.append(sum(maps))
    return [float(np.sqrt(np.mean((depth.values - m)[ap] ** 2))) for m in out]


def main() -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap_.add_argument("--seeds", type=int, default=4)
    args = ap_.parse_args()
    res: dict = {}
    for seed in range(args.seeds):
        z = random_rough_surface(N, L, 10.0, 16.0, seed=seed)
        ap = circular_mask(z.x1.values, z.x2.values, 48.0)
        d = z - float(z.min()) + 5.0
        dm = d.where(pg.make_map(ap, d.x1, d.x2, "a").astype(bool))
        for crossed in (False, True):
            kw = {"crossed": crossed, "margin_mm": MARGIN}
            runs = {
                "square belt": pg.program(d, W, 2, **kw),
                "square deconvolution": pg.program(d, W, 2, method="deconvolution", **kw),
            }
            for ext in ("zero", "nearest", "gerchberg"):
                runs[f"{ext} belt"] = pg.program(dm, W, 2, extension=ext, **kw)
                for w in (0.0, 0.1, 1.0):
                    runs[f"{ext} deconvolution w={w:g}"] = pg.program(
                        dm, W, 2, extension=ext, method="deconvolution", outside_weight=w, **kw
                    )
            for name, progs in runs.items():
                res.setdefault((name, crossed), []).append(rmsds(progs, d, ap))
    print(f"{'method':30s} {'crossed':7s} {'belt':>14s} {'superposed':>14s} {'smoothed':>14s}")
    for (name, crossed), v in res.items():
        v = np.array(v)
        cols = "".join(f"  {a:6.3f}+-{b:5.3f}" for a, b in zip(v.mean(0), v.std(0)))
        print(f"{name:30s} {crossed!s:7s}{cols}")


if __name__ == "__main__":
    main()
