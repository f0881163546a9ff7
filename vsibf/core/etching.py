"""Integral etching time (paper eq. 4) and the beam scanning velocity (eq. 6).

``T_etch(s) = integral over t of B_n(s; t) dt`` (s), with ``B_n`` the normalized 1-D
removal function.  The removal is ``R(s) = r_etch_max * T_etch(s)`` (eq. 5).

Quadrature
----------
The trajectory ``(t, center(t), phi1(t))`` is taken as piecewise linear between its
samples.  Intervals in which the beam moves or changes size by more than
``max_step_fwhm`` of its current FWHM are subdivided, and the integral over t is the
trapezoid rule on the refined nodes.  For a Gaussian integrand the trapezoid rule is
spectrally accurate (relative error ``~2 exp(-2 pi^2 sigma^2/h^2)``, i.e. below 1e-6
for node spacings up to half a FWHM), so a modest number of nodes reproduces the
analytic plateau to machine precision.  Each node only touches the positions within
``cutoff_fwhm`` FWHMs of the beam centre, where ``exp`` has not underflowed to
irrelevance (``exp(-4 ln2 * 3**2) = 1.5e-11``); nodes are processed in blocks sorted
by centre, so the cost grows linearly with the line length.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .kernels import even_spacing, gaussian_window_sum
from .removal import FOUR_LN2, GAUSS_AREA_PER_FWHM, check_apertures
from .validation import as_float_array, check_increasing, check_same_length, check_scalar

#: Gaussians are summed within this many FWHMs of their centre (beyond: below 1e-10 of the
#: peak); the default of every etching-time sum, of a line's forward model and of the
#: conventional (fixed-spot) kernels (:mod:`vsibf.conventional`).
DEFAULT_CUTOFF_FWHM = 3.0


def plateau_etching_time(phi1_mm: float, phi2_mm: float, phi0_mm: float, v_mm_s: float) -> float:
    """Etching time (s) far from the ends of a constant-aperture, constant-speed pass.

    ``T = phi1*phi2/phi0**2 * 1.0645*phi1 / v``.
    """
    for name, val in (("phi1_mm", phi1_mm), ("phi2_mm", phi2_mm), ("phi0_mm", phi0_mm)):
        check_scalar(name, val, lo=0, lo_open=True)
    check_scalar("v_mm_s", v_mm_s, lo=0, lo_open=True)
    return phi1_mm * phi2_mm / phi0_mm**2 * GAUSS_AREA_PER_FWHM * phi1_mm / v_mm_s


#: Most quadrature nodes one etching-time evaluation may ask for (~0.5 GB of work arrays).
MAX_NODES = 20_000_000


def _refine(t: np.ndarray, c: np.ndarray, p: np.ndarray, max_step: float):
    """Subdivide intervals so that no node moves more than ``max_step`` FWHM.

    One subdivision factor for all intervals when that stays within :data:`MAX_NODES`:
    the trapezoid rule is spectrally accurate on uniform nodes, and changes of node
    spacing would cost that.  Otherwise (one coarse interval among many fine ones) each
    interval gets its own factor, which keeps the node count to what the motion needs at
    the price of a second-order error where the spacing changes; a request that even then
    exceeds :data:`MAX_NODES` is refused before any work.
    """
    if t.size < 2:
        return t, c, p
    pmin = np.minimum(p[:-1], p[1:])
    ratio = np.maximum(np.abs(np.diff(c)), np.abs(np.diff(p))) / pmin
    need = np.maximum(1, np.ceil(ratio / max_step - 1e-9)).astype(np.int64)
    n = int(need.max())
    if n == 1:
        return t, c, p
    if n * (t.size - 1) + 1 <= MAX_NODES:
        n_sub = np.full(t.size - 1, n, dtype=np.int64)
    elif int(need.sum()) + 1 <= MAX_NODES:
        n_sub = need
    else:
        i = int(np.argmax(need))
        raise ValueError(
            f"the trajectory moves too far between samples: resolving it to max_step_fwhm="
            f"{max_step:g} needs {int(need.sum()) + 1:.3g} quadrature nodes (at most "
            f"{MAX_NODES:.0e}); interval {i} (t={t[i]!r}..{t[i + 1]!r} s) alone moves "
            f"{ratio[i]:.3g} FWHM.  Sample the trajectory more finely where it moves, or "
            "coarsen max_step_fwhm"
        )
    # Fractional positions inside each interval: 0, 1/n, ..., (n-1)/n, then the last node.
    idx = np.repeat(np.arange(t.size - 1), n_sub)
    first = np.cumsum(n_sub) - n_sub
    frac = (np.arange(idx.size) - np.repeat(first, n_sub)) / np.repeat(n_sub, n_sub)

    def lerp(a):
        return np.concatenate([a[idx] + frac * (a[idx + 1] - a[idx]), a[-1:]])

    return lerp(t), lerp(c), lerp(p)


def _endpoint_correction(s, t, c, p, phi2, phi0) -> np.ndarray:
    """Euler-Maclaurin term ``h^2/12 (f'(t_end) - f'(t_start))`` of the trapezoid rule.

    It matters where the beam starts or stops over the evaluated positions (the
    integrand is cut off there); elsewhere it is ~0.  Derivatives use the end
    intervals' (linear) velocities of centre and aperture.
    """
    out = np.zeros(s.size)
    for k, j, sign in ((0, 1, -1.0), (t.size - 1, t.size - 2, 1.0)):
        h = t[j] - t[k]  # signed: +h at the start, -h at the end
        dc, dp = (c[j] - c[k]) / h, (p[j] - p[k]) / h
        x = s - c[k]
        g = np.exp(-FOUR_LN2 * (x / p[k]) ** 2)
        # f = p g phi2/phi0^2; df/dt = phi2/phi0^2 * g * [dp (1 + 2 K x^2/p^2) + 2 K x dc / p]
        df = (
            phi2
            / phi0**2
            * g
            * (dp * (1 + 2 * FOUR_LN2 * x * x / p[k] ** 2) + 2 * FOUR_LN2 * x * dc / p[k])
        )
        out += sign * (h * h / 12.0) * df
    return out


def gaussian_track_sum(
    s_sorted: np.ndarray,
    centers: np.ndarray,
    fwhm: np.ndarray,
    weights: np.ndarray,
    cutoff_fwhm: float = DEFAULT_CUTOFF_FWHM,
) -> np.ndarray:
    """``sum_k weights[k] * exp(-4 ln2 ((s - centers[k])/fwhm[k])**2)`` on sorted ``s``.

    Banded: each node contributes within ``cutoff_fwhm`` of its own FWHM (mm).  Summed by
    the compiled kernel :func:`vsibf.core.kernels.gaussian_window_sum`, node by node (no
    (node, position) matrix, so memory stays that of ``s``).  This is the kernel of every
    etching-time evaluation (1-D lines, 2-D maps).
    """
    out = np.zeros(s_sorted.size)
    if centers.size == 0 or s_sorted.size == 0:
        return out
    j0, vals = gaussian_window_sum(
        np.ascontiguousarray(s_sorted, dtype=float),
        np.ascontiguousarray(centers, dtype=float),
        np.ascontiguousarray(fwhm, dtype=float),
        np.ascontiguousarray(weights, dtype=float),
        float(cutoff_fwhm),
        FOUR_LN2,
        even_spacing(s_sorted),
    )
    out[j0 : j0 + vals.size] = vals
    return out


def etching_time(
    s: ArrayLike,
    t: ArrayLike,
    center: ArrayLike,
    phi1: ArrayLike,
    *,
    phi2: float,
    phi0: float,
    cutoff_fwhm: float = DEFAULT_CUTOFF_FWHM,
    max_step_fwhm: float = 0.35,
) -> np.ndarray:
    """Integral etching time ``T_etch(s)`` (s) of a sampled trajectory (paper eq. 4).

    Parameters
    ----------
    s : array_like
        1-D positions (mm) at which to evaluate; any order.
    t : array_like
        Strictly increasing sample times (s) of the trajectory.
    center : array_like
        Beam centre ``s1(t)`` (mm) at each time, same length as ``t``.
    phi1 : array_like
        Variable aperture (mm) at each time, same length as ``t`` (or a scalar),
        ``0 < phi1 <= phi0``.
    phi2 : float
        Fixed transverse aperture, mm.
    phi0 : float
        Largest aperture, mm.
    cutoff_fwhm : float
        Kernel truncation radius in FWHMs (default 3: neglected tail < 1e-11).
    max_step_fwhm : float
        Largest beam motion between quadrature nodes, in FWHMs; coarser samples are
        refined by linear interpolation of the trajectory.

    Returns
    -------
    numpy.ndarray
        Etching time at each ``s``, seconds (same shape and order as ``s``).
    """
    s_arr = as_float_array("s", s, ndim=1)
    t_arr = as_float_array("t", t, ndim=1)
    c_arr = as_float_array("center", center, ndim=1)
    p_arr = as_float_array("phi1", phi1)
    if p_arr.ndim == 0:
        p_arr = np.full(t_arr.shape, float(p_arr))
    elif p_arr.ndim != 1:
        raise ValueError(f"phi1 must be a scalar or 1-D array, got shape {p_arr.shape}")
    check_same_length(t=t_arr, center=c_arr, phi1=p_arr)
    if t_arr.size < 2:
        raise ValueError(f"t must hold at least 2 samples, got {t_arr.size}")
    check_increasing("t", t_arr)
    check_apertures(
        p_arr,
        check_scalar("phi2", phi2, lo=0, lo_open=True),
        check_scalar("phi0", phi0, lo=0, lo_open=True),
    )
    check_scalar("cutoff_fwhm", cutoff_fwhm, lo=1.0)
    check_scalar("max_step_fwhm", max_step_fwhm, lo=0, hi=1.0, lo_open=True)

    tt, cc, pp = _refine(t_arr, c_arr, p_arr, max_step_fwhm)
    dt = np.diff(tt)
    w_t = np.zeros(tt.size)
    w_t[:-1] += dt / 2
    w_t[1:] += dt / 2
    weights = w_t * pp * phi2 / phi0**2

    order = np.argsort(s_arr, kind="stable")
    s_sorted = s_arr[order]
    vals = gaussian_track_sum(s_sorted, cc, pp, weights, cutoff_fwhm)
    vals -= _endpoint_correction(s_sorted, tt, cc, pp, phi2, phi0)
    out = np.empty_like(vals)
    out[order] = vals
    return out


def beam_scanning_velocity(
    target_etching_time_s: ArrayLike, phi2: float, phi0: float, r: float = 1.0
) -> float:
    """Initial estimate of the constant beam scanning velocity (mm/s), paper eq. 6.

    ``v_scan = r * (phi2/phi0) * integral exp(-4 ln2 (x/phi0)^2) dx / max(T)
    = r * 1.0645 * phi2 / max(T)``: at ``r = 1`` the largest aperture exactly delivers
    the largest target etching time on a plateau; ``r < 1`` leaves headroom.

    Parameters
    ----------
    target_etching_time_s : array_like
        Target etching times, s; the maximum must be > 0.
    phi2, phi0 : float
        Transverse and largest aperture, mm.
    r : float
        Empirical factor in ``(0, 1]`` (paper default 1, Table 1 uses 0.9).
    """
    T = as_float_array("target_etching_time_s", target_etching_time_s)
    if T.size == 0 or np.max(T) <= 0:
        raise ValueError(
            "target_etching_time_s must have a positive maximum, got "
            f"max={float(np.max(T)) if T.size else 'empty'}"
        )
    if np.min(T) < 0:
        raise ValueError(
            f"target_etching_time_s must be >= 0 (etching cannot deposit), got min={T.min()!r} s"
        )
    phi0 = check_scalar("phi0", phi0, lo=0, lo_open=True)
    p2 = check_scalar("phi2", phi2, lo=0, lo_open=True)
    if p2 > phi0:
        raise ValueError(f"phi2 must not exceed phi0={phi0!r} mm, got {phi2!r}")
    r = check_scalar("r", r, lo=0, hi=1.0, lo_open=True)
    gauss_area = GAUSS_AREA_PER_FWHM * phi0  # integral of exp(-4 ln2 (x/phi0)^2) dx
    return r * (p2 / phi0) * gauss_area / float(np.max(T))
