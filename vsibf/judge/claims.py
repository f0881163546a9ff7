"""The claims ledger: every quantitative result and conclusion of the paper's sections 4-6,
next to what this compendium measured, with its uncertainty and a verdict (notebook 13).

One rule per claim kind, applied the same way on every surface
----------------------------------------------------------------
Every claim is judged on every surface it can be computed on: for claims from the robustness
ensemble (notebook 10) that is every ``(surface_family, corr_length_mm)`` of
``table2_ensemble.csv``; ``claims_by_surface.csv`` lists them all.  A claim's statistic
(``ours``) is a median over the surface's members (values) or a fraction of them (statements
that hold or not), with a bootstrap 95 % confidence interval over the seeds (``ci_low``,
``ci_high``; ``n`` members).  The rules (:class:`Rule`, the ``rule`` column says it in words):

* ``relative`` (a number of the paper): ``reproduced`` if ``|ours / paper - 1| <= good``,
  ``partly`` if ``<= fair``, ``not reproduced`` beyond.  Residuals (RMS/PV, nm) take 25 % /
  50 % (the 25 % of :func:`vsibf.judge.ensemble.paper_consistency`), times and rates 5 % / 25 %.
* ``fraction`` (a statement): ``reproduced`` if it holds on >= 0.8 of the members, ``partly``
  on >= 0.5, ``not reproduced`` below.
* ``at_most`` (an upper bound, e.g. a residual ratio): ``reproduced`` if ``ours <= good``,
  ``partly`` if ``<= fair``, ``not reproduced`` beyond.

A verdict is the same at both ends of the confidence interval, or it is ``undecided`` (the
interval straddles a threshold).  A sampled statistic from fewer than two members has no
interval and is ``undecided``; a single deterministic computation (fig. 5's line, the 1-D
comparison) takes its value as its interval.  ``not testable``: nothing here decides it.

The headline (``claims.csv``)
-----------------------------
For an ensemble claim the headline verdict is the verdict *on the surface most consistent
with Table 2*: the ``(surface_family, corr_length_mm)`` with the highest consistency score,
the mean over the paper's 18 RMS/PV numbers of the fraction of that surface's members within
25 % of the number (:func:`consistency_scores`).  ``surface`` names it; ``elsewhere`` lists
the verdict on every other surface, so a reader sees where the claim holds and where not.

Noise
-----
``robust_to_noise`` says whether the headline verdict would stay the same if every number
behind it moved by a relative tolerance: values (medians and their interval bounds) are
scaled by ``1 +- tol``; for fractions every comparison whose relative gap is within ``tol``
may go either way.  Each claim has a quantity kind (``ClaimDef.kind``: ``residual``,
``time``, ``rate``, ``exact``, the kinds of ``vsibf.compendium.verify``) and the default
tolerance of its kind is :data:`NOISE_REL_TOL`, the relative bands the verify command
measured (issue 16).  :func:`verdict_flips` takes any tolerance per claim id or per kind.

``note``: what the numbers leave open, e.g. case 3's time with a 20 mm and a 30 mm margin
and its residual gap to the paper, labelled ``unexplained`` with the hypotheses tried
(``case3_margin_time.csv``, notebook 10).

Claim ids are written next to each definition below (:data:`CLAIMS`) and never renumbered.
Dropped as duplicates: C24 (was C23 computed twice) and C22 (case 3 / case 2 time ratio,
the same fact as C21 and C20).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..core.atomic import write_text
from ..core.paper import PAPER_ETCH_RATE_OPTIMUM, PAPER_TABLE2
from ..core.tolerances import relative_band
from ..core.validation import check_scalar
from .ensemble import METRICS, bootstrap_ci

#: Ledger columns (in order).
CLAIM_COLUMNS = (
    "claim_id",
    "section",
    "claim",
    "rule",
    "paper_value",
    "ours",
    "ci_low",
    "ci_high",
    "n",
    "verdict",
    "surface",
    "elsewhere",
    "robust_to_noise",
    "note",
    "evidence",
)
#: Columns of ``claims_by_surface.csv`` (in order).
BY_SURFACE_COLUMNS = (
    "claim_id",
    "surface_family",
    "corr_length_mm",
    "condition",
    "ours",
    "ci_low",
    "ci_high",
    "n",
    "verdict",
    "robust_to_noise",
)
#: Allowed verdicts.
VERDICTS = ("reproduced", "partly", "not reproduced", "undecided", "not testable")
#: Default relative tolerance of ``robust_to_noise`` per quantity kind: the relative bands of
#: :data:`vsibf.core.tolerances.TOLERANCES`, the ones ``python -m vsibf verify`` uses (about
#: twice the largest change measured between machines by ``benchmarks/measure_noise.py``).
NOISE_REL_TOL: dict[str, float] = {
    k: relative_band(k) for k in ("residual", "time", "rate", "exact")
}
#: Quantity kinds of the claims.
KINDS = tuple(NOISE_REL_TOL)
#: Surface family of tables written before the family column existed.
DEFAULT_FAMILY = "gaussian"

_REGION = {"whole": "whole area", "centre": "centre 240 x 240 mm", "margin": "margin"}


# --------------------------------------------------------------------------- rules


@dataclass(frozen=True)
class Rule:
    """A verdict rule with a failing branch.

    Parameters
    ----------
    kind : {"relative", "fraction", "at_most"}
        See the module docstring.
    good, fair : float
        Thresholds of ``reproduced`` and ``partly`` (relative errors for ``relative``,
        fractions for ``fraction``, upper bounds for ``at_most``).
    paper : float
        The paper's number (``relative`` only).
    """

    kind: str
    good: float
    fair: float
    paper: float = float("nan")

    def __post_init__(self) -> None:
        if self.kind not in ("relative", "fraction", "at_most"):
            raise ValueError(f"kind must be 'relative', 'fraction' or 'at_most', got {self.kind!r}")
        check_scalar("good", self.good)
        check_scalar("fair", self.fair)
        if self.kind == "fraction":
            if not 0 <= self.fair <= self.good <= 1:
                raise ValueError(
                    f"a fraction rule needs 0 <= fair <= good <= 1, got good={self.good!r}, "
                    f"fair={self.fair!r}"
                )
        elif not 0 <= self.good <= self.fair:
            raise ValueError(
                f"a {self.kind} rule needs 0 <= good <= fair, got good={self.good!r}, "
                f"fair={self.fair!r}"
            )
        if self.kind == "relative" and not (math.isfinite(self.paper) and self.paper != 0):
            raise ValueError(f"a relative rule needs a finite non-zero paper, got {self.paper!r}")

    def describe(self) -> str:
        """The rule in words (the ledger's ``rule`` column)."""
        if self.kind == "relative":
            return (
                f"reproduced if |ours/paper - 1| <= {self.good:.0%}, partly if <= "
                f"{self.fair:.0%}, else not reproduced"
            )
        if self.kind == "fraction":
            return (
                f"reproduced if it holds on >= {self.good:g} of the members, partly if >= "
                f"{self.fair:g}, else not reproduced"
            )
        return (
            f"reproduced if ours <= {self.good:g}, partly if <= {self.fair:g}, else not reproduced"
        )

    def _grade(self, score: float) -> int:
        """0 reproduced, 1 partly, 2 not reproduced, for a score in the rule's own measure."""
        if self.kind == "fraction":
            return 0 if score >= self.good else 1 if score >= self.fair else 2
        return 0 if score <= self.good else 1 if score <= self.fair else 2

    def verdict(self, value: float) -> str:
        """The verdict of one number (no uncertainty)."""
        return self.verdict_interval(value, value)

    def verdict_interval(self, low: float, high: float) -> str:
        """The verdict of an interval: the same at both ends, or ``undecided``."""
        if not (math.isfinite(low) and math.isfinite(high)):
            return "undecided"
        if low > high:
            raise ValueError(f"low must not exceed high, got low={low!r}, high={high!r}")
        if self.kind == "relative":
            a, b = abs(low / self.paper - 1.0), abs(high / self.paper - 1.0)
            inside = min(low, high) <= self.paper <= max(low, high)
            ends = (0.0 if inside else min(a, b), max(a, b))
        else:
            ends = (low, high)
        g = {self._grade(e) for e in ends}
        return ("reproduced", "partly", "not reproduced")[g.pop()] if len(g) == 1 else "undecided"


def residual_rule(paper: float) -> Rule:
    """A paper residual (RMS/PV, nm): 25 % / 50 %."""
    return Rule("relative", 0.25, 0.50, paper)


def time_rule(paper: float) -> Rule:
    """A paper time, rate or ratio: 5 % / 25 %."""
    return Rule("relative", 0.05, 0.25, paper)


FRACTION = Rule("fraction", 0.8, 0.5)


# --------------------------------------------------------------------------- one claim's data


@dataclass(frozen=True)
class Sample:
    """What a claim measured on one surface.

    ``values`` (one per member) for a median claim; ``margins`` (members x comparisons, the
    signed relative gap, > 0 where the statement holds) for a fraction claim.
    """

    surface_family: str
    corr_length_mm: float
    condition: str = ""
    values: np.ndarray | None = None
    margins: np.ndarray | None = None
    sampled: bool = True


@dataclass(frozen=True)
class ClaimDef:
    """One claim: its stable id, text, rule and how to measure it from the tables."""

    claim_id: str
    section: str
    claim: str
    rule: Rule
    paper_value: float
    measure: Callable[[dict], list[Sample]]
    evidence: str
    ensemble: bool = True
    kind: str = "residual"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")


def _rel_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed relative gap ``(b - a) / max(|a|, |b|)``: > 0 where a < b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return (b - a) / np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-300)


