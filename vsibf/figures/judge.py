"""Figures that judge the paper: robustness over surfaces (fig. 13), error budget (fig. 14)."""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ._style import style_context


def fig13_robustness(summary: pd.DataFrame, paper: Mapping[str, Mapping[str, float]]) -> Figure:
    """Centre and whole-area RMS (nm) against correlation length: a 10-90 % band per case.

    One row per surface family (``surface_family``; one row if the column is absent).

    Parameters
    ----------
    summary : pandas.DataFrame
        :func:`vsibf.judge.ensemble.summarise` output (``case, corr_length_mm, quantity, p10, p50,
        p90``, and ``surface_family``).
    paper : mapping
        The paper's Table 2 by case name (``rms_centre_nm``, ``rms_whole_nm``); drawn as
        dashed reference lines in the case's colour.
    """
    cases = list(dict.fromkeys(summary["case"]))
    fams = (
        list(dict.fromkeys(summary["surface_family"]))
        if "surface_family" in summary.columns
        else [None]
    )
    with style_context():
        fig, axes = plt.subplots(
            len(fams),
            2,
            figsize=(9.0, 3.6 * len(fams)),
            sharey=True,
            squeeze=False,
            constrained_layout=True,
        )
        for row, fam in zip(axes, fams):
            part = summary if fam is None else summary[summary["surface_family"] == fam]
            for ax, q, title in (
                (row[0], "rms_centre_nm", "centre (240 x 240 mm)"),
                (row[1], "rms_whole_nm", "whole area"),
            ):
                for i, case in enumerate(cases):
                    g = part[(part["case"] == case) & (part["quantity"] == q)]
                    g = g.sort_values("corr_length_mm")
                    if g.empty:
                        continue
                    color = f"C{i}"
                    x = g["corr_length_mm"].to_numpy()
                    ax.fill_between(x, g["p10"], g["p90"], color=color, alpha=0.2, lw=0)
                    ax.plot(x, g["p50"], "o-", color=color, ms=3, label=f"{case} (median, 10-90 %)")
                    if case in paper:
                        ax.axhline(paper[case][q], color=color, ls="--", lw=1)
                ax.set_yscale("log")
                ax.set_xlabel("correlation length of the surface (mm)")
                surfaces = "" if fam is None else f"{fam} surfaces, "
                ax.set_title(f"{surfaces}RMS, {title}; dashed: the paper", fontsize=9)
            row[0].set_ylabel("RMS (nm)")
        axes[0][1].legend(loc="best", fontsize=7)
    return fig


def fig14_error_budget(budget: pd.DataFrame) -> Figure:
    """Stacked bars of the programming and dynamics errors (centre RMS, nm) per case.

    ``budget`` is :func:`vsibf.judge.ensemble.error_budget_table` output; one group of bars per
    ``surfaces`` label (e.g. seed 3 and the ensemble mean).  The black tick is the total
    error's RMS (RMS of a sum is not the sum of RMS: the tick shows how the two combine).
    """
    cases = list(dict.fromkeys(budget["case"]))
    groups = list(dict.fromkeys(budget["surfaces"]))
    width = 0.8 / max(1, len(groups))
    with style_context():
        fig, ax = plt.subplots(figsize=(8.0, 4.2), constrained_layout=True)
        x = np.arange(len(cases))
        for k, label in enumerate(groups):
            g = budget[budget["surfaces"] == label].set_index("case").reindex(cases)
            xs = x - 0.4 + width * (k + 0.5)
            prog = g["programming_rms_centre_nm"].to_numpy(float)
            dyn = g["dynamics_rms_centre_nm"].to_numpy(float)
            hatch = ["", "//", ".."][k % 3]
            ax.bar(xs, prog, width * 0.9, color="C0", hatch=hatch, edgecolor="k", lw=0.3)
            ax.bar(
                xs, dyn, width * 0.9, bottom=prog, color="C1", hatch=hatch, edgecolor="k", lw=0.3
            )
            tot = g["total_rms_centre_nm"].to_numpy(float)
            ax.plot(xs, tot, "k_", ms=14, mew=2)
            ax.bar([np.nan], [np.nan], color="w", hatch=hatch, edgecolor="k", label=label)
        ax.bar([np.nan], [np.nan], color="C0", label="programming (perfect 1-D fits)")
        ax.bar([np.nan], [np.nan], color="C1", label="line dynamics (predicted vs programmed)")
        ax.plot(
            [np.nan],
            [np.nan],
            "k_",
            ms=14,
            mew=2,
            label="total error's RMS (less than the stack: the parts partly cancel)",
        )
        ax.set_xticks(x, cases, rotation=10)
        ax.set_ylabel("RMS in the centre (nm)")
        ax.set_title("Error budget: what the programming and the diaphragm's dynamics cost")
        # Below the axes: a legend inside would cover the bars.
        fig.legend(loc="outside lower center", fontsize=7, ncols=2, frameon=False)
    return fig


