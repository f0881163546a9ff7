"""Figure of a measured part figured end to end (fig. 15): initial, removal, residual on the CA.

Maps are drawn with ``x1`` horizontal and ``x2`` vertical (mm), on the clear aperture
only (blank outside it), each with its RMS and PV over the aperture in the title.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import xarray as xr
from matplotlib.figure import Figure

from ..maps.aperture import APERTURE_COORD, aperture_mask
from ..maps.metrics import pv, rms
from ._style import style_context
from .twod import show_map


def _on_ca(da: xr.DataArray, mask: np.ndarray) -> xr.DataArray:
    d = da.transpose("x1", "x2")
    out = d.where(xr.DataArray(mask, dims=("x1", "x2"), coords={"x1": d.x1, "x2": d.x2}))
    return out.drop_vars(APERTURE_COORD, errors="ignore")


def fig15_measured_surface(maps: xr.Dataset, title: str = "") -> Figure:
    """Initial figure error, predicted removal and predicted residual on the clear aperture.

    Parameters
    ----------
    maps : xarray.Dataset
        ``initial_nm``, ``removal_nm``, ``residual_nm`` over ``x1, x2`` (mm) with the
        ``aperture`` coordinate (:func:`vsibf.pipeline.measured.measured_maps`).
    title : str
        Figure title (e.g. the part and the case).
    """
    ap = aperture_mask(maps["initial_nm"].assign_coords({APERTURE_COORD: maps[APERTURE_COORD]}))
    panels = [
        ("initial_nm", "initial (to figure)", "RdBu_r"),
        ("removal_nm", "predicted removal", "viridis"),
        ("residual_nm", "predicted residual", "RdBu_r"),
    ]
    with style_context():
        fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.2), layout="constrained")
        for ax, (name, label, cmap) in zip(axes, panels):
            da = _on_ca(maps[name], ap)
            v = np.asarray(da.values, float)
            v = v[np.isfinite(v)]
            if cmap == "RdBu_r":
                lim = float(np.max(np.abs(v))) or 1.0
                vmin, vmax = -lim, lim
            else:
                vmin, vmax = float(v.min()), float(v.max())
            show_map(
                ax,
                da,
                f"{label}\nCA RMS {rms(v):.2f} nm, PV {pv(v):.2f} nm",
                cmap=cmap,
                vmin=vmin,
                vmax=vmax,
            )
        if title:
            fig.suptitle(title)
    return fig


def fig15b_plan_pareto(table: pd.DataFrame, initial: dict, title: str = "") -> Figure:
    """The part planner's candidates: CA RMS (nm) against process time (min), both processes.

    Parameters
    ----------
    table : pandas.DataFrame
        :attr:`vsibf.judge.planner.PartPlan.table` (rows not run have NaN and are left out).
    initial : dict
        :attr:`vsibf.judge.planner.PartPlan.initial` (its ``rms_ca_nm`` is drawn as a line).
    title : str
        Figure title.
    """
    for c in ("process", "rms_ca_nm", "process_time_min", "pareto", "width_mm"):
        if c not in table.columns:
            raise ValueError(f"table must have a column {c!r}, got {list(table.columns)}")
    t = table[np.isfinite(table["rms_ca_nm"]) & np.isfinite(table["process_time_min"])]
    with style_context():
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        styles = {"variable spot": ("o", "C0"), "conventional": ("s", "C3")}
        for proc, (marker, colour) in styles.items():
            d = t[t["process"] == proc]
            if not d.empty:
                ax.scatter(
                    d["process_time_min"], d["rms_ca_nm"], marker=marker, color=colour, label=proc
                )
        front = t[t["pareto"]].sort_values("process_time_min")
        if len(front):
            ax.plot(front["process_time_min"], front["rms_ca_nm"], "k--", lw=0.8, label="Pareto")
        ax.axhline(float(initial["rms_ca_nm"]), color="0.5", lw=0.8, label="initial")
        # Residuals span from the initial map's RMS down to a few per cent of it: log axes.
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.margins(x=0.15, y=0.1)
        ax.set_xlabel("process time (min)")
        ax.set_ylabel("CA RMS after figuring (nm)")
        ax.legend(fontsize=8, loc="center right")
        if title:
            ax.set_title(title)
        fig.tight_layout()
        _label_candidates(ax, t)
    return fig


def _label_candidates(ax, t: pd.DataFrame) -> None:
    """Label each candidate (W; for variable spot 2n, "x" if crossed, the programming's first
    five letters) where its text does not cover another label.

    Labels are placed by hand (no library here places point labels): each takes the first
    of four offsets around its point whose box (in display pixels) misses the labels
    already placed; candidates with equal numbers share a point and one label.
    """
    placed: list = []
    fig = ax.figure
    fig.canvas.draw()  # the renderer sizes the text
    renderer = fig.canvas.get_renderer()
    seen = set()
    offsets = ((4, 4), (4, -11), (-4, 4), (-4, -11))
    for _, r in t.sort_values("process_time_min").iterrows():
        text = f"W={r['width_mm']:g}"
        if r["process"] == "variable spot":
            if "layers" in r and np.isfinite(r["layers"]):
                text += f", 2n={int(r['layers'])}"
            if "crossed" in r and str(r["crossed"]) == "True":
                text += ", x"
            if "method" in r and isinstance(r["method"], str):
                text += f", {r['method'][:5]}"
        xy = (float(r["process_time_min"]), float(r["rms_ca_nm"]))
        if (text, xy) in seen:
            continue
        seen.add((text, xy))
        for dx, dy in offsets:
            ann = ax.annotate(
                text, xy, fontsize=7, xytext=(dx, dy), textcoords="offset points",
                ha="left" if dx > 0 else "right",
            )  # fmt: skip
            box = ann.get_window_extent(renderer)
            if not any(box.overlaps(b) for b in placed) or (dx, dy) == offsets[-1]:
                placed.append(box)
                break
            ann.remove()


def fig15c_executed_line(executed, title: str = "") -> Figure:
    """One line of the plan as the controller executed it: aperture over time, removal along it.

    Parameters
    ----------
    executed : vsibf.hardware.ExecutedJobLine
        :func:`vsibf.hardware.run_job_line`'s record (status log, plan, etching times).
    title : str
        Figure title.
    """
    for name in ("t_s", "x_mm", "planned_mm", "line", "rate_nm_s"):
        if not hasattr(executed, name):
            raise ValueError(f"executed must be an ExecutedJobLine (no {name!r})")
    ln = executed.line
    rate = float(executed.rate_nm_s)
    with style_context():
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.6))
        a1.plot(executed.t_s, executed.planned_mm, color="0.3", lw=1.2, label="planned")
        a1.plot(executed.t_s, executed.x_mm, color="C0", lw=0.8, ls="--", label="executed")
        a1.set_xlabel("time from the start of the line (s)")
        a1.set_ylabel("aperture phi1 (mm)")
        a1.legend(fontsize=8)
        a2.plot(ln.s_mm, rate * ln.planned_s, color="0.3", lw=1.2, label="planned removal")
        a2.plot(ln.s_mm, rate * ln.executed_s, color="C0", lw=0.8, ls="--",
                label="removal from the executed aperture")  # fmt: skip
        a2.set_xlabel("position along the line (mm)")
        a2.set_ylabel("removal (nm)")
        d = a2.twinx()
        d.plot(ln.s_mm, rate * (ln.executed_s - ln.planned_s), color="C3", lw=0.8)
        d.set_ylabel("executed - planned (nm)", color="C3")
        a2.legend(fontsize=8, loc="upper left")
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    return fig


__all__ = ["fig15_measured_surface", "fig15b_plan_pareto", "fig15c_executed_line"]