def _surfaces(rows: pd.DataFrame):
    for (fam, cl), g in rows.groupby(["surface_family", "corr_length_mm"], sort=True):
        yield str(fam), float(cl), g


def _values(case: str, column: str) -> Callable[[dict], list[Sample]]:
    def measure(t: dict) -> list[Sample]:
        out = []
        for fam, cl, g in _surfaces(t["rows"]):
            v = g.loc[g["case"] == case].sort_values("seed")[column].to_numpy(float)
            out.append(Sample(fam, cl, values=v))
        return out

    return measure


def _wide(g: pd.DataFrame, column: str) -> pd.DataFrame:
    return g.pivot_table(index="seed", columns="case", values=column)


def _case2_beats_case1(t: dict) -> list[Sample]:
    out = []
    for fam, cl, g in _surfaces(t["rows"]):
        w = _wide(g, "rms_centre_nm")
        out.append(Sample(fam, cl, margins=_rel_gap(w["case 2"], w["case 1"])[:, None]))
    return out


def _ordering(t: dict) -> list[Sample]:
    out = []
    for fam, cl, g in _surfaces(t["rows"]):
        w = _wide(g, "rms_centre_nm")
        m = np.minimum(_rel_gap(w["case 2"], w["case 1"]), _rel_gap(w["case 1"], w["case 3"]))
        out.append(Sample(fam, cl, margins=m[:, None]))
    return out


