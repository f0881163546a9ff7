"""The claims ledger's rules can fail, carry their uncertainty and keep their ids."""

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vsibf.core import write_table
from vsibf.judge import claims as cl
from vsibf.pipeline.case import PAPER_TABLE2

CASES = ("case 1", "case 2", "case 3", "improved")


# ----------------------------------------------------------------------------- rules


def _failing_value(rule: cl.Rule) -> float:
    if rule.kind == "relative":
        return rule.paper * (1 + 2 * rule.fair)
    if rule.kind == "fraction":
        return rule.fair / 2
    return rule.fair * 10


@pytest.mark.parametrize("claim", cl.CLAIMS, ids=lambda c: c.claim_id)
def test_every_rule_has_a_failing_branch(claim):
    rule = claim.rule
    assert rule.verdict(_failing_value(rule)) == "not reproduced"
    assert "not reproduced" in rule.describe()


def test_rule_branches():
    rel = cl.residual_rule(2.0)
    assert rel.verdict(2.4) == "reproduced"  # 20 % off
    assert rel.verdict(1.2) == "partly"  # 40 % off
    assert rel.verdict(0.5) == "not reproduced"  # 75 % off
    assert rel.verdict(3.5) == "not reproduced"
    # The interval [1.9, 2.1] holds the paper's number: the best end is 0 % off.
    assert rel.verdict_interval(1.9, 2.1) == "reproduced"
    assert rel.verdict_interval(1.1, 1.4) == "partly"  # 45 % and 30 % off: partly at both ends
    assert rel.verdict_interval(1.0, 2.2) == "undecided"  # holds 2.0 (0 %) and 1.0 (50 %)
    assert cl.FRACTION.verdict(0.85) == "reproduced"
    assert cl.FRACTION.verdict(0.6) == "partly"
    assert cl.FRACTION.verdict(0.0) == "not reproduced"
    bound = cl.Rule("at_most", 1.0, 2.0)
    # C33's old rule said "partly" at 12.8x; this one cannot.
    assert bound.verdict(12.8) == "not reproduced"
    assert bound.verdict(0.9) == "reproduced"
    assert bound.verdict(1.5) == "partly"


def test_interval_straddling_a_threshold_is_undecided():
    assert cl.FRACTION.verdict_interval(0.7, 0.9) == "undecided"
    assert cl.FRACTION.verdict_interval(0.4, 0.6) == "undecided"
    assert cl.FRACTION.verdict_interval(0.81, 0.95) == "reproduced"
    assert cl.residual_rule(1.0).verdict_interval(0.6, 0.8) == "undecided"  # 40 % and 20 %
    assert cl.Rule("at_most", 1.0, 2.0).verdict_interval(1.9, 4.1) == "undecided"
    assert cl.FRACTION.verdict_interval(float("nan"), float("nan")) == "undecided"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"kind": "ratio", "good": 1, "fair": 2}, "kind"),
        ({"kind": "fraction", "good": 0.5, "fair": 0.8}, "fair <= good"),
        ({"kind": "at_most", "good": 2, "fair": 1}, "good <= fair"),
        ({"kind": "relative", "good": 0.1, "fair": 0.2}, "paper"),
    ],
)
def test_bad_rules_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        cl.Rule(**kwargs)


# ----------------------------------------------------------------------------- bootstrap


def test_bootstrap_ci_is_seeded_and_covers_the_median():
    v = np.random.default_rng(1).normal(10.0, 1.0, 16)
    lo, hi = cl.bootstrap_ci(v)
    assert (lo, hi) == cl.bootstrap_ci(v)  # same seed, same interval (a pure function)
    assert lo < np.median(v) < hi
    assert hi - lo < 2.0  # ~ 2 x 1.25 sd / sqrt(16) for a normal sample
    lo2, hi2 = cl.bootstrap_ci(np.tile(v, 16))
    assert hi2 - lo2 < (hi - lo) / 2  # 16x the members: about 4x narrower
    assert all(np.isnan(cl.bootstrap_ci([1.0])))
    with pytest.raises(ValueError, match="statistic"):
        cl.bootstrap_ci(v, "mode")


