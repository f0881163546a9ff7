"""Head-to-head rows: the stage only times variable spot's line changes; who wins where."""

import math
import warnings

import numpy as np
import pandas as pd
import pytest
from test_ensemble import SMALL, SerialExecutor

from vsibf.conventional import StageLimits
from vsibf.judge import (
    COLUMNS,
    ensemble_surface,
    head_to_head,
    median_verdicts,
    variable_spot_rows,
    verdicts,
)
from vsibf.maps import rms
from vsibf.pipeline import case as f2
from vsibf.pipeline import paper_cases
from vsibf.pipeline.process import line_change_removal


@pytest.fixture(scope="module")
def case2():
    warnings.simplefilter("ignore")
    z = ensemble_surface(3, 16.0, **SMALL)
    st = f2.FiguringSettings(max_iter=3, centre_size_mm=72.0)
    return f2.run_case(z, paper_cases(15.0)[1], st, executor=SerialExecutor(), progress=False)


def test_variable_spot_residual_carries_the_line_changes_at_each_stage(case2):
    stages = [StageLimits(2.0, 0.2), StageLimits(20.0, 2.0), StageLimits(200.0, 20.0)]
    rows = pd.DataFrame(variable_spot_rows(case2, stages, surface="s"))
    assert tuple(rows.columns) == COLUMNS
    off = pd.DataFrame(variable_spot_rows(case2, stages, surface="s", beam_on=False))
    # Without the line changes' removal the residual is the case's and the stage's business
    # is time only; with it, each stage leaves its own residual.
    assert off["rms_ca_nm"].to_numpy() == pytest.approx(
        np.full(3, case2.metrics()["rms_whole_nm"]), rel=1e-12
    )
    assert not np.allclose(rows["rms_ca_nm"], off["rms_ca_nm"], rtol=1e-6)
    fast = line_change_removal(case2, step_speed_mm_s=200.0, step_accel_mm_s2=20.0)
    err = case2.error.transpose("x1", "x2") - fast.transpose("x1", "x2")
    assert rows["rms_ca_nm"].iloc[2] == pytest.approx(rms(err.values[case2.aperture]), rel=1e-12)
    t = rows["process_time_min"].to_numpy()
    assert t[0] > t[1] >= t[2] > case2.total_time_s / 60  # faster steps, never below the scan


def test_median_verdicts_have_intervals():
    v = pd.DataFrame(
        {
            "surface": [f"paper surface (seed {i})" for i in range(6)] + ["round mirror"],
            "stage_v_max_mm_s": 2.0,
            "stage_a_max_mm_s2": 0.2,
            "rms_ratio": [1.9, 2.4, 3.3, 3.5, 4.1, 3.0, 9.0],
            "time_ratio": [0.36, 0.37, 0.38, 0.43, 0.40, 0.41, 0.35],
        }
    )
    m = median_verdicts(v).iloc[0]
    assert m["n"] == 6  # the round mirror is not a paper surface
    assert m["rms_ratio_median"] == pytest.approx(3.15, rel=1e-12)
    assert m["rms_ratio_ci_low"] <= 3.15 <= m["rms_ratio_ci_high"]
    assert m["rms_ratio_ci_low"] >= 1.9 and m["rms_ratio_ci_high"] <= 4.1
    assert m["wins"] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="prefix"):
        median_verdicts(v, prefix="nothing")


def test_verdicts_pick_the_best_of_each_side():
    def row(proc, v, r, t):
        return {
            "surface": "m",
            "process": proc,
            "method": "x",
            "stage_v_max_mm_s": v,
            "stage_a_max_mm_s2": v / 10,
            "rms_ca_nm": r,
            "pv_ca_nm": 5 * r,
            "process_time_min": t,
        }

    table = pd.DataFrame(
        [
            row("variable spot, a", 2.0, 1.0, 100),
            row("variable spot, b", 2.0, 0.5, 150),
            row("conventional, raster", 2.0, 2.0, 300),
            row("conventional, ideal dwell", math.inf, 0.1, 90),
            row("variable spot, b", 200.0, 0.5, 140),
            row("conventional, raster", 200.0, 0.25, 200),
        ]
    )
    v = verdicts(table).set_index("stage_v_max_mm_s")
    assert list(v.index) == [2.0, 200.0]  # the unlimited (ideal) row is not a stage
    assert v.loc[2.0, "winner"] == "variable spot" and v.loc[2.0, "rms_ratio"] == 0.25
    assert v.loc[2.0, "time_ratio"] == pytest.approx(0.5)
    assert v.loc[200.0, "winner"] == "conventional" and v.loc[200.0, "rms_ratio"] == 2.0


def _h2h_maps():
    st = f2.FiguringSettings(max_iter=2, centre_size_mm=72.0)
    sp = paper_cases(15.0)[1:2]
    return [(f"s{seed}", ensemble_surface(seed, 16.0, **SMALL), sp, st) for seed in (3, 0)]


def test_head_to_head_maps_on_a_process_pool_give_the_serial_rows():
    """One map per worker: the same rows, to the bit, in the maps' order."""
    import concurrent.futures as cf

    warnings.simplefilter("ignore")
    maps, stages = _h2h_maps(), [StageLimits(20.0, 2.0)]
    here = head_to_head(maps, stages, dwell_floors_s=[0.0])
    with cf.ProcessPoolExecutor(max_workers=2) as pool:
        pooled = head_to_head(maps, stages, dwell_floors_s=[0.0], executor=pool)
    pd.testing.assert_frame_equal(pooled, here, check_exact=True)
    assert tuple(here.columns) == COLUMNS
    assert list(dict.fromkeys(here["surface"])) == ["s3", "s0"]
    assert {p.split(",")[0] for p in here["process"]} == {"variable spot", "conventional"}


def test_a_failed_head_to_head_map_is_named():
    maps = _h2h_maps()
    label, z, sp, st = maps[1]
    wide = [f2.CaseSpec("too wide", 2, 500.0, margin_mm=15.0)]
    with pytest.raises(RuntimeError, match=r"map 's0' failed \(ValueError"):
        head_to_head(
            [maps[0], (label, z, wide, st)],
            [StageLimits(20.0, 2.0)],
            executor=SerialExecutor(),
        )
