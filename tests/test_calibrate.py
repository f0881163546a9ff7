"""``reproduce --estimate``: the expected times scaled by one round timed on this host.

The member must be the one notebook 10 runs (its rows are the committed ensemble's rows),
the scaling must be the measured ratio (and the workers' for a pool notebook), and bad
input is one line before anything runs.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from vsibf.compendium import calibrate, cli
from vsibf.compendium import reproduce as rp
from vsibf.compendium.manifest import (
    MANIFEST,
    REFERENCE_ROUND_S,
    REFERENCE_WORKERS,
    REPO_ROOT,
    NotebookEntry,
)
from vsibf.judge.ensemble import ensemble_setup, run_member, timed_rounds
from vsibf.pipeline import PAPER_SURFACE, cases_named, default_workers
from vsibf.pipeline.cases import BEST_IMPROVED

ENSEMBLE_CSV = REPO_ROOT / "paper_tables" / "table2_ensemble.csv"


@pytest.fixture(autouse=True)
def _never_execute(monkeypatch):
    import papermill

    def boom(*a, **k):
        raise AssertionError("--estimate executed a notebook")

    monkeypatch.setattr(papermill, "execute_notebook", boom)


def _entry(name: str, minutes: float, pool: bool = False) -> NotebookEntry:
    return NotebookEntry(name=name, description="", outputs=(), est_minutes=minutes, pool=pool)


def test_scaled_minutes_are_the_expected_times_times_the_measured_ratios():
    entries = [_entry("a", 0.1), _entry("b", 8.0, pool=True)]
    rows = calibrate.scaled_minutes(entries, 6.0, 4, reference_s=4.0, reference_workers=2)
    assert [r[0] for r in rows] == ["a", "b"]
    assert [r[1] for r in rows] == [0.1, 8.0]
    # 1.5x slower rounds; the pool notebook also runs on twice the workers.
    np.testing.assert_allclose([r[2] for r in rows], [0.15, 6.0], rtol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "4", None])
@pytest.mark.parametrize("name", ["round_s", "reference_s"])
def test_a_bad_time_is_refused_by_name(name, bad):
    kw = {"round_s": 4.0, "workers": 2, "reference_s": 4.0, name: bad}
    with pytest.raises(ValueError, match=f"{name}=.*positive, finite number of seconds"):
        calibrate.scaled_minutes([_entry("a", 1.0)], **kw)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
@pytest.mark.parametrize("name", ["workers", "reference_workers"])
def test_a_bad_worker_count_is_refused_by_name(name, bad):
    kw = {"round_s": 4.0, "workers": 2, "reference_workers": 2, name: bad}
    with pytest.raises(ValueError, match=f"{name}=.*whole number of workers"):
        calibrate.scaled_minutes([_entry("a", 1.0)], **kw)


def test_the_reference_is_a_measured_time_of_the_right_size():
    # Measured here in a fresh clone (the README's Times paragraph): seconds, on this host's
    # two cores.
    assert 1.0 < REFERENCE_ROUND_S < 30.0 and REFERENCE_WORKERS == 2


def test_estimate_prints_every_selected_notebook_and_the_ratio(capsys, monkeypatch):
    monkeypatch.setattr(calibrate._compiled, "warm_in_subprocess", lambda: None)
    asked = []

    def timer(repeat):
        asked.append(repeat)
        return {"workers": 4, "round_s": [3.0 * REFERENCE_ROUND_S, 2.0 * REFERENCE_ROUND_S]}

    total = calibrate.estimate(["10", "12", "05"], repeat=2, timer=timer)
    out = capsys.readouterr().out
    assert asked == [2]
    chosen = [e for e in MANIFEST if e.name[:2] in ("10", "12", "05")]
    pool = 2.0 * REFERENCE_WORKERS / 4
    want = sum(e.est_minutes * (pool if e.pool else 2.0) for e in chosen)
    assert any(e.pool for e in chosen) and not all(e.pool for e in chosen)
    assert total == pytest.approx(want, rel=1e-12)
    assert f"this host takes 2.00x those times, {pool:.2f}x for a pool notebook" in out
    for e in chosen:
        assert (f"{e.name} (*)" in out) == e.pool and e.name in out
    assert "01_ibf_schematic" not in out
    n = rp.notebook_defaults(MANIFEST[0].path.parent / "10_robustness.ipynb")["n_seeds"]
    assert f"--only 10 -p n_seeds={n // 2}" in out


@pytest.mark.parametrize("repeat", [0, -2, 1.5, True])
def test_a_bad_repeat_is_refused_before_any_timing(repeat):
    def timer(r):
        raise AssertionError("timed with a bad repeat")

    with pytest.raises(ValueError, match="repeat="):
        calibrate.estimate(["10"], repeat=repeat, timer=timer)
    with pytest.raises(ValueError, match="repeat"):
        calibrate.round_times_s(repeat)
    with pytest.raises(ValueError, match="repeat"):
        timed_rounds("gaussian", 50.0, 3, ["case 1"], repeat=repeat, margin_mm=30.0)


def test_the_calibration_member_is_the_member_notebook_10_logs():
    """Run the calibration's member and find its rows in the committed ensemble."""
    m = calibrate.calibration_member()
    keys = ("surface_family", "corr_length_mm", "seed", "workers")
    setup = {k: v for k, v in m.items() if k not in keys}
    specs, settings, surface_kwargs = ensemble_setup(setup.pop("cases"), **setup)
    rows = pd.DataFrame(
        run_member(
            m["surface_family"], m["corr_length_mm"], m["seed"], specs, settings, surface_kwargs
        )
    )
    logged = pd.read_csv(ENSEMBLE_CSV)
    logged = logged[
        (logged["surface_family"] == m["surface_family"])
        & np.isclose(logged["corr_length_mm"], m["corr_length_mm"], rtol=0, atol=1e-9)
        & (logged["seed"] == m["seed"])
    ].set_index("case")
    assert sorted(logged.index) == sorted(rows["case"])
    for col in ("rms_centre_nm", "pv_centre_nm", "process_time_min"):
        # The CSV keeps 3 decimals: half a unit of the last.
        ours = rows.set_index("case")[col]
        np.testing.assert_allclose(ours, logged.loc[ours.index, col], rtol=0, atol=5.1e-4)


