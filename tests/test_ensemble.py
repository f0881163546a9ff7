"""Robustness ensemble, process time, error budget and the claims ledger."""

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vsibf.core.paper import PAPER_TABLE2
from vsibf.judge import ensemble as en
from vsibf.judge.claims import CLAIM_COLUMNS, README_END, README_START, VERDICTS
from vsibf.maps import pv, rms
from vsibf.pipeline import (
    PAPER_SURFACE,
    InlineExecutor,
    improved_cases,
    paper_cases,
    process_time,
)
from vsibf.pipeline import case as f2

pytestmark = pytest.mark.filterwarnings("ignore:target not reached")
REPO = Path(__file__).resolve().parents[1]
SMALL = {"n_cells": 32, "length_mm": 96.0}
SETTINGS = f2.FiguringSettings(max_iter=3, centre_size_mm=72.0)


SerialExecutor = InlineExecutor  # runs jobs in this process (fast, no pickling)


@pytest.fixture(scope="module")
def small_results():
    warnings.simplefilter("ignore")
    z = en.ensemble_surface(3, 16.0, **SMALL)
    specs = paper_cases(15.0) + improved_cases(15.0)[:1]
    return f2.run_cases(z, specs, SETTINGS, executor=SerialExecutor(), progress=False)


def test_surface_recipe_meets_rms_and_pv_for_every_seed():
    # Seed 5 at 30 mm is one whose PV/RMS a monotone cubic cannot reach (asinh fallback).
    for seed, cl in ((3, 50.0), (5, 30.0)):
        z = en.ensemble_surface(seed, cl)
        assert rms(z) == pytest.approx(12.9, rel=1e-9) and pv(z) == pytest.approx(60.0, rel=1e-9)
    assert z.attrs["pv_method"] == "asinh compression"
    raw = en.random_rough_surface(300, 300.0, 12.9, 30.0, 5)
    # Monotone: the order of the heights is the raw field's.
    np.testing.assert_array_equal(
        np.argsort(raw.values, axis=None), np.argsort(z.values, axis=None)
    )


def test_seed3_surface_is_notebook07s():
    z = en.ensemble_surface(PAPER_SURFACE["seed"], PAPER_SURFACE["corr_length_mm"])
    ref = en.random_rough_surface(300, 300.0, 12.9, 50.0, 3, pv_nm=60.0)
    np.testing.assert_array_equal(z.values, ref.values)


@pytest.mark.parametrize("name", ["06_scan_path_programming", "07_figuring_2d"])
def test_notebook_surface_parameters_are_the_recipe(name):
    """Notebooks 06 and 07 draw the recipe (``vsibf.pipeline.cases.PAPER_SURFACE``, as
    notebooks 10 and 12 do) without retyping it: each surface parameter is ``None`` (a
    reader turns it by giving a value), and the notebook draws with ``paper_surface``."""
    from vsibf.compendium.reproduce import notebook_parameters

    p = notebook_parameters(REPO / "notebooks" / f"{name}.ipynb")
    for k in PAPER_SURFACE:
        assert p[k]["default"] == "None", (k, p[k]["default"])
    src = (REPO / "notebooks" / f"{name}.py").read_text()
    assert "paper_surface(n_cells, length_mm, rms_nm, pv_nm, corr_length_mm, seed)" in src


def test_process_time_adds_line_changes(small_results):
    for res in small_results:
        t = process_time(res)
        assert t.scan_s == pytest.approx(res.total_time_s, rel=1e-12)
        assert t.process_s > t.scan_s
        assert t.change_s.size == res.n_lines - 1
        np.testing.assert_array_equal(t.change_s, np.maximum(t.step_s, t.diaphragm_s))
    # Case 2 (one programming, pitch W/2n = 6 mm): every stage step is the pitch at the scan
    # speed with 2 mm/s^2 ramps, i.e. pitch/v + v/a.
    c2 = small_results[1]
    v = float(c2.v_scan_mm_s[0][0])
    np.testing.assert_allclose(process_time(c2).step_s, 6.0 / v + v / 2.0, rtol=1e-9)
    # A faster stage shortens only the steps; the diaphragm's moves stay.
    fast = process_time(c2, step_speed_mm_s=50.0, step_accel_mm_s2=500.0)
    slow = process_time(c2)
    np.testing.assert_array_equal(fast.diaphragm_s, slow.diaphragm_s)
    assert np.all(fast.step_s < slow.step_s)
    # a change lasts as long as the longer of the two moves: it shortens only where the
    # stage's step was the longer one
    shorter = slow.step_s > slow.diaphragm_s
    np.testing.assert_array_less(fast.change_s[shorter], slow.change_s[shorter])
    np.testing.assert_array_equal(fast.change_s[~shorter], slow.change_s[~shorter])
    assert fast.process_s <= slow.process_s


