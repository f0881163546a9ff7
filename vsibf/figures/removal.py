"""Fig. 2: the normalized Gaussian removal function and its aperture rectangle."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..core.removal import normalized_removal_2d
from ._style import style_context


def removal_function_map(
    phi1_mm: float, phi2_mm: float, phi0_mm: float, grid_step_mm: float
) -> xr.DataArray:
    """Normalized removal ``B_n(x1, x2)`` (dimensionless) centred at 0 on a square grid (mm)."""
    half = 1.25 * phi0_mm
    x = np.arange(-half, half + grid_step_mm / 2, grid_step_mm)
    X1, X2 = np.meshgrid(x, x, indexing="ij")
    b = normalized_removal_2d(X1, X2, 0.0, 0.0, phi1_mm, phi2_mm, phi0_mm)
    return xr.DataArray(
        b,
        dims=("x1", "x2"),
        coords={"x1": ("x1", x, {"units": "mm"}), "x2": ("x2", x, {"units": "mm"})},
        name="B_n",
        attrs={"units": "1", "phi1_mm": phi1_mm, "phi2_mm": phi2_mm, "phi0_mm": phi0_mm},
    )


def fig02_removal_function(
    phi1_mm: float, phi2_mm: float, phi0_mm: float, grid_step_mm: float
) -> Figure:
    """Normalized Gaussian removal function (paper Fig. 2): surface plot and aperture.

    Left: ``B_n(x1, x2)`` as a 3-D surface (peak ``phi1*phi2/phi0**2``).  Right: its
    contours with the ``phi1 x phi2`` diaphragm rectangle, which coincides with the
    half-maximum contour's extent (FWHM = aperture).
    """
    b = removal_function_map(phi1_mm, phi2_mm, phi0_mm, grid_step_mm)
    x1, x2 = b.x1.values, b.x2.values
    X1, X2 = np.meshgrid(x1, x2, indexing="ij")
    peak = phi1_mm * phi2_mm / phi0_mm**2
    with style_context():
        fig = plt.figure(figsize=(7.2, 3.3))
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        # Same colour scale as panel (b): one colour bar serves both panels.
        ax.plot_surface(
            X1,
            X2,
            b.values,
            cmap="viridis",
            vmin=0.0,
            vmax=peak,
            rstride=2,
            cstride=2,
            linewidth=0,
            antialiased=False,
        )
        ax.set_xlabel("$x_1$ (mm)")
        ax.set_ylabel("$x_2$ (mm)")
        ax.set_zlabel("$B_n$")
        ax.set_title(f"(a) peak $\\Phi_1\\Phi_2/\\Phi_0^2$ = {peak:.2f}")
        ax.view_init(elev=28, azim=-60)
        ax2 = fig.add_subplot(1, 2, 2)
        cs = ax2.contourf(
            x1, x2, b.values.T, levels=np.linspace(0, peak, 11), cmap="viridis", vmin=0.0, vmax=peak
        )
        ax2.contour(
            x1, x2, b.values.T, levels=[peak / 2], colors="w", linewidths=1.0, linestyles="--"
        )
        ax2.add_patch(
            Rectangle((-phi1_mm / 2, -phi2_mm / 2), phi1_mm, phi2_mm, fill=False, ec="r", lw=1.5)
        )
        ax2.text(
            0, -phi2_mm / 2 - 3, f"$\\Phi_1$ = {phi1_mm:g} mm", ha="center", va="top", color="r"
        )
        ax2.text(
            phi1_mm / 2 + 2,
            0,
            f"$\\Phi_2$ = {phi2_mm:g} mm",
            ha="left",
            va="center",
            color="r",
            rotation=90,
        )
        ax2.set_aspect("equal")
        ax2.set_xlabel("$x_1$ (mm)")
        ax2.set_ylabel("$x_2$ (mm)")
        ax2.set_title("(b) aperture rectangle; dashed: half maximum")
        fig.tight_layout()
        fig.colorbar(cs, ax=[ax, ax2], label="$B_n$ (both panels)", shrink=0.85)
    return fig