def test_knife_edge_fraction_is_undecided_and_not_robust():
    # 10 members, 5 hold: 0.5 sits on the partly threshold; the interval straddles it.
    m = np.r_[np.full(5, 0.3), np.full(5, -0.3)][:, None]
    r = cl.judge_sample(cl.FRACTION, cl.Sample("g", 50.0, margins=m))
    assert r["ours"] == pytest.approx(0.5, abs=1e-12) and r["verdict"] == "undecided"
    # Clear-cut: every member holds by a 30 % gap.
    r = cl.judge_sample(cl.FRACTION, cl.Sample("g", 50.0, margins=np.full((10, 1), 0.3)))
    assert r["verdict"] == "reproduced" and r["robust_to_noise"]
    # Deterministic 0.81 with gaps of 0.5 %: a 1 % noise can flip a fifth of them.
    m = np.r_[np.full(81, 0.005), np.full(19, -0.5)][:, None]
    r = cl.judge_sample(cl.FRACTION, cl.Sample("g", 50.0, margins=m, sampled=False), rel_tol=0.01)
    assert r["verdict"] == "reproduced" and not r["robust_to_noise"]
    # Sampled: every member holds, 3 of 10 by 0.5 %: the interval [1, 1] can fall to 0.7.
    m = np.r_[np.full(7, 0.3), np.full(3, 0.005)][:, None]
    r = cl.judge_sample(cl.FRACTION, cl.Sample("g", 50.0, margins=m), rel_tol=0.01)
    assert r["verdict"] == "reproduced" and not r["robust_to_noise"]
    m = np.r_[np.full(8, 0.3), np.full(2, 0.005)][:, None]  # 0.8 at worst: still reproduced
    assert cl.judge_sample(cl.FRACTION, cl.Sample("g", 50.0, margins=m))["robust_to_noise"]
    # No member has the number: not testable (not "undecided").
    s = cl.Sample("g", 50.0, values=np.array([np.nan, np.nan]))
    assert cl.judge_sample(cl.residual_rule(1.0), s)["verdict"] == "not testable"
    # A value 0.5 % inside a bound is not robust to 1 %, robust to 0.1 %.
    s = cl.Sample("1-D", float("nan"), values=np.array([0.995]), sampled=False)
    assert not cl.judge_sample(cl.Rule("at_most", 1.0, 2.0), s, rel_tol=0.01)["robust_to_noise"]
    assert cl.judge_sample(cl.Rule("at_most", 1.0, 2.0), s, rel_tol=0.001)["robust_to_noise"]


# ----------------------------------------------------------------------------- ids


def test_claim_ids_are_stable_and_unique():
    ids = [c.claim_id for c in cl.CLAIMS]
    assert len(ids) == len(set(ids))
    assert all(re.fullmatch(r"C\d\d", i) for i in ids)
    assert "C22" not in ids and "C24" not in ids  # dropped duplicates keep their numbers free
    assert cl.TABLE2_IDS[("case 2", "rms_centre_nm")] == "C09"
    assert cl.TIME_IDS["case 3"] == "C21"
    by_id = {c.claim_id: c for c in cl.CLAIMS}
    assert "ordering" in by_id["C25"].claim and "fine-tuning" in by_id["C28"].claim
    assert "conventional" in by_id["C33"].claim


# ----------------------------------------------------------------------------- the ledger


def _rows(family: str, corr: float, scale: float, n_seeds: int, rng) -> list[dict]:
    """Members whose Table 2 numbers are ``scale`` x the paper's (2 % scatter)."""
    out = []
    for seed in range(n_seeds):
        for k, case in enumerate(CASES):
            ref = PAPER_TABLE2.get(case, PAPER_TABLE2["case 2"])
            row = {"seed": seed, "corr_length_mm": corr, "case": case, "surface_family": family}
            for q in cl.METRICS:
                row[q] = ref[q] * scale * (1 + 0.02 * rng.standard_normal())
            row["scan_time_min"] = ref["total_time_min"] * (1 + 0.001 * k)
            row["tuned_rate_sum_nm_s"] = 2.9 if case == "case 1" else np.nan
            row["tuned_rmsd_nm"] = 0.9 if case == "case 1" else np.nan
            out.append(row)
    return out


@pytest.fixture()
def tables(tmp_path):
    rng = np.random.default_rng(0)
    rows = (
        _rows("gaussian", 50.0, 1.0, 8, rng)
        + _rows("gaussian", 100.0, 3.0, 8, rng)
        + _rows("power-law", 50.0, 0.2, 8, rng)
    )
    pd.DataFrame(rows).to_csv(tmp_path / "table2_ensemble.csv", index=False)
    fig9 = [
        {"width_mm": w, "layers": n, "crossed": c, "rmsd_programmed_nm": w * 0.1 / n}
        for w in (6.0, 12.0, 24.0)
        for n in (2, 4)
        for c in (False, True)
    ]
    pd.DataFrame(fig9).to_csv(tmp_path / "fig09_programming_rmsd.csv", index=False)
    pd.DataFrame({"target": ["fig5_demo"], "rmsd_pct_of_range": [1.7]}).to_csv(
        tmp_path / "line_optimisation_quality_gps.csv", index=False
    )
    pd.DataFrame(
        {
            "process": ["dwell -> motion within stage limits (realised)", "variable spot (x)"],
            "residual_rms_nm": [0.01, 0.128],
        }
    ).to_csv(tmp_path / "conventional_vs_variable_spot.csv", index=False)
    return tmp_path


