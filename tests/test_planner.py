"""The part planner (issue 18 section 2): candidates, pruning, both processes, the best plan."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_figuring2d import InlineExecutor, standin_optimize_line

from vsibf.core import NUDT_2025, PAPER_MACHINE, Machine
from vsibf.judge import PLAN_COLUMNS, candidate_specs, pareto_mask, plan_part
from vsibf.maps import remove_piston_tilt, surface_metrics
from vsibf.pipeline import synthetic_measured_map

MACHINE = Machine(diaphragm=NUDT_2025, phi0_mm=8.0)


@pytest.fixture(scope="module")
def part():
    # 30 mm disc in a 34 mm field at 1 mm, with a planted alignment tilt.
    return synthetic_measured_map(
        4, diameter_mm=30.0, field_mm=34.0, pixel_mm=1.0, rms_nm=5.0, corr_length_mm=8.0,
        piston_nm=5.0, tilt_x1_urad=0.3, tilt_x2_urad=-0.2,
    )  # fmt: skip


@pytest.fixture(scope="module")
def plan(part):
    specs = [s for s in candidate_specs(MACHINE) if s.width_mm >= 4.0 and s.layers == 2]
    return plan_part(
        part, MACHINE, executor=InlineExecutor(), specs=specs, optimizer=standin_optimize_line
    )


def test_machine_objects():
    assert MACHINE.diaphragm is NUDT_2025 and MACHINE.phi0_eff_mm == pytest.approx(8.0, rel=0)
    assert MACHINE.line_limits.phi_max_mm == pytest.approx(8.0, rel=1e-12)
    assert Machine(diaphragm=MACHINE).diaphragm is NUDT_2025
    assert PAPER_MACHINE.phi0_eff_mm == pytest.approx(36.0, rel=1e-12)
    with pytest.raises(ValueError, match="phi0_mm=30.0"):
        Machine(diaphragm=NUDT_2025, phi0_mm=30.0)
    with pytest.raises(ValueError, match="diaphragm must be"):
        Machine(diaphragm=8.0)


def test_candidates_search_w_from_the_beam_down():
    widths = sorted({s.width_mm for s in candidate_specs(MACHINE)}, reverse=True)
    assert widths == pytest.approx([8.0, 4.0, 2.0], rel=1e-12)
    specs = candidate_specs(MACHINE)
    assert len(specs) == 3 * 2 * 2 * 2
    assert {s.method for s in specs} == {"belt", "deconvolution"}


def test_pareto_mask():
    r = np.array([1.0, 2.0, 0.5, 3.0, np.nan])
    t = np.array([10.0, 5.0, 20.0, 6.0, 1.0])
    np.testing.assert_array_equal(pareto_mask(r, t), [True, True, True, False, False])


def test_plan_initial_is_after_piston_and_tilt(part, plan):
    flat, _ = remove_piston_tilt(part, tilt=True)
    m = surface_metrics(flat, centre_margin_mm=0.1 * 30.0)
    assert plan.initial["rms_ca_nm"] == pytest.approx(m["rms_whole_nm"], rel=1e-9)
    assert plan.initial["pv_ca_nm"] == pytest.approx(m["pv_whole_nm"], rel=1e-9)
    assert plan.initial["rms_centre_nm"] == pytest.approx(m["rms_centre_nm"], rel=1e-9)


def test_plan_table_and_best(plan):
    t = plan.table
    assert list(t.columns) == list(PLAN_COLUMNS)
    assert set(t["process"]) == {"variable spot", "conventional"}
    vs = t[(t.process == "variable spot") & (t.status == "run")]
    assert len(vs) >= 1
    # best = the variable-spot row run with the lowest CA RMS, and its result agrees.
    i = vs["rms_ca_nm"].idxmin()
    m = plan.best.metrics()
    assert m["rms_whole_nm"] == pytest.approx(t.loc[i, "rms_ca_nm"], rel=1e-12)
    assert plan.best.spec.width_mm == pytest.approx(t.loc[i, "width_mm"], rel=1e-12)
    # Every run row figures the part (the stand-in optimiser meets the 1-D targets).
    assert (vs["rms_ca_nm"] < plan.initial["rms_ca_nm"]).all()
    # Pruned rows: a finished row beats both their bounds (programming residual, scan time).
    pruned = t[t.status == "pruned: dominated by a finished candidate"]
    for _, r in pruned.iterrows():
        assert (
            (vs["rms_ca_nm"] <= r["programming_rms_ca_nm"])
            & (vs["process_time_min"] <= r["scan_time_min"])
        ).any()
    conv = t[t.process == "conventional"]
    assert (conv["process_time_min"] > 0).all() and (conv["rms_ca_nm"] > 0).all()
    assert t["pareto"].any()
    # The best plan's maps are NaN off the clear aperture (a measured part).
    ap = plan.best.aperture
    assert np.isnan(plan.best.error.values[~ap]).all()
    assert np.isnan(plan.best.predicted.values[~ap]).all()
    assert np.isfinite(plan.best.error.values[ap]).all()


def test_prune_best_runs_fewer_and_finds_the_same_best(part, plan):
    specs = [s for s in candidate_specs(MACHINE) if s.width_mm >= 4.0 and s.layers == 2]
    fast = plan_part(
        part,
        MACHINE,
        executor=InlineExecutor(),
        specs=specs,
        optimizer=standin_optimize_line,
        prune="best",
    )
    run_fast = (fast.table.status == "run").sum()
    assert run_fast <= (plan.table.status == "run").sum()
    assert fast.best.spec == plan.best.spec
    pruned = fast.table[fast.table.status == "pruned: cannot beat the best within the cap"]
    best_rms = fast.best.metrics()["rms_whole_nm"]
    assert (pruned["programming_rms_ca_nm"] >= best_rms).all()


def test_time_cap_prunes_before_running(part):
    specs = [s for s in candidate_specs(MACHINE) if s.width_mm == 8.0 and s.layers == 2][:2]
    plan = plan_part(
        part,
        MACHINE,
        max_process_time_min=1e-6,
        executor=InlineExecutor(),
        specs=specs,
        optimizer=standin_optimize_line,
    )
    vs = plan.table[plan.table.process == "variable spot"]
    assert (vs.status == "pruned: scan time over the cap").all()
    assert plan.best is None and math.isnan(vs["rms_ca_nm"].iloc[0])


def test_bad_input_raises_before_work(part):
    with pytest.raises(ValueError, match="machine must be"):
        plan_part(part, NUDT_2025)
    with pytest.raises(ValueError, match="max_process_time_min"):
        plan_part(part, MACHINE, max_process_time_min=-1.0)
    with pytest.raises(ValueError, match="prune"):
        plan_part(part, MACHINE, prune="all")


# --------------------------------------------------------------------------- notebook 11's file


def test_surface_file_checked_before_any_kernel(tmp_path, monkeypatch):
    from vsibf.compendium import reproduce
    from vsibf.compendium.manifest import entry
    from vsibf.compendium.reproduce import RunnerInputError, resolve_file_parameters

    e = [entry("11_measured_surface")]
    # The default (the real map in ../shared/data) resolves against the repository root.
    repo = tmp_path / "repo"
    repo.mkdir()
    monkeypatch.setattr(reproduce, "REPO_ROOT", repo)
    assert resolve_file_parameters(e, {}) == {}  # absent: the notebook skips it, says so
    (tmp_path / "shared" / "data").mkdir(parents=True)
    (tmp_path / "shared" / "data" / "zygo_strip.datx").write_bytes(b"x")
    assert resolve_file_parameters(e, {}) == {}
    # A relative -p path resolves against the caller's directory and is passed on absolute.
    (tmp_path / "part.datx").write_bytes(b"x")
    monkeypatch.chdir(tmp_path)
    got = resolve_file_parameters(e, {"surface_file": "part.datx"})
    assert got["surface_file"] == str(tmp_path / "part.datx")
    with pytest.raises(RunnerInputError, match=r"no such file \(looked at .*nothere.dat\)"):
        resolve_file_parameters(e, {"surface_file": "nothere.dat"})
    (tmp_path / "part.xyz").write_bytes(b"x")
    with pytest.raises(RunnerInputError, match="unknown format '.xyz'"):
        resolve_file_parameters(e, {"surface_file": "part.xyz"})
    # A MATLAB file carries no units: both the heights' and the lateral unit are asked for.
    (tmp_path / "map.mat").write_bytes(b"x")
    with pytest.raises(RunnerInputError, match="-p units="):
        resolve_file_parameters(e, {"surface_file": "map.mat"})
    with pytest.raises(RunnerInputError, match="-p lateral_units=... or -p pixel_mm="):
        resolve_file_parameters(e, {"surface_file": "map.mat", "units": "m"})
    ok = resolve_file_parameters(e, {"surface_file": "map.mat", "units": "m", "pixel_mm": 0.5})
    assert ok["surface_file"] == str(tmp_path / "map.mat")
    # The empty string: no file (the stand-in only).
    assert resolve_file_parameters(e, {"surface_file": ""}) == {"surface_file": ""}