def _margin_rougher(t: dict) -> list[Sample]:
    out = []
    for fam, cl, g in _surfaces(t["rows"]):
        cols = []
        for case in PAPER_TABLE2:
            c = g[g["case"] == case].sort_values("seed")
            cols.append(_rel_gap(c["rms_centre_nm"], c["rms_margin_nm"]))
        out.append(Sample(fam, cl, margins=np.column_stack(cols)))
    return out


def _fig9_trend(t: dict) -> list[Sample]:
    """Neighbouring (W, 2n) pairs of fig. 9 where the RMSD falls (narrower W, more 2n)."""
    gaps = []
    for _, g in t["fig9"].groupby("crossed"):
        p = g.pivot_table(index="width_mm", columns="layers", values="rmsd_programmed_nm")
        v = p.sort_index().reindex(sorted(p.columns), axis=1).to_numpy(float)
        gaps += list(_rel_gap(v[:-1, :], v[1:, :]).ravel())  # wider W -> larger RMSD
        gaps += list(_rel_gap(v[:, 1:], v[:, :-1]).ravel())  # more layers -> smaller RMSD
    return [Sample(DEFAULT_FAMILY, 50.0, "fig. 9 grid (notebook 06 surface)", margins=np.c_[gaps])]


def _fig5_quality(t: dict) -> list[Sample]:
    pct = float(t["quality"].set_index("target").loc["fig5_demo", "rmsd_pct_of_range"])
    return [Sample("1-D line", float("nan"), "fig. 5 line", values=np.array([pct]), sampled=False)]


def _two_d_ratio(t: dict) -> list[Sample]:
    """Per stage: variable spot / conventional residual on every paper-recipe surface."""
    h2h = t.get("h2h")
    if h2h is None:
        return []
    out = []
    fam_col = h2h["surface_family"] if "surface_family" in h2h else None
    h2h = h2h.assign(_fam=DEFAULT_FAMILY if fam_col is None else fam_col)
    paper = h2h[h2h["surface"].str.startswith("paper surface")]
    stages = paper.sort_values("stage_v_max_mm_s")[["stage_v_max_mm_s", "stage_a_max_mm_s2"]]
    for v, a in stages.drop_duplicates().itertuples(index=False):
        st = paper[(paper["stage_v_max_mm_s"] == v) & (paper["stage_a_max_mm_s2"] == a)]
        for fam, g in st.groupby("_fam", sort=True):
            tr = g["time_ratio"].to_numpy(float)
            cond = f"stage {v:g} mm/s, {a:g} mm/s^2 (time ratio median {np.median(tr):.3g})"
            out.append(Sample(str(fam), 50.0, cond, values=g["rms_ratio"].to_numpy(float)))
    other = h2h[~h2h["surface"].str.startswith("paper surface")]
    for (surf, v, a), g in other.groupby(["surface", "stage_v_max_mm_s", "stage_a_max_mm_s2"]):
        cond = f"{surf}, stage {v:g} mm/s, {a:g} mm/s^2"
        r = g["rms_ratio"].to_numpy(float)
        out.append(Sample("round mirror", float("nan"), cond, values=r, sampled=False))
    return out