def test_rounds_are_timed_in_a_child_on_the_default_pool():
    timed = calibrate.round_times_s(1)
    assert timed["workers"] == default_workers()
    (t,) = timed["round_s"]
    assert math.isfinite(t) and t > 0


def test_ensemble_setup_takes_the_paper_recipe_for_none():
    specs, settings, kw = ensemble_setup(["case 2", "improved"], margin_mm=20.0, max_iter=7)
    assert [s.name for s in specs] == ["case 2", BEST_IMPROVED]
    assert all(s.margin_mm == 20.0 for s in specs)
    assert settings.max_iter == 7
    assert kw == {k: PAPER_SURFACE[k] for k in ("n_cells", "length_mm", "rms_nm", "pv_nm")}
    _, _, kw = ensemble_setup(["case 1"], margin_mm=30.0, n_cells=101, length_mm=100.0)
    assert (kw["n_cells"], kw["length_mm"]) == (101, 100.0)


def test_cases_named_lists_the_known_names_for_an_unknown_one():
    with pytest.raises(ValueError, match=r"no case named 'case 9'; known: \['case 1'"):
        cases_named(["case 1", "case 9"])


@pytest.mark.parametrize(
    "extra, flag",
    [
        (["--quick"], "--quick"),
        (["-p", "n_seeds=8"], "-p"),
        (["--out", "somewhere"], "--out"),
        (["--cell-timeout", "60"], "--cell-timeout"),
        (["-j", "1"], "--jobs"),
    ],
)
def test_estimate_refuses_what_it_would_ignore(extra, flag, capsys):
    assert cli.main(["reproduce", "--estimate", *extra]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"it takes no {flag}" in err, err


def test_estimate_with_an_unknown_notebook_is_a_usage_error(capsys):
    assert cli.main(["reproduce", "--estimate", "--only", "99"]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such notebook" in err


def test_a_failed_calibration_is_one_line(monkeypatch, capsys):
    monkeypatch.setattr(calibrate._compiled, "warm_in_subprocess", lambda: None)

    def fails(repeat):
        raise RuntimeError("timing the calibration round failed (exit code 1):\nplanted")

    monkeypatch.setattr(calibrate, "round_times_s", fails)
    assert cli.main(["reproduce", "--estimate", "--only", "10"]) == cli.EXIT_FAILED
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "planted" in err and "Traceback" not in err


def test_notebook_defaults_are_python_values(tiny_notebook):
    e = tiny_notebook("d", "a = 3\nb = [1.5, 2]\nc = len('xy')\nd = None\n")
    d = rp.notebook_defaults(e.path)
    assert (d["a"], d["b"], d["c"], d["d"]) == (3, [1.5, 2], ..., None)
