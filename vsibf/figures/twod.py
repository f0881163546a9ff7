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
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import FormatStrFormatter

from ..maps.aperture import APERTURE_COORD, masked
from ..maps.grid import cell_edges, map_coords, part_extent
from ..maps.metrics import centre_mask
from ..programming.scan import belt_maps, program, programmed_map, raster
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
    ax.figure.colorbar(im, ax=ax, label=label, shrink=0.8)
    return im


def fig04_scan_path_programming(
    depth: xr.DataArray,
    width_mm: float = 24.0,
    layers: int = 2,
    margin_mm: float = 30.0,
    show_lines: int | None = None,
) -> Figure:
    """Scan path programming on a real map: rastering, grouping, belt-like surfaces, superposing.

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
    """(a) desired, (b) programmed, (c) predicted and (d) error (desired - predicted) maps."""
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
            f"(d) error (mean {m:.2f} nm)",
            cmap="RdBu_r",
            vmin=m - lim,
            vmax=m + lim,
        )
        if title:
            fig.suptitle(title)
    return fig


def fig08_error_distribution(errors: Mapping[str, xr.DataArray], bins: int = 80) -> Figure:
    """Histogram of the etch-depth differences (desired - predicted), piston removed, per case."""

    def finite(e):
        v = np.asarray(_on_aperture(e).values).ravel()
        return v[np.isfinite(v)]

    with style_context():
        fig, ax = plt.subplots(figsize=(5.6, 3.6), constrained_layout=True)
        all_v = np.concatenate([finite(e) - float(finite(e).mean()) for e in errors.values()])
        lim = float(np.percentile(np.abs(all_v), 99.9))
        edges = np.linspace(-lim, lim, bins + 1)
        for name, e in errors.items():
            v = finite(e) - float(finite(e).mean())
            ax.hist(
                v,
                bins=edges,
                histtype="step",
                lw=1.2,
                density=True,
                label=f"{name}: RMS {np.sqrt(np.mean(v * v)):.2f} nm",
            )
        ax.set_xlabel("etch-depth difference about its mean (nm)")
        ax.set_ylabel("probability density (1/nm)")
        ax.legend(loc="upper left", frameon=False)
    return fig


def fig09_programming_rmsd(
    df: pd.DataFrame, cases: Sequence[tuple[str, float, int, bool]] = ()
) -> Figure:
    """RMSD of desired and programmed maps over ``W`` and ``2n``, crossed (dashed) or not.

    ``df`` from :func:`vsibf.pipeline.case.programming_rmsd_grid`; ``cases`` are
    ``(label, width_mm, layers, crossed)`` points to mark.
    """
    colors = plt.get_cmap("viridis")
    ns = sorted(df["layers"].unique())
    with style_context():
        fig, axs = plt.subplots(1, 2, figsize=(8.4, 3.5), constrained_layout=True, sharey=True)
        for ax, col, title in (
            (axs[0], "rmsd_programmed_nm", "(a) belt-averaged programmed map"),
            (axs[1], "rmsd_superposed_nm", "(b) superposed line cross-profiles"),
        ):
            for i, n in enumerate(ns):
                c = colors(i / max(1, len(ns) - 1) * 0.85)
                for crossed, ls in ((False, "-"), (True, "--")):
                    sub = df[(df["layers"] == n) & (df["crossed"] == crossed)].sort_values(
                        "width_mm"
                    )
                    ax.plot(
                        sub["width_mm"],
                        sub[col],
                        ls,
                        marker="o",
                        ms=3,
                        color=c,
                        label=f"2n = {n}{' crossed' if crossed else ''}",
                    )
            for label, w, n, crossed in cases:
                row = df[(df["width_mm"] == w) & (df["layers"] == n) & (df["crossed"] == crossed)]
                if not row.empty:
                    y = float(row[col].iloc[0])
                    ax.plot([w], [y], "x", color="r", ms=9, mew=2, zorder=5)
                    # Cases 1 and 2 share W = 24 mm: put their labels on opposite sides.
                    offset = {"case 1": (6, -12), "case 2": (-34, 8)}.get(label, (4, 6))
                    ax.annotate(label, (w, y), textcoords="offset points", xytext=offset, color="r")
            ax.set_xlabel("width of removal function $W$ (mm)")
            ax.set_title(title)
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
            ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
        axs[0].set_ylabel("RMSD desired vs programmed (nm)")
        axs[1].legend(fontsize=7, ncol=2, frameon=False, loc="lower right")
    return fig


def fig10_centre_and_margin(
    error: xr.DataArray,
    centre_size_mm: float = 240.0,
    title: str = "",
    *,
    centre_margin_mm: float | None = None,
) -> Figure:
    """(a) centre and (b) margin of an error map (piston removed over the whole aperture).

    The centre is the square of side ``centre_size_mm`` or, with ``centre_margin_mm``,
    the clear aperture eroded by that width (see :mod:`vsibf.maps.metrics`).
    """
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
    with style_context():
        fig, axs = plt.subplots(1, 2, figsize=(8.2, 3.6), constrained_layout=True)
        show_map(
            axs[0],
            centre,
            f"(a) {label}: RMS {float(np.sqrt(((centre - centre.mean()) ** 2).mean())):.2f} nm",
            cmap="RdBu_r",
            vmin=-lim,
            vmax=lim,
        )
        mv = margin.values[np.isfinite(margin.values)]
        show_map(
            axs[1],
            margin,
            f"(b) margin: RMS {float(np.std(mv)):.2f} nm",
            cmap="RdBu_r",
            vmin=-lim,
            vmax=lim,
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
) -> Figure:
    """RMSD over the two programmings' maximum etch rates: lowlands, grid, closed-form optimum."""
    r1, r2 = grid.rate1_nm_s.values, grid.rate2_nm_s.values
    i, j = np.unravel_index(int(np.argmin(grid.values)), grid.shape)
    with style_context():
        fig, ax = plt.subplots(figsize=(5.4, 4.4), constrained_layout=True)
        levels = np.quantile(grid.values, np.linspace(0, 1, 16))
        cs = ax.contourf(r1, r2, grid.values.T, levels=np.unique(levels), cmap="viridis")
        ax.contour(r1, r2, grid.values.T, levels=np.unique(levels), colors="k", linewidths=0.3)
        fig.colorbar(cs, ax=ax, label="RMSD (nm)")
        s = closed_form[0] + closed_form[1]
        xx = np.array([r1.min(), r1.max()])
        ax.plot(xx, s - xx, "w--", lw=1, label=f"$r_1 + r_2$ = {s:.2f} nm/s")
        ax.plot(
            r1[i],
            r2[j],
            "s",
            mfc="none",
            mec="w",
            ms=9,
            mew=1.5,
            label=f"grid min ({r1[i]:.3f}, {r2[j]:.3f}): {grid.values[i, j]:.3f} nm",
        )
        ax.plot(
            closed_form[0],
            closed_form[1],
            "x",
            color="r",
            ms=10,
            mew=2,
            label=(
                f"closed form ({closed_form[0]:.3f}, {closed_form[1]:.3f}): {closed_form[2]:.3f} nm"
            ),
        )
        if (
            paper is not None
            and r1.min() <= paper[0] <= r1.max()
            and r2.min() <= paper[1] <= r2.max()
        ):
            ax.plot(
                *paper, "+", color="orange", ms=10, mew=2, label=f"paper ({paper[0]}, {paper[1]})"
            )
        ax.set_xlim(r1.min(), r1.max())
        ax.set_ylim(r2.min(), r2.max())
        ax.set_xlabel("max. etch rate, programming #1 (nm/s)")
        ax.set_ylabel("max. etch rate, programming #2 (nm/s)")
        ax.legend(fontsize=7, loc="lower left", framealpha=0.8)
    return fig


__all__ = [
    "fig04_scan_path_programming",
    "fig07_error_maps",
    "fig08_error_distribution",
    "fig09_programming_rmsd",
    "fig10_centre_and_margin",
    "fig11_etch_rate_tuning",
]