def _two_d_time_ratio(t: dict) -> list[Sample]:
    """Per stage: variable spot's process time / conventional's on the paper-recipe surfaces."""
    h2h = t.get("h2h")
    if h2h is None:
        return []
    fam = h2h["surface_family"] if "surface_family" in h2h else DEFAULT_FAMILY
    paper = h2h[h2h["surface"].str.startswith("paper surface")].assign(_fam=fam)
    out = []
    stages = paper.sort_values("stage_v_max_mm_s")[["stage_v_max_mm_s", "stage_a_max_mm_s2"]]
    for v, a in stages.drop_duplicates().itertuples(index=False):
        st = paper[(paper["stage_v_max_mm_s"] == v) & (paper["stage_a_max_mm_s2"] == a)]
        for f, g in st.groupby("_fam", sort=True):
            r = g["rms_ratio"].to_numpy(float)
            cond = f"stage {v:g} mm/s, {a:g} mm/s^2 (residual ratio median {np.median(r):.3g})"
            out.append(Sample(str(f), 50.0, cond, values=g["time_ratio"].to_numpy(float)))
    return out


def _one_d_ratio(t: dict) -> list[Sample]:
    v = t["conv"].set_index("process")["residual_rms_nm"]
    vs = float(v[[p for p in v.index if p.startswith("variable spot")][0]])
    cv = float(v[[p for p in v.index if "within stage limits" in p][0]])
    return [
        Sample("1-D line", float("nan"), "fig. 3 target, 20 mm/s, 2 mm/s^2 stage (realised)",
               values=np.array([vs / cv]), sampled=False)
    ]  # fmt: skip


# --------------------------------------------------------------------------- the claims

#: Stable ids of the Table 2 numbers (case, quantity) -> id.
TABLE2_IDS = {
    ("case 1", "rms_whole_nm"): "C01",
    ("case 1", "pv_whole_nm"): "C02",
    ("case 1", "rms_centre_nm"): "C03",
    ("case 1", "pv_centre_nm"): "C04",
    ("case 1", "rms_margin_nm"): "C05",
    ("case 1", "pv_margin_nm"): "C06",
    ("case 2", "rms_whole_nm"): "C07",
    ("case 2", "pv_whole_nm"): "C08",
    ("case 2", "rms_centre_nm"): "C09",
    ("case 2", "pv_centre_nm"): "C10",
    ("case 2", "rms_margin_nm"): "C11",
    ("case 2", "pv_margin_nm"): "C12",
    ("case 3", "rms_whole_nm"): "C13",
    ("case 3", "pv_whole_nm"): "C14",
    ("case 3", "rms_centre_nm"): "C15",
    ("case 3", "pv_centre_nm"): "C16",
    ("case 3", "rms_margin_nm"): "C17",
    ("case 3", "pv_margin_nm"): "C18",
}
#: Stable ids of the Table 2 times.
TIME_IDS = {"case 1": "C19", "case 2": "C20", "case 3": "C21"}
_EV_ROWS = "table2_ensemble.csv"


def _table2_claims() -> list[ClaimDef]:
    out = []
    for (case, q), cid in TABLE2_IDS.items():
        ref = PAPER_TABLE2[case]
        kind, region = q.split("_")[0].upper(), q.split("_")[1]
        out.append(
            ClaimDef(
                cid,
                "5.2, Table 2",
                f"{case} ({ref['layers']} layers, W = {ref['width_mm']:g} mm"
                f"{', crossed' if ref['crossed'] else ''}): {kind} in the {_REGION[region]} "
                "(nm), median over the members",
                residual_rule(ref[q]),
                ref[q],
                _values(case, q),
                f"{_EV_ROWS} ({case}, {q})",
            )
        )
    for case, cid in TIME_IDS.items():
        ref = PAPER_TABLE2[case]["total_time_min"]
        extra = (
            " (the text's 'case 3 takes about 3.6 times as long' is this time over case 2's, "
            "C20; see case3_margin_time.csv for the margin's effect)"
            if case == "case 3"
            else ""
        )
        out.append(
            ClaimDef(
                cid,
                "5.2, Table 2",
                f"{case}: total time (min), scan path length / v_scan, median over the members"
                + extra,
                time_rule(ref),
                ref,
                _values(case, "scan_time_min"),
                f"{_EV_ROWS} ({case}, scan_time_min; process_time_min adds the line changes)",
                kind="exact",
            )
        )
    return out


