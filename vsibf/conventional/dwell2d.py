"""Conventional 2-D IBF: dwell time of a fixed Gaussian spot, and its realisation by a stage.

Removal model
-------------
A fixed spot of FWHM ``f`` (mm) and peak removal rate ``q`` (nm/s) that dwells ``t_j`` (s)
at dwell point ``(s1_j, s2_j)`` removes ``q t_j g1(x1 - s1_j) g(x2 - s2_j)`` (nm), with
``g(d) = exp(-4 ln2 d^2/f^2)`` the unit-peak Gaussian of :mod:`vsibf.core.removal`.  The dwell
points lie on a uniform *dwell grid* (pitch ``dwell_pitch_mm``) over the clear aperture
(CA) extended by ``extension_mm`` on every side.  Two spot models (``spot_model``):

* ``"raster"`` (default): velocity mode.  The spot crosses dwell pixel ``j`` (width
  ``d1`` along the raster direction ``x1``) at the constant speed ``d1/t_j``; its
  removal per second of dwell is the Gaussian averaged over the pixel along ``x1``,
  ``g1(d) = (1/d1) int_{-d1/2}^{d1/2} g(d - u) du`` (closed form with ``erf``), and a
  point along ``x2`` (the raster lines sit at the dwell rows).  This is exactly what a
  stage that follows the feed rates removes (:func:`realise_raster`).
* ``"point"``: the textbook model, ``g1 = g`` (the spot rests at each point).

Both conserve volume: one second of dwell removes ``q (1.0645 f)^2`` nm mm^2.  On the
variable-spot machine (:mod:`vsibf.core.removal`, largest aperture ``phi0``, maximum etch
rate ``r_etch_max``) a fixed spot of FWHM ``f`` has ``q = r_etch_max f^2/phi0^2``
(:func:`spot_peak_rate_nm_s`); with ``phi0 = f`` the two normalisations coincide.

The removal on the map's cells is ``R = A1 T A2^T`` with ``T`` the dwell map and
``A1, A2`` sparse (``scipy.sparse``) kernel matrices truncated at ``cutoff_fwhm`` FWHMs:
the removal matrix is their Kronecker product (:class:`RemovalOperator`), applied
without forming it.

Masks: the CA is the set of finite cells of ``desired_nm`` (NaN outside), the
convention of the measured-surfaces work.  Dwell points farther than ``extension_mm``
from every CA cell are not used (their dwell is 0).

Methods (``method``)
--------------------
``"tikhonov"`` (default)
    Regularised least squares ``min ||C t - (z + p)||^2 + lambda^2 ||t||^2`` over the CA
    cells, ``t >= min_dwell_s``.  Rule for ``lambda``: a fixed fraction of the removal
    matrix's largest singular value, ``lambda = eps sigma_max`` (``eps = 1e-3``): the
    beam transfers spatial frequency ``k`` with gain ``sigma_max exp(-k^2 sigma^2/2)``
    (``sigma = f/2.355``), so the filter halves the modes the beam transfers at less
    than ``eps`` (for ``1e-3``: wavelengths below ``0.72 f``) and keeps the rest.
    Solved by :func:`scipy.sparse.linalg.lsmr` (damped, matrix-free).  The solution is
    linear in the target, ``t(p) = t_z + p t_1`` (``t_1``: the dwell of a uniform 1 nm),
    so the smallest piston that makes every dwell feasible is exact:
    ``p = max_j (min_dwell - t_z,j)/t_1,j``; non-negativity (``t >= min_dwell_s``)
    holds without clipping.  ``bounded=True`` adds a bounded step: the same objective
    with the piston free, solved by :func:`scipy.optimize.minimize` (L-BFGS-B,
    Jacobi-scaled) from the LSMR solution.  It lets dwell points sit on the bound instead
    of lifting the whole map: about 45 % less total dwell on the UDO-like strip at a
    similar residual, but a dwell map that a stage follows much worse (its speed jumps to
    ``v_max`` where the dwell sits on the floor), so it is not the default.
    ``scipy.optimize.lsq_linear`` (TRF) was measured too and converges too slowly here
    (``benchmarks/bench_dwell2d.py``).
``"rifta"``
    Robust iterative Fourier-transform algorithm (Wang et al., Sci. Rep. 10, 8135,
    2020), 2-D: the target is sampled on the dwell grid (continued outside the CA by
    the nearest CA value); ``t = max(min_dwell, IFFT(H FFT(z + p)))`` with the
    thresholded inverse ``H = 1/B`` where ``|B| gamma > 1``, else ``gamma`` (``B``: the
    kernel's transfer function, centred at index 0 like ``psf2otf``; the target is padded
    by reflection so the circular wrap stays off the grid).  ``gamma`` minimises the CA
    residual RMS (bounded search in ``log gamma`` around Wang et al.'s start); an outer
    loop lifts the piston by the largest over-removal on the CA while the RMS improves.
    The residual is always evaluated with the exact removal matrix on the map's cells.
``"rl"``
    Richardson-Lucy (Jiao et al. 2009), 2-D with the CA mask:
    ``t <- t C^T(z/(C t)) / C^T 1``; multiplicative, so ``t >= 0``; volume on the CA is
    conserved at every iteration; the best iterate (CA RMS) of ``n_iter`` is returned.
    Needs ``z + p >= 0``: the piston is ``max(0, -min(z))``.

Realisation by a stage
----------------------
:func:`realise_raster` turns the dwell map into a serpentine raster along ``x1`` (one
line per dwell row, velocity mode): each line's feed rates are planned within the
stage's ``v_max``/``a_max`` by :func:`vsibf.conventional.dwell1d.plan_motion` (time-optimal
forward/backward passes, trapezoidal ramps of :mod:`vsibf.core.motion`), its removal is the
eq.-4 integral of :func:`vsibf.core.etching.etching_time` along ``x1`` times the spot's
``x2`` profile.  Between lines the stage decelerates beyond the line's end, moves to
the next line's run-up point (both axes rest-to-rest at the limits, simultaneously) and
accelerates into it; the beam stays on unless ``shutter=True``, so those moves remove
material too.  The process time includes all of it.

Units: mm, s, nm, nm/s, mm/s, mm/s^2.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.fft as sfft
import scipy.sparse as sp
import xarray as xr
from numpy.typing import ArrayLike
from scipy import ndimage
from scipy.interpolate import RegularGridInterpolator
from scipy.optimize import minimize, minimize_scalar
from scipy.sparse.linalg import LinearOperator, lsmr, svds
from scipy.spatial import cKDTree
from scipy.special import erf

from ..core.etching import DEFAULT_CUTOFF_FWHM
from ..core.motion import trapezoid_distance, trapezoid_duration_s, trapezoid_phases
from ..core.removal import FOUR_LN2, GAUSS_AREA_PER_FWHM, SIGMA_PER_FWHM
from ..core.units import is_millimetres
from ..core.validation import check_choice, check_int, check_scalar
from ..maps.grid import make_map
from ..maps.metrics import pv, rms
from ..maps.surface import random_rough_surface
from .dwell1d import StageLimits, plan_motion

#: Method names of :func:`dwell_time_2d`.
METHODS = ("tikhonov", "rifta", "rl")
#: Spot models (see the module docstring).
SPOT_MODELS = ("raster", "point")
#: Default dwell pitch per FWHM (1 mm for a 4 mm beam): ``sigma/pitch = 1.7``, where a
#: uniform dwell's ripple ``2 exp(-2 pi^2 sigma^2/pitch^2)`` is ~1e-25; finer grids only
#: add unknowns (the benchmark measures 0.5 mm: no better residual, twice the time).
DWELL_PITCH_PER_FWHM = 0.25
#: Default extension of the dwell grid beyond the CA per FWHM ("one beam diameter",
#: the beam's FWHM): a dwell point one FWHM outside the CA still reaches its edge with
#: 1/16 of the peak rate, and points farther out barely help (see the benchmark).
EXTENSION_PER_FWHM = 1.0
#: Width of the CA's edge band per FWHM (CA cells closer than this to the CA's boundary).
EDGE_WIDTH_PER_FWHM = 1.0
#: Default Tikhonov fraction ``eps`` of the largest singular value.
DEFAULT_EPS = 1e-3
#: Size guards: refuse problems that would not fit a workstation's memory or time.
MAX_MAP_CELLS = 4_000_000
MAX_DWELL_POINTS = 250_000
#: Relative slack of :attr:`RasterRealisation.respects_limits`.
PEAK_RTOL = 1e-6
#: Stand-in for an infinite acceleration in rest-to-rest moves (ramps of ~1e-150 s).
_HUGE_ACCEL = 1e150


class DwellClippedWarning(UserWarning):
    """Tikhonov dwell times below the bound were clipped (the fit is spoilt there)."""


# --------------------------------------------------------------------------- the spot


def _real(name: str, value, **bounds) -> float:
    """:func:`check_scalar`, but a string is refused (numpy would parse ``"4"`` as 4.0)."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a real number, got the string {value!r}")
    return check_scalar(name, value, **bounds)


