"""Etch-rate fine tuning (paper sec. 5.2.2, fig. 11): closed form, grid and quadratic fit.

With the trajectories of a case fixed, the predicted map is ``sum_p rate_p * M_p``
(``M_p``: programming ``p``'s removal map at 1 nm/s, nm), so the RMSD of the desired and
predicted maps (no piston removed: it measures the overall shift) is quadratic in the
rates (nm/s).  Its optimum is the least-squares solution (:func:`etch_rate_closed_form`);
:func:`etch_rate_grid` evaluates the RMSD directly on a grid of rates as an independent
check, and :func:`grid_quadratic_optimum` fits the grid's quadratic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import xarray as xr

from ..core.validation import check_int, check_scalar
from ..maps.aperture import aperture_mask


def _on_aperture(desired: xr.DataArray, maps: Sequence[xr.DataArray]) -> list[np.ndarray]:
    """``desired`` and ``maps`` as 1-D arrays over the desired map's clear aperture.

    The aperture is the desired map's ``aperture`` coordinate, else its finite cells
    (:func:`vsibf.maps.aperture.aperture_mask`); a full map keeps every cell in the same
    order as before, so its numbers do not change.
    """
    d = desired.transpose("x1", "x2")
    m = aperture_mask(d, "desired")
    out = [np.asarray(d.values, float)[m]]
    for k, a in enumerate(maps, 1):
        v = np.asarray(a.transpose("x1", "x2").values, float)
        if v.shape != m.shape:
            raise ValueError(f"map {k} has shape {v.shape}, the desired map {m.shape}")
        out.append(v[m])
    return out


def etch_rate_closed_form(
    desired: xr.DataArray, unit_maps: Sequence[xr.DataArray], *, nonnegative: bool = False
) -> tuple[np.ndarray, float]:
    """Least-squares etch rates (nm/s) of the programmings and the RMSD (nm) they give.

    Minimises ``mean((desired - sum_p rate_p M_p)^2)`` (no piston removed): the normal
    equations of a ``len(unit_maps)``-parameter linear fit.  The two crossed maps are
    nearly collinear (each is about half the desired map), so the optimum along the
    lowlands ``r1 + r2 = const`` is set by the small differences of the two
    programmings' errors and may fall at a negative (unphysical) rate;
    ``nonnegative=True`` solves with ``rates >= 0`` instead.  Only the clear aperture
    of ``desired`` counts (its ``aperture`` coordinate or finite cells): the extension
    past a masked part's edge is planned, not figured.
    """
    d, *cols = _on_aperture(desired, unit_maps)
    A = np.stack(cols, axis=1)
    G = A.T @ A
    if nonnegative:
        from scipy.optimize import nnls

        # Same normal equations, via the Cholesky factor (a 2 x 2 problem, exact).
        L = np.linalg.cholesky(G)
        rates = nnls(L.T, np.linalg.solve(L, A.T @ d))[0]
    else:
        rates = np.linalg.solve(G, A.T @ d)
    res = d - A @ rates
    return rates, float(np.sqrt(np.mean(res * res)))


def etch_rate_grid(
    desired: xr.DataArray,
    m1: xr.DataArray,
    m2: xr.DataArray,
    rate1_nm_s: np.ndarray,
    rate2_nm_s: np.ndarray,
) -> xr.DataArray:
    """RMSD (nm) of ``desired - (r1 M1 + r2 M2)`` on a grid of rates (direct evaluation).

    Over the clear aperture of ``desired`` only, as :func:`etch_rate_closed_form`.
    """
    d, a, b = _on_aperture(desired, [m1, m2])
    r1 = np.asarray(rate1_nm_s, float)
    r2 = np.asarray(rate2_nm_s, float)
    out = np.empty((r1.size, r2.size))
    for i, x in enumerate(r1):
        base = d - x * a
        # (n_r2, n_cells) residuals, row by row of the grid to bound memory.
        res = base[None, :] - r2[:, None] * b[None, :]
        out[i] = np.sqrt(np.mean(res * res, axis=1))
    return xr.DataArray(
        out,
        dims=("rate1_nm_s", "rate2_nm_s"),
        coords={
            "rate1_nm_s": ("rate1_nm_s", r1, {"units": "nm/s"}),
            "rate2_nm_s": ("rate2_nm_s", r2, {"units": "nm/s"}),
        },
        name="rmsd_nm",
        attrs={
            "units": "nm",
            "long_name": "RMSD of desired and predicted maps (no piston removed)",
        },
    )


def etch_rate_axes(
    optimum_nm_s: Sequence[float],
    *,
    pad_nm_s: float = 0.5,
    n: int = 41,
    include: Sequence[float] = (1.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Grid axes (nm/s) spanning ``optimum`` and ``include`` with ``pad_nm_s`` on every side.

    Both axes get the same span (the larger one), so the lowlands keep their true slope.
    """
    n = check_int("n", n, lo=20)
    pad = check_scalar("pad_nm_s", pad_nm_s, lo=0, lo_open=True)
    pts = np.array([optimum_nm_s, include], dtype=float)
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    span = float(np.max(hi - lo))
    mid = 0.5 * (lo + hi)
    return (
        np.linspace(mid[0] - span / 2, mid[0] + span / 2, n),
        np.linspace(mid[1] - span / 2, mid[1] + span / 2, n),
    )


def grid_quadratic_optimum(grid: xr.DataArray) -> tuple[float, float, float]:
    """Optimum of the quadratic fitted to ``RMSD**2`` on the grid: ``(rate1, rate2, rmsd)``.

    ``RMSD**2`` is exactly quadratic in the rates, so the fit is exact and its optimum
    must equal the closed form; the grid's own argmin is within a step or so of it
    (the lowlands are long and flat).
    """
    r1, r2 = np.meshgrid(grid.rate1_nm_s.values, grid.rate2_nm_s.values, indexing="ij")
    x, y, z = r1.ravel(), r2.ravel(), grid.values.ravel() ** 2
    A = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)
    c = np.linalg.lstsq(A, z, rcond=None)[0]
    H = np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]])
    opt = np.linalg.solve(H, -c[1:3])
    val = (
        c[0]
        + c[1] * opt[0]
        + c[2] * opt[1]
        + c[3] * opt[0] ** 2
        + c[4] * opt[0] * opt[1]
        + c[5] * opt[1] ** 2
    )
    return float(opt[0]), float(opt[1]), float(math.sqrt(max(val, 0.0)))


__all__ = [
    "etch_rate_axes",
    "etch_rate_closed_form",
    "etch_rate_grid",
    "grid_quadratic_optimum",
]