CLAIMS: tuple[ClaimDef, ...] = (
    *_table2_claims(),
    ClaimDef(
        "C23",
        "5.2.1",
        "case 2 is the best choice of the three, and crossing two programmings is not the "
        "most effective approach: fraction of members where case 2's centre RMS < case 1's",
        FRACTION,
        float("nan"),
        _case2_beats_case1,
        f"{_EV_ROWS} (rms_centre_nm)",
    ),
    ClaimDef(
        "C25",
        "5.2.1, Table 2",
        "the ordering of centre RMS case 2 < case 1 < case 3: fraction of members",
        FRACTION,
        float("nan"),
        _ordering,
        f"{_EV_ROWS} (rms_centre_nm)",
    ),
    ClaimDef(
        "C26",
        "5.2.1, fig. 10",
        "the margin is rougher than the centre (preallocated margins matter): fraction of "
        "members and paper cases",
        FRACTION,
        float("nan"),
        _margin_rougher,
        f"{_EV_ROWS} (rms_margin_nm vs rms_centre_nm)",
    ),
    ClaimDef(
        "C27",
        "5.2.1, fig. 9",
        "the programming RMSD falls as W narrows and 2n grows: fraction of neighbouring "
        "(W, 2n) pairs where it does",
        FRACTION,
        float("nan"),
        _fig9_trend,
        "fig09_programming_rmsd.csv (rmsd_programmed_nm)",
        ensemble=False,
        kind="exact",
    ),
    ClaimDef(
        "C28",
        "5.2.2, fig. 11",
        "the fine-tuning lowlands lie along r1 + r2 = 2.9 nm/s (closed-form optimum's "
        "r1 + r2, median over the members)",
        time_rule(2.9),
        2.9,
        _values("case 1", "tuned_rate_sum_nm_s"),
        f"{_EV_ROWS} (tuned_rate_sum_nm_s, case 1)",
        kind="rate",
    ),
    ClaimDef(
        "C29",
        "5.2.2, fig. 11",
        "at the best fine-tuned rates, about (1.6, 1.3) nm/s, the RMSD is about 0.9 nm "
        "(median closed-form RMSD over the members)",
        residual_rule(PAPER_ETCH_RATE_OPTIMUM["rmsd_nm"]),
        PAPER_ETCH_RATE_OPTIMUM["rmsd_nm"],
        _values("case 1", "tuned_rmsd_nm"),
        f"{_EV_ROWS} (tuned_rmsd_nm, case 1); etch_rate_optimum.csv (seed 3)",
    ),
    ClaimDef(
        "C30",
        "5.1, fig. 5; 6",
        "the trajectory optimisation by pattern search on S-curves is feasible within the "
        "motor's limits (fig. 5 line: RMSD in % of the target's range, every limit held)",
        Rule("at_most", 3.0, 10.0),
        float("nan"),
        _fig5_quality,
        "line_optimisation_quality_gps.csv (fig5_demo, rmsd_pct_of_range)",
        ensemble=False,
    ),
    ClaimDef(
        "C31",
        "5.2, 6",
        "one figuring run takes the 12.9 nm RMS surface to about 0.9 nm RMS (case 1, whole "
        "area, median over the members; bounds: 1.25 x the paper's 0.91 nm, and 1/4 of "
        "12.9 nm): variable-spot IBF is competent for precision figuring",
        Rule("at_most", 1.25 * PAPER_TABLE2["case 1"]["rms_whole_nm"], 0.25 * 12.9),
        PAPER_TABLE2["case 1"]["rms_whole_nm"],
        _values("case 1", "rms_whole_nm"),
        f"{_EV_ROWS} (case 1, rms_whole_nm)",
    ),
    ClaimDef(
        "C32",
        "3.2, 6",
        "variable-spot IBF is a promising alternative to conventional IBF (2-D, same maps: "
        "residual of the best variable-spot row / the best conventional row, median over the "
        "paper-recipe surfaces; headline at the slowest stage, the paper's premise)",
        Rule("at_most", 1.0, 2.0),
        float("nan"),
        _two_d_ratio,
        "vs_conventional_2d_verdicts.csv (rms_ratio, time_ratio); fig16",
        ensemble=False,
    ),
    ClaimDef(
        "C33",
        "3.2, 6",
        "variable-spot IBF is a possible alternative to conventional IBF (1-D, fig. 3's "
        "target: residual of variable spot / conventional realised by a 20 mm/s, 2 mm/s^2 "
        "stage)",
        Rule("at_most", 1.0, 2.0),
        float("nan"),
        _one_d_ratio,
        "conventional_vs_variable_spot.csv (residual_rms_nm); fig03x",
        ensemble=False,
    ),
    ClaimDef(
        "C34",
        "3.2, 6",
        "variable spot's time advantage over conventional IBF on a slow stage (the premise of "
        "the paper's introduction; 2-D, same maps: process time of the best variable-spot row "
        "/ the best conventional row, median over the paper-recipe surfaces; headline at the "
        "slowest stage, residual ratio beside it)",
        Rule("at_most", 0.5, 1.0),
        float("nan"),
        _two_d_time_ratio,
        "vs_conventional_2d_verdicts.csv (time_ratio, rms_ratio); fig16",
        ensemble=False,
        kind="time",
    ),
)
#: Rule of every claim, by id.
CLAIM_RULES: dict[str, Rule] = {c.claim_id: c.rule for c in CLAIMS}


