"""The notebooks, executed through the runner with quick parameters (into a temp dir)."""

import json

import pandas as pd
import pytest

from vsibf.compendium.manifest import MANIFEST, NOTEBOOK_DIR
from vsibf.compendium.reproduce import ReproduceError, notebook_parameters, run_notebook, validate

pytestmark = pytest.mark.notebooks


def test_manifest_matches_notebook_folder():
    on_disk = sorted(p.stem for p in NOTEBOOK_DIR.glob("*.ipynb"))
    assert on_disk == sorted(e.name for e in MANIFEST)


@pytest.mark.parametrize("e", MANIFEST, ids=lambda e: e.name)
def test_manifest_quick_overrides_exist_in_notebook(e):
    # Defaults live in the notebook only; the manifest keeps the quick overrides.
    known = notebook_parameters(e.path)
    assert not hasattr(e, "defaults")
    assert set(e.quick) <= set(known), set(e.quick) - set(known)
    assert {"figures_dir", "tables_dir"} <= set(known)
    validate(e, e.quick)  # names and types of the overrides match the parameters cell


@pytest.mark.parametrize("e", MANIFEST, ids=lambda e: e.name)
def test_committed_notebook_is_clean(e):
    nb = json.loads(e.path.read_text())
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell.get("outputs", []) == [], f"{e.name}: committed notebook has outputs"
            assert cell.get("execution_count") is None, f"{e.name}: committed notebook was run"
    tagged = [c for c in nb["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, f"{e.name}: needs exactly one cell tagged 'parameters'"


def test_every_notebook_has_its_jupytext_pair():
    ipynb = sorted(p.stem for p in NOTEBOOK_DIR.glob("*.ipynb"))
    py = sorted(p.stem for p in NOTEBOOK_DIR.glob("*.py"))
    assert ipynb == py, f"unpaired: {sorted(set(ipynb) ^ set(py))}"


def test_jupytext_sync_leaves_the_pairs_unchanged(tmp_path):
    """``jupytext --sync`` on a copy of the tree changes nothing: no pair has drifted."""
    import shutil
    import subprocess
    import sys

    repo = NOTEBOOK_DIR.parent
    shutil.copy(repo / "jupytext.toml", tmp_path / "jupytext.toml")
    nbdir = shutil.copytree(
        NOTEBOOK_DIR, tmp_path / "notebooks", ignore=shutil.ignore_patterns(".*")
    )
    before = {p.name: p.read_bytes() for p in nbdir.iterdir() if p.suffix in (".py", ".ipynb")}
    notebooks = sorted(str(p) for p in nbdir.glob("*.ipynb"))
    run = subprocess.run(
        [sys.executable, "-m", "jupytext", "--sync", *notebooks], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    after = {p.name: p.read_bytes() for p in nbdir.iterdir() if p.suffix in (".py", ".ipynb")}
    drifted = sorted(k for k in before if before[k] != after.get(k))
    assert not drifted, f"pairs out of sync (run `jupytext --sync notebooks/*.ipynb`): {drifted}"


def test_unknown_parameter_is_rejected_before_running():
    e = MANIFEST[1]
    with pytest.raises(ReproduceError, match="unknown parameter"):
        validate(e, {"no_such_parameter": 1})


@pytest.mark.parametrize("e", MANIFEST, ids=lambda e: e.name)
def test_quick_run_writes_declared_outputs(quick_outputs, e):
    for rel in e.outputs:
        p = quick_outputs / rel
        assert p.exists() and p.stat().st_size > 0, rel
    executed = quick_outputs / "build" / "notebooks" / f"{e.name}.quick.ipynb"
    meta = json.loads(executed.read_text())["metadata"].get("papermill", {})
    assert "start_time" not in meta and "duration" not in meta


def test_table1_values(quick_outputs):
    df = pd.read_csv(quick_outputs / "paper_tables" / "table1_parameters.csv")
    values = dict(zip(df["symbol"], df["value"]))
    assert values["v_scan"] == 1.1 and values["v_u"] == 600 and values["a_u"] == 30
    assert values["Phi_0"] == 36 and values["r"] == 0.9 and values["N_iter,max"] == 240
    assert values["k"] == 0.001 and values["r_etch,max"] == 1


def test_runner_reports_missing_output(tmp_path, monkeypatch):
    # A manifest entry promising a file its notebook never writes must fail loudly.
    from dataclasses import replace

    e = replace(MANIFEST[0], outputs=MANIFEST[0].outputs + ("figures/fig99_never_written.png",))
    with pytest.raises(ReproduceError, match="did not write"):
        run_notebook(e, tmp_path, quick=True)


def test_conventional_vs_variable_spot_table(quick_outputs):
    df = pd.read_csv(quick_outputs / "paper_tables" / "conventional_vs_variable_spot.csv")
    assert list(df.columns) == [
        "process",
        "residual_rms_nm",
        "residual_rmsd_nm",
        "process_time_s",
        "moving_axis",
        "v_peak_mm_s",
        "v_limit_mm_s",
        "a_peak_mm_s2",
        "a_limit_mm_s2",
    ]
    assert len(df) == 4
    assert (
        df["process"].str.contains("ideal").iloc[0]
        and df["process"].str.contains("variable spot").iloc[-1]
    )
    assert (df["residual_rms_nm"] >= 0).all() and (df["residual_rms_nm"] < 10).all()
    assert (df["residual_rmsd_nm"] >= df["residual_rms_nm"] - 1e-4).all()
    assert (df["process_time_s"] > 0).all()
    # Realised motions respect their limits (the 4-decimal rounding of the CSV aside).
    limited = df.drop(index=1)
    assert (limited["v_peak_mm_s"] <= limited["v_limit_mm_s"] + 1e-4).all()
    assert (df.loc[2:, "a_peak_mm_s2"] <= df.loc[2:, "a_limit_mm_s2"] + 1e-4).all()
    # The ideal dwell model and its limit-free motion agree in time.
    assert abs(df["process_time_s"].iloc[0] - df["process_time_s"].iloc[1]) < 1e-3


def test_programming_rmsd_table(quick_outputs):
    df = pd.read_csv(quick_outputs / "paper_tables" / "fig09_programming_rmsd.csv")
    assert list(df.columns) == [
        "width_mm",
        "layers",
        "crossed",
        "rmsd_programmed_nm",
        "rmsd_superposed_nm",
    ]
    assert (df["rmsd_programmed_nm"] > 0).all() and (df["layers"] % 2 == 0).all()
    # More layers at the same width never programs worse.
    for w, g in df[~df["crossed"]].groupby("width_mm"):
        assert g.sort_values("layers")["rmsd_programmed_nm"].is_monotonic_decreasing, w


def test_table2_columns_and_values(quick_outputs):
    from vsibf.pipeline import TABLE2_COLUMNS

    df = pd.read_csv(quick_outputs / "paper_tables" / "table2_three_cases.csv")
    assert list(df.columns) == [*TABLE2_COLUMNS, "scan_time_min", "process_time_min"]
    assert (df["process_time_min"] > df["scan_time_min"]).all()
    assert (df["scan_time_min"] - df["total_time_min"]).abs().max() < 1e-3
    assert list(df["case"][:3]) == ["case 1", "case 2", "case 3"] and len(df) > 3
    assert list(df["layers"][:3]) == [2, 4, 2] and list(df["width_mm"][:3]) == [24, 24, 12]
    assert list(df["crossed"][:3]) == [True, False, False]
    metrics = df[list(TABLE2_COLUMNS[4:10])]
    assert (metrics > 0).all().all() and (metrics < 100).all().all()
    assert (df["pv_whole_nm"] >= df["pv_centre_nm"] - 1e-9).all()
    t = dict(zip(df["case"], df["total_time_min"]))
    # Case 3 (half the width): half the speed and twice the lines -> about 4x the time.
    assert 3.0 < t["case 3"] / t["case 2"] < 5.0
    assert 0.8 < t["case 1"] / t["case 2"] < 1.25
    cmp = pd.read_csv(quick_outputs / "paper_tables" / "table2_vs_paper.csv")
    assert list(cmp.columns) == ["case", "quantity", "ours", "paper", "ratio"]
    assert set(cmp["case"]) == {"case 1", "case 2", "case 3"}
    assert (cmp["ratio"] - cmp["ours"] / cmp["paper"]).abs().max() < 1e-2
    import xarray as xr

    with xr.open_dataset(quick_outputs / "paper_tables" / "maps_case1.nc", engine="scipy") as ds:
        assert {
            "desired_nm",
            "programmed_nm",
            "predicted_nm",
            "unit_map_1_nm",
            "unit_map_2_nm",
        } <= set(ds.data_vars)
        assert ds["desired_nm"].dims == ("x1", "x2") and ds["x1"].attrs["units"] == "mm"


def test_etch_rate_grid_optimum_inside_and_equal_to_closed_form(quick_outputs):
    import numpy as np

    grid = pd.read_csv(quick_outputs / "paper_tables" / "etch_rate_tuning.csv")
    assert list(grid.columns) == ["rate1_nm_s", "rate2_nm_s", "rmsd_nm"]
    r1, r2 = np.unique(grid["rate1_nm_s"]), np.unique(grid["rate2_nm_s"])
    assert r1.size >= 20 and r2.size >= 20 and len(grid) == r1.size * r2.size
    best = grid.loc[grid["rmsd_nm"].idxmin()]
    assert r1[0] < best["rate1_nm_s"] < r1[-1] and r2[0] < best["rate2_nm_s"] < r2[-1]
    opt = pd.read_csv(quick_outputs / "paper_tables" / "etch_rate_optimum.csv").set_index("source")
    cf, fit = opt.loc["closed form"], opt.loc["grid quadratic fit"]
    assert (
        abs(fit["rate1_nm_s"] - cf["rate1_nm_s"]) < 1e-3
        and abs(fit["rate2_nm_s"] - cf["rate2_nm_s"]) < 1e-3
    )
    assert cf["rmsd_nm"] <= best["rmsd_nm"] + 1e-4
    assert best["rmsd_nm"] - cf["rmsd_nm"] < 0.01 * cf["rmsd_nm"]
    assert r1[0] < cf["rate1_nm_s"] < r1[-1] and r2[0] < cf["rate2_nm_s"] < r2[-1]


def test_calibration_table_values(quick_outputs):
    # Emulator with planted gear 1.002 and backlash 15 um, gauge noise 0.5 um.
    df = pd.read_csv(quick_outputs / "paper_tables" / "calibration_iso230.csv")
    assert list(df.columns) == ["quantity", "symbol", "value", "unit", "nominal", "planted"]
    v = dict(zip(df["symbol"], df["value"]))
    assert abs(v["g"] - 1.002) < 1e-4 and abs(v["$100"] - 1000 / 1.002) < 0.1
    assert abs(v["b"] - 15.0) < 1.0 and abs(v["B"] - 15.0) < 2.0 and v["B_mean"] < 0
    assert 0 < v["R_up"] < 5 and 0 < v["R_down"] < 5 and v["R"] >= v["B"]
    assert v["E"] > 60 and v["A"] >= v["E"]  # the uncorrected gear error dominates
    assert abs(v["v_max"] - 600) < 3 and abs(v["a_max"] - 30) < 0.5 and 0 <= v["t_lat"] < 0.05
    ds_path = quick_outputs / "paper_tables" / "calibration_traverse.nc"
    import xarray as xr

    with xr.open_dataset(ds_path, engine="scipy") as ds:
        assert ds["deviation_um"].shape == (5, 2, 5)
        assert ds.attrs["planted_gear"] == 1.002


def test_executed_notebook_is_byte_stable(quick_outputs, tmp_path):
    # A second run of a real notebook (inline figure included) into another root: same bytes.
    e = next(x for x in MANIFEST if x.name == "02_removal_function")
    run_notebook(e, tmp_path, quick=True)
    name = f"build/notebooks/{e.name}.quick.ipynb"
    assert (tmp_path / name).read_bytes() == (quick_outputs / name).read_bytes()


@pytest.mark.parametrize("e", MANIFEST, ids=lambda e: e.name)
def test_papermill_parses_every_parameter(e):
    """papermill silently skips a parameter it cannot parse (e.g. a value holding '='):
    then ``-p`` rejects it and the runner cannot set it."""
    import ast

    nb = json.loads(e.path.read_text())
    cell = next(c for c in nb["cells"] if "parameters" in c["metadata"].get("tags", []))
    src = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
    assigned = [n.targets[0].id for n in ast.parse(src).body if isinstance(n, ast.Assign)]
    assert sorted(assigned) == sorted(notebook_parameters(e.path)), e.name
