"""Fig. 3: spatio-temporal view of conventional and variable-spot 1-D figuring, and a
comparison of the two that goes past the paper.

A process is anything with a sampled beam trajectory ``t_s, center_mm, phi1_mm`` (s,
mm, mm) and apertures ``phi2_mm, phi0_mm`` (mm): a :class:`vsibf.conventional.dwell1d.StageMotion`
(fixed spot, variable speed) or a :class:`vsibf.line.solve.LineTrajectory` (constant
speed, variable spot).  The figure functions take computed results; they compute only
the image of the removal-function track.
"""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from ..core.removal import normalized_removal_1d
from ..core.validation import as_float_array, check_int, check_same_length
from ..maps.metrics import rms
from ._style import style_context

#: Colour map of the "rainbow" track.
TRACK_CMAP = "turbo"
#: Track values below this fraction of the colour scale are left blank (background).
TRACK_FLOOR = 0.01


def removal_track(
    process, s_mm: ArrayLike, n_t: int = 400
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The track ``B_n(s; t)`` of a process on a regular (t, s) grid.

    Parameters
    ----------
    process
        Object with ``t_s, center_mm, phi1_mm`` (equal-length arrays, s, mm, mm) and
        ``phi2_mm, phi0_mm`` (mm).
    s_mm : array_like
        Positions of the image columns, mm.
    n_t : int
        Number of image rows, uniformly spaced over the process time.

    Returns
    -------
    t_grid_s, s_grid_mm, track : numpy.ndarray
        Row times (s), column positions (mm) and ``B_n`` (dimensionless, shape (n_t, n_s)).
    """
    s = as_float_array("s_mm", s_mm, ndim=1)
    n_t = check_int("n_t", n_t, lo=2)
    t = as_float_array("process.t_s", process.t_s, ndim=1)
    c = as_float_array("process.center_mm", process.center_mm, ndim=1)
    p = as_float_array("process.phi1_mm", np.broadcast_to(process.phi1_mm, t.shape), ndim=1)
    check_same_length(t_s=t, center_mm=c, phi1_mm=p)
    tg = np.linspace(t[0], t[-1], n_t)
    cg, pg = np.interp(tg, t, c), np.interp(tg, t, p)
    track = normalized_removal_1d(
        s[None, :], cg[:, None], pg[:, None], process.phi2_mm, process.phi0_mm
    )
    return tg - t[0], s, track


def _track_image(ax, process, s_img, n_t, vmax):
    tg, sg, B = removal_track(process, s_img, n_t)
    img = np.ma.masked_less(B, TRACK_FLOOR * vmax)
    ds, dt = sg[1] - sg[0], tg[1] - tg[0]
    return ax.imshow(
        img,
        origin="lower",
        aspect="auto",
        cmap=TRACK_CMAP,
        vmin=0.0,
        vmax=vmax,
        interpolation="nearest",
        extent=(sg[0] - ds / 2, sg[-1] + ds / 2, tg[0] - dt / 2, tg[-1] + dt / 2),
    )


def fig03_spatiotemporal(
    s_mm: ArrayLike,
    target_removal_nm: ArrayLike,
    conventional,
    conventional_removal_nm: ArrayLike,
    variable_spot,
    variable_spot_removal_nm: ArrayLike,
    *,
    n_t: int = 500,
    image_step_mm: float = 1.0,
) -> Figure:
    """Spatio-temporal visualization of conventional (a) and variable-spot (b) 1-D IBF.

    Top: the track of the normalized removal function ``B_n(s; t)`` in the (s, t)
    plane (the "rainbow"; s horizontal, t vertical, both processes on the same time
    scale).  Bottom: target removal (solid) and the removal the process achieves
    (dotted), nm; dashed lines mark the clear aperture.

    Parameters
    ----------
    s_mm, target_removal_nm : array_like
        Clear aperture (mm) and the common target removal (nm).
    conventional, variable_spot
        Processes (see the module docstring), e.g. a realised
        :class:`vsibf.conventional.dwell1d.StageMotion` and a ``LineTrajectory``.
    conventional_removal_nm, variable_spot_removal_nm : array_like
        Removal each achieves on ``s_mm``, nm.
    n_t : int
        Image rows per process.
    image_step_mm : float
        Image column spacing, mm.
    """
    s = as_float_array("s_mm", s_mm, ndim=1)
    z = as_float_array("target_removal_nm", target_removal_nm, ndim=1)
    r_c = as_float_array("conventional_removal_nm", conventional_removal_nm, ndim=1)
    r_v = as_float_array("variable_spot_removal_nm", variable_spot_removal_nm, ndim=1)
    check_same_length(
        s_mm=s, target_removal_nm=z, conventional_removal_nm=r_c, variable_spot_removal_nm=r_v
    )
    procs = (conventional, variable_spot)
    lo = min(float(np.min(p.center_mm)) for p in procs) - 0.6 * max(p.phi0_mm for p in procs)
    hi = max(float(np.max(p.center_mm)) for p in procs) + 0.6 * max(p.phi0_mm for p in procs)
    s_img = np.arange(lo, hi + image_step_mm / 2, image_step_mm)
    vmax = max(float(np.max(np.asarray(p.phi1_mm) * p.phi2_mm / p.phi0_mm**2)) for p in procs)
    t_top = max(float(p.t_s[-1] - p.t_s[0]) for p in procs)
    zlo, zhi = min(z.min(), r_c.min(), r_v.min()), max(z.max(), r_c.max(), r_v.max())
    pad = 0.08 * (zhi - zlo)
    with style_context():
        fig, axes = plt.subplots(
            2,
            2,
            figsize=(7.2, 5.4),
            sharex=True,
            gridspec_kw={"height_ratios": [3.0, 1.3], "hspace": 0.08},
            layout="constrained",
        )
        titles = (
            "(a) conventional: fixed spot, variable speed",
            "(b) variable spot: constant speed",
        )
        removals = (r_c, r_v)
        for k, (proc, title, rem) in enumerate(zip(procs, titles, removals)):
            ax, axr = axes[0, k], axes[1, k]
            im = _track_image(ax, proc, s_img, n_t, vmax)
            ax.set_ylim(0, t_top * 1.02)
            ax.set_title(title)
            dur = float(proc.t_s[-1] - proc.t_s[0])
            speed = np.diff(np.asarray(proc.center_mm)) / np.diff(np.asarray(proc.t_s))
            phi1 = np.broadcast_to(proc.phi1_mm, np.shape(proc.t_s))
            ax.text(
                0.02,
                0.98,
                f"duration {dur:.0f} s\nspeed {speed.min():.2f}-{speed.max():.2f} mm/s\n"
                f"$\\Phi_1$ {float(np.min(phi1)):.1f}-{float(np.max(phi1)):.1f} mm",
                transform=ax.transAxes,
                va="top",
                ha="left",
                fontsize=7.5,
                bbox={"boxstyle": "round", "fc": "white", "ec": "0.7", "alpha": 0.9},
            )
            axr.plot(s, z, "k-", lw=1.4, label="target")
            axr.plot(
                s,
                rem,
                ":",
                color="C3",
                lw=2.0,
                label=f"calculated (RMS error {rms(rem - z):.3f} nm)",
            )
            for a in (ax, axr):
                for edge in (s[0], s[-1]):
                    a.axvline(edge, color="0.4", ls="--", lw=0.7)
            axr.set_ylim(zlo - pad, zhi + 5 * pad)  # headroom for the legend
            axr.set_xlabel("position $s$ (mm)")
            axr.legend(loc="upper center", ncol=2, frameon=False, fontsize=7)
            axr.set_xlim(s_img[0], s_img[-1])
        axes[0, 0].set_ylabel("time $t$ (s)")
        axes[1, 0].set_ylabel("removal (nm)")
        axes[0, 1].tick_params(labelleft=False)
        axes[1, 1].tick_params(labelleft=False)
        axes[1, 1].sharey(axes[1, 0])
        fig.colorbar(im, ax=axes[0, :], label="$B_n(s;t)$", shrink=0.9, pad=0.01)
    return fig


def fig03x_conventional_vs_variable_spot(
    s_mm: ArrayLike,
    target_removal_nm: ArrayLike,
    removals_nm: Mapping[str, ArrayLike],
    speeds: Mapping[str, tuple[ArrayLike, ArrayLike]],
    stage_v_max_mm_s: float,
    accel_sweep: Mapping[str, ArrayLike],
    reference_rms_nm: Mapping[str, float],
    period_sweep: Mapping[str, ArrayLike],
    *,
    stage_a_max_mm_s2: float | None = None,
) -> Figure:
    """Conventional vs variable-spot IBF on sinusoidal targets (beyond the paper).

    (a) Beam-centre speed along the line; (b) removal error (achieved - target, mean
    removed) along the line; (c) realised residual RMS of the conventional process
    versus the stage's acceleration limit, with the limit-free references as lines;
    (d) residual RMS versus the target's period.

    Parameters
    ----------
    s_mm, target_removal_nm : array_like
        Clear aperture (mm) and target removal (nm) of panels (a) and (b).
    removals_nm : mapping
        Label -> achieved removal on ``s_mm`` (nm).
    speeds : mapping
        Label -> ``(positions_mm, speed_mm_s)`` drawn as steps (conventional) or lines.
    stage_v_max_mm_s : float
        Stage speed limit drawn in (a), mm/s.
    accel_sweep : mapping
        ``a_max_mm_s2`` and ``residual_rms_nm`` arrays
        (:func:`vsibf.conventional.dwell1d.acceleration_sweep`).
    reference_rms_nm : mapping
        Label -> residual RMS (nm) drawn as horizontal lines in (c).
    period_sweep : mapping
        ``period_mm`` and, per label, a residual-RMS array (nm) of the same length.
    stage_a_max_mm_s2 : float, optional
        The default stage acceleration limit, marked in (c), mm/s^2.
    """
    s = as_float_array("s_mm", s_mm, ndim=1)
    z = as_float_array("target_removal_nm", target_removal_nm, ndim=1)
    colors = [f"C{i}" for i in range(10)]
    with style_context():
        fig, axes = plt.subplots(2, 2, figsize=(7.2, 5.6), layout="constrained")
        ax = axes[0, 0]
        for i, (label, (pos, v)) in enumerate(speeds.items()):
            # Wide, pale first curve (commanded) so that a coinciding realised one shows.
            ax.plot(
                pos,
                v,
                color=colors[i],
                lw=3.0 if i == 0 else 1.2,
                alpha=0.45 if i == 0 else 1.0,
                label=label,
            )
        ax.axhline(stage_v_max_mm_s, color="k", ls="--", lw=0.8, label="stage $v_{max}$")
        ax.set_yscale("log")
        ax.set_xlabel("position $s$ (mm)")
        ax.set_ylabel("beam-centre speed (mm/s)")
        ax.set_title("(a) scan speed along the line")
        ax.legend(frameon=False, fontsize=7, loc="upper center", ncol=2, bbox_to_anchor=(0.5, 0.94))
        ax = axes[0, 1]
        for i, (label, rem) in enumerate(removals_nm.items()):
            err = np.asarray(rem, float) - z
            err = err - err.mean()
            ax.plot(s, err, color=colors[i], lw=1.1, label=f"{label} ({rms(err):.3f} nm RMS)")
        ax.axhline(0, color="0.5", lw=0.6)
        ax.set_xlabel("position $s$ (mm)")
        ax.set_ylabel("removal error (nm)")
        ax.set_title("(b) achieved - target (piston removed)")
        ax.legend(frameon=False, fontsize=7)
        ax = axes[1, 0]
        a = np.asarray(accel_sweep["a_max_mm_s2"], float)
        ax.loglog(
            a,
            accel_sweep["residual_rms_nm"],
            "o-",
            color="C1",
            ms=3.5,
            lw=1.2,
            label="conventional, realised",
        )
        for j, (label, val) in enumerate(reference_rms_nm.items()):
            ax.axhline(
                val, color=colors[(j * 2) % 10], ls=("--" if j == 0 else "-."), lw=1.0, label=label
            )
        if stage_a_max_mm_s2 is not None:
            ax.axvline(
                stage_a_max_mm_s2, color="0.5", ls=":", lw=0.8, label="default stage $a_{max}$"
            )
        ax.set_xlabel("stage acceleration limit $a_{max}$ (mm/s$^2$)")
        ax.set_ylabel("residual RMS (nm)")
        ax.set_title(f"(c) vs stage $a_{{max}}$ ($v_{{max}}$ = {stage_v_max_mm_s:g} mm/s)")
        ax.legend(frameon=False, fontsize=7)
        ax = axes[1, 1]
        p = np.asarray(period_sweep["period_mm"], float)
        markers = "osd^v"
        k = 0
        for label, vals in period_sweep.items():
            if label == "period_mm":
                continue
            ax.semilogy(
                p, vals, marker=markers[k % 5], ms=3.5, lw=1.2, color=colors[k], label=label
            )
            k += 1
        ax.set_xlabel("target period (mm)")
        ax.set_ylabel("residual RMS (nm)")
        ax.set_title("(d) vs target period")
        ax.legend(frameon=False, fontsize=7)
    return fig