# --------------------------------------------------------------------------- judging


def _tol_for(rel_tol: float | Mapping[str, float], claim: ClaimDef) -> float:
    """A claim's tolerance: by its id, else its kind, else ``"default"``, else its kind's."""
    claim_id = claim.claim_id
    if isinstance(rel_tol, Mapping):
        tol = rel_tol.get(claim_id, rel_tol.get(claim.kind, rel_tol.get("default")))
        if tol is None:
            tol = NOISE_REL_TOL[claim.kind]
    else:
        tol = rel_tol
    return check_scalar(f"rel_tol[{claim_id!r}]", tol, lo=0, hi=1, hi_open=True)


def judge_sample(rule: Rule, sample: Sample, *, rel_tol: float = 0.08) -> dict:
    """``ours, ci_low, ci_high, n, verdict, robust_to_noise`` of one claim on one surface."""
    if sample.margins is not None:
        m = np.asarray(sample.margins, float)
        per_member = (m > 0).mean(axis=1)
        stat = "mean"
    else:
        m = None
        per_member = np.asarray(sample.values, float)
        per_member = per_member[np.isfinite(per_member)]  # a member without the number
        stat = "median"
    n = int(per_member.size)
    if n == 0:
        return {"ours": np.nan, "ci_low": np.nan, "ci_high": np.nan, "n": 0,
                "verdict": "not testable", "robust_to_noise": True}  # fmt: skip
    ours = float(np.median(per_member) if stat == "median" else np.mean(per_member))
    if sample.sampled:
        lo, hi = bootstrap_ci(per_member, stat)
        if math.isfinite(lo):
            lo, hi = min(lo, ours), max(hi, ours)
    else:
        lo = hi = ours
    verdict = rule.verdict_interval(lo, hi)
    # Noise: could a relative change of rel_tol in the numbers behind it flip the verdict?
    if m is not None:
        # Comparisons within rel_tol of a tie may go either way: the fraction, and with it
        # both ends of its interval, can move down by d_lo and up by d_hi.
        d_lo = ours - float(np.mean(m > rel_tol))
        d_hi = float(np.mean(m > -rel_tol)) - ours
        nlo, nhi = max(0.0, lo - d_lo), min(1.0, hi + d_hi)
    else:
        ends = np.array([lo, hi]) * np.array([[1 - rel_tol], [1 + rel_tol]])
        nlo, nhi = float(np.min(ends)), float(np.max(ends))
    robust = rule.verdict_interval(nlo, nhi) == verdict
    return {"ours": ours, "ci_low": lo, "ci_high": hi, "n": n, "verdict": verdict,
            "robust_to_noise": bool(robust)}  # fmt: skip


