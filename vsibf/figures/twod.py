"""Figures of 2-D figuring (paper figs 4, 7, 8, 9, 10, 11).

Maps are drawn with ``x1`` horizontal and ``x2`` vertical (mm), origin lower left.
Masked maps (NaN outside the clear aperture, or an ``aperture`` coordinate) are drawn
on the aperture only (blank elsewhere), and their colour limits, means and histograms
use aperture cells only; full maps are drawn as before.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import xarray as xr
from matplotlib import patheffects
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.ticker import FormatStrFormatter, MaxNLocator

from ..core.paper import PAPER_ETCH_RATE_OPTIMUM, PAPER_ETCH_RATE_VALLEY_NM_S, PAPER_TABLE2
from ..maps.aperture import APERTURE_COORD, masked
from ..maps.grid import cell_edges, map_coords, part_extent
from ..maps.metrics import centre_mask, pv, rms
from ..programming.scan import DEFAULT_MARGIN_MM, belt_maps, program, programmed_map, raster
from ._style import style_context


def _extent(da: xr.DataArray) -> list[float]:
    x1, x2 = map_coords(da)
    e1, e2 = cell_edges(x1), cell_edges(x2)
    return [e1[0], e1[-1], e2[0], e2[-1]]


def _on_aperture(da: xr.DataArray) -> xr.DataArray:
    """The map with NaN outside its ``aperture`` coordinate (unchanged without one)."""
    return masked(da) if APERTURE_COORD in da.coords else da


def show_map(
    ax,
    da: xr.DataArray,
    title: str,
    *,
    cmap: str = "viridis",
    vmin=None,
    vmax=None,
    label: str = "nm",
):
    da = _on_aperture(da)
    im = ax.imshow(
        np.asarray(da.transpose("x1", "x2").values).T,
        origin="lower",
        extent=_extent(da),
        cmap=cmap,
        vmin=vmin,
        vmax=vmax,
        interpolation="nearest",
    )
    ax.set_title(title)
    ax.set_xlabel("$x_1$ (mm)")
    ax.set_ylabel("$x_2$ (mm)")
    ax.set_aspect("equal")
    # Full height (no shrink): constrained layout then reserves room for the label.
    ax.figure.colorbar(im, ax=ax, label=label, fraction=0.046, pad=0.03)
    return im


def fig04_scan_path_programming(
    depth: xr.DataArray,
    width_mm: float,
    layers: int,
    margin_mm: float = DEFAULT_MARGIN_MM,
    show_lines: int | None = None,
) -> Figure:
    """Scan path programming on a real map: rastering, grouping, belt-like surfaces, superposing.

    ``width_mm`` (removal width W, mm) and ``layers`` (``n``) are the notebook's; the
    margin (mm) is the programming's default (:data:`vsibf.programming.DEFAULT_MARGIN_MM`).

    (a) the desired map with the boustrophedon raster (lines coloured by layer, run into
    the margin); (b), (c) the belt-like surfaces of the first two layers with their bands;
    (d) the programmed map (point-to-point mean of the ``2n`` belt-like surfaces).
    """
    path = raster(depth, width_mm, layers, margin_mm)
    belts = belt_maps(depth, path)
    prog = programmed_map(program(depth, width_mm, layers, margin_mm=margin_mm))
    vmin, vmax = float(depth.min()), float(depth.max())
    colors = plt.get_cmap("tab10")
    with style_context():
        fig, axs = plt.subplots(1, 4, figsize=(13.0, 3.4), constrained_layout=True)
        show_map(axs[0], depth, "(a) rastering and grouping", vmin=vmin, vmax=vmax)
        lines = path.lines if show_lines is None else path.lines[:show_lines]
        xs, ys = [], []
        for ln in lines:
            xs += [ln.start_mm, ln.end_mm]
            ys += [ln.center_mm, ln.center_mm]
        axs[0].plot(xs, ys, color="0.85", lw=0.5, zorder=2)  # the zig-zag, turnarounds included
        for ln in lines:
            axs[0].plot(
                [ln.start_mm, ln.end_mm],
                [ln.center_mm] * 2,
                color=colors(ln.layer % 10),
                lw=0.9,
                zorder=3,
            )
        lo1, hi1 = path.x1_extent_mm
        lo2, hi2 = path.x2_extent_mm
        axs[0].add_patch(
            Rectangle((lo1, lo2), hi1 - lo1, hi2 - lo2, fill=False, ec="k", lw=0.8, zorder=4)
        )
        axs[0].set_xlim(lo1 - margin_mm - 5, hi1 + margin_mm + 5)
        axs[0].set_ylim(lo2 - margin_mm - 5, hi2 + margin_mm + 5)
        for k, ax in zip(range(min(2, layers)), axs[1:3]):
            show_map(
                ax,
                belts.isel(layer=k).rename("belt"),
                f"({'bc'[k]}) belt-like surface, layer {k + 1}",
                vmin=vmin,
                vmax=vmax,
            )
            for ln in path.layer_lines(k):
                ax.axhline(ln.center_mm - width_mm / 2, color="w", lw=0.4)
                ax.axhline(ln.center_mm, color=colors(k % 10), lw=0.6, ls="--")
            ax.set_ylim(lo2, hi2)
        show_map(axs[3], prog, f"(d) superposed ({layers} layers)", vmin=vmin, vmax=vmax)
        fig.suptitle(
            f"Scan path programming, W = {width_mm:g} mm, 2n = {layers}, spacing "
            f"{path.pitch_mm:g} mm"
        )
    return fig


def fig07_error_maps(
    desired: xr.DataArray, programmed: xr.DataArray, predicted: xr.DataArray, title: str = ""
) -> Figure:
    """(a) desired, (b) programmed, (c) predicted and (d) error (desired - predicted) maps.

    Maps in nm on ``x1``, ``x2`` (mm); panel (d) gives the error's RMS (about its mean) and
    PV, nm, as Table 2 does.
    """
    err = _on_aperture(desired - predicted)
    desired = _on_aperture(desired)
    vmin, vmax = float(desired.min()), float(desired.max())
    with style_context():
        fig, axs = plt.subplots(2, 2, figsize=(7.6, 6.4), constrained_layout=True)
        show_map(axs[0, 0], desired, "(a) desired", vmin=vmin, vmax=vmax)
        show_map(axs[0, 1], programmed, "(b) programmed", vmin=vmin, vmax=vmax)
        show_map(axs[1, 0], predicted, "(c) predicted", vmin=vmin, vmax=vmax)
        lim = float(np.nanmax(np.abs(err.values - float(err.mean()))))
        m = float(err.mean())
        show_map(
            axs[1, 1],
            err,
            f"(d) error: RMS {rms(err.values):.2f} nm, PV {pv(err.values):.2f} nm\n"
            f"(mean {m:.2f} nm, the colour scale's centre)",
            cmap="RdBu_r",
            vmin=m - lim,
            vmax=m + lim,
        )
        if title:
            fig.suptitle(title)
    return fig


def fig08_error_distribution(
    errors: Mapping[str, xr.DataArray],
    bins: int = 80,
    *,
    paper_rms_nm: Mapping[str, float] | None = None,
) -> Figure:
    """Histogram of the etch-depth differences (desired - predicted), piston removed, per case.

    Parameters
    ----------
    errors : mapping of str to DataArray
        Error maps (nm) by case name.
    bins : int
        Number of histogram bins.
    paper_rms_nm : mapping, optional
        The paper's whole-area RMS (nm) by case name, drawn as dotted lines at +-RMS in the
        case's colour (ours dashed); default the paper's Table 2 for the names it has.
    """
    if paper_rms_nm is None:
        paper_rms_nm = {k: v["rms_whole_nm"] for k, v in PAPER_TABLE2.items() if k in errors}

    def finite(e):
        v = np.asarray(_on_aperture(e).values).ravel()
        return v[np.isfinite(v)]

    with style_context():
        fig, ax = plt.subplots(figsize=(6.4, 3.8), constrained_layout=True)
        all_v = np.concatenate([finite(e) - float(finite(e).mean()) for e in errors.values()])
        lim = float(np.percentile(np.abs(all_v), 99.9))
        edges = np.linspace(-lim, lim, bins + 1)
        for i, (name, e) in enumerate(errors.items()):
            v = finite(e) - float(finite(e).mean())
            ours = float(np.sqrt(np.mean(v * v)))
            color = f"C{i}"
            paper = paper_rms_nm.get(name)
            ax.hist(
                v,
                bins=edges,
                histtype="step",
                lw=1.2,
                density=True,
                color=color,
                label=f"{name}: RMS {ours:.2f} nm"
                + (f" (paper {paper:.2f} nm)" if paper is not None else ""),
            )
            for sign in (-1, 1):
                ax.axvline(sign * ours, color=color, ls="--", lw=0.8)
                if paper is not None:
                    ax.axvline(sign * paper, color=color, ls=":", lw=1.2)
        ax.set_xlim(-lim, lim)
        ax.set_xlabel("etch-depth difference about its mean (nm)")
        ax.set_ylabel("probability density (1/nm)")
        handles, labels = ax.get_legend_handles_labels()
        handles += [
            Line2D([], [], color="0.3", ls="--", lw=0.8),
            Line2D([], [], color="0.3", ls=":", lw=1.2),
        ]
        labels += ["\u00b1RMS, ours", "\u00b1RMS, the paper's Table 2"]
        fig.legend(handles, labels, loc="outside right upper", frameon=False)
    return fig


#: One colour and one marker per number of layers 2n (colour-blind safe, told apart in grey).
_LAYER_STYLE = (
    ("#0072B2", "o"),
    ("#E69F00", "s"),
    ("#009E73", "^"),
    ("#CC79A7", "D"),
    ("#56B4E9", "v"),
    ("#D55E00", "P"),
)
#: Markers of the paper's three cases (our RMSD at the paper's W, 2n, crossing).
_CASE_MARKERS = {"case 1": "X", "case 2": "*", "case 3": "h"}


def fig09_programming_rmsd(
    df: pd.DataFrame, cases: Sequence[tuple[str, float, int, bool]] = ()
) -> Figure:
    """RMSD of desired and programmed maps over ``W`` and ``2n``, crossed (dashed) or not.

    ``df`` from :func:`vsibf.pipeline.case.programming_rmsd_grid`; ``cases`` are
    ``(label, width_mm, layers, crossed)`` points to mark: our RMSD at the paper's setting
    of each case (the paper's fig. 9 draws curves only, it gives no value to mark).  One
    legend below both panels.
    """
    ns = sorted(df["layers"].unique())
    with style_context():
        fig, axs = plt.subplots(1, 2, figsize=(8.6, 4.2), constrained_layout=True, sharey=True)
        for ax, col, title in (
            (axs[0], "rmsd_programmed_nm", "(a) belt-averaged programmed map"),
            (axs[1], "rmsd_superposed_nm", "(b) superposed line cross-profiles"),
        ):
            for i, n in enumerate(ns):
                c, mk = _LAYER_STYLE[i % len(_LAYER_STYLE)]
                for crossed, ls in ((False, "-"), (True, "--")):
                    sub = df[(df["layers"] == n) & (df["crossed"] == crossed)].sort_values(
                        "width_mm"
                    )
                    ax.plot(
                        sub["width_mm"],
                        sub[col],
                        ls,
                        marker=mk,
                        ms=3.5,
                        mfc="white" if crossed else c,
                        color=c,
                        label=f"2n = {n}{', crossed' if crossed else ''}",
                    )
            for label, w, n, crossed in cases:
                row = df[(df["width_mm"] == w) & (df["layers"] == n) & (df["crossed"] == crossed)]
                if not row.empty:
                    y = float(row[col].iloc[0])
                    ax.plot(
                        [w],
                        [y],
                        _CASE_MARKERS.get(label, "X"),
                        color="k",
                        mfc="none",
                        ms=11,
                        mew=1.3,
                        zorder=5,
                        label=f"{label} (W = {w:g} mm, 2n = {n}{', crossed' if crossed else ''})"
                        ": ours",
                    )
                    # Cases 1 and 2 share W = 24 mm: their numbers go on opposite sides.
                    offset = {"case 1": (-16, -14), "case 2": (9, 5)}.get(label, (9, -12))
                    ax.annotate(
                        label.replace("case ", "#"),
                        (w, y),
                        textcoords="offset points",
                        xytext=offset,
                        fontsize=7,
                    )
            ax.set_xlabel("width of removal function $W$ (mm)")
            ax.set_title(title)
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
            ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
        axs[0].set_ylabel("RMSD desired vs programmed (nm)")
        handles, labels = axs[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=7, frameon=False)
    return fig


def fig10_centre_and_margin(
    error: xr.DataArray,
    centre_size_mm: float | None = None,
    title: str = "",
    *,
    centre_margin_mm: float | None = None,
    paper: Mapping[str, float] | None = None,
) -> Figure:
    """(a) centre and (b) margin of an error map (piston removed over the whole aperture).

    The centre is the square of side ``centre_size_mm`` or, with ``centre_margin_mm``,
    the clear aperture eroded by that width (see :mod:`vsibf.maps.metrics`); give one,
    e.g. a case's own ``**CaseResult.regions``.  Each panel's
    title gives our RMS/PV (nm) and the paper's (``paper``: ``rms_centre_nm``,
    ``pv_centre_nm``, ``rms_margin_nm``, ``pv_margin_nm``; default the paper's Table 2 row
    when ``title`` names one of its cases).
    """
    if (centre_size_mm is None) == (centre_margin_mm is None):
        raise ValueError(
            f"give centre_size_mm ({centre_size_mm!r}) or centre_margin_mm "
            f"({centre_margin_mm!r}) in mm: exactly one"
        )
    if paper is None:
        paper = PAPER_TABLE2.get(title.strip())
    error = _on_aperture(error)
    e = error - float(error.mean())
    if centre_margin_mm is None:
        c = centre_mask(e, centre_size_mm).transpose("x1", "x2")
        label = f"centre {centre_size_mm:g} x {centre_size_mm:g} mm"
    else:
        c = centre_mask(e, centre_margin_mm=centre_margin_mm).transpose("x1", "x2")
        label = f"centre (edge {centre_margin_mm:g} mm off)"
    centre = e.where(c, drop=True)
    margin = e.where(~c)
    lim = float(np.nanmax(np.abs(e.values)))

    def heading(part: str, name: str, da: xr.DataArray) -> str:
        text = f"{part} {name}\nours: RMS/PV {rms(da.values):.2f}/{pv(da.values):.2f} nm"
        key = "centre" if part == "(a)" else "margin"
        if paper and f"rms_{key}_nm" in paper:
            text += f"; paper {paper[f'rms_{key}_nm']:.2f}/{paper[f'pv_{key}_nm']:.2f} nm"
        return text

    with style_context():
        fig, axs = plt.subplots(1, 2, figsize=(8.6, 4.0), constrained_layout=True)
        show_map(axs[0], centre, heading("(a)", label, centre), cmap="RdBu_r", vmin=-lim, vmax=lim)
        show_map(
            axs[1], margin, heading("(b)", "margin", margin), cmap="RdBu_r", vmin=-lim, vmax=lim
        )
        x1, x2 = map_coords(e)
        lo1, hi1 = part_extent(x1)
        axs[1].set_xlim(lo1, hi1)
        if title:
            fig.suptitle(title)
    return fig


def fig11_etch_rate_tuning(
    grid: xr.DataArray,
    closed_form: tuple[float, float, float],
    paper: tuple[float, float] | None = None,
    *,
    paper_rmsd_nm: float | None = PAPER_ETCH_RATE_OPTIMUM["rmsd_nm"],
    paper_valley_nm_s: float | None = PAPER_ETCH_RATE_VALLEY_NM_S,
) -> Figure:
    """RMSD (nm) over the two programmings' maximum etch rates r1, r2 (nm/s).

    Filled contours at round levels with a colour bar; our valley (the closed form's
    ``r1 + r2``), the grid minimum and the closed-form optimum; the paper's best point
    ``paper`` (with ``paper_rmsd_nm``) and its valley ``r1 + r2 = paper_valley_nm_s``.
    The axes show non-negative rates only, widened to hold the paper's point.
    """
    r1, r2 = grid.rate1_nm_s.values, grid.rate2_nm_s.values
    values = np.asarray(grid.values, dtype=float)
    i, j = np.unravel_index(int(np.nanargmin(values)), values.shape)
    lo1, hi1 = max(0.0, float(r1.min())), float(r1.max())
    lo2, hi2 = max(0.0, float(r2.min())), float(r2.max())
    if paper is not None:
        lo1, hi1 = min(lo1, paper[0]), max(hi1, paper[0] * 1.05)
        lo2, hi2 = min(lo2, paper[1]), max(hi2, paper[1] * 1.05)
    with style_context():
        fig, ax = plt.subplots(figsize=(6.0, 4.8), constrained_layout=True)
        levels = MaxNLocator(nbins=14, steps=[1, 2, 2.5, 5, 10]).tick_values(
            float(np.nanmin(values)), float(np.nanmax(values))
        )
        cs = ax.contourf(r1, r2, values.T, levels=levels, cmap="viridis", extend="neither")
        ax.contour(r1, r2, values.T, levels=levels, colors="k", linewidths=0.3)
        cbar = fig.colorbar(cs, ax=ax, label="RMSD (nm)")
        cbar.ax.yaxis.set_major_locator(MaxNLocator(nbins=8, steps=[1, 2, 2.5, 5, 10]))
        xx = np.array([lo1, hi1])
        s = closed_form[0] + closed_form[1]
        outline = [patheffects.withStroke(linewidth=2.6, foreground="k")]
        ax.plot(
            xx, s - xx, "w--", lw=1, path_effects=outline, label=f"ours: $r_1 + r_2$ = {s:.2f} nm/s"
        )
        if paper_valley_nm_s is not None:
            ax.plot(
                xx,
                paper_valley_nm_s - xx,
                ":",
                color="orange",
                lw=1.6,
                label=f"paper's valley: $r_1 + r_2$ = {paper_valley_nm_s:g} nm/s",
            )
        ax.plot(
            r1[i],
            r2[j],
            "s",
            mfc="none",
            mec="w",
            ms=9,
            mew=1.5,
            path_effects=outline,
            label=f"grid min ({r1[i]:.2f}, {r2[j]:.2f}) nm/s: {values[i, j]:.2f} nm",
        )
        ax.plot(
            closed_form[0],
            closed_form[1],
            "x",
            color="r",
            ms=10,
            mew=2,
            label=(
                f"closed form ({closed_form[0]:.2f}, {closed_form[1]:.2f}) nm/s: "
                f"{closed_form[2]:.2f} nm"
            ),
        )
        if paper is not None:
            extra = f": {paper_rmsd_nm:g} nm" if paper_rmsd_nm is not None else ""
            ax.plot(
                *paper,
                "P",
                color="orange",
                mec="k",
                ms=10,
                mew=0.8,
                label=f"paper's best ({paper[0]:g}, {paper[1]:g}) nm/s{extra}",
            )
        ax.set_xlim(lo1, hi1)
        ax.set_ylim(lo2, hi2)
        ax.set_xlabel("max. etch rate $r_1$, programming #1 (nm/s)")
        ax.set_ylabel("max. etch rate $r_2$, programming #2 (nm/s)")
        fig.legend(loc="outside lower center", ncols=2, fontsize=7, frameon=False)
    return fig


__all__ = [
    "fig04_scan_path_programming",
    "fig07_error_maps",
    "fig08_error_distribution",
    "fig09_programming_rmsd",
    "fig10_centre_and_margin",
    "fig11_etch_rate_tuning",
]