def test_ledger_judges_every_surface_with_one_rule(tables):
    ledger, by = cl.build_claims(tables)
    assert tuple(ledger.columns) == cl.CLAIM_COLUMNS
    assert tuple(by.columns) == cl.BY_SURFACE_COLUMNS
    assert set(ledger["verdict"]) | set(by["verdict"]) <= set(cl.VERDICTS)
    c09 = by[by["claim_id"] == "C09"].set_index(["surface_family", "corr_length_mm"])
    assert len(c09) == 3  # every surface reported
    # Members at the paper's numbers: reproduced; at 3x or 0.2x them: not reproduced.
    assert c09.loc[("gaussian", 50.0), "verdict"] == "reproduced"
    assert c09.loc[("gaussian", 100.0), "verdict"] == "not reproduced"
    assert c09.loc[("power-law", 50.0), "verdict"] == "not reproduced"
    assert c09.loc[("gaussian", 50.0), "n"] == 8
    lo, hi = c09.loc[("gaussian", 50.0), ["ci_low", "ci_high"]]
    assert lo <= c09.loc[("gaussian", 50.0), "ours"] <= hi
    assert hi / lo - 1 < 0.05  # 2 % scatter, 8 members
    # The headline is the surface most consistent with Table 2, the others listed.
    head = ledger.set_index("claim_id")
    assert head.loc["C09", "surface"].startswith("gaussian 50 mm")
    assert "gaussian 100 mm: not reproduced" in head.loc["C09", "elsewhere"]
    assert "power-law 50 mm: not reproduced" in head.loc["C09", "elsewhere"]
    assert head.loc["C33", "verdict"] == "not reproduced"  # 12.8x
    assert head.loc["C33", "ours"] == pytest.approx(12.8, rel=1e-12)
    assert head.loc["C27", "verdict"] == "reproduced"  # the fig9 grid falls everywhere
    assert head.loc["C28", "verdict"] == "reproduced"
    # Members at the paper's own numbers obey its ordering (0.40 < 0.66 < 1.24 nm).
    assert head.loc["C25", "verdict"] == "reproduced" and head.loc["C23", "ours"] == pytest.approx(
        1.0, abs=1e-12
    )
    assert "C32" in set(head.index) and head.loc["C32", "verdict"] == "not testable"
    assert head.loc["C34", "verdict"] == "not testable"  # no head-to-head table here


def test_head_to_head_claims_on_the_median_over_surfaces(tables):
    rows = []
    for v, rr, tr in ((2.0, [1.9, 3.3, 3.5, 4.1], [0.36, 0.37, 0.38, 0.43]),
                      (200.0, [20.0, 29.0, 29.4, 32.8], [0.99, 1.02, 1.03, 1.04])):  # fmt: skip
        for i, (r, t) in enumerate(zip(rr, tr)):
            rows.append({"surface": f"paper surface (seed {i})", "surface_family": "gaussian",
                         "stage_v_max_mm_s": v, "stage_a_max_mm_s2": v / 10,
                         "rms_ratio": r, "time_ratio": t})  # fmt: skip
    pd.DataFrame(rows).to_csv(tables / "vs_conventional_2d_verdicts.csv", index=False)
    head = cl.build_claims(tables)[0].set_index("claim_id")
    # The median (3.4x), not the worst row (4.1x); its interval reaches 1.9x, below the
    # partly bound of 2: undecided. At the fast stage 29x: not reproduced.
    assert head.loc["C32", "ours"] == pytest.approx(3.4, rel=1e-12)
    assert head.loc["C32", "verdict"] == "undecided"
    assert "stage 200 mm/s, 20 mm/s^2" in head.loc["C32", "elsewhere"]
    assert "not reproduced (29.2)" in head.loc["C32", "elsewhere"]
    # The time axis: 0.375x at the slow stage (reproduced), ~1x at the fast one.
    assert head.loc["C34", "ours"] == pytest.approx(0.375, rel=1e-12)
    assert head.loc["C34", "verdict"] == "reproduced"