def test_line_changes_etch_at_the_edges_only(small_results):
    from vsibf.pipeline.process import beam_on_metrics, line_change_removal

    c2 = small_results[1]  # case 2: one programming, lines along x1
    rem = line_change_removal(c2)
    v = rem.transpose("x1", "x2").values
    assert rem.shape == c2.error.shape and (v >= 0).all() and v.max() > 1e-3
    x1 = rem.x1.values
    # The beam waits margin_mm (15 mm) outside the part's x1 ends: the edges get the most,
    # the middle along x1 (63 mm from the beam, 1.75 FWHM of the largest aperture, 36 mm:
    # a Gaussian factor of 2e-4) next to nothing.
    mid = np.abs(x1 - x1.mean()) < 2.0
    assert v[mid].max() < 5e-4 * v.max()
    assert v[0].max() > 0.5 * v.max() or v[-1].max() > 0.5 * v.max()
    # Converged in the time step; a slower stage dwells longer and removes more.
    fine = line_change_removal(c2, dt_s=0.01).transpose("x1", "x2").values
    np.testing.assert_allclose(v, fine, rtol=2e-3, atol=1e-6 * v.max())
    slow = line_change_removal(c2, step_speed_mm_s=0.05, step_accel_mm_s2=0.01)
    assert float(slow.sum()) > 1.5 * float(rem.sum())
    # The metrics are the error minus that removal.
    m = beam_on_metrics(c2, rem)
    from vsibf.maps import surface_metrics

    ref = surface_metrics(c2.error - rem.transpose(*c2.error.dims), c2.centre_size_mm)
    assert m["rms_whole_beam_on_nm"] == pytest.approx(ref["rms_whole_nm"], rel=1e-12)
    assert m["line_change_peak_nm"] == pytest.approx(v[c2.aperture].max(), rel=1e-12)
    with pytest.raises(ValueError, match="dt_s"):
        line_change_removal(c2, dt_s=0.0)


def test_planned_scan_time_is_the_run_cases_time(small_results):
    from vsibf.pipeline.process import planned_scan_time_s

    z = en.ensemble_surface(3, 16.0, **SMALL)
    for res in small_results:
        t = planned_scan_time_s(z, res.spec, SETTINGS)
        assert t == pytest.approx(res.total_time_s, rel=1e-9)
    # A narrower margin shortens every line by 2 x 5 mm: less time.
    narrow = dataclasses.replace(small_results[2].spec, margin_mm=10.0)
    assert planned_scan_time_s(z, narrow, SETTINGS) < small_results[2].total_time_s


def test_error_budget_parts_add_up_to_the_error(small_results):
    for res in small_results:
        b = en.error_budget_row(res)
        assert b["total_rms_centre_nm"] == pytest.approx(res.metrics()["rms_centre_nm"])
        sup = en._superposed_targets(res)
        err = (res.desired - sup) + (sup - res.predicted)
        np.testing.assert_allclose(err.values, res.error.transpose("x1", "x2").values, atol=1e-9)
    # Deconvolution programs the superposition itself: its programmed map is that sum.
    dec = small_results[3]
    np.testing.assert_allclose(
        en._superposed_targets(dec).values, dec.programmed.transpose("x1", "x2").values, atol=1e-9
    )


def test_error_budget_takes_the_cases_own_centre_region(small_results):
    # A case whose centre is the aperture less a 15 mm margin (a measured part's way): the
    # budget's centre is that region, as its metrics' (not a fixed 240 mm square).
    res = dataclasses.replace(small_results[1], centre_size_mm=None, centre_margin_mm=15.0)
    assert res.regions == {"centre_margin_mm": 15.0}
    b = en.error_budget_row(res)
    m = res.metrics()
    assert b["total_rms_centre_nm"] == pytest.approx(m["rms_centre_nm"], rel=1e-12)
    assert b["total_rms_whole_nm"] == pytest.approx(m["rms_whole_nm"], rel=1e-12)
    assert m["rms_centre_nm"] != pytest.approx(m["rms_whole_nm"], rel=1e-3)  # a real region
    with pytest.raises(ValueError, match="centre_size_mm or centre_margin_mm"):
        _ = dataclasses.replace(res, centre_margin_mm=None).regions


