"""Head-to-head rows: the stage only times variable spot's line changes; who wins where."""

import math
import warnings

import pandas as pd
import pytest
from test_ensemble import SMALL, SerialExecutor

from vsibf.conventional import StageLimits
from vsibf.judge import COLUMNS, ensemble_surface, variable_spot_rows, verdicts
from vsibf.pipeline import case as f2
from vsibf.pipeline import paper_cases


@pytest.fixture(scope="module")
def case2():
    warnings.simplefilter("ignore")
    z = ensemble_surface(3, 16.0, **SMALL)
    st = f2.FiguringSettings(max_iter=3, centre_size_mm=72.0)
    return f2.run_case(z, paper_cases(15.0)[1], st, executor=SerialExecutor(), progress=False)


def test_variable_spot_residual_does_not_depend_on_the_stage(case2):
    stages = [StageLimits(2.0, 0.2), StageLimits(20.0, 2.0), StageLimits(200.0, 20.0)]
    rows = pd.DataFrame(variable_spot_rows(case2, stages, surface="s"))
    assert tuple(rows.columns) == COLUMNS
    assert rows["rms_ca_nm"].nunique() == 1
    assert rows["rms_ca_nm"].iloc[0] == pytest.approx(case2.metrics()["rms_whole_nm"])
    t = rows["process_time_min"].to_numpy()
    assert t[0] > t[1] >= t[2] > case2.total_time_s / 60  # faster steps, never below the scan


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
