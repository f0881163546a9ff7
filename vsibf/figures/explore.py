"""The teaching figure of notebook 00: a hand-set line's aperture, track and removal."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from ..core.removal import normalized_removal_1d
from ..line.handset import HandSetLine
from ._style import style_context


def fig00_explore(line: HandSetLine, target_nm: np.ndarray | None = None) -> Figure:
    """Four panels: (a) removal function now and at the widest spot, (b) the aperture profile
    and its control points, (c) the spatio-temporal track ``B_n(s; t)`` (as fig. 3b), (d) the
    removal against a target, with the motor's limits (feasible or not) in the title.
    """
    lim = line.limits
    with style_context():
        fig, ax = plt.subplots(2, 2, figsize=(9.0, 6.0), constrained_layout=True)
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

        ax[0, 1].plot(line.center_mm, line.phi1_mm, color="C0")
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
        ax[0, 1].legend()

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

        ax[1, 1].plot(line.s_mm, line.removal_nm, color="C0", label="removal")
        if target_nm is not None:
            tgt = np.asarray(target_nm, dtype=float)
            ax[1, 1].plot(line.s_mm, tgt, "k--", label="target")
            r = np.sqrt(np.mean((line.removal_nm - tgt) ** 2))
            ax[1, 1].set_title(f"(d) removal at {line.r_etch_nm_s:g} nm/s; RMSD {r:.2f} nm")
        else:
            ax[1, 1].set_title(f"(d) removal at {line.r_etch_nm_s:g} nm/s")
        ax[1, 1].set_xlabel("s (mm)")
        ax[1, 1].set_ylabel("removal (nm)")
        ax[1, 1].legend()
    return fig
