"""The claims ledger: every quantitative result and conclusion of the paper's sections 4-6,
next to what this compendium measured and a verdict (notebook 13).

Verdicts come from the robustness ensemble (notebook 10), not from one seed:

* Table 2 RMS/PV numbers: ``reproduced`` if the paper's number lies in the ensemble's
  10-90 % range at the best matching correlation length (one length for the whole table,
  chosen by :func:`vsibf.judge.ensemble.best_matching`); ``partly`` if it lies in that range at
  another studied correlation length; ``not reproduced`` otherwise.
* Times and ratios: ``reproduced`` within 5 % of the paper, ``partly`` within 25 %.
* Statements about orderings and trends: the fraction of ensemble members (or of the fig. 9
  comparisons) for which they hold; ``reproduced`` at >= 0.8, ``partly`` at >= 0.5.
* ``not testable``: nothing here can decide it.

``evidence`` names the file (under ``paper_tables/``) whose numbers back ``ours``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..core.atomic import write_text
from ..core.paper import PAPER_ETCH_RATE_OPTIMUM, PAPER_TABLE2
from .ensemble import METRICS, best_matching

#: Ledger columns (in order).
CLAIM_COLUMNS = ("claim_id", "section", "claim", "paper_value", "ours", "verdict", "evidence")
#: Allowed verdicts.
VERDICTS = ("reproduced", "partly", "not reproduced", "not testable")

_REGION = {"whole": "whole area", "centre": "centre 240 x 240 mm", "margin": "margin"}


def _rel_verdict(ours: float, paper: float) -> str:
    err = abs(ours / paper - 1.0)
    return "reproduced" if err <= 0.05 else "partly" if err <= 0.25 else "not reproduced"


def _frac_verdict(fraction: float) -> str:
    return "reproduced" if fraction >= 0.8 else "partly" if fraction >= 0.5 else "not reproduced"


def _fig9_trend_fraction(fig9: pd.DataFrame) -> float:
    """Fraction of neighbour comparisons in fig. 9 where RMSD falls (narrower W, more 2n)."""
    ok = []
    for _, g in fig9.groupby("crossed"):
        t = g.pivot_table(index="width_mm", columns="layers", values="rmsd_programmed_nm")
        t = t.sort_index().reindex(sorted(t.columns), axis=1)
        v = t.to_numpy(float)
        ok += list((np.diff(v, axis=0) > 0).ravel())  # wider W -> larger RMSD
        ok += list((np.diff(v, axis=1) < 0).ravel())  # more layers -> smaller RMSD
    return float(np.mean(ok))


def build_claims(tables_dir: str | Path) -> pd.DataFrame:
    """The ledger (:data:`CLAIM_COLUMNS`) from the tables in ``tables_dir``.

    Reads ``table2_ensemble.csv``, ``table2_ensemble_summary.csv``, ``paper_consistency.csv``,
    ``fig09_programming_rmsd.csv``, ``line_optimisation_quality_gps.csv`` and
    ``conventional_vs_variable_spot.csv``.
    """
    d = Path(tables_dir)
    need = (
        "table2_ensemble.csv",
        "table2_ensemble_summary.csv",
        "paper_consistency.csv",
        "fig09_programming_rmsd.csv",
        "line_optimisation_quality_gps.csv",
        "conventional_vs_variable_spot.csv",
    )
    missing = [n for n in need if not (d / n).exists()]
    if missing:
        raise FileNotFoundError(
            f"build_claims needs {missing} in {d} (run notebooks 04, 05, 06 and 10 first)"
        )
    rows = pd.read_csv(d / "table2_ensemble.csv")
    summ = pd.read_csv(d / "table2_ensemble_summary.csv")
    cons = pd.read_csv(d / "paper_consistency.csv")
    fig9 = pd.read_csv(d / "fig09_programming_rmsd.csv")
    quality = pd.read_csv(d / "line_optimisation_quality_gps.csv")
    conv = pd.read_csv(d / "conventional_vs_variable_spot.csv")
    best_cl, _, _, _ = best_matching(cons)
    out: list[dict] = []

    def add(section, claim, paper_value, ours, verdict, evidence):
        out.append(
            {
                "claim_id": f"C{len(out) + 1:02d}",
                "section": section,
                "claim": claim,
                "paper_value": paper_value,
                "ours": ours,
                "verdict": verdict,
                "evidence": evidence,
            }
        )

    # Table 2: every RMS/PV number.
    for case, ref in PAPER_TABLE2.items():
        for q in METRICS:
            kind, region = q.split("_")[0].upper(), q.split("_")[1]
            g = summ[(summ["case"] == case) & (summ["quantity"] == q)]
            if g.empty:
                continue
            at = g[g["corr_length_mm"] == best_cl].iloc[0]
            inside = (g["p10"] <= ref[q]) & (ref[q] <= g["p90"])
            if at["p10"] <= ref[q] <= at["p90"]:
                verdict = "reproduced"
            elif inside.any():
                verdict = "partly"
            else:
                verdict = "not reproduced"
            add(
                "5.2, Table 2",
                f"{case} ({ref['layers']} layers, W = {ref['width_mm']:g} mm"
                f"{', crossed' if ref['crossed'] else ''}): {kind} in the {_REGION[region]} (nm)",
                ref[q],
                float(at["p50"]),
                verdict,
                f"table2_ensemble_summary.csv ({case}, {q}, cl {best_cl:g} mm: 10-90 % "
                f"{at['p10']:.3g}-{at['p90']:.3g} nm)",
            )
    # Table 2: times.
    for case, ref in PAPER_TABLE2.items():
        t = rows.loc[rows["case"] == case, "scan_time_min"].to_numpy(float)
        if t.size:
            add(
                "5.2, Table 2",
                f"{case}: total time (min), scan path length / v_scan",
                ref["total_time_min"],
                float(np.median(t)),
                _rel_verdict(float(np.median(t)), ref["total_time_min"]),
                "table2_ensemble.csv (scan_time_min; process_time_min adds the line changes)",
            )
    w = rows.pivot_table(index=["corr_length_mm", "seed"], columns="case", values="scan_time_min")
    ratio = float(np.median(w["case 3"] / w["case 2"]))
    add(
        "5.2.1",
        "case 3 takes about 3.6 times as long as the other two cases",
        round(791.2 / 221.0, 2),
        ratio,
        _rel_verdict(ratio, 791.2 / 221.0),
        "table2_ensemble.csv (scan_time_min, case 3 / case 2, median over members)",
    )
    rc = rows.pivot_table(index=["corr_length_mm", "seed"], columns="case", values="rms_centre_nm")
    f21 = float(np.mean(rc["case 2"] < rc["case 1"]))
    add(
        "5.2.1",
        "case 2 is the best choice of the three (better than case 1 at the same time; "
        "case 3 costs 3.6x): fraction of surfaces where case 2's centre RMS < case 1's",
        np.nan,
        f21,
        _frac_verdict(f21),
        "table2_ensemble.csv (rms_centre_nm)",
    )
    add(
        "5.2.1",
        "crossing two programmings is not the most effective approach (crossed case 1 "
        "worse than case 2): fraction of surfaces where it holds",
        np.nan,
        f21,
        _frac_verdict(f21),
        "table2_ensemble.csv (rms_centre_nm)",
    )
    order = float(np.mean((rc["case 2"] < rc["case 1"]) & (rc["case 1"] < rc["case 3"])))
    add(
        "5.2.1, Table 2",
        "the ordering of centre RMS case 2 < case 1 < case 3: fraction of surfaces",
        np.nan,
        order,
        _frac_verdict(order),
        "table2_ensemble.csv (rms_centre_nm)",
    )
    paper_cases = rows[rows["case"].isin(list(PAPER_TABLE2))]
    rough = float(np.mean(paper_cases["rms_margin_nm"] > paper_cases["rms_centre_nm"]))
    add(
        "5.2.1, fig. 10",
        "the margin is rougher than the centre (preallocated margins matter): fraction of "
        "surfaces and cases",
        np.nan,
        rough,
        _frac_verdict(rough),
        "table2_ensemble.csv (rms_margin_nm vs rms_centre_nm)",
    )
    trend = _fig9_trend_fraction(fig9)
    add(
        "5.2.1, fig. 9",
        "the programming RMSD falls as W narrows and 2n grows: fraction of neighbouring "
        "(W, 2n) pairs where it does",
        np.nan,
        trend,
        _frac_verdict(trend),
        "fig09_programming_rmsd.csv (rmsd_programmed_nm)",
    )
    tuned = rows[rows["case"] == "case 1"]
    if "tuned_rate_sum_nm_s" in tuned and tuned["tuned_rate_sum_nm_s"].notna().any():
        s = float(np.median(tuned["tuned_rate_sum_nm_s"]))
        add(
            "5.2.2, fig. 11",
            "the fine-tuning lowlands lie along r1 + r2 = 2.9 nm/s (closed-form optimum's "
            "r1 + r2, median over surfaces)",
            2.9,
            s,
            _rel_verdict(s, 2.9),
            "table2_ensemble.csv (tuned_rate_sum_nm_s, case 1)",
        )
        e = float(np.median(tuned["tuned_rmsd_nm"]))
        add(
            "5.2.2, fig. 11",
            "at the best fine-tuned rates, about (1.6, 1.3) nm/s, the RMSD is about 0.9 nm "
            "(median closed-form RMSD over surfaces)",
            PAPER_ETCH_RATE_OPTIMUM["rmsd_nm"],
            e,
            _rel_verdict(e, PAPER_ETCH_RATE_OPTIMUM["rmsd_nm"]),
            "table2_ensemble.csv (tuned_rmsd_nm, case 1); etch_rate_optimum.csv (seed 3)",
        )
    demo = quality.set_index("target").loc["fig5_demo"]
    pct = float(demo["rmsd_pct_of_range"])
    add(
        "5.1, fig. 5; 6",
        "the trajectory optimisation by pattern search on S-curves is feasible within the "
        "motor's limits (fig. 5 line: RMSD in % of the target's range, every limit held)",
        np.nan,
        pct,
        "reproduced" if pct < 3.0 else "partly",
        "line_optimisation_quality_gps.csv (fig5_demo, rmsd_pct_of_range)",
    )
    c1 = summ[(summ["case"] == "case 1") & (summ["quantity"] == "rms_whole_nm")]
    c1 = c1[c1["corr_length_mm"] == best_cl]
    whole = float(c1["p50"].iloc[0]) if not c1.empty else float("nan")
    add(
        "5.2, 6",
        "one figuring run takes the 12.9 nm RMS surface to about 0.9 nm RMS (case 1, whole "
        "area): variable-spot IBF is competent for precision figuring",
        PAPER_TABLE2["case 1"]["rms_whole_nm"],
        whole,
        # As good as the paper's (within 25 %) reproduces it; a large gain short of it, partly.
        "reproduced"
        if whole <= 1.25 * PAPER_TABLE2["case 1"]["rms_whole_nm"]
        else "partly"
        if whole < 0.25 * 12.9
        else "not reproduced",
        f"table2_ensemble_summary.csv (case 1, rms_whole_nm, cl {best_cl:g} mm)",
    )
    v = conv.set_index("process")["residual_rms_nm"]
    vs = float(v[[p for p in v.index if p.startswith("variable spot")][0]])
    cv = float(v[[p for p in v.index if "within stage limits" in p][0]])
    two_d = d / "vs_conventional_2d_verdicts.csv"
    if two_d.exists():
        h2h = pd.read_csv(two_d)
        wins = float(np.mean(h2h["winner"] == "variable spot"))
        slow = h2h.loc[h2h["stage_v_max_mm_s"].idxmin()]
        add(
            "3.2, 6",
            "variable-spot IBF is a promising alternative to conventional IBF (2-D, same maps: "
            "fraction of (surface, stage) pairs where variable spot leaves the smaller residual; "
            f"at the slowest stage its residual is {slow['rms_ratio']:.3g}x the conventional's "
            f"in {slow['time_ratio']:.3g}x the time)",
            np.nan,
            wins,
            "reproduced" if wins >= 0.8 else "partly" if wins > 0 else "not reproduced",
            "vs_conventional_2d_verdicts.csv (winner, rms_ratio, time_ratio); fig16",
        )
    add(
        "3.2, 6",
        "variable-spot IBF is a possible alternative to conventional IBF (1-D, fig. 3's "
        "target: residual of variable spot / conventional with a 20 mm/s, 2 mm/s^2 stage)",
        np.nan,
        vs / cv,
        "reproduced" if vs / cv <= 1 else "partly",
        "conventional_vs_variable_spot.csv (residual_rms_nm); fig03x",
    )
    df = pd.DataFrame(out, columns=list(CLAIM_COLUMNS))
    bad = set(df["verdict"]) - set(VERDICTS)
    if bad:  # pragma: no cover - the rules above only produce VERDICTS
        raise RuntimeError(f"internal error: unknown verdicts {bad}")
    return df


def verdict_counts(claims: pd.DataFrame) -> dict[str, int]:
    """How many claims got each verdict (every verdict listed, zeros included)."""
    return {v: int((claims["verdict"] == v).sum()) for v in VERDICTS}


README_START = "<!-- claims-ledger:start (generated from paper_tables/claims.md) -->"
README_END = "<!-- claims-ledger:end -->"


def readme_section(claims_md: str) -> str:
    """The README's ledger section: the markers around the ledger's Markdown."""
    return f"{README_START}\n{claims_md.rstrip()}\n{README_END}"


def update_readme(readme_path: str | Path, claims_md_path: str | Path) -> bool:
    """Replace the README's ledger section with ``claims.md``; returns True if it changed."""

    readme = Path(readme_path)
    text = readme.read_text(encoding="utf-8")
    i, j = text.find(README_START), text.find(README_END)
    if i < 0 or j < 0:
        raise ValueError(f"{readme} has no ledger markers {README_START!r} ... {README_END!r}")
    new = text[:i] + readme_section(Path(claims_md_path).read_text()) + text[j + len(README_END) :]
    if new != text:
        write_text(readme, new)
    return new != text