def test_verdict_flips_takes_a_tolerance_per_claim(tables):
    base = cl.verdict_flips(tables)
    assert not base.set_index(["claim_id", "surface_family", "corr_length_mm"]).loc[
        ("C19", "gaussian", 50.0), "flips"
    ]
    # C19's time sits on the paper's: a 30 % tolerance crosses both bands.
    wide = cl.verdict_flips(tables, {"C19": 0.3, "default": 0.0})
    w = wide.set_index(["claim_id", "surface_family", "corr_length_mm"])
    assert w.loc[("C19", "gaussian", 50.0), "flips"]
    assert not w.loc[("C20", "gaussian", 50.0), "flips"]
    # By quantity kind: scan times are "exact" (verify's kinds); 30 % on them flips C19 too.
    by_kind = cl.verdict_flips(tables, {"exact": 0.3})
    k = by_kind.set_index(["claim_id", "surface_family", "corr_length_mm"])
    assert k.loc[("C19", "gaussian", 50.0), "flips"]
    assert cl.NOISE_REL_TOL["residual"] == pytest.approx(0.08, abs=1e-12)
    assert {c.kind for c in cl.CLAIMS} <= set(cl.KINDS)
    with pytest.raises(ValueError, match="rel_tol"):
        cl.verdict_flips(tables, 1.5)


def test_missing_tables_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="table2_ensemble.csv"):
        cl.build_claims(tmp_path)


def test_case3_notes_say_unexplained_and_judge_the_margin_times():
    margins = pd.DataFrame(
        {
            "case": "case 3",
            "margin_mm": [20.0, 30.0],
            "reference": "case 2",
            "n": 20,
            "scan_time_min": [795.6, 901.5],
            "scan_time_ci_low": [790.0, 895.0],
            "scan_time_ci_high": [800.0, 905.0],
            "ratio_to_reference": [3.55, 4.02],
            "reference_surface": "seed 3, cl 50 mm",
            "reference_rms_centre_nm": [0.47, 0.468],
            "paper_rms_centre_nm": 1.24,
        }
    )
    ids = list(cl.CASE3_RESIDUAL_IDS)
    assert len(ids) == 6 and "C15" in ids
    paper = [cl.CLAIM_RULES[i].paper for i in ids]
    low = pd.DataFrame({"claim_id": ids, "ours": [0.25 * p for p in paper]})
    notes = cl._notes({"margins": margins}, low)
    assert all(notes[i].startswith("unexplained: ours is 4.0x below") for i in ids)
    assert "20 mm: 0.47 nm" in notes["C15"]
    # 795.6 min is within 5 % of 791.2 (reproduced), 901.5 min 14 % off (partly).
    c21 = notes["C21"]
    assert "20 mm margin: 795.6 min [790.0, 800.0], 3.55x case 2 (reproduced)" in c21
    assert "30 mm margin: 901.5 min [895.0, 905.0], 4.02x case 2 (partly)" in c21
    # Residuals at the paper's: no "unexplained" label.
    near = pd.DataFrame({"claim_id": ids, "ours": paper})
    assert set(cl._notes({"margins": margins}, near)) == {"C21"}


# ----------------------------------------------------------- the committed ledger

PAPER_TABLES = Path(__file__).resolve().parents[1] / "paper_tables"


def _decimals(text: str) -> int:
    """Decimals a number was written with (``"2.2090"``: 4)."""
    return len(text.partition(".")[2])


def test_committed_ledger_is_its_rules_applied_to_the_committed_tables(tmp_path):
    """A referee's check: the committed ledger is what its rules give on the named CSVs.

    Text (verdicts, rules, the surfaces elsewhere, the evidence) must match exactly; a
    number may differ by one unit of the decimals it was written with (another CPU's last
    bit), read from the committed file itself.
    """
    ledger, by = cl.build_claims(PAPER_TABLES)
    for name, df in (("claims", ledger), ("claims_by_surface", by)):
        write_table(df, name, tmp_path, float_decimals=12, formats=("csv",))
        want = pd.read_csv(PAPER_TABLES / f"{name}.csv", dtype=str, keep_default_na=False)
        got = pd.read_csv(tmp_path / f"{name}.csv", dtype=str, keep_default_na=False)
        assert list(got.columns) == list(want.columns) and got.shape == want.shape, name
        for col in want.columns:
            if pd.api.types.is_float_dtype(df[col]):
                w = pd.to_numeric(want[col], errors="coerce").to_numpy()
                g = pd.to_numeric(got[col], errors="coerce").to_numpy()
                assert np.array_equal(np.isnan(w), np.isnan(g)), (name, col)
                unit = np.array([10.0 ** -_decimals(t) for t in want[col]])
                ok = ~np.isnan(w)
                assert np.all(np.abs(g[ok] - w[ok]) <= 1.01 * unit[ok]), (name, col)
            else:
                bad = want.index[want[col] != got[col]]
                assert bad.empty, (name, col, want.loc[bad[:3], col].tolist())