def spot_peak_rate_nm_s(fwhm_mm: float, r_etch_max_nm_s: float, phi0_mm: float) -> float:
    """Peak removal rate (nm/s) of a fixed spot of FWHM ``fwhm_mm`` on the variable-spot machine.

    :func:`vsibf.core.removal.normalized_removal_2d` at ``phi1 = phi2 = fwhm`` peaks at
    ``fwhm^2/phi0^2``, so the rate is ``r_etch_max * fwhm^2/phi0^2`` (nm/s).
    """
    f = _real("fwhm_mm", fwhm_mm, lo=0, lo_open=True)
    r = _real("r_etch_max_nm_s", r_etch_max_nm_s, lo=0, lo_open=True)
    p0 = _real("phi0_mm", phi0_mm, lo=0, lo_open=True)
    if f > p0 * (1 + 1e-12):
        raise ValueError(f"fwhm_mm must not exceed phi0_mm={p0!r} mm, got {f!r}")
    return r * f * f / (p0 * p0)


def spot_volume_rate(fwhm_mm: float, peak_rate_nm_s: float) -> float:
    """Removal volume per second of dwell, nm mm^2/s: ``q (1.0645 f)^2``."""
    return peak_rate_nm_s * (GAUSS_AREA_PER_FWHM * fwhm_mm) ** 2


def spot_profile(d_mm: ArrayLike, fwhm_mm: float, pixel_mm: float = 0.0) -> np.ndarray:
    """Unit-peak Gaussian ``exp(-4 ln2 d^2/f^2)`` at offsets ``d_mm`` (mm), or its pixel average.

    With ``pixel_mm > 0`` it returns the average over ``[d - pixel/2, d + pixel/2]``
    (what a spot crossing a pixel of that width at constant speed removes per second of
    dwell): ``sigma sqrt(pi/2)/pixel [erf((d + pixel/2)/(sigma sqrt2)) - erf(...)]``.
    """
    d = np.asarray(d_mm, dtype=float)
    if pixel_mm <= 0:
        return np.exp(-FOUR_LN2 * (d / fwhm_mm) ** 2)
    sig = SIGMA_PER_FWHM * fwhm_mm
    a = sig * math.sqrt(2.0)
    h = 0.5 * pixel_mm
    return sig * math.sqrt(math.pi / 2.0) / pixel_mm * (erf((d + h) / a) - erf((d - h) / a))


def _kernel_matrix(x: np.ndarray, s: np.ndarray, fwhm: float, pixel: float, cut: float):
    """Sparse ``(x.size, s.size)`` matrix of the 1-D profile, zero beyond ``cut`` mm."""
    rows, cols, vals = [], [], []
    lo = np.searchsorted(x, s - cut, side="left")
    hi = np.searchsorted(x, s + cut, side="right")
    for j in range(s.size):
        i = np.arange(lo[j], hi[j])
        rows.append(i)
        cols.append(np.full(i.size, j))
        vals.append(spot_profile(x[i] - s[j], fwhm, pixel))
    r, c, v = (np.concatenate(a) if a else np.zeros(0) for a in (rows, cols, vals))
    return sp.csr_array((v, (r.astype(np.int64), c.astype(np.int64))), shape=(x.size, s.size))


# --------------------------------------------------------------------------- input


def _check_axis(name: str, da: xr.DataArray, dim: str) -> np.ndarray:
    x = np.asarray(da[dim].values, dtype=float)
    units = da[dim].attrs.get("units")
    if units is not None and not is_millimetres(units, f"{name} coordinate {dim} units"):
        raise ValueError(
            f"{name} coordinate {dim} must be in mm, got units={units!r} (convert it, e.g. "
            f"{name}.assign_coords({dim}={name}.{dim} * factor))"
        )
    if x.size < 3:
        raise ValueError(f"{name} needs at least 3 cells along {dim}, got {x.size}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} coordinate {dim} must be finite, got non-finite values")
    d = np.diff(x)
    if np.any(d <= 0) or not np.allclose(d, d[0], rtol=1e-6, atol=0):
        raise ValueError(
            f"{name} coordinate {dim} must be uniform and increasing (cell centres, mm); got "
            f"spacings from {float(d.min())!r} to {float(d.max())!r} mm (a map stored top-down "
            f"can be turned with {name}.sortby({dim!r}))"
        )
    return x