def _load(tables_dir: str | Path) -> dict:
    d = Path(tables_dir)
    need = (
        "table2_ensemble.csv",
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
    if "surface_family" not in rows:
        rows["surface_family"] = DEFAULT_FAMILY
    t = {
        "rows": rows,
        "fig9": pd.read_csv(d / "fig09_programming_rmsd.csv"),
        "quality": pd.read_csv(d / "line_optimisation_quality_gps.csv"),
        "conv": pd.read_csv(d / "conventional_vs_variable_spot.csv"),
    }
    if (d / "vs_conventional_2d_verdicts.csv").exists():
        t["h2h"] = pd.read_csv(d / "vs_conventional_2d_verdicts.csv")
    if (d / "case3_margin_time.csv").exists():
        t["margins"] = pd.read_csv(d / "case3_margin_time.csv")
    return t


#: Case 3's residual claims (the gap to the paper the margin does not explain).
CASE3_RESIDUAL_IDS = tuple(v for (c, _), v in TABLE2_IDS.items() if c == "case 3")


def _notes(t: dict, ledger: pd.DataFrame) -> dict[str, str]:
    """Notes from ``case3_margin_time.csv``: the margin's effect on case 3's time and residual."""
    m = t.get("margins")
    if m is None or m.empty:
        return {}
    m = m.sort_values("margin_mm")
    rule = CLAIM_RULES[TIME_IDS["case 3"]]
    parts = []
    for r in m.itertuples():
        v = rule.verdict_interval(r.scan_time_ci_low, r.scan_time_ci_high)
        parts.append(
            f"{r.margin_mm:g} mm margin: {r.scan_time_min:.1f} min "
            f"[{r.scan_time_ci_low:.1f}, {r.scan_time_ci_high:.1f}], {r.ratio_to_reference:.2f}x "
            f"{r.reference} ({v})"
        )
    notes = {TIME_IDS["case 3"]: "the margin sets case 3's time: " + "; ".join(parts) + "."}
    if "reference_rms_centre_nm" in m:
        ref = "; ".join(
            f"{r.margin_mm:g} mm: {r.reference_rms_centre_nm:.3g} nm" for r in m.itertuples()
        )
        head = ledger.set_index("claim_id")
        for cid in CASE3_RESIDUAL_IDS:
            rule = CLAIM_RULES[cid]
            ours = float(head.loc[cid, "ours"])
            if math.isfinite(ours) and ours < rule.paper * (1 - rule.fair):
                notes[cid] = (
                    f"unexplained: ours is {rule.paper / ours:.1f}x below the paper's. Hypotheses "
                    f"tried: the margin (centre RMS on {m['reference_surface'].iloc[0]} at {ref}; "
                    f"paper {m['paper_rms_centre_nm'].iloc[0]:g} nm), the paper's pattern search "
                    "(issue 19: four central lines, no change)."
                )
    return notes


def consistency_scores(rows: pd.DataFrame, *, tolerance: float = 0.25) -> pd.DataFrame:
    """Per ``(surface_family, corr_length_mm)``: how consistent the paper's Table 2 is with it.

    ``score`` = the mean, over the paper's RMS/PV numbers, of the fraction of the surface's
    members within ``tolerance`` (relative) of the number.  Sorted by score, best first
    (ties: family, then length).
    """
    check_scalar("tolerance", tolerance, lo=0, lo_open=True)
    if "surface_family" not in rows:
        rows = rows.assign(surface_family=DEFAULT_FAMILY)
    out = []
    for fam, cl, g in _surfaces(rows):
        fr = []
        for case, ref in PAPER_TABLE2.items():
            gc = g[g["case"] == case]
            for q in METRICS:
                if not gc.empty:
                    v = gc[q].to_numpy(float)
                    fr.append(float(np.mean(np.abs(v - ref[q]) <= tolerance * ref[q])))
        out.append({"surface_family": fam, "corr_length_mm": cl,
                    "score": float(np.mean(fr)) if fr else float("nan")})  # fmt: skip
    df = pd.DataFrame(out)
    return df.sort_values(
        ["score", "surface_family", "corr_length_mm"], ascending=[False, True, True]
    ).reset_index(drop=True)


def _label(fam: str, cl: float, cond: str = "") -> str:
    s = fam if not math.isfinite(cl) else f"{fam} {cl:g} mm"
    return f"{s}, {cond}" if cond and math.isfinite(cl) else cond or s


def claims_by_surface(
    tables_dir: str | Path, *, rel_tol: float | Mapping[str, float] = NOISE_REL_TOL
) -> pd.DataFrame:
    """Every claim on every surface it is measured on (:data:`BY_SURFACE_COLUMNS`)."""
    t = _load(tables_dir)
    return _by_surface(t, rel_tol)


def _by_surface(t: dict, rel_tol) -> pd.DataFrame:
    out = []
    for c in CLAIMS:
        tol = _tol_for(rel_tol, c)
        for s in c.measure(t):
            out.append(
                {
                    "claim_id": c.claim_id,
                    "surface_family": s.surface_family,
                    "corr_length_mm": s.corr_length_mm,
                    "condition": s.condition,
                    **judge_sample(c.rule, s, rel_tol=tol),
                }
            )
    return pd.DataFrame(out, columns=list(BY_SURFACE_COLUMNS))


def verdict_flips(
    tables_dir: str | Path, rel_tol: float | Mapping[str, float] = NOISE_REL_TOL
) -> pd.DataFrame:
    """Would a claim's verdict flip if its numbers moved by a relative tolerance?

    ``rel_tol``: one tolerance for all, or a mapping from claim ids and/or quantity kinds
    (:data:`KINDS`) to tolerances, with an optional ``"default"``; a claim found in none takes
    its kind's :data:`NOISE_REL_TOL`.  Returns
    ``claim_id, surface_family, corr_length_mm, condition, verdict, flips`` for every claim on
    every surface (``flips`` = not ``robust_to_noise``).
    """
    by = claims_by_surface(tables_dir, rel_tol=rel_tol)
    by["flips"] = ~by["robust_to_noise"].astype(bool)
    keep = ["claim_id", "surface_family", "corr_length_mm", "condition", "verdict", "flips"]
    return by[keep]


def build_claims(
    tables_dir: str | Path, *, rel_tol: float | Mapping[str, float] = NOISE_REL_TOL
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The ledger (:data:`CLAIM_COLUMNS`) and the per-surface table, from ``tables_dir``.

    Reads ``table2_ensemble.csv``, ``fig09_programming_rmsd.csv``,
    ``line_optimisation_quality_gps.csv``, ``conventional_vs_variable_spot.csv`` and, if
    present, ``vs_conventional_2d_verdicts.csv`` and ``case3_margin_time.csv``.  See the
    module docstring for the rules and the headline.
    """
    t = _load(tables_dir)
    by = _by_surface(t, rel_tol)
    scores = consistency_scores(t["rows"])
    best = scores.iloc[0]
    best_fam, best_cl = str(best["surface_family"]), float(best["corr_length_mm"])
    why = (
        f"{best_fam} {best_cl:g} mm: most consistent with Table 2 (score {best['score']:.2f}, "
        "the mean fraction of members within 25 % of the paper's 18 RMS/PV numbers)"
    )
    out = []
    for c in CLAIMS:
        g = by[by["claim_id"] == c.claim_id]
        if c.ensemble:
            head = g[(g["surface_family"] == best_fam) & (g["corr_length_mm"] == best_cl)]
            surface = why
        else:
            head = g.iloc[:1]
            surface = "" if head.empty else _label(*head[["surface_family", "corr_length_mm",
                                                           "condition"]].iloc[0])  # fmt: skip
        if head.empty:
            h = {"ours": np.nan, "ci_low": np.nan, "ci_high": np.nan, "n": 0,
                 "verdict": "not testable", "robust_to_noise": True}  # fmt: skip
        else:
            h = head.iloc[0].to_dict()
        rest = g.drop(index=head.index)
        elsewhere = "; ".join(
            f"{_label(r.surface_family, r.corr_length_mm, r.condition)}: {r.verdict} ({r.ours:.3g})"
            for r in rest.itertuples()
        )
        out.append(
            {
                "claim_id": c.claim_id,
                "section": c.section,
                "claim": c.claim,
                "rule": c.rule.describe()
                + ("; undecided if the 95 % bootstrap interval straddles a threshold"),
                "paper_value": c.paper_value,
                "ours": h["ours"],
                "ci_low": h["ci_low"],
                "ci_high": h["ci_high"],
                "n": int(h["n"]),
                "verdict": h["verdict"],
                "surface": surface,
                "elsewhere": elsewhere,
                "robust_to_noise": bool(h["robust_to_noise"]),
                "note": "",
                "evidence": c.evidence,
            }
        )
    df = pd.DataFrame(out, columns=list(CLAIM_COLUMNS))
    for cid, text in _notes(t, df).items():
        df.loc[df["claim_id"] == cid, "note"] = text
    bad = set(df["verdict"]) | set(by["verdict"])
    if bad - set(VERDICTS):  # pragma: no cover - the rules only produce VERDICTS
        raise RuntimeError(f"internal error: unknown verdicts {bad - set(VERDICTS)}")
    return df, by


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
