"""Fig. 12: calibration traverse of the diaphragm motor (ISO 230-2 and dynamics)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from ..hardware.calibration import trapezoid_position
from ._style import style_context

_COLORS = {1: "tab:blue", -1: "tab:red"}
_LABELS = {1: "up (+)", -1: "down (-)"}


def calibration_figure(ds: xr.Dataset) -> Figure:
    """Deviations per target and direction, residuals after the linear fit, fitted trapezoid.

    Parameters
    ----------
    ds : xarray.Dataset
        Output of :func:`vsibf.hardware.calibration.analyse` (deviations in µm, positions
        in mm, dynamics samples in s and mm).

    Returns
    -------
    matplotlib.figure.Figure
        (a) ISO 230-2 deviations ``x_ij`` (dots), means and ``+-2s`` bands for each
        approach direction, with the least-squares line; (b) the same after removing
        the fitted gear ratio and offset; (c) speed from the status polls of the long
        moves against the fitted trapezoid and ``$110``.
    """
    P = ds["target_mm"].values
    g, c = ds.attrs["gear_ratio"], ds.attrs["offset_mm"]
    b = ds.attrs["backlash_mm"]
    spm = ds.attrs["setting_100_steps_per_mm"]
    with style_context():
        fig, axes = plt.subplots(1, 3, figsize=(7.4, 2.7), constrained_layout=True)
        xx = np.linspace(P.min(), P.max(), 50)
        for ax, residual in ((axes[0], False), (axes[1], True)):
            for k, d in enumerate((1, -1)):
                dev = ds["deviation_um"].values[:, k, :]
                line = ((g - 1) * P + c - d * b / 2) * 1000 if residual else 0 * P
                x = dev - np.asarray(line)[:, None]
                mean, s = x.mean(axis=1), x.std(axis=1, ddof=1)
                off = 0.12 * d
                ax.plot(
                    np.repeat(P + off, x.shape[1]),
                    x.ravel(),
                    ".",
                    ms=2.5,
                    color=_COLORS[d],
                    alpha=0.6,
                )
                ax.plot(P + off, mean, "-", color=_COLORS[d], lw=1, label=_LABELS[d])
                ax.fill_between(
                    P + off, mean - 2 * s, mean + 2 * s, color=_COLORS[d], alpha=0.15, lw=0
                )
            if not residual:
                for d in (1, -1):
                    ax.plot(
                        xx, ((g - 1) * xx + c - d * b / 2) * 1000, ":", color=_COLORS[d], lw=0.8
                    )
            ax.axhline(0, color="0.6", lw=0.5)
            ax.set_xlabel("target position P (mm)")
        axes[0].set_ylabel("deviation (\u00b5m)")
        axes[0].set_title("(a) ISO 230-2 deviations")
        axes[0].text(
            0.97,
            0.04,
            f"g = {g:.5f}\nE = {ds.attrs['E_um']:.1f} \u00b5m\nA = {ds.attrs['A_um']:.1f} \u00b5m",
            transform=axes[0].transAxes,
            ha="right",
            va="bottom",
            fontsize=7,
        )
        axes[1].set_ylabel("residual of the linear fit (\u00b5m)")
        axes[1].set_title("(b) after gear, offset, backlash")
        axes[1].text(
            0.03,
            0.96,
            f"b = {1000 * b:.1f} \u00b5m, R = {ds.attrs['R_um']:.1f} \u00b5m",
            transform=axes[1].transAxes,
            ha="left",
            va="top",
            fontsize=7,
        )
        axes[0].legend(loc="best", frameon=False)
        ax = axes[2]
        if ds.sizes.get("dyn_sample", 0):
            t, x, run = ds["dyn_t_s"].values, ds["dyn_x_mm"].values, ds["dyn_run"].values
            v_fit, a_fit, lat = (
                ds.attrs["v_fit_mm_s"],
                ds.attrs["a_fit_mm_s2"],
                ds.attrs["latency_s"],
            )
            for d in (1, -1):
                sel = run == d
                ts, xs = t[sel], x[sel]
                # speed over ~0.5 s windows of the status polls (positions are whole steps)
                w = max(1, int(round(0.5 / max(np.median(np.diff(ts)), 1e-9))))
                # signed speed: the down run below zero, so the two runs do not overlap
                v = (xs[w:] - xs[:-w]) / (ts[w:] - ts[:-w]) * spm
                # About 60 polled speeds per run, drawn over the fitted curve (zorder).
                step = max(1, len(v) // 60)
                ax.plot(
                    0.5 * (ts[w:] + ts[:-w])[::step],
                    v[::step],
                    "o",
                    ms=2.2,
                    mfc="none",
                    mew=0.6,
                    color=_COLORS[d],
                    zorder=3,
                    label=f"polled {_LABELS[d]}",
                )
                D = abs(xs[-1] - xs[0])
                tt = np.linspace(ts.min(), ts.max(), 400)
                s = trapezoid_position(tt, D, v_fit, a_fit, lat)
                ax.plot(
                    tt[1:],
                    np.diff(s) / np.diff(tt) * spm * d,
                    "-",
                    color="k",
                    lw=0.7,
                    zorder=2,
                    label="fitted trapezoid" if d == 1 else None,
                )
            vnom = ds.attrs["setting_110_mm_min"] / 60 * spm
            ax.axhline(vnom, color="0.4", ls="--", lw=0.7)
            ax.axhline(-vnom, color="0.4", ls="--", lw=0.7)
            ax.axhline(0, color="0.6", lw=0.5)
            ax.text(
                0.02, vnom, "  $110", va="bottom", fontsize=7, transform=ax.get_yaxis_transform()
            )
            ax.set_title("(c) fitted trapezoid")
            ax.text(
                0.5,
                0.64,
                f"v = {v_fit * spm:.1f} steps/s\na = {a_fit * spm:.2f} steps/s$^2$",
                transform=ax.transAxes,
                ha="center",
                va="center",
                fontsize=7,
            )
            ax.set_xlabel("time after command (s)")
            ax.set_ylabel("signed speed (steps/s)")
            ax.set_ylim(-1.35 * vnom, 1.35 * vnom)
            # inside the two trapezoids, where there is no data
            ax.legend(loc="center", bbox_to_anchor=(0.5, 0.4), frameon=False, fontsize=6)
        else:
            ax.set_axis_off()
    return fig


__all__ = ["calibration_figure"]