def _check_map(name: str, da) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``x1, x2`` (mm), values (nm, NaN outside the CA) in (x1, x2) order, and the CA mask."""
    if not isinstance(da, xr.DataArray):
        raise ValueError(
            f"{name} must be an xarray.DataArray over (x1, x2) in mm, got {type(da).__name__}"
        )
    if set(da.dims) != {"x1", "x2"} or da.ndim != 2:
        raise ValueError(f"{name} must have dims ('x1', 'x2'), got {da.dims}")
    units = da.attrs.get("units")
    if units is not None and str(units).strip().lower() not in ("nm", "nanometer", "nanometre"):
        raise ValueError(f"{name} must be in nm, got units={units!r}")
    da = da.transpose("x1", "x2")
    x1 = _check_axis(name, da, "x1")
    x2 = _check_axis(name, da, "x2")
    if x1.size * x2.size > MAX_MAP_CELLS:
        raise ValueError(
            f"{name} has {x1.size * x2.size} cells, more than {MAX_MAP_CELLS}; resample it "
            "coarser (a few cells per beam FWHM suffice)"
        )
    if np.iscomplexobj(da.values):
        raise ValueError(f"{name} must be real (nm), got complex values")
    try:
        z = np.asarray(da.values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric (nm), got dtype {da.dtype}") from exc
    if np.any(np.isinf(z)):
        raise ValueError(f"{name} must not hold inf (NaN marks cells outside the clear aperture)")
    ca = np.isfinite(z)
    if ca.sum() < 4:
        raise ValueError(
            f"{name} needs at least 4 finite cells (the clear aperture), got {int(ca.sum())}"
        )
    return x1, x2, z, ca


# --------------------------------------------------------------------------- geometry


#: Largest kernel matrix (entries) that :class:`RemovalOperator` also keeps dense (8 MB).
DENSE_KERNEL_ENTRIES = 1_000_000


@dataclass(frozen=True)
class RemovalOperator:
    """Removal (nm) on the map's cells of dwell times (s) on the dwell grid: ``R = A1 T A2^T``.

    Attributes
    ----------
    a1, a2 : scipy.sparse.csr_array
        Kernel matrices ``(m1, n1)`` along ``x1`` (peak rate included, nm/s) and ``(m2, n2)``
        along ``x2`` (unit peak); ``m`` map cells, ``n`` dwell points.
    ca : numpy.ndarray of bool, shape (m1, m2)
        Clear-aperture cells (the rows of the least-squares problem).
    support : numpy.ndarray of bool, shape (n1, n2)
        Dwell points in use (the unknowns).
    x1_mm, x2_mm : numpy.ndarray
        Map cell centres, mm.
    s1_mm, s2_mm : numpy.ndarray
        Dwell grid, mm.
    """

    a1: sp.csr_array
    a2: sp.csr_array
    ca: np.ndarray
    support: np.ndarray
    x1_mm: np.ndarray
    x2_mm: np.ndarray
    s1_mm: np.ndarray
    s2_mm: np.ndarray
    _a1t: sp.csr_array = field(init=False, repr=False, compare=False)
    _a2t: sp.csr_array = field(init=False, repr=False, compare=False)
    _dense: tuple | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Transposes kept in CSR: the adjoint runs once per solver iteration.
        object.__setattr__(self, "_a1t", sp.csr_array(self.a1.T))
        object.__setattr__(self, "_a2t", sp.csr_array(self.a2.T))
        # A spot spans a good part of a map (a 24 mm FWHM reaches 144 of 300 cells): the
        # kernels are banded but not sparse, and BLAS multiplies them as dense matrices ~10x
        # faster than a sparse product (benchmarks/bench_removal_operator.py).  Kept while small.
        small = max(self.a1.shape[0] * self.a1.shape[1], self.a2.shape[0] * self.a2.shape[1])
        dense = None
        if small <= DENSE_KERNEL_ENTRIES:
            dense = (self.a1.toarray(), self.a2.toarray())
        object.__setattr__(self, "_dense", dense)

    @property
    def n_rows(self) -> int:
        return int(self.ca.sum())

    @property
    def n_unknowns(self) -> int:
        return int(self.support.sum())

    def apply(self, dwell_grid_s: np.ndarray) -> np.ndarray:
        """Removal map (nm, all map cells) of a full dwell-grid array (s)."""
        if self._dense is not None:
            a1, a2 = self._dense
            return a1 @ np.asarray(dwell_grid_s, dtype=float) @ a2.T
        return np.asarray(self.a1 @ (self.a2 @ np.asarray(dwell_grid_s).T).T)

    def adjoint(self, map_nm: np.ndarray) -> np.ndarray:
        """Transpose: a map-cell array to the dwell grid."""
        if self._dense is not None:
            a1, a2 = self._dense
            return a1.T @ np.asarray(map_nm, dtype=float) @ a2
        return np.asarray(self._a1t @ (self._a2t @ np.asarray(map_nm).T).T)

    def scatter(self, t: np.ndarray) -> np.ndarray:
        """Unknowns (support order) to a full dwell-grid array (0 off the support)."""
        out = np.zeros(self.support.shape)
        out[self.support] = t
        return out

    def matvec(self, t: np.ndarray) -> np.ndarray:
        """CA removal (nm) of the unknowns ``t`` (s)."""
        return self.apply(self.scatter(t))[self.ca]

    def rmatvec(self, r: np.ndarray) -> np.ndarray:
        """Transpose of :meth:`matvec`."""
        full = np.zeros(self.ca.shape)
        full[self.ca] = r
        return self.adjoint(full)[self.support]

    def linear_operator(self) -> LinearOperator:
        """The CA rows x support columns removal matrix as a :class:`LinearOperator`."""
        return LinearOperator(
            (self.n_rows, self.n_unknowns),
            matvec=lambda v: self.matvec(np.ravel(v)),
            rmatvec=lambda v: self.rmatvec(np.ravel(v)),
            dtype=float,
        )

    def matrix(self) -> sp.csr_array:
        """The explicit sparse removal matrix ``kron(A1, A2)`` restricted to CA rows and support.

        Memory grows with (kernel cells per dwell point) x (dwell points); meant for small
        problems and checks.
        """
        full = sp.kron(sp.csr_matrix(self.a1), sp.csr_matrix(self.a2), format="csr")
        return sp.csr_array(full[np.flatnonzero(self.ca.ravel())][:, self.support.ravel()])

    def column_sq_norms(self) -> np.ndarray:
        """``sum_i C_ij^2`` per unknown (Jacobi scaling)."""
        a1s = self.a1.multiply(self.a1)
        a2s = self.a2.multiply(self.a2)
        w = self.ca.astype(float)
        return np.asarray(a1s.T @ (a2s.T @ w.T).T)[self.support]


def _dwell_axis(lo: float, hi: float, pitch: float, ext: float) -> np.ndarray:
    """Uniform dwell points centred on ``[lo, hi]``, reaching at least ``ext`` beyond it."""
    n = int(math.ceil((hi - lo + 2.0 * ext) / pitch - 1e-9)) + 1
    mid = 0.5 * (lo + hi)
    return mid + pitch * (np.arange(n) - 0.5 * (n - 1))


def _edge_mask(ca: np.ndarray, h1: float, h2: float, width: float) -> np.ndarray:
    """CA cells closer than ``width`` (mm) to the CA's boundary (the map's border counts)."""
    padded = np.pad(ca, 1, constant_values=False)
    dist = ndimage.distance_transform_edt(padded, sampling=(h1, h2))[1:-1, 1:-1]
    # dist is centre-to-centre to the nearest cell outside; the boundary is half a cell in.
    return ca & (dist - 0.5 * min(h1, h2) < width)


def _fill_outside(z: np.ndarray, ca: np.ndarray) -> np.ndarray:
    """Map values with cells outside the CA set to the nearest CA cell's value."""
    if ca.all():
        return z.copy()
    _, idx = ndimage.distance_transform_edt(~ca, return_indices=True)
    return z[idx[0], idx[1]]


# --------------------------------------------------------------------------- the result


def residual_metrics(residual: xr.DataArray, edge: xr.DataArray) -> dict:
    """RMS (about the mean) and PV (nm) of a residual on the CA, its edge band and interior."""
    v = residual.values
    e = edge.values
    inner = np.isfinite(v) & ~e
    out = {"rms_ca_nm": rms(v), "pv_ca_nm": pv(v)}
    for name, sel in (("edge", e), ("interior", inner)):
        ok = sel.any()
        out[f"rms_{name}_nm"] = rms(v[sel]) if ok else math.nan
        out[f"pv_{name}_nm"] = pv(v[sel]) if ok else math.nan
    return out


@dataclass(frozen=True)
class DwellMap2D:
    """A fixed spot's dwell map on the dwell grid and what it removes on the CA.

    Attributes
    ----------
    dwell_s : xarray.DataArray
        Dwell time per dwell point, s, ``>= 0`` (coordinates ``x1``, ``x2`` in mm).
    desired_nm : xarray.DataArray
        The desired removal map (nm, NaN outside the CA), as given.
    predicted_nm : xarray.DataArray
        Removal of the dwell map on the map's cells, nm (NaN outside the CA).
    residual_nm : xarray.DataArray
        ``desired + piston - predicted`` (nm, NaN outside the CA): the figure error left.
    piston_nm : float
        Uniform removal added to the desired map so that every dwell is feasible, nm.
    edge : xarray.DataArray of bool
        CA cells within ``edge_width_mm`` of the CA's boundary.
    method, spot_model : str
    fwhm_mm, peak_rate_nm_s, extension_mm, edge_width_mm, min_dwell_s : float
    operator : RemovalOperator
    info : dict
        Solver details (``eps``, ``lambda``, ``gamma``, iterations, messages, compute time).
    """

    dwell_s: xr.DataArray
    desired_nm: xr.DataArray
    predicted_nm: xr.DataArray
    residual_nm: xr.DataArray
    piston_nm: float
    edge: xr.DataArray
    method: str
    spot_model: str
    fwhm_mm: float
    peak_rate_nm_s: float
    extension_mm: float
    edge_width_mm: float
    min_dwell_s: float
    operator: RemovalOperator = field(repr=False)
    info: dict = field(default_factory=dict)

    @property
    def dwell_pitch_mm(self) -> tuple[float, float]:
        """Dwell-grid pitch along ``x1`` and ``x2``, mm."""
        return tuple(float(self.dwell_s[d][1] - self.dwell_s[d][0]) for d in ("x1", "x2"))

    @property
    def total_dwell_s(self) -> float:
        """Sum of the dwell times, s (the process time of the ideal dwell model)."""
        return float(self.dwell_s.sum())

    @property
    def rms_ca_nm(self) -> float:
        """RMS of the CA residual about its mean, nm."""
        return rms(self.residual_nm.values)

    @property
    def pv_ca_nm(self) -> float:
        """PV of the CA residual, nm."""
        return pv(self.residual_nm.values)

    def metrics(self) -> dict:
        """RMS/PV (nm) on the CA, its edge band and its interior, total dwell (s), piston (nm)."""
        out = residual_metrics(self.residual_nm, self.edge)
        out.update(total_dwell_s=self.total_dwell_s, piston_nm=self.piston_nm)
        return out

    def removal_nm(self, x1_mm: ArrayLike, x2_mm: ArrayLike) -> xr.DataArray:
        """Removal (nm) of the dwell map on any grid ``x1_mm x x2_mm`` (no mask)."""
        x1 = np.asarray(x1_mm, dtype=float)
        x2 = np.asarray(x2_mm, dtype=float)
        s1 = self.dwell_s.x1.values
        s2 = self.dwell_s.x2.values
        pix = self.dwell_pitch_mm[0] if self.spot_model == "raster" else 0.0
        cut = self.info["cutoff_fwhm"] * self.fwhm_mm
        a1 = _kernel_matrix(x1, s1, self.fwhm_mm, pix, cut) * self.peak_rate_nm_s
        a2 = _kernel_matrix(x2, s2, self.fwhm_mm, 0.0, cut)
        r = np.asarray(a1 @ (a2 @ self.dwell_s.values.T).T)
        return make_map(r, x1, x2, "removal_nm", "nm")