def _stage_labels(real: pd.DataFrame, rel_tol: float = 0.1) -> list[tuple[float, float, str]]:
    """``(time, rms, "v/a, v/a")``: points that coincide (within ``rel_tol``) share one label."""
    groups: list[list] = []
    for _, r in real.iterrows():
        t, y = float(r["process_time_min"]), float(r["rms_ca_nm"])
        stage = f"{r['stage_v_max_mm_s']:g}/{r['stage_a_max_mm_s2']:g}"
        for g in groups:
            if abs(np.log(t / g[0])) < rel_tol and abs(np.log(y / g[1])) < rel_tol:
                g[2].append(stage)
                break
        else:
            groups.append([t, y, [stage]])
    return [(t, y, ", ".join(st)) for t, y, st in groups]


def fig16_vs_conventional(rows: pd.DataFrame) -> Figure:
    """Residual (CA RMS, nm) against process time (min): one curve per process and surface,
    points labelled by the stage (``v_max``/``a_max``, mm/s and mm/s^2; points that coincide
    share one label); the ideal dwell (no stage limits) as an open marker.  One colour per
    process in every panel and one legend for all panels.

    ``rows`` has the columns of :data:`vsibf.judge.headtohead.COLUMNS`.
    """
    surfaces = list(dict.fromkeys(rows["surface"]))
    processes = list(dict.fromkeys(rows["process"]))
    colour = {p: f"C{i}" for i, p in enumerate(processes)}
    with style_context():
        ncols = min(3, len(surfaces))
        nrows = -(-len(surfaces) // ncols)
        fig, axes = plt.subplots(
            nrows,
            ncols,
            figsize=(4.6 * ncols, 3.6 * nrows + 0.6),
            constrained_layout=True,
            squeeze=False,
        )
        axes = axes.ravel()
        for ax in axes[len(surfaces) :]:
            ax.set_visible(False)
        handles: dict[str, object] = {}
        for ax, surf in zip(axes, surfaces):
            g = rows[rows["surface"] == surf]
            for proc, gp in g.groupby("process", sort=False):
                gp = gp.sort_values("process_time_min")
                ideal = ~np.isfinite(gp["stage_v_max_mm_s"].to_numpy(float))
                style = "s--" if proc.startswith("conventional") else "o-"
                real = gp[~ideal]
                if not real.empty:
                    (h,) = ax.plot(
                        real["process_time_min"],
                        real["rms_ca_nm"],
                        style,
                        color=colour[proc],
                        ms=4,
                    )
                    handles.setdefault(proc, h)
                if ideal.any():
                    (h,) = ax.plot(
                        gp[ideal]["process_time_min"],
                        gp[ideal]["rms_ca_nm"],
                        "s",
                        mfc="none",
                        color=colour[proc],
                        ms=6,
                    )
                    handles.setdefault(f"{proc} (no stage limits)", h)
                # Neighbouring labels of a curve are staggered so they do not print over each other.
                for k, (t, y, text) in enumerate(_stage_labels(real)):
                    ax.annotate(
                        text,
                        (t, y),
                        fontsize=6,
                        xytext=(4, 3 + 8 * (k % 3)),
                        textcoords="offset points",
                    )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.margins(x=0.15, y=0.12)
            ax.set_xlabel("process time (min)")
            ax.set_title(surf)
        for ax in axes[::ncols]:
            ax.set_ylabel("residual RMS on the clear aperture (nm)")
        fig.legend(
            list(handles.values()),
            list(handles),
            loc="outside lower center",
            ncols=min(3, len(handles)),
            fontsize=7,
            frameon=False,
            title="point labels: stage v_max (mm/s) / a_max (mm/s$^2$)",
            title_fontsize=7,
        )
    return fig


__all__ = ["fig13_robustness", "fig14_error_budget", "fig16_vs_conventional"]