def test_run_ensemble_logs_resumes_and_drops_a_torn_row(tmp_path, monkeypatch):
    calls = []
    real = en.run_cases

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(en, "run_cases", counting)
    specs = paper_cases(15.0)[1:2]
    log = tmp_path / "rows.csv"
    kw = {"log_path": log, "surface_kwargs": SMALL, "executor": SerialExecutor(), "progress": None}
    rows = en.run_ensemble([3, 7], [16.0], specs, SETTINGS, **kw)
    assert len(calls) == 2 and list(rows["seed"]) == [3, 7]
    # A kill mid-append leaves a torn last row: it is dropped and only that member reruns.
    text = log.read_text()
    log.write_text(text[: text.rfind("\n", 0, len(text) - 1) + 1] + "case 2,4,24.0,Fal")
    again = en.run_ensemble([3, 7], [16.0], specs, SETTINGS, **kw)
    assert len(calls) == 3
    pd.testing.assert_frame_equal(again, rows)
    # Other parameters: the old log is kept aside, not mixed in.
    other = f2.FiguringSettings(max_iter=2, centre_size_mm=72.0)
    en.run_ensemble([3], [16.0], specs, other, **kw)
    assert (tmp_path / "rows.stale.csv").exists() and len(calls) == 4


def test_run_ensemble_rejects_bad_input_before_work(tmp_path):
    specs = paper_cases(15.0)
    with pytest.raises(ValueError, match="seeds"):
        en.run_ensemble([-1], [16.0], specs, SETTINGS, log_path=tmp_path / "x.csv")
    with pytest.raises(ValueError, match="corr_lengths_mm"):
        en.run_ensemble([3], [0.0], specs, SETTINGS, log_path=tmp_path / "x.csv")
    with pytest.raises(ValueError, match="at least one"):
        en.run_ensemble([], [16.0], specs, SETTINGS, log_path=tmp_path / "x.csv")
    assert not (tmp_path / "x.csv").exists()


def _fake_rows(rng):
    rows = []
    for cl in (30.0, 50.0):
        for seed in range(5):
            for case, ref in PAPER_TABLE2.items():
                row = {"case": case, "corr_length_mm": cl, "seed": seed}
                for q in (*en.METRICS, "scan_time_min", "process_time_min", *en.BUDGET):
                    base = ref.get(q, 1.0)
                    row[q] = base * (1 + (0.1 if cl == 50.0 else 1.0) * rng.standard_normal())
                rows.append(row)
    return pd.DataFrame(rows)


def test_summary_is_recomputed_from_rows():
    rows = _fake_rows(np.random.default_rng(0))
    s = en.summarise(rows)
    g = rows[(rows["case"] == "case 2") & (rows["corr_length_mm"] == 50.0)]["rms_centre_nm"]
    got = s[(s["case"] == "case 2") & (s["corr_length_mm"] == 50.0)]
    got = got[got["quantity"] == "rms_centre_nm"].iloc[0]
    assert got["n"] == 5 and got["mean"] == pytest.approx(g.mean())
    assert got["sd"] == pytest.approx(g.std(ddof=1)) and got["p50"] == pytest.approx(g.median())
    assert got["p10"] <= got["p50"] <= got["p90"]


def test_consistency_picks_the_length_that_matches():
    # Members at 50 mm scatter 10 % around the paper's numbers, at 30 mm by 100 %.
    cons = en.paper_consistency(_fake_rows(np.random.default_rng(1)))
    best_cl, score, _, _ = en.best_matching(cons)
    assert best_cl == 50.0 and score > 0.8
    frac = cons["fraction_within"].dropna()
    assert ((frac >= 0) & (frac <= 1)).all()


def test_same_surface_ratio():
    rows = _fake_rows(np.random.default_rng(2))
    better = rows[rows["case"] == "case 2"].copy()
    better["case"] = "improved"
    better["rms_centre_nm"] *= 0.5
    out = en.same_surface_ratio(pd.concat([rows, better]), "improved")
    assert out["members"] == 10 and out["rms_ratio_p50"] == pytest.approx(0.5)
    assert out["time_ratio_p50"] == pytest.approx(1.0)


# ----------------------------------------------------------- outputs of the notebooks


def test_quick_ensemble_outputs(quick_outputs):
    t = quick_outputs / "paper_tables"
    rows = pd.read_csv(t / "table2_ensemble.csv")
    t2 = pd.read_csv(t / "table2_three_cases.csv")
    assert set(t2.columns) <= set(rows.columns)
    assert {"seed", "corr_length_mm", "scan_time_min", "process_time_min"} <= set(rows.columns)
    assert (rows["process_time_min"] >= rows["scan_time_min"]).all()
    np.testing.assert_allclose(rows["scan_time_min"], rows["total_time_min"], atol=1e-3)
    assert len(rows) == 2 * 2 * 2 * 4  # families x seeds x lengths x cases (quick parameters)
    assert set(rows["surface_family"]) == {"gaussian", "power-law"}
    summary = pd.read_csv(t / "table2_ensemble_summary.csv")
    again = en.summarise(rows)
    keys = ["surface_family", "case", "corr_length_mm", "quantity"]
    merged = summary.merge(again, on=keys, suffixes=("", "_r"))
    assert len(merged) == len(summary)
    np.testing.assert_allclose(merged["mean"], merged["mean_r"], atol=1e-3)


