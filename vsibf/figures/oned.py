"""Figures of the 1-D trajectory optimisation: Fig. 5, its convergence, and Fig. 6."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from ..core.removal import normalized_removal_1d
from ..line.scurve import target_spline
from ..line.solve import LineTrajectory
from ._style import style_context


def removal_track(traj: LineTrajectory, ds_mm: float = 1.0, dt_s: float = 1.0) -> xr.DataArray:
    """Normalized removal ``B_n(s; t)`` of a trajectory on an (t, s) grid (dimensionless).

    This is the "scanning track mapped by normalized 1-D removal functions" (paper
    Fig. 6a); its integral over t at each s is the etching time.
    """
    lo = min(traj.start_mm, traj.end_mm)
    hi = max(traj.start_mm, traj.end_mm)
    s = np.arange(lo, hi + ds_mm / 2, ds_mm)
    t = np.arange(traj.t_s[0], traj.t_s[-1] + dt_s / 2, dt_s)
    c = np.interp(t, traj.t_s, traj.center_mm)
    p = np.interp(t, traj.t_s, traj.phi1_mm)
    b = normalized_removal_1d(s[None, :], c[:, None], p[:, None], traj.phi2_mm, traj.phi0_mm)
    return xr.DataArray(
        b,
        dims=("t", "s"),
        coords={"t": ("t", t, {"units": "s"}), "s": ("s", s, {"units": "mm"})},
        name="B_n",
        attrs={"units": "1"},
    )


def fig05_iteration(traj: LineTrajectory, smoothing: float | None = 2.0) -> Figure:
    """Paper Fig. 5: (a) target spline and division points, (b) the motion profile in
    its feasible region (limits dotted), (c) optimised vs target etching time, and
    (d) the aperture along the line within the aperture range."""
    lim = traj.limits
    s, T = traj.s_mm, traj.target_etching_time_s
    spline = target_spline(s, T, smoothing)
    sf = np.linspace(s[0], s[-1], 1200)
    dc = np.concatenate([[s[0]], traj.stationary_s_mm, [s[-1]]])
    with style_context():
        fig, axes = plt.subplots(2, 2, figsize=(7.2, 5.4))
        ax = axes[0, 0]
        ax.plot(sf, spline(sf), "C0-", label="target spline")
        ax.plot(dc, spline(dc), "o", mfc="none", mec="C3", ms=7, label="division points")
        ax.set_xlabel("s (mm)")
        ax.set_ylabel("etching time (s)")
        ax.set_title(f"(a) target spline: {dc.size - 1} S-curves")
        ax.legend(loc="best")

        ax = axes[0, 1]
        t = np.linspace(traj.t_s[0], traj.t_s[-1], 4000)
        _, vel, acc = traj.program.sample(t)
        ax.plot(t, vel, "C0-", lw=1.0, label="velocity")
        for y in (lim.v_max_steps_s, -lim.v_max_steps_s):
            ax.axhline(y, color="C0", ls=":", lw=1.0)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("velocity (steps/s)", color="C0")
        ax.set_ylim(-1.15 * lim.v_max_steps_s, 1.15 * lim.v_max_steps_s)
        ax2 = ax.twinx()
        ax2.plot(t, acc, "C1-", lw=0.8, label="acceleration")
        for y in (lim.a_max_steps_s2, -lim.a_max_steps_s2):
            ax2.axhline(y, color="C1", ls=":", lw=1.0)
        ax2.set_ylim(-1.15 * lim.a_max_steps_s2, 1.15 * lim.a_max_steps_s2)
        ax2.set_ylabel("acceleration (steps/s$^2$)", color="C1")
        for td in traj.division_t_s:
            ax.axvline(td, color="0.8", lw=0.6, zorder=0)
        ax.set_title("(b) motion profile; dotted: feasible region")

        ax = axes[1, 0]
        ax.plot(s, T, "C0-", label="target")
        ax.plot(s, traj.etching_time_s, "C3--", label="optimised")
        ax.set_xlabel("s (mm)")
        ax.set_ylabel("etching time (s)")
        ax.set_title(f"(c) RMSD {traj.rmsd_s:.3f} s ({100 * traj.relative_rmsd:.2f} % of range)")
        ax.legend(loc="best")

        ax = axes[1, 1]
        ax.plot(traj.center_mm, traj.phi1_mm, "C2-")
        ax.plot(traj.division_center_mm, traj.division_phi1_mm, "o", mfc="none", mec="C3")
        for y in (lim.phi_min_mm, lim.phi_max_mm):
            ax.axhline(y, color="C2", ls=":", lw=1.0)
        ax.axvspan(s[0], s[-1], color="0.93", zorder=0)
        ax.set_xlabel("beam centre s$_1$(t) (mm)")
        ax.set_ylabel("aperture $\\Phi_1$ (mm)")
        ax.set_title(f"(d) aperture at v$_{{scan}}$ = {traj.v_scan_mm_s:.2f} mm/s")
        fig.tight_layout()
    return fig


def fig05b_convergence(traj: LineTrajectory) -> Figure:
    """RMSD (s) per iteration of the line optimiser, with the mesh size for pattern search."""
    h = traj.search.history
    it = np.arange(h["fun"].size)
    method = traj.search.get("method", "gps")
    with style_context():
        fig, ax = plt.subplots(figsize=(4.8, 3.0))
        ax.semilogy(it, h["fun"], "C0-", label="RMSD (s)")
        ax.set_xlabel("iteration")
        ax.set_ylabel("RMSD of etching time (s)", color="C0")
        if "mesh_size" in h:
            ax2 = ax.twinx()
            ax2.semilogy(it, h["mesh_size"], "C1:", label="mesh size")
            ax2.set_ylabel("mesh size $\\Delta$", color="C1")
        name = {
            "gps": "pattern search",
            "trf": "least squares (trf)",
            "lm": "Levenberg-Marquardt (lm)",
        }.get(method, method)
        ax.set_title(
            f"{name}: {traj.search.n_evals} evaluations, {traj.search.message}",
            fontsize=7,
            wrap=True,
        )
        fig.tight_layout()
    return fig


def fig06_etching_time_calculation(
    traj: LineTrajectory, probes_mm: tuple[float, ...] | None = None
) -> Figure:
    """Paper Fig. 6: (a) the scanning track mapped by normalized 1-D removal functions
    in the (s, t) plane; (b) the etching-time profiles ``B_n(s_i; t)`` at a few
    positions, whose integrals over t are the etching times ``T(s_i)``."""
    track = removal_track(traj)
    s0, s1 = traj.s_mm[0], traj.s_mm[-1]
    if probes_mm is None:
        probes_mm = tuple(np.linspace(s0, s1, 7)[1:-1].round())
    with style_context():
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(7.2, 3.4))
        im = ax.pcolormesh(
            track.s, track.t, track.values, shading="auto", cmap="turbo", rasterized=True
        )
        ax.plot(traj.center_mm, traj.t_s, "w-", lw=0.6)
        fig.colorbar(im, ax=ax, label="$B_n(s;t)$")
        for p in probes_mm:
            ax.axvline(p, color="w", ls=":", lw=0.8)
        ax.set_xlabel("s (mm)")
        ax.set_ylabel("t (s)")
        ax.set_title("(a) scanning track of the variable spot")
        dense_t = traj.t_s
        for i, p in enumerate(probes_mm):
            prof = normalized_removal_1d(
                p, traj.center_mm, traj.phi1_mm, traj.phi2_mm, traj.phi0_mm
            )
            area = float(np.trapezoid(prof, dense_t))
            bx.plot(dense_t, prof, color=f"C{i}", label=f"s = {p:g} mm: T = {area:.2f} s")
            bx.fill_between(dense_t, prof, color=f"C{i}", alpha=0.15)
        bx.set_xlabel("t (s)")
        bx.set_ylabel("$B_n(s_i; t)$")
        bx.set_title("(b) etching-time profiles (integral = T)")
        bx.legend(fontsize=6, loc="upper right")
        fig.tight_layout()
    return fig
