"""Notebook 11 (measured surface), run by the quick runner into a temporary root."""

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from vsibf.pipeline.measured import MEASURED_COLUMNS

pytestmark = pytest.mark.notebooks


def test_measured_surface_table(quick_outputs):
    df = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface.csv")
    assert list(df.columns) == list(MEASURED_COLUMNS)
    assert len(df) >= 1 and df["case"].str.startswith("stand-in").all()
    assert (df["rms_residual_nm"] < df["rms_initial_nm"]).all()
    assert (df["rms_initial_nm"] > 0).all() and (df["pv_initial_nm"] >= df["rms_initial_nm"]).all()
    assert (df["process_time_min"] >= df["scan_time_min"]).all() and (df["scan_time_min"] > 0).all()
    # The stand-in map carries a planted tilt: measured RMS includes it, the figured map not.
    assert (df["rms_measured_nm"] > df["rms_initial_nm"]).all()
    assert (df["tilt_removed_rms_nm"] > 0).all()


def test_measured_surface_maps_and_programs(quick_outputs):
    with xr.open_dataset(
        quick_outputs / "paper_tables" / "measured_surface_maps.nc", engine="scipy"
    ) as ds:
        assert {"initial_nm", "removal_nm", "residual_nm"} <= set(ds.data_vars)
        ap = ds["aperture"].transpose("x1", "x2").values
        res = ds["residual_nm"].transpose("x1", "x2").values
        assert ap.dtype == bool and 0 < ap.sum() < ap.size
        assert np.isnan(res[~ap]).all() and np.isfinite(res[ap]).all()
        assert ds["x1"].attrs["units"] == "mm"
    table = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface.csv")
    progs = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface_programs.csv")
    assert len(progs) == int(table["lines"].iloc[0])
    assert progs["feasible"].all() and (progs["moves"] >= 1).all()
    assert (progs["phi1_min_mm"] >= 1.0 - 1e-4).all() and (progs["phi1_max_mm"] <= 8.0 + 1e-4).all()
    scan_min = float((progs["duration_s"]).sum()) / 60
    assert scan_min == pytest.approx(float(table["scan_time_min"].iloc[0]), rel=1e-3)
    moves = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface_moves.csv")
    assert len(moves) == int(progs["moves"].sum())
    # The stand-in measurement was written and read back as a MATLAB file.
    assert (quick_outputs / "build" / "measured_surface_seed3.mat").is_file()


def test_measured_surface_plan(quick_outputs):
    plan = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface_plan.csv")
    assert set(plan["process"]) == {"variable spot", "conventional"}
    run = plan[plan["status"] == "run"]
    assert (run["rms_ca_nm"] > 0).all() and (run["process_time_min"] > 0).all()
    assert plan["pareto"].any() and not plan.loc[plan["status"] != "run", "pareto"].any()
    table = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface.csv")
    vs = run[run["process"] == "variable spot"]
    # measured_surface.csv holds the best variable-spot plan: the lowest CA RMS of the plan.
    assert float(table["rms_residual_nm"].iloc[0]) == pytest.approx(vs["rms_ca_nm"].min(), rel=1e-3)
    assert (quick_outputs / "figures" / "fig15b_plan_pareto.png").stat().st_size > 0


def test_own_zygo_dat_file_runs_in_one_command(tmp_path):
    # A user's Zygo MetroPro .dat of a round mirror (written with the format's header),
    # figured by the notebook with -p surface_file=... and nothing else.
    from metrology_files import write_metropro_dat

    from vsibf.compendium.manifest import entry
    from vsibf.compendium.reproduce import run_notebook
    from vsibf.pipeline import synthetic_measured_map

    z = synthetic_measured_map(
        11, diameter_mm=24.0, field_mm=28.0, pixel_mm=1.0, rms_nm=5.0, corr_length_mm=8.0
    )
    dat = tmp_path / "mirror.dat"
    write_metropro_dat(dat, z.values.T[::-1], 1e-3)  # image rows top-down
    out = tmp_path / "out"
    run_notebook(
        entry("11_measured_surface"),
        out,
        quick=True,
        parameters={"surface_file": str(dat), "standin": False},
    )
    df = pd.read_csv(out / "paper_tables" / "measured_surface.csv")
    assert len(df) == 1 and df["case"].iloc[0].startswith("mirror.dat: ")
    assert int(df["aperture_cells"].iloc[0]) == int(np.isfinite(z.values).sum())
    assert (df["rms_residual_nm"] < df["rms_initial_nm"]).all()
    assert (out / "figures" / "fig15_measured_surface.png").stat().st_size > 0


def test_measured_surface_job_and_executed_line(quick_outputs):
    import json

    progs = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface_programs.csv")
    job = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface_job.csv")
    assert len(job) == len(progs) and list(job["order"]) == list(range(1, len(job) + 1))
    # the job's start apertures and scan times are the plan's
    assert np.allclose(job["phi1_start_mm"], progs["phi1_start_mm"], atol=1e-4)
    assert np.allclose(job["scan_s"], progs["duration_s"], rtol=1e-4)
    (folder,) = (quick_outputs / "build" / "lab_job").iterdir()
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["n_lines"] == len(job)
    assert manifest["grbl"]["setup_lines"][1] == "$100=400"  # the notebook's gear
    for name in job["file"]:
        lines = (folder / name).read_text().splitlines()
        assert lines[0] == "G90 G93" and lines[-1] == "G94"
    ex = pd.read_csv(quick_outputs / "paper_tables" / "measured_surface_executed.csv")
    r = ex.iloc[0]
    # the goal for the executed motion: 0.05 mm RMS, 0.15 mm max, end within 0.5 s
    assert r["aperture_rms_dev_mm"] < 0.05 and r["aperture_max_dev_mm"] < 0.15
    assert abs(r["last_step_lag_s"]) < 0.5
    assert 0 <= r["removal_rms_diff_nm"] < 0.1 * r["removal_planned_pv_nm"]
    assert (quick_outputs / "figures" / "fig15c_executed_line.png").stat().st_size > 0