def test_quick_claims_ledger(quick_outputs):
    t = quick_outputs / "paper_tables"
    claims = pd.read_csv(t / "claims.csv")
    assert tuple(claims.columns) == CLAIM_COLUMNS and len(claims) >= 12
    assert set(claims["verdict"]) <= set(VERDICTS)
    for ev in claims["evidence"]:
        name = ev.split(" ")[0]
        assert (t / name).exists(), ev  # every verdict is backed by a named file
    assert claims["ours"].notna().all()


# ----------------------------------------------------------- the committed results


def test_committed_ensemble_reproduces_table2():
    """The Gaussian seed-3 / 50 mm members are notebook 07's Table 2 rows, number for number."""
    t = REPO / "paper_tables"
    rows = pd.read_csv(t / "table2_ensemble.csv", dtype=str)
    rows = rows[rows.get("surface_family", "gaussian") == "gaussian"]
    t2 = pd.read_csv(t / "table2_three_cases.csv", dtype=str).set_index("case")
    mine = rows[(rows["seed"] == "3") & (rows["corr_length_mm"].astype(float) == 50.0)]
    assert set(mine["case"]) <= set(t2.index) and len(mine) >= 4
    for _, r in mine.iterrows():
        for col in t2.columns:
            assert r[col] == t2.loc[r["case"], col], (r["case"], col)


def test_readme_results_are_the_committed_ledger():
    readme = (REPO / "README.md").read_text()
    md = (REPO / "paper_tables" / "claims.md").read_text().rstrip()
    i, j = readme.index(README_START), readme.index(README_END)
    assert readme[i + len(README_START) : j].strip() == md.strip()


# ----------------------------------------------------------- the power-law family


def _psd_over_model_slope(z, corr_mm, alpha, f_lo=0.02, f_hi=0.45):
    """Log-log slope of (radially averaged 2-D PSD) / (the ABC model's shape): 0 if it fits."""
    v = np.asarray(z.values, float)
    dx = float(np.diff(z.x1.values[:2])[0])
    p = (np.abs(np.fft.fft2(v)) ** 2).ravel()
    f = np.fft.fftfreq(v.shape[0], d=dx)
    fr = np.hypot(f[:, None], f[None, :]).ravel()
    edges = np.geomspace(f_lo, f_hi, 14)
    idx = np.digitize(fr, edges)
    mid = np.sqrt(edges[:-1] * edges[1:])
    avg = np.array([p[idx == i].mean() for i in range(1, edges.size)])
    model = (1 + (corr_mm * mid) ** 2) ** (-(1 + alpha) / 2)
    return np.polyfit(np.log(mid), np.log(avg / model), 1)[0]


def test_power_law_surface_has_the_slope_and_the_recipe():
    from vsibf.maps.surface import POWER_LAW_ALPHA, power_law_surface

    z = power_law_surface(256, 256.0, 12.9, 16.0, 3)
    assert rms(z) == pytest.approx(12.9, rel=1e-9) and abs(float(z.mean())) < 1e-9
    # The PSD is the ABC model with alpha = 1.55 (2-D slope -2.55 above 1/16 per mm) ...
    assert _psd_over_model_slope(z, 16.0, POWER_LAW_ALPHA) == pytest.approx(0.0, abs=0.1)
    # ... and not a Gaussian-autocorrelation or a steeper one.
    assert abs(_psd_over_model_slope(z, 16.0, 3.0)) > 0.8
    g = en.random_rough_surface(256, 256.0, 12.9, 16.0, 3)
    assert abs(_psd_over_model_slope(g, 16.0, POWER_LAW_ALPHA, f_hi=0.15)) > 1.0
    # Seeded: same seed, same map; another seed, another map.
    np.testing.assert_allclose(
        z.values, power_law_surface(256, 256.0, 12.9, 16.0, 3).values, rtol=1e-12
    )
    assert not np.allclose(z.values, power_law_surface(256, 256.0, 12.9, 16.0, 4).values)
    with pytest.raises(ValueError, match="alpha"):
        power_law_surface(64, 64.0, 12.9, 8.0, 3, alpha=0.0)
    # The ensemble's recipe: exact RMS and PV on the power-law family too.
    e = en.ensemble_surface(3, 30.0, family="power-law")
    assert rms(e) == pytest.approx(12.9, rel=1e-9) and pv(e) == pytest.approx(60.0, rel=1e-9)
    assert e.attrs["surface_family"] == "power-law"
    with pytest.raises(ValueError, match="family"):
        en.ensemble_surface(3, 30.0, family="fractal")


