"""The teaching figure of notebook 00: a hand-set line's aperture, track and removal."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..core.removal import normalized_removal_1d
from ..line.handset import FixedSpotLine, HandSetLine, removal_until
from ..line.solve import LineTrajectory
from ._style import style_context


def fig00_explore(
    line: HandSetLine,
    target_nm: np.ndarray | None = None,
    *,
    solver: LineTrajectory | None = None,
    figsize: tuple[float, float] = (9.0, 6.0),
) -> Figure:
    """Four panels: (a) removal function now and at the widest spot, (b) the aperture profile
    and its control points, (c) the spatio-temporal track ``B_n(s; t)`` (as fig. 3b), (d) the
    removal against a target, with the motor's limits (feasible or not) in the title.

    With ``solver`` (the optimiser's trajectory for the same target, speed and ``Phi2``),
    its aperture profile and removal are drawn next to the hand-set ones in (b) and (d).
    """
    lim = line.limits
    with style_context():
        fig, ax = plt.subplots(2, 2, figsize=figsize, constrained_layout=True)
        x = np.linspace(-1.5 * lim.phi_max_mm, 1.5 * lim.phi_max_mm, 301)
        for phi, ls, which in (
            (float(np.min(line.phi1_mm)), "-", "narrowest"),
            (float(np.max(line.phi1_mm)), "--", "widest"),
        ):
            b = normalized_removal_1d(x, 0.0, phi, line.phi2_mm, lim.phi_max_mm)
            ax[0, 0].plot(x, b, ls, label=f"{which} spot on the line: $\\Phi_1$ = {phi:.1f} mm")
        ax[0, 0].set_xlabel("s - s$_1$(t) (mm)")
        ax[0, 0].set_ylabel("$B_n$ (eq. 3)")
        ax[0, 0].set_title(f"(a) removal function, $\\Phi_2$ = {line.phi2_mm:g} mm")
        ax[0, 0].set_ylim(0, 1.45 * ax[0, 0].get_ylim()[1])  # room for the legend above
        ax[0, 0].legend(fontsize=7, loc="upper center", frameon=False)

        ax[0, 1].plot(line.center_mm, line.phi1_mm, color="C0", label="hand-set")
        ax[0, 1].plot(line.control_s_mm, line.control_phi1_mm, "o", color="C3", label="controls")
        ax[0, 1].axhspan(lim.phi_min_mm, lim.phi_max_mm, color="0.9", zorder=0)
        ax[0, 1].set_xlabel("beam centre s$_1$ (mm)")
        ax[0, 1].set_ylabel("$\\Phi_1$ (mm)")
        ok = line.feasible
        ax[0, 1].set_title(
            "(b) aperture: the motor " + ("can follow it" if ok else "CANNOT follow it") + "\n"
            f"peak {line.peak_speed_mm_s:.3f} mm/s (limit {lim.v_max_mm_s:g}), "
            f"{line.peak_accel_mm_s2:.4f} mm/s$^2$ (limit {lim.a_max_mm_s2:g})",
            color="k" if ok else "C3",
        )
        if solver is not None:
            ax[0, 1].plot(solver.center_mm, solver.phi1_mm, color="C2", lw=1.2, label="optimiser")
        ax[0, 1].legend(fontsize=7)

        s_img = np.arange(line.center_mm[0], line.center_mm[-1], 2.0)
        step = max(1, line.t_s.size // 300)
        t, c, p = line.t_s[::step], line.center_mm[::step], line.phi1_mm[::step]
        img = normalized_removal_1d(
            s_img[None, :], c[:, None], p[:, None], line.phi2_mm, lim.phi_max_mm
        )
        im = ax[1, 0].imshow(
            img,
            origin="lower",
            aspect="auto",
            extent=[s_img[0], s_img[-1], t[0], t[-1]],
            cmap="viridis",
            interpolation="nearest",
        )
        fig.colorbar(im, ax=ax[1, 0], label="$B_n$ (eq. 3)")
        ax[1, 0].set_xlabel("s (mm)")
        ax[1, 0].set_ylabel("t (s)")
        ax[1, 0].set_title(f"(c) track of $B_n$ at v = {line.v_scan_mm_s:g} mm/s")

        ax[1, 1].plot(line.s_mm, line.removal_nm, color="C0", label="hand-set removal")
        if target_nm is not None:
            tgt = np.asarray(target_nm, dtype=float)
            ax[1, 1].plot(line.s_mm, tgt, "k--", label="target")
            r = np.sqrt(np.mean((line.removal_nm - tgt) ** 2))
            title = f"(d) removal at {line.r_etch_nm_s:g} nm/s; RMSD {r:.2f} nm"
            if solver is not None:
                opt = line.r_etch_nm_s * solver.etching_time_s
                r_opt = np.sqrt(np.mean((np.interp(line.s_mm, solver.s_mm, opt) - tgt) ** 2))
                ax[1, 1].plot(solver.s_mm, opt, color="C2", lw=1.2, label="optimiser's removal")
                title += f"\n(optimiser: RMSD {r_opt:.2f} nm)"
            ax[1, 1].set_title(title)
        else:
            ax[1, 1].set_title(f"(d) removal at {line.r_etch_nm_s:g} nm/s")
        ax[1, 1].set_xlabel("s (mm)")
        ax[1, 1].set_ylabel("removal (nm)")
        # Below the axes: inside, the legend would cover the removal curves.
        ax[1, 1].legend(
            fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncols=3, frameon=False
        )
    return fig


def fig00_scan_frame(
    line: HandSetLine,
    t_s: float,
    *,
    fixed: FixedSpotLine | None = None,
    figsize: tuple[float, float] = (9.0, 4.2),
) -> Figure:
    """One frame of the scan at time ``t_s`` (s): the spot on the line, the removal so far.

    Top: the spot (its width ``Phi1`` along the line, mm) where the beam is at ``t_s``;
    bottom: the removal built up until then (filled) against the whole scan's (dashed), nm.
    With ``fixed`` (:func:`vsibf.line.handset.fixed_spot_line`: a fixed spot at a variable
    speed for the same removal), a second column shows that scan at the same fraction of
    its own duration.
    """
    lines = [("variable spot, constant speed", line, t_s / line.t_s[-1])]
    if fixed is not None:
        lines.append(("fixed spot, variable speed (conventional)", fixed, t_s / line.t_s[-1]))
    with style_context():
        fig, axes = plt.subplots(
            2,
            len(lines),
            figsize=figsize,
            constrained_layout=True,
            squeeze=False,
            sharex=True,
            height_ratios=[1, 2],
        )
        top = max(float(np.max(ln.removal_nm)) for _, ln, _ in lines)
        for k, (name, ln, frac) in enumerate(lines):
            t = float(np.clip(frac, 0.0, 1.0)) * float(ln.t_s[-1])
            i = int(np.clip(np.searchsorted(ln.t_s, t), 0, ln.t_s.size - 1))
            c = float(ln.center_mm[i])
            phi1 = ln.phi1_mm if isinstance(ln, HandSetLine) else ln.phi1_profile_mm
            w = float(phi1[i])
            a = axes[0, k]
            a.add_patch(Rectangle((c - w / 2, -0.5), w, 1.0, color="C1", alpha=0.8))
            a.axvline(c, color="k", lw=0.6)
            a.set_ylim(-1, 1)
            a.set_yticks([])
            speed = (
                ln.v_scan_mm_s
                if isinstance(ln, HandSetLine)
                else float(np.interp(c, ln.center_mm, ln.speed_mm_s))
            )
            a.set_title(
                f"{name}\nt = {t:.0f} s: beam at {c:.0f} mm, $\\Phi_1$ = {w:.1f} mm, "
                f"v = {speed:.2f} mm/s",
                fontsize=8,
            )
            b = axes[1, k]
            now = removal_until(ln, t)
            b.fill_between(ln.s_mm, 0, now, color="C0", alpha=0.6, label="removal so far")
            b.plot(ln.s_mm, ln.removal_nm, "k--", lw=0.8, label="whole scan")
            b.set_ylim(0, 1.15 * top)
            b.set_xlim(float(ln.s_mm[0]) - 20, float(ln.s_mm[-1]) + 20)
            b.set_xlabel("s (mm)")
            b.set_ylabel("removal (nm)")
            b.legend(fontsize=7, loc="upper right", frameon=False)
    return fig


__all__ = ["fig00_explore", "fig00_scan_frame"]
