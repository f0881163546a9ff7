"""The headline results, recomputed with the notebooks' parameters, against the committed tables.

- the 1-D quality table of notebook 05 (``paper_tables/line_optimisation_quality.csv``);
- case 2 of Table 2 from notebook 07 (``paper_tables/table2_three_cases.csv``).

Tolerances are those of ``python -m vsibf verify`` (:mod:`vsibf.compendium.verify`, one
home): the optimiser is deterministic but finds a local optimum, and a different BLAS,
CPU or numpy can move it to a neighbouring one; the bands per quantity come from the
measured noise (``benchmarks/measure_noise.py``).  Quantities that do not depend on the
search (S-curves, speeds, target ranges, scan time) must agree to the printed precision.

The committed tables are read from ``paper_tables/`` (set ``VSIBF_HEADLINE_TABLES`` to
check a scratch run's tables instead).
"""

import ast
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vsibf.compendium.manifest import REPO_ROOT, entry
from vsibf.compendium.reproduce import notebook_parameters
from vsibf.compendium.verify import compare_table, round_like

pytestmark = [pytest.mark.slow, pytest.mark.headline]

TABLES = Path(os.environ.get("VSIBF_HEADLINE_TABLES", REPO_ROOT / "paper_tables"))


def params(name: str) -> dict:
    """The notebook's parameters cell (its defaults), as Python values."""
    out = {}
    for key, info in notebook_parameters(entry(name).path).items():
        try:
            out[key] = ast.literal_eval(info["default"])
        except (ValueError, SyntaxError):
            out[key] = info["default"]
    return out


def test_line_quality_table_matches_the_committed_one():
    from vsibf.core import TABLE1
    from vsibf.line import DivisionOptions, demo_quality_table

    p = params("05_trajectory_optimisation")
    s = np.arange(0.0, p["length_mm"] + p["ds_mm"] / 2, p["ds_mm"])
    got = demo_quality_table(
        s,
        phi2_mm=p["phi2_mm"],
        limits=TABLE1.limits,
        r=p["r"],
        max_iter=p["max_iter"],
        division=DivisionOptions(
            shift_divisions=p["shift_divisions"], shoulder_slope_ratio=p["shoulder_slope_ratio"]
        ),
        method=p["method"],
    ).set_index("target")
    ref = pd.read_csv(TABLES / "line_optimisation_quality.csv").set_index("target")
    assert list(got.index) == list(ref.index)
    cols = ["s_curves", "v_scan_mm_s", "target_range_s", "rmsd_s", "rmsd_pct_of_range"]
    # the committed table is rounded as written: compare what would be written
    got = round_like(got[cols].reset_index(drop=True), TABLES / "line_optimisation_quality.csv")
    bad = compare_table("line_optimisation_quality.csv", ref[cols].reset_index(drop=True), got)
    assert not bad, bad


@pytest.mark.deadline(240)
def test_case_2_of_table_2_matches_the_committed_row(deadline):
    from vsibf.core import TABLE1
    from vsibf.pipeline import case as f2
    from vsibf.pipeline import paper_surface

    p = params("07_figuring_2d")
    surface = paper_surface(
        p["n_cells"], p["length_mm"], p["rms_nm"], p["pv_nm"], p["corr_length_mm"], p["seed"]
    )
    settings = f2.FiguringSettings(
        limits=TABLE1.limits,
        r=p["r"],
        max_iter=p["max_iter"],
        r_etch_nm_s=p["r_etch_nm_s"],
        floor_safety=p["floor_safety"],
        centre_size_mm=p["centre_size_mm"],
    )
    spec = f2.CaseSpec("case 2", 4, 24.0, margin_mm=p["margin_mm"])
    row = f2.run_case(surface, spec, settings, progress=False).row()
    ref = pd.read_csv(TABLES / "table2_three_cases.csv").set_index("case").loc[["case 2"]]
    cols = [c for c in ref.columns if c in row and c not in ("scan_time_min", "process_time_min")]
    got = round_like(pd.DataFrame([{c: row[c] for c in cols}]), TABLES / "table2_three_cases.csv")
    bad = compare_table("table2_three_cases.csv", ref[cols].reset_index(drop=True), got)
    assert not bad, bad