def test_run_ensemble_adds_a_family_to_an_old_log(tmp_path, monkeypatch):
    calls = []
    real = en.run_cases

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(en, "run_cases", counting)
    specs = paper_cases(15.0)[1:2]
    log = tmp_path / "rows.csv"
    kw = {"log_path": log, "surface_kwargs": SMALL, "executor": SerialExecutor(), "progress": None}
    first = en.run_ensemble([3], [16.0], specs, SETTINGS, **kw)
    # A log written before the families had no surface_family column: it is Gaussian.
    pd.read_csv(log).drop(columns="surface_family").to_csv(log, index=False)
    both = en.run_ensemble(
        [3], [16.0], specs, SETTINGS, surface_families=("gaussian", "power-law"), **kw
    )
    assert len(calls) == 2  # only the power-law member ran
    assert list(both["surface_family"]) == ["gaussian", "power-law"]
    np.testing.assert_allclose(
        both["rms_centre_nm"].iloc[0], first["rms_centre_nm"].iloc[0], rtol=1e-6
    )
    assert both["rms_centre_nm"].iloc[1] != pytest.approx(both["rms_centre_nm"].iloc[0])
    s = en.summarise(both)
    assert set(s["surface_family"]) == {"gaussian", "power-law"}
    with pytest.raises(ValueError, match="surface_families"):
        en.run_ensemble([3], [16.0], specs, SETTINGS, surface_families=("fractal",), **kw)


def test_margin_time_table_over_the_surfaces():
    from vsibf.pipeline.process import planned_scan_time_s

    c1, c2, c3 = paper_cases(15.0)
    t = en.margin_time_table(
        [3, 7], [16.0], c3, c2, SETTINGS, [10.0, 15.0], surface_kwargs=SMALL
    ).set_index("margin_mm")
    assert list(t["n"]) == [2, 2]
    assert t.loc[10.0, "scan_time_min"] < t.loc[15.0, "scan_time_min"]
    z = [en.ensemble_surface(s, 16.0, **SMALL) for s in (3, 7)]
    want = np.median([planned_scan_time_s(x, c3, SETTINGS) for x in z]) / 60
    assert t.loc[15.0, "scan_time_min"] == pytest.approx(want, rel=1e-12)
    assert t.loc[15.0, "scan_time_ci_low"] <= want <= t.loc[15.0, "scan_time_ci_high"]
    assert t.loc[15.0, "ratio_to_reference"] > 1.0  # case 3 (W = 12 mm) is slower than case 2
    with pytest.raises(ValueError, match="margins_mm"):
        en.margin_time_table([3], [16.0], c3, c2, SETTINGS, [-1.0], surface_kwargs=SMALL)


def test_margin_time_table_on_a_process_pool_matches_the_inline_run():
    """One surface per job on a pool: the same table, to the bit, as in this process."""
    import concurrent.futures as cf

    c1, c2, c3 = paper_cases(15.0)
    args = ([3, 7], [16.0, 20.0], c3, c2, SETTINGS, [10.0, 15.0])
    here = en.margin_time_table(*args, surface_kwargs=SMALL)
    with cf.ProcessPoolExecutor(2) as pool:
        there = en.margin_time_table(*args, surface_kwargs=SMALL, executor=pool)
    pd.testing.assert_frame_equal(here, there, check_exact=True)
    assert list(here["n"]) == [4, 4]


def test_members_on_a_process_pool_match_the_inline_run(tmp_path):
    """Whole members in worker processes give the rows of members run here, to the bit."""
    import concurrent.futures as cf

    specs = paper_cases(15.0)[1:2]
    kw = {"surface_kwargs": SMALL, "progress": None}
    inline = en.run_ensemble(
        [3, 7],
        [16.0],
        specs,
        SETTINGS,
        log_path=tmp_path / "a.csv",
        executor=SerialExecutor(),
        **kw,
    )
    with cf.ProcessPoolExecutor(max_workers=2) as pool:
        pooled = en.run_ensemble(
            [3, 7], [16.0], specs, SETTINGS, log_path=tmp_path / "b.csv", executor=pool, **kw
        )
    pd.testing.assert_frame_equal(pooled, inline, check_exact=True)