# --------------------------------------------------------------------------- solvers


def _solve_tikhonov(op, z, t_min, eps, bounded, piston, max_iter):
    info: dict = {"eps": eps}
    A = op.linear_operator()
    s_max = float(svds(A, k=1, tol=1e-4, return_singular_vectors=False, random_state=0)[0])
    lam = eps * s_max
    info.update(sigma_max=s_max, **{"lambda": lam})
    tol = 1e-6
    if piston is None:
        r_z = lsmr(A, z, damp=lam, atol=tol, btol=tol, maxiter=max_iter)
        t_z = r_z[0]
        info["lsmr_iterations"] = [int(r_z[2])]
        r_1 = lsmr(A, np.ones(z.size), damp=lam, atol=tol, btol=tol, maxiter=max_iter)
        t_1 = r_1[0]
        info["lsmr_iterations"].append(int(r_1[2]))
        ok = t_1 > 0
        p = float(np.max(np.where(ok, (t_min - t_z) / np.where(ok, t_1, 1.0), -np.inf)))
        if not np.isfinite(p):
            p = 0.0
        t = t_z + p * t_1
        # Points where a uniform removal needs no dwell (t_1 <= 0) cannot be lifted by
        # the piston; they are clipped to the bound below (counted, normally none).
        slack = 1e-12 * max(t_min, float(np.max(np.abs(t))))
        info["clipped_after_piston"] = int(np.sum(t < t_min - slack))
    else:
        # A fixed piston: the LSMR solution is clipped to the bound (counted); the bounded
        # step (bounded=True) solves the bounded problem properly.
        p = piston
        r_z = lsmr(A, z + p, damp=lam, atol=tol, btol=tol, maxiter=max_iter)
        t = r_z[0]
        info["lsmr_iterations"] = [int(r_z[2])]
        info["clipped_after_piston"] = int(np.sum(t < t_min))
    info["lsmr_reached_max_iter"] = bool(r_z[1] == 7)
    if info["clipped_after_piston"] and not bounded:
        why = (
            "where no piston can lift them"
            if piston is None
            else f"with the fixed piston_nm={piston!r} nm"
        )
        fix = "an extension_mm of at least one FWHM" if piston is None else "a larger piston_nm"
        warnings.warn(
            f"{info['clipped_after_piston']} dwell times fell below min_dwell_s={t_min!r} s "
            f"{why} and were clipped, which spoils the fit there; use bounded=True or {fix}",
            DwellClippedWarning,
            stacklevel=3,
        )
    t = np.maximum(t, t_min)
    info["piston_step1_nm"] = p
    info["total_dwell_step1_s"] = float(t.sum())
    if bounded:
        # Jacobi scaling: unit diagonal of the Hessian, for L-BFGS-B's sake.
        d = np.sqrt(op.column_sq_norms() + lam * lam)
        d = np.where(d > 0, d, 1.0)
        n_ca = z.size
        free_p = piston is None
        sp_ = math.sqrt(n_ca)

        def fun(x):
            tt = x[: t.size] / d
            pp = x[t.size] / sp_ if free_p else p
            r = op.matvec(tt) - z - pp
            f = r @ r + lam * lam * (tt @ tt)
            g_t = (2.0 * op.rmatvec(r) + 2.0 * lam * lam * tt) / d
            g_p = np.array([-2.0 * r.sum() / sp_]) if free_p else np.zeros(1)
            return f, np.concatenate([g_t, g_p])

        x0 = np.concatenate([t * d, [p * sp_ if free_p else 0.0]])
        bounds = [(t_min * dj, None) for dj in d] + [(None, None) if free_p else (0.0, 0.0)]
        res = minimize(
            fun,
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": max_iter * 4, "maxfun": max_iter * 8, "ftol": 1e-9, "gtol": 1e-9},
        )
        t = np.maximum(res.x[: t.size] / d, t_min)
        if free_p:
            p = float(res.x[t.size] / sp_)
        info.update(lbfgsb_iterations=int(res.nit), lbfgsb_message=str(res.message))
    return t, p, info


def _dwell_grid_target(x1, x2, z_filled, s1, s2):
    """The (filled) map at the dwell points; beyond the map's extent, its edge values."""
    interp = RegularGridInterpolator((x1, x2), z_filled, method="linear")
    p1 = np.clip(s1, x1[0], x1[-1])
    p2 = np.clip(s2, x2[0], x2[-1])
    P1, P2 = np.meshgrid(p1, p2, indexing="ij")
    return interp(np.stack([P1.ravel(), P2.ravel()], axis=1)).reshape(P1.shape)


def _solve_rifta(op, z_ca, z_grid, kernel, t_min, n_piston_iter, gamma, piston):
    info: dict = {}
    r1, r2 = (kernel.shape[0] - 1) // 2, (kernel.shape[1] - 1) // 2
    n1, n2 = z_grid.shape
    shape = (sfft.next_fast_len(n1 + 2 * r1 + 1), sfft.next_fast_len(n2 + 2 * r2 + 1))
    # psf2otf: pad the kernel, move its centre to index (0, 0), transform.
    psf = np.zeros(shape)
    psf[: kernel.shape[0], : kernel.shape[1]] = kernel
    otf = sfft.rfft2(np.roll(psf, (-r1, -r2), axis=(0, 1)))
    mag = np.abs(otf)
    sup = op.support
    pad = ((r1, shape[0] - n1 - r1), (r2, shape[1] - n2 - r2))
    mode = "reflect" if (r1 < n1 and r2 < n2) else "edge"

    def dwell(T, g):
        x = np.pad(T, pad, mode=mode)
        with np.errstate(divide="ignore", invalid="ignore"):
            H = np.where(mag * g > 1.0, 1.0 / np.where(mag > 0, otf, 1.0), g)
        t = sfft.irfft2(H * sfft.rfft2(x), s=shape)[r1 : r1 + n1, r2 : r2 + n2]
        return np.maximum(t[sup], t_min)

    def ca_rms(t, p):
        return rms(op.matvec(t) - z_ca - p)

    p = max(0.0, -float(np.min(z_ca))) if piston is None else piston
    history, best = [], None
    for _ in range(n_piston_iter if piston is None else 1):
        T = z_grid + p
        if gamma is None:
            t1 = dwell(T, 1.0)
            spread = float(np.std(op.matvec(t1)))
            g0 = float(np.std(z_ca) / spread) if spread > 0 else 1.0
            g0 = g0 if g0 > 0 else 1.0
            opt = minimize_scalar(
                lambda lg, T=T, p=p: ca_rms(dwell(T, math.exp(lg)), p),
                bounds=(math.log(g0) - 8, math.log(g0) + 8),
                method="bounded",
                options={"xatol": 1e-3},
            )
            g = math.exp(opt.x)
        else:
            g = gamma
        t = dwell(T, g)
        res = op.matvec(t) - z_ca - p  # over-removal where > 0
        r_k = rms(res)
        history.append(r_k)
        if best is None or r_k < best[0]:
            best = (r_k, t, p, g)
        if len(history) > 1 and r_k >= history[-2]:
            break
        over = float(np.max(res))
        if over <= 0:
            break
        p += over  # RIFTA: lift the target by the largest over-removal
    _, t, p, g = best
    info.update(gamma=g, piston_iterations=len(history), history_rms_nm=history)
    return t, p, info


