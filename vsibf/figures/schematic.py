"""Fig. 1: IBF with the variable diaphragm (teaching schematic, drawn with matplotlib)."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch, Polygon, Rectangle

from ._style import style_context


def _arrow(ax, p, q, **kw):
    ax.add_patch(
        FancyArrowPatch(
            p, q, arrowstyle=kw.pop("arrowstyle", "-|>"), mutation_scale=10, lw=1.0, **kw
        )
    )


def fig01_ibf_diaphragm(phi1_mm: float, phi2_mm: float, phi0_mm: float) -> Figure:
    """Schematic of IBF with the variable diaphragm (paper Fig. 1).

    (a) Side view: a broad round ion beam from a Kaufman source is collimated by the
    diaphragm into a rectangular spot on the workpiece, which is scanned at constant
    speed.  (b) The diaphragm seen along the beam: the moving shutter pair S11/S12
    (gap ``Phi1 = k D``, driven by one linear motor) and the temporarily fixed pair
    S21/S22 (gap ``Phi2``) cut a ``Phi1 x Phi2`` rectangle out of the round beam of
    diameter ``Phi0``.  Apertures in mm.
    """
    with style_context():
        fig, (ax1, ax2) = plt.subplots(
            1, 2, figsize=(7.2, 3.4), gridspec_kw={"width_ratios": [1.0, 1.1]}
        )

        # (a) side view -------------------------------------------------------------
        ax = ax1
        ax.add_patch(Rectangle((-3.0, 8.0), 6.0, 1.4, fc="0.75", ec="k"))
        ax.text(0, 8.7, "Kaufman ion source", ha="center", va="center")
        ax.add_patch(
            Polygon(
                [(-2.2, 8.0), (2.2, 8.0), (2.2, 5.6), (-2.2, 5.6)],
                closed=True,
                fc="tab:orange",
                alpha=0.25,
                ec="none",
            )
        )
        ax.text(2.35, 6.9, "round beam\n(diameter $\\Phi_0$)", va="center", fontsize=7)
        # diaphragm shutters (moving pair in the plane of the drawing)
        gap = 1.6 * phi1_mm / phi0_mm * 2
        ax.add_patch(Rectangle((-3.2, 5.3), 3.2 - gap / 2, 0.3, fc="0.3", ec="k"))
        ax.add_patch(Rectangle((gap / 2, 5.3), 3.2 - gap / 2, 0.3, fc="0.3", ec="k"))
        ax.text(-3.1, 5.0, "S11", fontsize=7)
        ax.text(2.5, 5.0, "S12", fontsize=7)
        _arrow(ax, (-gap / 2, 4.75), (gap / 2, 4.75), arrowstyle="<|-|>")
        ax.text(0, 4.45, "$\\Phi_1(t)$", ha="center", fontsize=8)
        ax.add_patch(
            Polygon(
                [(-gap / 2, 5.3), (gap / 2, 5.3), (gap / 2 + 0.25, 1.3), (-gap / 2 - 0.25, 1.3)],
                closed=True,
                fc="tab:orange",
                alpha=0.45,
                ec="none",
            )
        )
        # workpiece
        ax.add_patch(Rectangle((-3.6, 0.5), 7.2, 0.8, fc="tab:blue", alpha=0.35, ec="k"))
        ax.text(0, 0.15, "workpiece (scanned at constant $v_{scan}$)", ha="center", fontsize=7)
        _arrow(ax, (1.8, 1.75), (3.4, 1.75))
        ax.text(2.6, 1.95, "$s_1(t)$", ha="center", fontsize=8)
        ax.set_xlim(-4, 4.6)
        ax.set_ylim(-0.2, 9.8)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_title("(a) side view")

        # (b) diaphragm along the beam ------------------------------------------------
        ax = ax2
        r = phi0_mm / 2
        ax.add_patch(Circle((0, 0), r, fc="tab:orange", alpha=0.25, ec="tab:orange"))
        ax.add_patch(
            Rectangle(
                (-phi1_mm / 2, -phi2_mm / 2),
                phi1_mm,
                phi2_mm,
                fc="tab:orange",
                alpha=0.6,
                ec="k",
                lw=1.2,
            )
        )
        big = 30.0
        # moving pair S11/S12 (x1), fixed pair S21/S22 (x2)
        ax.add_patch(
            Rectangle((-phi1_mm / 2 - big, -big), big, 2 * big, fc="0.35", alpha=0.55, ec="k")
        )
        ax.add_patch(Rectangle((phi1_mm / 2, -big), big, 2 * big, fc="0.35", alpha=0.55, ec="k"))
        ax.add_patch(Rectangle((-big, phi2_mm / 2), 2 * big, big / 2, fc="0.6", alpha=0.55, ec="k"))
        ax.add_patch(
            Rectangle(
                (-big, -phi2_mm / 2 - big / 2), 2 * big, big / 2, fc="0.6", alpha=0.55, ec="k"
            )
        )
        ax.text(-phi1_mm / 2 - 14, 0, "S11", ha="center", va="center", color="w")
        ax.text(phi1_mm / 2 + 14, 0, "S12", ha="center", va="center", color="w")
        ax.text(0, phi2_mm / 2 + 7, "S21 (fixed)", ha="center", va="center")
        ax.text(0, -phi2_mm / 2 - 7, "S22 (fixed)", ha="center", va="center")
        _arrow(ax, (-phi1_mm / 2, -3), (phi1_mm / 2, -3), arrowstyle="<|-|>")
        ax.text(0, -6.5, "$\\Phi_1 = kD$", ha="center", fontsize=8)
        _arrow(
            ax, (phi1_mm / 2 - 3, -phi2_mm / 2), (phi1_mm / 2 - 3, phi2_mm / 2), arrowstyle="<|-|>"
        )
        ax.text(phi1_mm / 2 - 4.2, 5, "$\\Phi_2$", ha="right", fontsize=8)
        # linear motor driving the moving pair symmetrically
        ax.add_patch(Rectangle((-26, -34), 52, 4, fc="0.85", ec="k"))
        ax.text(0, -32, "linear motor: travel $D(t)$ (steps)", ha="center", va="center", fontsize=7)
        _arrow(ax, (-phi1_mm / 2 - 2, -30), (-phi1_mm / 2 - 8, -30), arrowstyle="<|-|>")
        _arrow(ax, (phi1_mm / 2 + 2, -30), (phi1_mm / 2 + 8, -30), arrowstyle="<|-|>")
        ax.set_xlim(-40, 40)
        ax.set_ylim(-37, 37)
        ax.set_aspect("equal")
        ax.set_xlabel("$x_1$ (scan direction), mm")
        ax.set_ylabel("$x_2$, mm")
        ax.set_title("(b) variable diaphragm seen along the beam")
        fig.tight_layout()
    return fig
