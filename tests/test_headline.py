"""The headline results, recomputed with the notebooks' parameters, against the committed tables.

- the 1-D quality table of notebook 05 (``paper_tables/line_optimisation_quality.csv``);
- case 2 of Table 2 from notebook 07 (``paper_tables/table2_three_cases.csv``).

Tolerances.  The optimiser is deterministic, but it finds a local optimum: a different
BLAS, CPU or numpy can change the last bits of a step and move the search to a
neighbouring optimum.  Over many starts of the 1-D targets the neighbouring optima
differ by up to 1.5 % in RMSD, so line RMSDs must agree to 3 % (relative) or 0.002 s.
Case 2 averages 61 such lines over 90,000 cells, so its RMS and PV must agree to 3 %
and 5 % (PV is one cell's extreme); the scan time is fixed by the speed and the path
and must agree to 1e-4.  Quantities that do not depend on the search (S-curves,
speeds, target ranges) must agree to the printed precision.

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
    from vsibf.line import demo_quality_table

    p = params("05_trajectory_optimisation")
    s = np.arange(0.0, p["length_mm"] + p["ds_mm"] / 2, p["ds_mm"])
    got = demo_quality_table(
        s,
        phi2_mm=p["phi2_mm"],
        limits=TABLE1.limits,
        r=p["r"],
        max_iter=p["max_iter"],
        shift_divisions=p["shift_divisions"],
        shoulder_slope_ratio=p["shoulder_slope_ratio"],
        method=p["method"],
    ).set_index("target")
    ref = pd.read_csv(TABLES / "line_optimisation_quality.csv").set_index("target")
    assert list(got.index) == list(ref.index)
    assert (got["s_curves"] == ref["s_curves"]).all()
    np.testing.assert_allclose(got["v_scan_mm_s"], ref["v_scan_mm_s"], atol=1e-4)
    np.testing.assert_allclose(got["target_range_s"], ref["target_range_s"], atol=1e-4)
    np.testing.assert_allclose(got["rmsd_s"], ref["rmsd_s"], rtol=0.03, atol=0.002)


@pytest.mark.deadline(240)
def test_case_2_of_table_2_matches_the_committed_row(deadline):
    from vsibf.core import TABLE1
    from vsibf.maps import random_rough_surface
    from vsibf.pipeline import case as f2

    p = params("07_figuring_2d")
    surface = random_rough_surface(
        p["n_cells"], p["length_mm"], p["rms_nm"], p["corr_length_mm"], p["seed"], pv_nm=p["pv_nm"]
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
    ref = pd.read_csv(TABLES / "table2_three_cases.csv").set_index("case").loc["case 2"]
    for q in ("rms_whole_nm", "rms_centre_nm", "rms_margin_nm"):
        assert row[q] == pytest.approx(ref[q], rel=0.03), q
    for q in ("pv_whole_nm", "pv_centre_nm", "pv_margin_nm"):
        assert row[q] == pytest.approx(ref[q], rel=0.05), q
    assert row["total_time_min"] == pytest.approx(ref["total_time_min"], rel=1e-4)