def _solve_rl(op, z_ca, z_grid_sup, t_min, n_iter, piston):
    p = max(0.0, -float(np.min(z_ca))) if piston is None else piston
    zp = z_ca + p
    if np.any(zp < 0) or not np.any(zp > 0):
        raise ValueError(
            f"desired_nm + piston_nm must be >= 0 and not all zero for method='rl'; got "
            f"min(desired) = {float(np.min(z_ca))!r} nm with piston_nm = {p!r} nm"
        )
    norm = op.rmatvec(np.ones(zp.size))
    reach = norm > 0
    safe = np.where(reach, norm, 1.0)
    # t_0: the target over the removal of a uniform unit dwell (the kernel summed over
    # the dwell grid at one map cell), as the 1-D z / sum(b).
    ksum = float(op.a1.sum(axis=1).max() * op.a2.sum(axis=1).max())
    t = np.where(reach, np.maximum(z_grid_sup + p, 0.0) / ksum, 0.0)
    t = np.maximum(t, t_min)
    # Candidates are the iterates after an update (each conserves the CA's removal
    # volume); the start t_0 is not one.
    best_t, best_rms, history = t, math.inf, []
    for k in range(n_iter + 1):
        est = op.matvec(t)
        if k > 0:
            r_k = rms(est - zp)
            history.append(r_k)
            if r_k < best_rms:
                best_t, best_rms = t, r_k
        if k == n_iter:
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(est > 0, zp / est, 0.0)
        t = np.where(reach, np.maximum(t * op.rmatvec(ratio) / safe, t_min), 0.0)
    return best_t, p, {"n_iter": n_iter, "history_rms_nm": history}


# --------------------------------------------------------------------------- public API


def _build_operator(
    desired_nm, fwhm_mm, peak_rate_nm_s, dwell_pitch_mm, extension_mm, spot_model, cutoff_fwhm
):
    """Check the map and the geometry; return ``(operator, z_map, h1, h2, ext, f, q, cut)``."""
    x1, x2, z_map, ca = _check_map("desired_nm", desired_nm)
    f = _real("fwhm_mm", fwhm_mm, lo=0, lo_open=True)
    q = _real("peak_rate_nm_s", peak_rate_nm_s, lo=0, lo_open=True)
    check_choice("spot_model", spot_model, SPOT_MODELS)
    if dwell_pitch_mm is None:
        d1 = d2 = DWELL_PITCH_PER_FWHM * f
    elif np.ndim(dwell_pitch_mm) == 0:
        d1 = d2 = _real("dwell_pitch_mm", dwell_pitch_mm, lo=0, lo_open=True)
    else:
        if len(dwell_pitch_mm) != 2:
            raise ValueError(f"dwell_pitch_mm must be a float or a pair, got {dwell_pitch_mm!r}")
        d1 = _real("dwell_pitch_mm[0]", dwell_pitch_mm[0], lo=0, lo_open=True)
        d2 = _real("dwell_pitch_mm[1]", dwell_pitch_mm[1], lo=0, lo_open=True)
    if max(d1, d2) > 0.5 * f:
        raise ValueError(
            f"dwell_pitch_mm must be <= fwhm_mm/2 = {0.5 * f!r} mm, got {dwell_pitch_mm!r}"
        )
    h1, h2 = float(x1[1] - x1[0]), float(x2[1] - x2[0])
    if max(h1, h2) > 0.5 * f:
        raise ValueError(
            f"desired_nm's cells ({h1:g} x {h2:g} mm) must be <= fwhm_mm/2 = {0.5 * f!r} mm "
            "to resolve the spot"
        )
    ext = EXTENSION_PER_FWHM * f if extension_mm is None else extension_mm
    ext = _real("extension_mm", ext, lo=0)
    cut = _real("cutoff_fwhm", cutoff_fwhm, lo=1.5)

    # Dwell grid over the CA's bounding box (cell edges) plus the extension.
    i1 = np.flatnonzero(ca.any(axis=1))
    i2 = np.flatnonzero(ca.any(axis=0))
    s1 = _dwell_axis(x1[i1[0]] - h1 / 2, x1[i1[-1]] + h1 / 2, d1, ext)
    s2 = _dwell_axis(x2[i2[0]] - h2 / 2, x2[i2[-1]] + h2 / 2, d2, ext)
    if s1.size * s2.size > MAX_DWELL_POINTS:
        raise ValueError(
            f"the dwell grid would hold {s1.size * s2.size} points (> {MAX_DWELL_POINTS}); "
            f"raise dwell_pitch_mm (got {d1:g} x {d2:g} mm) or lower extension_mm ({ext:g} mm)"
        )
    X1, X2 = np.meshgrid(x1, x2, indexing="ij")
    tree = cKDTree(np.stack([X1[ca], X2[ca]], axis=1))
    S1, S2 = np.meshgrid(s1, s2, indexing="ij")
    dist, _ = tree.query(np.stack([S1.ravel(), S2.ravel()], axis=1))
    # A point belongs to the grid if it lies within the extension of a CA cell (a cell's
    # half-diagonal of slack, so a rectangle's grid reaches the full extension).
    support = (dist <= ext + 0.5 * math.hypot(h1, h2) + 1e-9).reshape(S1.shape)

    pix = d1 if spot_model == "raster" else 0.0
    a1 = _kernel_matrix(x1, s1, f, pix, cut * f) * q
    a2 = _kernel_matrix(x2, s2, f, 0.0, cut * f)
    op = RemovalOperator(sp.csr_array(a1), a2, ca, support, x1, x2, s1, s2)
    return op, z_map, h1, h2, ext, f, q, cut


def removal_operator(
    desired_nm: xr.DataArray,
    *,
    fwhm_mm: float,
    peak_rate_nm_s: float,
    dwell_pitch_mm: float | tuple[float, float] | None = None,
    extension_mm: float | None = None,
    spot_model: str = "raster",
    cutoff_fwhm: float = DEFAULT_CUTOFF_FWHM,
) -> RemovalOperator:
    """The removal matrix of :func:`dwell_time_2d` for a map, without solving (same parameters)."""
    return _build_operator(
        desired_nm, fwhm_mm, peak_rate_nm_s, dwell_pitch_mm, extension_mm, spot_model, cutoff_fwhm
    )[0]


