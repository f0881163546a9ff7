"""Measure how far the optimiser's tables move under the kernels other machines use.

Runs notebooks 05-08 (the 1-D and 2-D optimisations, the etch-rate tuning) into temporary
folders, once pinned (``vsibf.platform_pins``) and once under each variant below, which is
what another x86-64 machine or another thread count would run:

- ``sandybridge``: ``OPENBLAS_CORETYPE=Sandybridge`` (AVX kernels, no FMA);
- ``npy_sse``: numpy without its AVX2 loops (``NPY_DISABLE_CPU_FEATURES`` adds ``X86_V3``);
- ``threads2``: two BLAS/OpenMP threads.

Prints, per table and column, the largest change against the pinned run (relative to the
cell, and relative to the column's largest magnitude); these are the figures behind the
tolerances of :mod:`vsibf.compendium.verify`.  Takes about 4 x 3 min on 2 cores.

Usage: ``python benchmarks/measure_noise.py [--keep DIR] [--reuse DIR]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from vsibf.compendium.verify import column_kind

NOTEBOOKS = (
    "05_trajectory_optimisation",
    "06_scan_path_programming",
    "07_figuring_2d",
    "08_etch_rate_tuning",
)
VARIANTS: dict[str, dict[str, str]] = {
    "base": {},
    "sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "npy_sse": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"},
    "threads2": {"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"},
}


def run(variant: str, root: Path) -> Path:
    out = root / variant
    if (out / "paper_tables").is_dir():
        return out
    env = dict(os.environ, **VARIANTS[variant])
    cmd = [sys.executable, "-m", "vsibf", "reproduce", "--out", str(out)]
    for nb in NOTEBOOKS:
        cmd += ["--only", nb]
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    return out


def changes(base: Path, other: Path) -> pd.DataFrame:
    rows = []
    for p in sorted((base / "paper_tables").glob("*.csv")):
        a = pd.read_csv(p)
        b = pd.read_csv(other / "paper_tables" / p.name)
        for col in a.columns:
            if not pd.api.types.is_numeric_dtype(a[col]) or pd.api.types.is_bool_dtype(a[col]):
                continue
            x, y = a[col].to_numpy(float), b[col].to_numpy(float)
            ok = np.isfinite(x) & np.isfinite(y)
            if not ok.any():
                continue
            d = np.abs(y[ok] - x[ok])
            scale = np.max(np.abs(x[ok])) or 1.0
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = np.where(np.abs(x[ok]) > 0, d / np.abs(x[ok]), 0.0)
            rows.append(
                {
                    "table": p.name,
                    "column": col,
                    "kind": column_kind(p.name, col),
                    "max_rel_change": float(rel.max()),
                    "max_change_of_column_scale": float(d.max() / scale),
                }
            )
    return pd.DataFrame(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reuse", help="folder with earlier runs (one subfolder per variant)")
    args = ap.parse_args()
    root = Path(args.reuse) if args.reuse else Path(tempfile.mkdtemp(prefix="vsibf-noise-"))
    outs = {v: run(v, root) for v in VARIANTS}
    frames = []
    for v in VARIANTS:
        if v == "base":
            continue
        c = changes(outs["base"], outs[v])
        c["variant"] = v
        frames.append(c)
    allc = pd.concat(frames, ignore_index=True)
    moved = allc[allc["max_rel_change"] > 0]
    pd.set_option("display.width", 160)
    print(f"runs in {root}")
    print("\nLargest change per table and column over the variants (columns that moved):")
    worst = (
        moved.groupby(["table", "column", "kind"])[["max_rel_change", "max_change_of_column_scale"]]
        .max()
        .reset_index()
    )
    print(worst.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print("\nLargest relative change per kind and variant:")
    print(
        allc.pivot_table(
            index="kind", columns="variant", values="max_rel_change", aggfunc="max"
        ).to_string(float_format=lambda v: f"{v:.3g}")
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