def dwell_time_2d(
    desired_nm: xr.DataArray,
    *,
    fwhm_mm: float,
    peak_rate_nm_s: float,
    method: str = "tikhonov",
    dwell_pitch_mm: float | tuple[float, float] | None = None,
    extension_mm: float | None = None,
    spot_model: str = "raster",
    min_dwell_s: float = 0.0,
    piston_nm: float | None = None,
    eps: float = DEFAULT_EPS,
    bounded: bool = False,
    max_iter: int = 5000,
    gamma: float | None = None,
    n_piston_iter: int = 10,
    n_iter: int = 1000,
    cutoff_fwhm: float = DEFAULT_CUTOFF_FWHM,
    edge_width_mm: float | None = None,
) -> DwellMap2D:
    """Dwell map (s) of a fixed Gaussian spot for a desired removal map (nm) on a clear aperture.

    Parameters
    ----------
    desired_nm : xarray.DataArray
        Desired removal, nm, over ``x1``, ``x2`` (uniform cell centres, mm); finite cells
        are the clear aperture (CA), NaN marks cells outside it.  A surface height map
        is a valid input too: only differences matter, the piston absorbs the offset.
    fwhm_mm : float
        Spot FWHM, mm.
    peak_rate_nm_s : float
        Peak removal rate of the spot, nm/s (:func:`spot_peak_rate_nm_s` on the
        variable-spot machine).
    method : {"tikhonov", "rifta", "rl"}
        Solver (module docstring).
    dwell_pitch_mm : float or (float, float), optional
        Dwell-grid pitch along ``x1`` and ``x2``, mm, each ``<= fwhm/2`` (default
        ``fwhm/4``).
    extension_mm : float, optional
        Dwell grid beyond the CA on every side, mm (default one FWHM).
    spot_model : {"raster", "point"}
        Removal per unit dwell: averaged over the raster pixel along ``x1`` (velocity
        mode, default) or a resting spot.
    min_dwell_s : float
        Lower bound of every dwell, s (e.g. ``pitch/v_max`` so that a stage can make it).
    piston_nm : float, optional
        Uniform removal added to ``desired_nm``, nm; ``0`` removes exactly ``desired_nm``.
        Default (``None``): only the map's shape is figured and the method chooses the
        piston (tikhonov: the smallest that makes every dwell feasible, which may be
        negative, then optimised with ``bounded``; rifta: its piston loop from
        ``max(0, -min(desired))``; rl: ``max(0, -min(desired))``).  With a fixed piston,
        tikhonov clips
        dwells below ``min_dwell_s`` (counted in ``info``) unless ``bounded=True``.
    eps : float
        Tikhonov: ``lambda = eps * sigma_max`` (``0 < eps < 1``).
    bounded : bool
        Tikhonov: run the bounded step (L-BFGS-B, free piston) after the damped LSMR
        (shorter total dwell, harder for a stage; see the module docstring).
    max_iter : int
        Tikhonov: LSMR iteration limit (L-BFGS-B gets four times as many).
    gamma : float, optional
        RIFTA: fixed threshold (s/nm) instead of the tuned one.
    n_piston_iter : int
        RIFTA: outer piston iterations.
    n_iter : int
        RL: iterations.
    cutoff_fwhm : float
        Kernel truncation radius, FWHMs (``>= 1.5``; 3: tail < 1e-11 of the peak).
    edge_width_mm : float, optional
        Width of the CA's edge band for :meth:`DwellMap2D.metrics`, mm (default one FWHM).

    Returns
    -------
    DwellMap2D
    """
    check_choice("method", method, METHODS)
    t_min = _real("min_dwell_s", min_dwell_s, lo=0)
    piston = None if piston_nm is None else _real("piston_nm", piston_nm)
    eps = _real("eps", eps, lo=0, hi=1, lo_open=True, hi_open=True)
    if not isinstance(bounded, (bool, np.bool_)):
        raise ValueError(f"bounded must be True or False, got {bounded!r}")
    max_iter = check_int("max_iter", max_iter, lo=1)
    if gamma is not None:
        gamma = _real("gamma", gamma, lo=0, lo_open=True)
    n_piston_iter = check_int("n_piston_iter", n_piston_iter, lo=1)
    n_iter = check_int("n_iter", n_iter, lo=1)
    if edge_width_mm is not None:
        _real("edge_width_mm", edge_width_mm, lo=0)
    op, z_map, h1, h2, ext, f, q, cut = _build_operator(
        desired_nm, fwhm_mm, peak_rate_nm_s, dwell_pitch_mm, extension_mm, spot_model, cutoff_fwhm
    )
    ew = EDGE_WIDTH_PER_FWHM * f if edge_width_mm is None else float(edge_width_mm)
    x1, x2, s1, s2, ca, support = op.x1_mm, op.x2_mm, op.s1_mm, op.s2_mm, op.ca, op.support
    d1, d2 = float(s1[1] - s1[0]), float(s2[1] - s2[0])
    pix = d1 if spot_model == "raster" else 0.0
    z_ca = z_map[ca]

    t0 = time.perf_counter()
    if method == "tikhonov":
        t, p, info = _solve_tikhonov(op, z_ca, t_min, eps, bool(bounded), piston, max_iter)
    else:
        z_grid = _dwell_grid_target(x1, x2, _fill_outside(z_map, ca), s1, s2)
        if method == "rifta":
            m1 = int(math.ceil(cut * f / d1))
            m2 = int(math.ceil(cut * f / d2))
            k1 = q * spot_profile(d1 * np.arange(-m1, m1 + 1), f, pix)
            k2 = spot_profile(d2 * np.arange(-m2, m2 + 1), f, 0.0)
            t, p, info = _solve_rifta(
                op, z_ca, z_grid, np.outer(k1, k2), t_min, n_piston_iter, gamma, piston
            )
        else:
            t, p, info = _solve_rl(op, z_ca, z_grid[support], t_min, n_iter, piston)
    info["compute_time_s"] = time.perf_counter() - t0
    info["cutoff_fwhm"] = cut

    T = op.scatter(t)
    pred = op.apply(T)
    pred_map = np.where(ca, pred, np.nan)
    resid = np.where(ca, z_map + p - pred, np.nan)
    attrs = {"method": method, "spot_model": spot_model, "fwhm_mm": f, "peak_rate_nm_s": q}
    return DwellMap2D(
        dwell_s=make_map(T, s1, s2, "dwell_s", "s", attrs),
        desired_nm=desired_nm,
        predicted_nm=make_map(pred_map, x1, x2, "predicted_nm", "nm", attrs),
        residual_nm=make_map(resid, x1, x2, "residual_nm", "nm", attrs),
        piston_nm=float(p),
        edge=make_map(_edge_mask(ca, h1, h2, ew), x1, x2, "edge", "1").astype(bool),
        method=method,
        spot_model=spot_model,
        fwhm_mm=f,
        peak_rate_nm_s=q,
        extension_mm=ext,
        edge_width_mm=ew,
        min_dwell_s=t_min,
        operator=op,
        info=info,
    )


# --------------------------------------------------------------------------- realisation


@dataclass(frozen=True)
class RasterRealisation:
    """What a stage realises of a dwell map along a serpentine raster (velocity mode).

    Attributes
    ----------
    realised_nm : xarray.DataArray
        Removal of the feasible motion on the map's cells, nm (NaN outside the CA).
    residual_nm : xarray.DataArray
        ``desired + piston - realised`` (nm, NaN outside the CA), the dwell map's piston.
    edge : xarray.DataArray of bool
        The dwell map's CA edge band.
    piston_nm : float
    process_time_s : float
        Lines + turnarounds (ramps beyond the line ends and the moves to the next line), s.
    line_time_s, turnaround_time_s, total_dwell_s : float
        The lines' share, the turnarounds' share, and the dwell map's sum, s.
    n_lines : int
    limits : StageLimits
    shutter : bool
        Whether the beam was off during the turnarounds.
    peaks : dict
        ``v_peak_x1_mm_s``, ``v_peak_x2_mm_s`` (mm/s) and ``a_peak_x1_mm_s2``,
        ``a_peak_x2_mm_s2`` (mm/s^2; inf where an unlimited acceleration steps the speed).
    """

    realised_nm: xr.DataArray
    residual_nm: xr.DataArray
    edge: xr.DataArray
    piston_nm: float
    process_time_s: float
    line_time_s: float
    turnaround_time_s: float
    total_dwell_s: float
    n_lines: int
    limits: StageLimits
    shutter: bool
    peaks: dict

    @property
    def v_peak_mm_s(self) -> float:
        """Largest speed of either axis, mm/s."""
        return max(self.peaks["v_peak_x1_mm_s"], self.peaks["v_peak_x2_mm_s"])

    @property
    def a_peak_mm_s2(self) -> float:
        """Largest acceleration magnitude of either axis, mm/s^2."""
        return max(self.peaks["a_peak_x1_mm_s2"], self.peaks["a_peak_x2_mm_s2"])

    @property
    def respects_limits(self) -> bool:
        """Whether every speed and acceleration is within ``limits`` (relative slack 1e-6).

        The slack covers round-off in the measured accelerations of ramps as short as
        the line planner keeps (1e-9 pitch): ``dv^2 / (2 ds)`` of such a ramp carries a
        relative error up to ~1e-6.
        """
        tol = 1.0 + PEAK_RTOL
        return (
            self.v_peak_mm_s <= self.limits.v_max_mm_s * tol
            and self.a_peak_mm_s2 <= self.limits.a_max_mm_s2 * tol
        )

    @property
    def rms_ca_nm(self) -> float:
        """RMS of the realised CA residual about its mean, nm."""
        return rms(self.residual_nm.values)

    @property
    def pv_ca_nm(self) -> float:
        """PV of the realised CA residual, nm."""
        return pv(self.residual_nm.values)

    def metrics(self) -> dict:
        """Residual RMS/PV (nm) on the CA, edge and interior; times (s); peaks."""
        out = residual_metrics(self.residual_nm, self.edge)
        out.update(
            process_time_s=self.process_time_s,
            line_time_s=self.line_time_s,
            turnaround_time_s=self.turnaround_time_s,
            total_dwell_s=self.total_dwell_s,
        )
        out.update(self.peaks)
        return out


def _ramp(v: float, a: float, accelerate: bool, n: int):
    """Times (s) and distances (mm) of a ramp between rest and ``v`` at ``a``.

    The ramp is half of the rest-to-rest triangle of length ``v^2/a`` whose peak is ``v``
    (:func:`vsibf.core.motion.trapezoid_distance`); empty for ``v = 0`` or ``a = inf``.
    """
    if v <= 0 or not math.isfinite(a):
        return np.zeros(0), np.zeros(0), 0.0
    dist = v * v / a
    _, ta, _, _ = trapezoid_phases(dist, v, a)
    ta = float(ta)
    u = np.linspace(0.0, ta, n) if accelerate else np.linspace(ta, 2 * ta, n)
    d = trapezoid_distance(u, dist, v, a) - (0.0 if accelerate else 0.5 * dist)
    return u - u[0], d, ta


def _move(p0, p1, limits: StageLimits, n: int):
    """Both axes rest-to-rest at the limits from ``p0`` to ``p1`` (mm), started together.

    Returns times (s), positions (n, 2) (mm), duration (s) and per-axis peak speeds (mm/s).
    """
    a = min(limits.a_max_mm_s2, _HUGE_ACCEL)
    v = limits.v_max_mm_s
    d = np.asarray(p1, float) - np.asarray(p0, float)
    dur = trapezoid_duration_s(np.abs(d), v, a)
    total = float(np.max(dur))
    u = np.linspace(0.0, total, n)
    pos = np.asarray(p0, float) + np.sign(d) * trapezoid_distance(u[:, None], np.abs(d), v, a)
    peaks = np.where(d != 0, trapezoid_phases(np.abs(d), v, a)[0], 0.0)
    return u, pos, total, peaks


def _path_removal(x1, x2, paths, fwhm, q):
    """Removal (nm) of sampled beam paths ``(t_s, x1_mm, x2_mm)`` (trapezoid rule in time)."""
    out = np.zeros((x1.size, x2.size))
    for t, a, b in paths:
        if t.size < 2 or t[-1] <= t[0]:
            continue
        w = np.zeros(t.size)
        dt = np.diff(t)
        w[:-1] += dt / 2
        w[1:] += dt / 2
        g1 = spot_profile(x1[None, :] - a[:, None], fwhm)
        g2 = spot_profile(x2[None, :] - b[:, None], fwhm)
        out += q * (g1 * w[:, None]).T @ g2
    return out


def realise_raster(
    solution: DwellMap2D,
    limits: StageLimits,
    *,
    shutter: bool = False,
    samples_per_segment: int = 16,
) -> RasterRealisation:
    """Realise a dwell map with a stage of limited speed and acceleration (serpentine raster).

    Each dwell row (over its dwell points in use) is one line along ``x1``, run forward
    and backward in turn.  Its feed rates come from :func:`vsibf.conventional.dwell1d.plan_motion`
    (pixel ``j`` at ``pitch/dwell_j`` or slower, time-optimal within ``limits``); the
    line's removal is its eq.-4 etching time along ``x1`` (:func:`vsibf.core.etching.etching_time`)
    times the spot's ``x2`` profile.  The stage enters a line at the first pixel's
    planned speed after a run-up from rest beyond the line's start, and decelerates to
    rest beyond its end at ``a_max`` (:mod:`vsibf.core.motion` trapezoids); between lines
    both axes move rest-to-rest at the limits to the next run-up point.  With
    ``shutter=False`` (default) the beam stays on through run-ups, overruns and moves,
    and their removal counts; ``True`` assumes a shutter closes during them.  A dwell of
    0 is crossed at ``v_max`` (solve with ``min_dwell_s = pitch/v_max`` to plan for it).

    Parameters
    ----------
    solution : DwellMap2D
        The dwell map (any method; the realisation is physical, whatever the spot model).
    limits : StageLimits
        Stage limits, the same on both axes (mm/s, mm/s^2).
    shutter : bool
        Beam off during turnarounds.
    samples_per_segment : int
        Trajectory samples per knot interval of a line (see ``plan_motion``).  The eq.-4
        trapezoid rule is second order where the speed changes; 16 samples keep its error
        below 3e-5 of the removal (measured against the raster model's prediction).

    Returns
    -------
    RasterRealisation
    """
    if not isinstance(solution, DwellMap2D):
        raise ValueError(
            f"solution must be a DwellMap2D (from dwell_time_2d), got {type(solution).__name__}"
        )
    if not isinstance(limits, StageLimits):
        raise ValueError(f"limits must be a vsibf.conventional.dwell1d.StageLimits, got {limits!r}")
    if not isinstance(shutter, (bool, np.bool_)):
        raise ValueError(f"shutter must be True or False, got {shutter!r}")
    n_sub = check_int("samples_per_segment", samples_per_segment, lo=1)
    T = solution.dwell_s.values
    s1 = solution.dwell_s.x1.values
    s2 = solution.dwell_s.x2.values
    sup = solution.operator.support
    rows = [k for k in range(s2.size) if sup[:, k].any()]
    spans = []
    for k in rows:
        j = np.flatnonzero(sup[:, k])
        spans.append((int(j[0]), int(j[-1])))
    if not math.isfinite(limits.v_max_mm_s):
        zero = any(np.any(T[j0 : j1 + 1, k] <= 0) for k, (j0, j1) in zip(rows, spans))
        if zero:
            raise ValueError(
                "the dwell map has dwell times of 0 s, which an unlimited stage crosses in no "
                f"time at infinite speed; give limits.v_max_mm_s a finite value (got "
                f"{limits.v_max_mm_s!r}) or solve with min_dwell_s > 0"
            )
    x1 = solution.predicted_nm.x1.values
    x2 = solution.predicted_nm.x2.values
    f, q = solution.fwhm_mm, solution.peak_rate_nm_s
    a_max = limits.a_max_mm_s2

    def n_path(dist_mm: float) -> int:
        # Nodes uniform in time; at most a quarter FWHM apart where the stage is fastest.
        return 24 + int(8.0 * abs(dist_mm) / f)

    removal = np.zeros((x1.size, x2.size))
    paths: list = []
    line_time = turn_time = 0.0
    v1 = a1 = v2 = a2 = 0.0
    prev_rest = None
    for n, (k, (j0, j1)) in enumerate(zip(rows, spans)):
        forward = n % 2 == 0
        sign = 1.0 if forward else -1.0
        s_line = s1[j0 : j1 + 1]
        d_line = T[j0 : j1 + 1, k]
        if forward:
            s_loc, d_loc, x_eval = s_line, d_line, x1
        else:  # run in the local coordinate -x1, which increases along the motion
            s_loc, d_loc, x_eval = -s_line[::-1], d_line[::-1], -x1
        m = plan_motion(
            s_loc, d_loc, fwhm_mm=f, phi0_mm=f, limits=limits, samples_per_segment=n_sub
        )
        removal += q * np.outer(m.etching_time_s(x_eval), spot_profile(x2 - s2[k], f))
        line_time += m.duration_s
        v1 = max(v1, m.v_peak_mm_s)
        a1 = max(a1, m.a_peak_mm_s2)
        start = sign * float(m.pixel_edges_mm[0])
        end = sign * float(m.pixel_edges_mm[-1])
        v_in, v_out = float(m.knot_v_mm_s[0]), float(m.knot_v_mm_s[-1])
        # Run-up from rest into the line's first pixel.
        u, dist, dur = _ramp(v_in, a_max, True, n_path(v_in * v_in / (2 * a_max)))
        rest_in = start - sign * (dist[-1] if dist.size else 0.0)
        if dur > 0:
            paths.append((u, rest_in + sign * dist, np.full(u.size, s2[k])))
            a1 = max(a1, a_max)
        turn_time += dur
        if prev_rest is not None:
            reach = max(abs(rest_in - prev_rest[0]), abs(s2[k] - prev_rest[1]))
            u, pos, dur, pk = _move(prev_rest, (rest_in, s2[k]), limits, n_path(reach))
            paths.append((u, pos[:, 0], pos[:, 1]))
            turn_time += dur
            v1, v2 = max(v1, float(pk[0])), max(v2, float(pk[1]))
            a_mv = math.inf if not math.isfinite(a_max) else a_max
            if pk[0] > 0:
                a1 = max(a1, a_mv)
            if pk[1] > 0:
                a2 = max(a2, a_mv)
        # Overrun: decelerate to rest beyond the line's end.
        u, dist, dur = _ramp(v_out, a_max, False, n_path(v_out * v_out / (2 * a_max)))
        if dur > 0:
            paths.append((u, end + sign * dist, np.full(u.size, s2[k])))
            a1 = max(a1, a_max)
        turn_time += dur
        prev_rest = (end + sign * (dist[-1] if dist.size else 0.0), s2[k])
    if not shutter:
        removal += _path_removal(x1, x2, paths, f, q)
    ca = np.isfinite(solution.residual_nm.values)
    z = np.asarray(solution.desired_nm.transpose("x1", "x2").values, dtype=float)
    realised = np.where(ca, removal, np.nan)
    resid = np.where(ca, z + solution.piston_nm - removal, np.nan)
    return RasterRealisation(
        realised_nm=make_map(realised, x1, x2, "realised_nm", "nm"),
        residual_nm=make_map(resid, x1, x2, "residual_nm", "nm"),
        edge=solution.edge,
        piston_nm=solution.piston_nm,
        process_time_s=line_time + turn_time,
        line_time_s=line_time,
        turnaround_time_s=turn_time,
        total_dwell_s=solution.total_dwell_s,
        n_lines=len(rows),
        limits=limits,
        shutter=bool(shutter),
        peaks={
            "v_peak_x1_mm_s": v1,
            "v_peak_x2_mm_s": v2,
            "a_peak_x1_mm_s2": a1,
            "a_peak_x2_mm_s2": a2,
        },
    )


#: Columns of the head-to-head table (issue 12); :func:`conventional_rows` adds ``min_dwell_s``.
ROW_COLUMNS = (
    "surface",
    "process",
    "method",
    "stage_v_max_mm_s",
    "stage_a_max_mm_s2",
    "rms_ca_nm",
    "pv_ca_nm",
    "process_time_min",
)


def conventional_rows(
    desired_nm: xr.DataArray,
    *,
    fwhm_mm: float,
    peak_rate_nm_s: float,
    stages: Sequence[StageLimits],
    surface: str,
    method: str = "tikhonov",
    dwell_floors_s: Sequence[float] = (0.0,),
    select: str = "best",
    shutter: bool = False,
    include_ideal: bool = True,
    **dwell_options,
) -> list[dict]:
    """Rows ``surface, process, method, stage_v_max_mm_s, stage_a_max_mm_s2, rms_ca_nm,
    pv_ca_nm, process_time_min`` (and ``min_dwell_s``) for the conventional process.

    For each stage and each dwell floor ``F`` of ``dwell_floors_s`` the dwell map is
    solved with ``min_dwell_s = max(pitch_x1/v_max, F)`` (the stage cannot make a
    shorter dwell; a higher floor lifts the piston, which slows the stage down and makes
    the dwell map easier to follow at the cost of process time) and realised with
    :func:`realise_raster`.  ``select="best"`` keeps, per stage, the floor with the
    lowest realised CA RMS (what an engineer would pick after simulating the run, if
    time is no object); ``"pareto"`` the floors no other floor beats in both residual
    and time (the stage's residual-time trade-off, in order of time); ``"all"`` every
    floor.  With ``include_ideal`` a first row gives the dwell
    model itself (``process = "conventional, ideal dwell"``, stage limits ``inf``,
    time = total dwell).  Solutions are shared between equal ``min_dwell_s``;
    ``dwell_options`` go to :func:`dwell_time_2d`.  Process times are in minutes.
    """
    fwhm_mm = _real("fwhm_mm", fwhm_mm, lo=0, lo_open=True)
    if isinstance(stages, StageLimits) or not all(isinstance(x, StageLimits) for x in stages):
        raise ValueError(f"stages must be a sequence of StageLimits, got {stages!r:.120}")
    if len(stages) == 0 and not include_ideal:
        raise ValueError("stages must not be empty when include_ideal is False")
    if not isinstance(surface, str) or not surface:
        raise ValueError(f"surface must be a non-empty label, got {surface!r}")
    if "min_dwell_s" in dwell_options:
        raise ValueError("min_dwell_s is set per stage and floor; use dwell_floors_s instead")
    check_choice("method", method, METHODS)
    check_choice("select", select, ("best", "pareto", "all"))
    if np.ndim(dwell_floors_s) != 1 or len(dwell_floors_s) == 0:
        raise ValueError(
            "dwell_floors_s must be a non-empty sequence of dwell times (s), got "
            f"{dwell_floors_s!r}"
        )
    floors = [_real(f"dwell_floors_s[{i}]", x, lo=0) for i, x in enumerate(dwell_floors_s)]
    cache: dict = {}

    def solve(t_min: float) -> DwellMap2D:
        if t_min not in cache:
            cache[t_min] = dwell_time_2d(
                desired_nm,
                fwhm_mm=fwhm_mm,
                peak_rate_nm_s=peak_rate_nm_s,
                method=method,
                min_dwell_s=t_min,
                **dwell_options,
            )
        return cache[t_min]

    def row(process, v, a, rms_nm, pv_nm, time_s, t_min):
        return {
            "surface": surface,
            "process": process,
            "method": method,
            "stage_v_max_mm_s": v,
            "stage_a_max_mm_s2": a,
            "rms_ca_nm": rms_nm,
            "pv_ca_nm": pv_nm,
            "process_time_min": time_s / 60.0,
            "min_dwell_s": t_min,
        }

    rows = []
    if include_ideal:
        ideal = solve(0.0)
        rows.append(
            row(
                "conventional, ideal dwell",
                math.inf,
                math.inf,
                ideal.rms_ca_nm,
                ideal.pv_ca_nm,
                ideal.total_dwell_s,
                0.0,
            )
        )
    process = "conventional, raster" + (" (shuttered)" if shutter else "")
    dp = dwell_options.get("dwell_pitch_mm")
    pitch = DWELL_PITCH_PER_FWHM * fwhm_mm if dp is None else float(np.ravel(dp)[0])
    for lim in stages:
        per_stage = []
        for fl in floors:
            t_min = max(pitch / lim.v_max_mm_s, fl)
            real = realise_raster(solve(t_min), lim, shutter=shutter)
            per_stage.append(
                row(
                    process,
                    lim.v_max_mm_s,
                    lim.a_max_mm_s2,
                    real.rms_ca_nm,
                    real.pv_ca_nm,
                    real.process_time_s,
                    t_min,
                )
            )
        if select == "best":
            per_stage = [min(per_stage, key=lambda r: (r["rms_ca_nm"], r["process_time_min"]))]
        elif select == "pareto":
            # Non-dominated floors: none other is both faster and better (by time).
            per_stage.sort(key=lambda r: (r["process_time_min"], r["rms_ca_nm"]))
            front, best_rms = [], math.inf
            for r in per_stage:
                if r["rms_ca_nm"] < best_rms:
                    front.append(r)
                    best_rms = r["rms_ca_nm"]
            per_stage = front
        rows.extend(per_stage)
    return rows


# --------------------------------------------------------------------------- test maps


def rough_strip(
    size_mm: tuple[float, float],
    pitch_mm: float,
    rms_nm: float,
    corr_length_mm: float,
    seed: int,
) -> xr.DataArray:
    """Rectangular random rough surface (nm), a crop of
    :func:`vsibf.maps.surface.random_rough_surface`.

    The square RSG field (Gaussian statistics, Gaussian autocorrelation of length
    ``corr_length_mm``) is generated with side ``2 max(size)`` at ``pitch_mm`` and its
    centre ``round(size/pitch)`` cells are kept: twice the strip's length, so the FFT's
    periodic wrap does not correlate the strip's ends.  The crop is then set to zero
    mean and exactly ``rms_nm``.  The strip measures ``round(size/pitch) * pitch`` (within
    half a cell of ``size_mm``); coordinates are cell centres from 0, mm.
    """
    if len(size_mm) != 2:
        raise ValueError(f"size_mm must be a pair (x1, x2) in mm, got {size_mm!r}")
    l1 = _real("size_mm[0]", size_mm[0], lo=0, lo_open=True)
    l2 = _real("size_mm[1]", size_mm[1], lo=0, lo_open=True)
    h = _real("pitch_mm", pitch_mm, lo=0, lo_open=True)
    n1, n2 = round(l1 / h), round(l2 / h)
    if min(n1, n2) < 3:
        raise ValueError(f"pitch_mm={h!r} leaves fewer than 3 cells across size_mm={size_mm!r}")
    nb = 2 * max(n1, n2)
    big = random_rough_surface(nb, nb * h, 1.0, corr_length_mm, seed)
    i0, j0 = (nb - n1) // 2, (nb - n2) // 2
    v = big.values[i0 : i0 + n1, j0 : j0 + n2]
    rms_nm = _real("rms_nm", rms_nm, lo=0, lo_open=True)
    v = (v - v.mean()) / v.std() * rms_nm
    attrs = {
        "long_name": "surface height",
        "rms_nm": rms_nm,
        "corr_length_mm": float(corr_length_mm),
        "seed": int(seed),
        "construction": f"centre crop of a {nb}x{nb} RSG field (vsibf.maps.surface)",
    }
    return make_map(
        v, (np.arange(n1) + 0.5) * h, (np.arange(n2) + 0.5) * h, "height_nm", "nm", attrs
    )
