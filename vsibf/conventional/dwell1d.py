"""Conventional 1-D IBF baseline: fixed Gaussian spot, variable velocity.

The removal of a fixed spot that dwells ``t_j`` (s) at dwell point ``s_j`` (mm) is the
discrete convolution ``R(s) = r_etch_max * sum_j t_j B_n(s - s_j)`` (nm), with ``B_n``
the normalized removal function of :mod:`vsibf.core.removal` at ``phi1 = phi2 = fwhm``
(peak ``fwhm**2/phi0**2``).  Computing the dwell times is an ill-posed
deconvolution; two classic solvers are provided:

* :func:`richardson_lucy_dwell` -- Richardson-Lucy / Bayesian iteration (Matlab
  ``deconvlucy``'s basic step; Jiao et al., Appl. Opt. 48, 4090, 2009);
* :func:`inverse_filter_dwell` -- thresholded inverse filter with the RIFTA piston
  loop (Wang et al., Sci. Rep. 10, 8135, 2020), 1-D.

Both work on a dwell grid that extends the clear aperture (CA, where the target is
given) by the removal function's radius on each side, so the CA edges can be reached.

A dwell map is then turned into machine motion (:func:`plan_motion`): the beam crosses
the pixel of dwell point ``j`` at ``v_j = pitch / t_j``; a stage's velocity and
acceleration limits (:class:`StageLimits`) are enforced by clipping and a forward /
backward pass (the realised speed never exceeds the commanded one), and what the
realised motion removes is computed with :func:`vsibf.core.etching.etching_time`.  The
difference to the ideal dwell model is the error of the "approximate conversion from
dwell times to dwell velocities" that the paper criticises.

Units: positions mm, dwell time per dwell point s, removal nm, etch rate nm/s,
velocity mm/s, acceleration mm/s^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

from ..core.etching import DEFAULT_CUTOFF_FWHM, etching_time
from ..core.motion import trapezoid_distance, trapezoid_phases, trapezoid_time_s
from ..core.removal import SIGMA_PER_FWHM, normalized_removal_1d
from ..core.validation import (
    as_float_array,
    check_choice,
    check_increasing,
    check_int,
    check_same_length,
    check_scalar,
)
from ..maps.metrics import rms

#: Knot intervals shorter than this fraction of the pitch are round-off (zero length).
_TINY_REL = 1e-9
#: Default removal-function radius (dwell-grid extension), in FWHM: ``3 sigma``.
RADIUS_FWHM = 3.0 * SIGMA_PER_FWHM


# --------------------------------------------------------------------------- kernel


def gaussian_kernel(
    pitch_mm: float, fwhm_mm: float, phi0_mm: float, cutoff_fwhm: float = DEFAULT_CUTOFF_FWHM
) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-spot normalized removal function sampled on a centred, odd-length grid.

    Parameters
    ----------
    pitch_mm : float
        Grid spacing, mm.
    fwhm_mm : float
        Spot FWHM (``phi1 = phi2``), mm, ``<= phi0_mm``.
    phi0_mm : float
        Largest aperture (normalisation of :func:`vsibf.core.removal.normalized_removal_1d`), mm.
    cutoff_fwhm : float
        Half-width of the kernel in FWHMs (3: the neglected tail is < 1e-11 of the peak,
        the same truncation as :func:`vsibf.core.etching.etching_time`).

    Returns
    -------
    offsets_mm, kernel : numpy.ndarray
        Offsets ``-m*pitch .. m*pitch`` (mm) and ``B_n`` there (dimensionless); the
        peak is the middle element, so ``numpy.convolve`` with it is centred.
    """
    pitch = check_scalar("pitch_mm", pitch_mm, lo=0, lo_open=True)
    fwhm = check_scalar("fwhm_mm", fwhm_mm, lo=0, lo_open=True)
    phi0 = check_scalar("phi0_mm", phi0_mm, lo=0, lo_open=True)
    cut = check_scalar("cutoff_fwhm", cutoff_fwhm, lo=1.0)
    m = int(math.ceil(cut * fwhm / pitch))
    offsets = np.arange(-m, m + 1) * pitch
    return offsets, normalized_removal_1d(offsets, 0.0, fwhm, fwhm, phi0)


def _conv_same(x: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Linear convolution cropped to ``x``'s support, centred on the kernel's middle.

    ``numpy.convolve(mode="same")`` returns ``max(len(x), len(kernel))`` samples, which
    is wrong for kernels longer than the signal; the full product is cropped instead.
    Direct (not FFT) convolution keeps a non-negative product non-negative, which the
    Richardson-Lucy ratio needs.
    """
    m = (kernel.size - 1) // 2
    return np.convolve(x, kernel, mode="full")[m : m + x.size]


def convolve_dwell(dwell_s: ArrayLike, kernel: ArrayLike) -> np.ndarray:
    """Etching time (s) on the dwell grid of dwell times ``dwell_s`` (s): ``b (x) t``.

    ``kernel`` must have odd length with its peak in the middle (:func:`gaussian_kernel`).
    """
    t = as_float_array("dwell_s", dwell_s, ndim=1)
    b = as_float_array("kernel", kernel, ndim=1)
    if b.size % 2 != 1:
        raise ValueError(f"kernel must have odd length (centred), got length {b.size}")
    return _conv_same(t, b)


# ----------------------------------------------------------------------- dwell grid


def _check_line(
    s_mm: ArrayLike,
    values: ArrayLike,
    s_name: str = "s_mm",
    values_name: str = "target_removal_nm",
) -> tuple[np.ndarray, np.ndarray, float]:
    """A uniform, increasing grid and one value per point; errors name the caller's parameters."""
    s = as_float_array(s_name, s_mm, ndim=1)
    z = as_float_array(values_name, values, ndim=1)
    check_same_length(**{s_name: s, values_name: z})
    if s.size < 3:
        raise ValueError(f"{s_name} must hold at least 3 points, got {s.size}")
    check_increasing(s_name, s)
    d = np.diff(s)
    pitch = float(np.mean(d))
    if np.max(np.abs(d - pitch)) > 1e-6 * pitch:
        raise ValueError(
            f"{s_name} must be uniformly spaced (dwell grid), got spacings from {d.min()!r} to "
            f"{d.max()!r} mm"
        )
    return s, z, pitch


def dwell_grid(s_mm: ArrayLike, extension_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Dwell grid: the uniform CA grid ``s_mm`` extended by ``extension_mm`` on each side.

    Returns
    -------
    s_dwell_mm : numpy.ndarray
        Dwell point positions, mm (same pitch as ``s_mm``, which it contains exactly).
    in_ca : numpy.ndarray of bool
        True at the points of ``s_mm`` (the clear aperture).
    """
    s, _, pitch = _check_line(s_mm, np.zeros(np.size(s_mm)))
    ext = check_scalar("extension_mm", extension_mm, lo=0)
    n = int(math.ceil(ext / pitch - 1e-9))
    left = s[0] - pitch * np.arange(n, 0, -1)
    right = s[-1] + pitch * np.arange(1, n + 1)
    in_ca = np.concatenate([np.zeros(n, bool), np.ones(s.size, bool), np.zeros(n, bool)])
    return np.concatenate([left, s, right]), in_ca


@dataclass(frozen=True)
class DwellSolution:
    """Dwell times of a fixed spot on a dwell grid, and what they remove.

    Attributes
    ----------
    s_mm : numpy.ndarray
        Dwell grid (mm): the CA extended by ``extension_mm`` on each side.
    dwell_s : numpy.ndarray
        Dwell time per dwell point, s, ``>= 0``.
    in_ca : numpy.ndarray of bool
        Dwell points inside the clear aperture.
    target_removal_nm : numpy.ndarray
        Target removal on the CA (without piston), nm.
    piston_nm : float
        Uniform removal added to the target so that it is reachable with ``t >= 0``, nm.
    removal_nm : numpy.ndarray
        Removal of the discrete dwell model ``r_etch * b (x) t`` on the dwell grid, nm.
    fwhm_mm, phi0_mm, r_etch_max_nm_s : float
        Spot FWHM (mm), normalising aperture (mm), peak etch rate (nm/s).
    method : str
        ``"richardson_lucy"`` or ``"inverse_filter"``.
    n_iter : int
        Iterations performed (RL iterations, or RIFTA piston iterations).
    history_rms_nm : numpy.ndarray
        CA residual RMS (piston removed, nm) after each iteration.
    info : dict
        Solver details (e.g. the inverse filter's ``gamma``, the stopping reason).
    """

    s_mm: np.ndarray
    dwell_s: np.ndarray
    in_ca: np.ndarray
    target_removal_nm: np.ndarray
    piston_nm: float
    removal_nm: np.ndarray
    fwhm_mm: float
    phi0_mm: float
    r_etch_max_nm_s: float
    method: str
    n_iter: int
    history_rms_nm: np.ndarray
    info: dict = field(default_factory=dict)

    @property
    def pitch_mm(self) -> float:
        """Dwell-grid spacing, mm."""
        return float(self.s_mm[1] - self.s_mm[0])

    @property
    def s_ca_mm(self) -> np.ndarray:
        """Clear-aperture positions, mm."""
        return self.s_mm[self.in_ca]

    @property
    def removal_ca_nm(self) -> np.ndarray:
        """Removal of the dwell model on the CA, nm."""
        return self.removal_nm[self.in_ca]

    @property
    def residual_ca_nm(self) -> np.ndarray:
        """Achieved minus (target + piston) on the CA, nm."""
        return self.removal_ca_nm - (self.target_removal_nm + self.piston_nm)

    @property
    def residual_rms_nm(self) -> float:
        """RMS of the CA residual about its mean (a piston is no figure error), nm."""
        return rms(self.residual_ca_nm)

    @property
    def total_dwell_s(self) -> float:
        """Sum of the dwell times, s (the process time of the ideal dwell model)."""
        return float(np.sum(self.dwell_s))


def _prepare(
    s_mm, target_removal_nm, fwhm_mm, phi0_mm, r_etch_max_nm_s, piston_nm, extension_mm, cutoff_fwhm
):
    s, z, pitch = _check_line(s_mm, target_removal_nm)
    fwhm = check_scalar("fwhm_mm", fwhm_mm, lo=0, lo_open=True)
    phi0 = check_scalar("phi0_mm", phi0_mm, lo=0, lo_open=True)
    if fwhm > phi0 * (1 + 1e-12):
        raise ValueError(f"fwhm_mm must not exceed phi0_mm={phi0!r} mm, got {fwhm!r}")
    rate = check_scalar("r_etch_max_nm_s", r_etch_max_nm_s, lo=0, lo_open=True)
    piston = check_scalar("piston_nm", piston_nm, lo=0)
    ext = (
        RADIUS_FWHM * fwhm
        if extension_mm is None
        else check_scalar("extension_mm", extension_mm, lo=0)
    )
    if pitch > 0.5 * fwhm:
        raise ValueError(
            f"the pitch of s_mm must be <= fwhm_mm/2 = {fwhm / 2!r} mm, got {pitch!r} mm"
        )
    s_d, in_ca = dwell_grid(s, ext)
    _, kernel = gaussian_kernel(pitch, fwhm, phi0, cutoff_fwhm)
    return s, z, pitch, fwhm, phi0, rate, piston, s_d, in_ca, kernel


def _extend_edges(values_ca: np.ndarray, in_ca: np.ndarray) -> np.ndarray:
    """Values on the dwell grid: the CA values, continued by the edge values outside."""
    idx = np.flatnonzero(in_ca)
    return np.interp(np.arange(in_ca.size), idx, values_ca)


# ------------------------------------------------------------------ Richardson-Lucy


def richardson_lucy_dwell(
    s_mm: ArrayLike,
    target_removal_nm: ArrayLike,
    *,
    fwhm_mm: float,
    phi0_mm: float,
    r_etch_max_nm_s: float = 1.0,
    n_iter: int = 500,
    stop: str = "fixed",
    rtol: float = 1e-4,
    piston_nm: float = 0.0,
    extension_mm: float | None = None,
    cutoff_fwhm: float = DEFAULT_CUTOFF_FWHM,
) -> DwellSolution:
    """Dwell times of a fixed Gaussian spot by Richardson-Lucy deconvolution.

    The iteration (Jiao et al. 2009; ``deconvlucy`` without acceleration) is
    ``t_{k+1} = t_k * [b_flipped (x) (w z / (b (x) t_k))] / (b_flipped (x) w)`` with
    ``w`` the CA indicator (the target is only given there).  For dwell points whose
    kernel lies inside the CA the denominator is ``sum(b)``, the textbook form; the
    masked form keeps removal volume on the CA exactly:
    ``sum_CA(b (x) t_k) = sum_CA(z)`` after every iteration.  ``t_0`` is the target,
    continued by its edge values, divided by ``sum(b)``.  The update is multiplicative,
    so ``t`` stays non-negative.  Dwell points whose kernel does not reach the CA (an
    ``extension_mm`` longer than the kernel's ``cutoff_fwhm`` radius) get 0 s.

    Parameters
    ----------
    s_mm : array_like
        Clear-aperture positions, uniform grid, mm (pitch <= fwhm/2).
    target_removal_nm : array_like
        Target removal on ``s_mm``, nm; ``target + piston_nm`` must be >= 0 and not all 0.
    fwhm_mm : float
        Spot FWHM, mm (the removal function is ``B_n`` with ``phi1 = phi2 = fwhm_mm``).
    phi0_mm : float
        Largest aperture, mm (normalisation of ``B_n``).
    r_etch_max_nm_s : float
        Peak etch rate of the unobstructed beam, nm/s.
    n_iter : int
        Largest number of iterations (``stop="fixed"``: exactly this many).
    stop : {"fixed", "plateau"}
        Stopping rule: ``"fixed"`` runs ``n_iter`` iterations; ``"plateau"`` stops when
        an iteration improves the CA residual RMS by less than ``rtol`` (relative) and
        returns the best iterate.
    rtol : float
        Relative improvement threshold of ``stop="plateau"``.
    piston_nm : float
        Uniform removal (nm, >= 0) added to the target to make it reachable.
    extension_mm : float, optional
        Dwell-grid extension beyond the CA on each side, mm (default: the removal
        function's radius ``3 sigma = 1.27 fwhm``).
    cutoff_fwhm : float
        Kernel truncation, FWHMs.

    Returns
    -------
    DwellSolution
    """
    s, z, pitch, fwhm, phi0, rate, piston, s_d, in_ca, kernel = _prepare(
        s_mm,
        target_removal_nm,
        fwhm_mm,
        phi0_mm,
        r_etch_max_nm_s,
        piston_nm,
        extension_mm,
        cutoff_fwhm,
    )
    n_iter = check_int("n_iter", n_iter, lo=1)
    check_choice("stop", stop, ("fixed", "plateau"))
    rtol = check_scalar("rtol", rtol, lo=0, hi=1)
    zp = z + piston
    if np.any(zp < 0) or not np.any(zp > 0):
        raise ValueError(
            f"target_removal_nm + piston_nm must be >= 0 and not all zero for Richardson-Lucy; "
            f"got min(target) = {float(z.min())!r} nm with piston_nm = {piston!r} nm "
            f"(use piston_nm >= {max(0.0, -float(z.min()))!r})"
        )
    # Work in etching time (s): T = z / r_etch, T ~ b (x) t.
    T_ca = zp / rate
    w = in_ca.astype(float)
    T_w = np.zeros(s_d.size)
    T_w[in_ca] = T_ca
    b_flip = kernel[::-1]
    norm = _conv_same(w, b_flip)
    # Dwell points farther from the CA than the kernel's reach (a long extension_mm) see
    # no target: the update there would be 0/0.  They cannot change the CA's removal, so
    # their dwell is 0 (issue 10, item 7).
    reach = norm > 0
    safe_norm = np.where(reach, norm, 1.0)
    t = np.where(reach, _extend_edges(T_ca, in_ca) / kernel.sum(), 0.0)
    history: list[float] = []
    best_t, best_rms, reason = t, math.inf, "n_iter reached"
    for _ in range(n_iter):
        est = _conv_same(t, kernel)
        # Where the estimate is 0 the target there is 0 too (z >= 0, t > 0 nearby):
        # the ratio's limit is taken as 0, not NaN.
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(est > 0, T_w / est, 0.0)
        t = np.where(reach, t * _conv_same(ratio, b_flip) / safe_norm, 0.0)
        res = rate * (_conv_same(t, kernel)[in_ca] - T_ca)
        r_k = rms(res)
        history.append(r_k)
        if r_k < best_rms:
            improved = best_rms - r_k
            prev_best = best_rms
            best_t, best_rms = t, r_k
            if stop == "plateau" and math.isfinite(prev_best) and improved < rtol * prev_best:
                reason = f"relative improvement {improved / prev_best:.3g} < rtol"
                break
        elif stop == "plateau":
            reason = "residual RMS increased"
            break
    t_out = best_t if stop == "plateau" else t
    removal = rate * _conv_same(t_out, kernel)
    return DwellSolution(
        s_mm=s_d,
        dwell_s=t_out,
        in_ca=in_ca,
        target_removal_nm=z,
        piston_nm=piston,
        removal_nm=removal,
        fwhm_mm=fwhm,
        phi0_mm=phi0,
        r_etch_max_nm_s=rate,
        method="richardson_lucy",
        n_iter=len(history),
        history_rms_nm=np.asarray(history),
        info={"stop": stop, "reason": reason if stop == "plateau" else "n_iter reached"},
    )


# --------------------------------------------------------- thresholded inverse filter


def _otf(kernel: np.ndarray, n_fft: int) -> np.ndarray:
    """``psf2otf`` in 1-D: the kernel's centre moved to index 0 before the FFT.

    Padding the kernel at the array start instead would shift every dwell time by the
    kernel radius (the pitfall of conventional-ibf.md).
    """
    m = (kernel.size - 1) // 2
    padded = np.zeros(n_fft)
    padded[: kernel.size] = kernel
    return np.fft.rfft(np.roll(padded, -m))


def _inverse_filter(T_d: np.ndarray, otf: np.ndarray, n_pad: int, gamma: float) -> np.ndarray:
    """``max(0, IFFT(H FFT(T)))`` with ``H = 1/B`` where ``|B| gamma > 1``, else ``gamma``."""
    n_fft = 2 * (otf.size - 1)
    x = np.pad(
        T_d, (n_pad, n_fft - T_d.size - n_pad), mode="reflect" if n_pad < T_d.size else "edge"
    )
    mag = np.abs(otf)
    with np.errstate(divide="ignore"):
        H = np.where(mag * gamma > 1.0, 1.0 / np.where(mag > 0, otf, 1.0), gamma)
    t = np.fft.irfft(H * np.fft.rfft(x), n=n_fft)[n_pad : n_pad + T_d.size]
    return np.maximum(t, 0.0)


def inverse_filter_dwell(
    s_mm: ArrayLike,
    target_removal_nm: ArrayLike,
    *,
    fwhm_mm: float,
    phi0_mm: float,
    r_etch_max_nm_s: float = 1.0,
    n_piston_iter: int = 10,
    gamma: float | None = None,
    extension_mm: float | None = None,
    cutoff_fwhm: float = DEFAULT_CUTOFF_FWHM,
) -> DwellSolution:
    """Dwell times by the thresholded inverse filter with the RIFTA piston loop (1-D).

    ``t = max(0, IFFT(H FFT(T)))`` with ``H = 1/B`` where ``|B| gamma > 1``, else
    ``gamma`` (``B`` the kernel's centred transfer function).  ``gamma`` minimises the
    CA residual RMS (bounded 1-D search in ``log gamma`` around Wang et al.'s start
    ``std(T_CA)/std((b (x) t_{gamma=1})_CA)``) unless given.  The outer loop adds the
    piston ``-min(CA residual)`` (the largest over-removal) to the target and repeats, at
    most ``n_piston_iter`` times and only while the CA residual RMS improves (Wang et al.
    2020); the best iterate is returned.
    Outside the CA the target is continued by its edge values; the FFT is padded by
    reflection so that circular wrap-around stays outside the dwell grid.

    Parameters are those of :func:`richardson_lucy_dwell`; ``n_piston_iter`` (>= 1)
    counts the outer iterations, ``gamma`` (> 0) fixes the threshold.
    """
    s, z, pitch, fwhm, phi0, rate, _, s_d, in_ca, kernel = _prepare(
        s_mm, target_removal_nm, fwhm_mm, phi0_mm, r_etch_max_nm_s, 0.0, extension_mm, cutoff_fwhm
    )
    n_piston_iter = check_int("n_piston_iter", n_piston_iter, lo=1)
    if gamma is not None:
        gamma = check_scalar("gamma", gamma, lo=0, lo_open=True)
    n_pad = kernel.size
    n_fft = int(2 ** math.ceil(math.log2(s_d.size + 2 * n_pad)))
    otf = _otf(kernel, n_fft)
    piston = max(0.0, -float(z.min()))
    history, best = [], None
    for _ in range(n_piston_iter):
        T_ca = (z + piston) / rate
        T_d = _extend_edges(T_ca, in_ca)

        def ca_rms(g: float, T_d=T_d, T_ca=T_ca) -> float:
            t = _inverse_filter(T_d, otf, n_pad, g)
            return rms(_conv_same(t, kernel)[in_ca] - T_ca)

        if gamma is None:
            t1 = _inverse_filter(T_d, otf, n_pad, 1.0)
            spread = np.std(_conv_same(t1, kernel)[in_ca])
            g0 = float(np.std(T_ca) / spread) if spread > 0 else 1.0
            g0 = g0 if g0 > 0 else 1.0
            opt = minimize_scalar(
                lambda lg: ca_rms(math.exp(lg)),
                bounds=(math.log(g0) - 8, math.log(g0) + 8),
                method="bounded",
                options={"xatol": 1e-3},
            )
            g = math.exp(opt.x)
        else:
            g = gamma
        t = _inverse_filter(T_d, otf, n_pad, g)
        removal = rate * _conv_same(t, kernel)
        res = removal[in_ca] - (z + piston)
        r_k = rms(res)
        history.append(r_k)
        if best is None or r_k < best[0]:
            best = (r_k, t, removal, piston, g)
        if len(history) > 1 and r_k >= history[-2]:
            break  # the piston stopped helping
        # RIFTA: lift the target by the largest over-removal (-min of target - removal).
        over = float(np.max(res))
        if over <= 0:
            break
        piston += over
    _, t, removal, piston_best, g_best = best
    return DwellSolution(
        s_mm=s_d,
        dwell_s=t,
        in_ca=in_ca,
        target_removal_nm=z,
        piston_nm=piston_best,
        removal_nm=removal,
        fwhm_mm=fwhm,
        phi0_mm=phi0,
        r_etch_max_nm_s=rate,
        method="inverse_filter",
        n_iter=len(history),
        history_rms_nm=np.asarray(history),
        info={"gamma": g_best},
    )


# --------------------------------------------------------------------- machine motion


def _check_limit(name: str, value: float) -> float:
    # inf is allowed here (no limit), unlike check_scalar.
    if isinstance(value, (bool, str, bytes)) or np.ndim(value) != 0:
        raise ValueError(f"{name} must be a real scalar, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real scalar, got {value!r}") from exc
    if not x > 0:
        raise ValueError(f"{name} must be > 0 (math.inf for no limit), got {value!r}")
    return x


@dataclass(frozen=True)
class StageLimits:
    """Velocity and acceleration limits of the stage that moves the fixed spot.

    The paper gives no stage for the conventional process.  The defaults are our
    assumption of a modest, heavy-load IBF linear axis, ``v_max = 20 mm/s`` and
    ``a_max = 2 mm/s^2`` (a 0 -> 20 mm/s ramp takes 10 s and 100 mm).  The dwell map
    of the default Fig. 3 target commands about 5.6 mm/s and 0.6 mm/s^2, so there the
    limit only acts at the speed steps between pixels; the notebook's comparison sweeps
    ``a_max`` over decades, so no conclusion rests on this choice.

    Parameters
    ----------
    v_max_mm_s : float
        Largest speed, mm/s (``math.inf``: none).
    a_max_mm_s2 : float
        Largest acceleration magnitude, mm/s^2 (``math.inf``: none).
    """

    v_max_mm_s: float = 20.0
    a_max_mm_s2: float = 2.0

    def __post_init__(self) -> None:
        _check_limit("v_max_mm_s", self.v_max_mm_s)
        _check_limit("a_max_mm_s2", self.a_max_mm_s2)

    @classmethod
    def unlimited(cls) -> StageLimits:
        """No velocity or acceleration limit (the ideal conversion)."""
        return cls(math.inf, math.inf)


def dwell_to_velocity(dwell_s: ArrayLike, pitch_mm: float) -> np.ndarray:
    """Commanded speed (mm/s) across each dwell pixel: ``pitch / dwell`` (inf at 0 s)."""
    t = as_float_array("dwell_s", dwell_s, ndim=1)
    if np.any(t < 0):
        raise ValueError(f"dwell_s must be >= 0, got min {float(t.min())!r} s")
    pitch = check_scalar("pitch_mm", pitch_mm, lo=0, lo_open=True)
    with np.errstate(divide="ignore"):
        return pitch / t


def commanded_kinematics(dwell_s: ArrayLike, pitch_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Speed per pixel (mm/s) and the acceleration it implies between pixel centres (mm/s^2).

    A step change of speed needs infinite acceleration; the finite measure used here is
    ``(v_{j+1} - v_j) / ((t_j + t_{j+1})/2)``: the speed change over the time between
    the two pixel centres.
    """
    v = dwell_to_velocity(dwell_s, pitch_mm)
    t = np.asarray(dwell_s, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.diff(v) / (0.5 * (t[1:] + t[:-1]))
    return v, a


@dataclass(frozen=True)
class StageMotion:
    """Realised motion of the fixed spot (beam centre) along the line.

    The speed is given at knots ``knot_s_mm`` (four per pixel: left edge, end of the
    ramp-up, start of the ramp-down, right edge); between consecutive knots ``v**2``
    is linear in ``s`` (constant acceleration).  Knots may repeat a position (a speed
    step, which happens only without an acceleration limit).

    Attributes
    ----------
    t_s, center_mm : numpy.ndarray
        Sampled trajectory of the beam centre (s, mm), strictly increasing time.
    knot_s_mm, knot_v_mm_s : numpy.ndarray
        Speed profile knots (mm, mm/s).
    commanded_v_mm_s : numpy.ndarray
        Commanded speed per dwell pixel, ``pitch/dwell`` (mm/s).
    pixel_edges_mm : numpy.ndarray
        Pixel boundaries of the dwell grid, mm.
    limits : StageLimits
    fwhm_mm, phi0_mm : float
        Spot FWHM and normalising aperture, mm.
    """

    t_s: np.ndarray
    center_mm: np.ndarray
    knot_s_mm: np.ndarray
    knot_v_mm_s: np.ndarray
    commanded_v_mm_s: np.ndarray
    pixel_edges_mm: np.ndarray
    limits: StageLimits
    fwhm_mm: float
    phi0_mm: float

    @property
    def phi1_mm(self) -> np.ndarray:
        """Aperture along the scan at each sample (constant: the fixed spot), mm."""
        return np.full(self.t_s.shape, self.fwhm_mm)

    @property
    def phi2_mm(self) -> float:
        """Transverse aperture (the fixed spot is round), mm."""
        return self.fwhm_mm

    @property
    def duration_s(self) -> float:
        """Process time, s."""
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def segment_accel_mm_s2(self) -> np.ndarray:
        """Constant acceleration of each knot interval of non-zero length, mm/s^2."""
        ds = np.diff(self.knot_s_mm)
        keep = ds > _TINY_REL * (self.pixel_edges_mm[1] - self.pixel_edges_mm[0])
        v2 = self.knot_v_mm_s**2
        return np.diff(v2)[keep] / (2 * ds[keep])

    @property
    def v_peak_mm_s(self) -> float:
        """Largest realised speed, mm/s."""
        return float(np.max(self.knot_v_mm_s))

    @property
    def a_peak_mm_s2(self) -> float:
        """Largest realised acceleration magnitude, mm/s^2 (inf for a speed step)."""
        ds = np.diff(self.knot_s_mm)
        # Steps below 1e-6 of the speed are ramps of round-off length (see plan_motion).
        dv = np.abs(np.diff(self.knot_v_mm_s))
        short = ds <= _TINY_REL * (self.pixel_edges_mm[1] - self.pixel_edges_mm[0])
        steps = short & (dv > 1e-6 * self.knot_v_mm_s[1:])
        if np.any(steps):
            return math.inf
        a = self.segment_accel_mm_s2
        return float(np.max(np.abs(a))) if a.size else 0.0

    def etching_time_s(self, s_mm: ArrayLike) -> np.ndarray:
        """Etching time (s) at ``s_mm`` (eq. 4, :func:`vsibf.core.etching.etching_time`)."""
        return etching_time(
            s_mm, self.t_s, self.center_mm, self.fwhm_mm, phi2=self.fwhm_mm, phi0=self.phi0_mm
        )

    def removal_nm(self, s_mm: ArrayLike, r_etch_max_nm_s: float) -> np.ndarray:
        """Removal (nm) at ``s_mm``: ``r_etch_max * T_etch`` (paper eq. 5)."""
        rate = check_scalar("r_etch_max_nm_s", r_etch_max_nm_s, lo=0, lo_open=True)
        return rate * self.etching_time_s(s_mm)


def plan_motion(
    s_dwell_mm: ArrayLike,
    dwell_s: ArrayLike,
    *,
    fwhm_mm: float,
    phi0_mm: float,
    limits: StageLimits = StageLimits(),
    samples_per_segment: int = 4,
) -> StageMotion:
    """Convert dwell times into a stage motion within velocity and acceleration limits.

    Pixel ``j`` (width = pitch, centred on dwell point ``j``) is crossed at the
    commanded speed ``v_j = pitch / t_j`` (a dwell of 0 commands ``v_max``).  The
    realised speed profile is the largest one that stays below the commanded speed
    (clipped to ``v_max``) and changes ``v**2`` by at most ``2 a_max`` per mm
    (time-optimal feed-rate planning): a forward and a backward pass fix the speeds at
    the pixel boundaries, and inside each pixel the stage ramps at ``a_max`` to the
    largest allowed speed, cruises, and ramps to the next boundary speed.  Slowing down
    where the stage cannot follow means dwelling longer, i.e.
    over-removal there; without active limits the motion reproduces the commanded
    speeds exactly.  The stage enters the first and leaves the last pixel at their
    (clipped) commanded speeds: run-in and run-out outside the dwell grid are assumed
    shuttered and are not simulated.

    Parameters
    ----------
    s_dwell_mm : array_like
        Uniform dwell grid, mm (e.g. :attr:`DwellSolution.s_mm`).
    dwell_s : array_like
        Dwell time per dwell point, s, >= 0.
    fwhm_mm, phi0_mm : float
        Spot FWHM and normalising aperture, mm (for the removal).
    limits : StageLimits
        Stage limits (``StageLimits.unlimited()`` for the ideal conversion).
    samples_per_segment : int
        Trajectory samples per knot interval (the position is quadratic in time there;
        :func:`vsibf.core.etching.etching_time` interpolates linearly between samples).

    Returns
    -------
    StageMotion
    """
    s, t_dw, pitch = _check_line(s_dwell_mm, dwell_s, "s_dwell_mm", "dwell_s")
    if np.any(t_dw < 0):
        raise ValueError(f"dwell_s must be >= 0, got min {float(t_dw.min())!r} s")
    fwhm = check_scalar("fwhm_mm", fwhm_mm, lo=0, lo_open=True)
    phi0 = check_scalar("phi0_mm", phi0_mm, lo=0, lo_open=True)
    if fwhm > phi0 * (1 + 1e-12):
        raise ValueError(f"fwhm_mm must not exceed phi0_mm={phi0!r} mm, got {fwhm!r}")
    if not isinstance(limits, StageLimits):
        raise ValueError(f"limits must be a StageLimits, got {limits!r}")
    n_sub = check_int("samples_per_segment", samples_per_segment, lo=1)
    v_cmd = dwell_to_velocity(t_dw, pitch)
    cap = np.minimum(v_cmd, limits.v_max_mm_s)
    if not np.all(np.isfinite(cap)):
        bad = int(np.flatnonzero(~np.isfinite(cap))[0])
        raise ValueError(
            f"dwell_s[{bad}] = {t_dw[bad]!r} s commands an infinite speed; set a finite "
            f"limits.v_max_mm_s (got {limits.v_max_mm_s!r})"
        )
    edges = np.concatenate([s - pitch / 2, s[-1:] + pitch / 2])
    a_max = limits.a_max_mm_s2
    left = edges[:-1]
    tiny = _TINY_REL * pitch
    frac = np.arange(1, n_sub + 1) / n_sub
    # Speed at the pixel boundaries: below both neighbours' caps, then a forward and a
    # backward pass so that v**2 changes by at most 2 a_max pitch per pixel.
    vb = np.concatenate([cap[:1], np.minimum(cap[:-1], cap[1:]), cap[-1:]])
    if math.isfinite(a_max):
        two_a_p = 2.0 * a_max * pitch
        for i in range(vb.size - 1):
            vb[i + 1] = min(vb[i + 1], math.sqrt(vb[i] * vb[i] + two_a_p))
        for i in range(vb.size - 2, -1, -1):
            vb[i] = min(vb[i], math.sqrt(vb[i + 1] * vb[i + 1] + two_a_p))
        vl, vr = vb[:-1], vb[1:]
        # Inside pixel j the stage accelerates from its left boundary speed, cruises at
        # the largest speed allowed (<= cap_j) and decelerates to the right boundary
        # speed, all at a_max: the middle of a rest-to-rest trapezoid (vsibf.core.motion) of
        # length pitch + (vl^2 + vr^2)/(2 a_max) that enters the pixel after travelling
        # vl^2/(2 a_max) and leaves it vr^2/(2 a_max) before its end.
        u_l = vl * vl / (2.0 * a_max)
        dist = pitch + u_l + vr * vr / (2.0 * a_max)
        peak, t_acc, t_cru, _ = trapezoid_phases(dist, cap, a_max)
        u_knots = np.stack(
            [
                trapezoid_time_s(u_l, dist, cap, a_max),
                t_acc,
                t_acc + t_cru,
                trapezoid_time_s(dist - vr * vr / (2.0 * a_max), dist, cap, a_max),
            ],
            axis=1,
        )
        d_up = trapezoid_distance(t_acc, dist, cap, a_max) - u_l
        d_dn = dist - vr * vr / (2.0 * a_max) - trapezoid_distance(t_acc + t_cru, dist, cap, a_max)
    else:
        # No acceleration limit: each pixel at its cap, speed steps at the boundaries.
        vl = vr = peak = cap
        d_up = d_dn = np.zeros(cap.size)
        u_knots = np.stack([np.zeros(cap.size), np.zeros(cap.size), pitch / cap, pitch / cap], 1)
    # Ramps shorter than round-off (a boundary speed that is already the peak) are
    # snapped to zero length, so the sampled times stay strictly increasing.
    d_up = np.where(d_up < tiny, 0.0, np.clip(d_up, 0.0, pitch))
    d_dn = np.where(d_dn < tiny, 0.0, np.clip(d_dn, 0.0, pitch - d_up))
    # Four knots per pixel: left edge, end of ramp-up, start of ramp-down, right edge.
    knots = np.stack([left, left + d_up, left + pitch - d_dn, left + pitch], axis=1)
    knot_s = knots.ravel()
    v = np.stack([vl, peak, peak, vr], axis=1).ravel()
    # Sample each non-empty knot interval (ramp or cruise) at n_sub times; a speed step or
    # a round-off sliver (position error < 1e-9 pitch) is skipped.
    keep = np.diff(knots, axis=1) > tiny
    dt = np.where(keep, np.maximum(np.diff(u_knots, axis=1), 0.0), 0.0)
    tau = u_knots[:, :3, None] + dt[:, :, None] * frac  # time in the pixel's own profile
    if math.isfinite(a_max):
        pos = left[:, None, None] + (
            trapezoid_distance(tau, dist[:, None, None], cap[:, None, None], a_max)
            - u_l[:, None, None]
        )
    else:
        pos = left[:, None, None] + cap[:, None, None] * tau
    pos[:, :, -1] = knots[:, 1:]
    t_start = np.concatenate([[0.0], np.cumsum(dt.ravel())[:-1]]).reshape(dt.shape)
    t_samp = t_start[:, :, None] + dt[:, :, None] * frac
    ts = np.concatenate([[0.0], t_samp[keep].ravel()])
    cs = np.concatenate([knot_s[:1], pos[keep].ravel()])
    t_arr, c_arr = np.asarray(ts), np.asarray(cs)
    if np.any(np.diff(t_arr) <= 0):
        raise ValueError(
            "dwell_s is so short somewhere that the trajectory's time steps vanish; "
            f"lower limits.v_max_mm_s (got {limits.v_max_mm_s!r})"
        )
    return StageMotion(
        t_s=t_arr,
        center_mm=c_arr,
        knot_s_mm=knot_s,
        knot_v_mm_s=v,
        commanded_v_mm_s=v_cmd,
        pixel_edges_mm=edges,
        limits=limits,
        fwhm_mm=fwhm,
        phi0_mm=phi0,
    )


# ------------------------------------------------------------------ comparison rows


def sinusoid_target_nm(
    s_mm: ArrayLike, mean_nm: float, amplitude_nm: float, period_mm: float, phase_rad: float = 0.0
) -> np.ndarray:
    """Sinusoidal target removal ``mean + amplitude sin(2 pi s/period + phase)`` (nm)."""
    s = as_float_array("s_mm", s_mm, ndim=1)
    mean = check_scalar("mean_nm", mean_nm)
    amp = check_scalar("amplitude_nm", amplitude_nm, lo=0)
    period = check_scalar("period_mm", period_mm, lo=0, lo_open=True)
    phase = check_scalar("phase_rad", phase_rad)
    if amp > mean:
        raise ValueError(f"amplitude_nm must be <= mean_nm={mean!r} (removal >= 0), got {amp!r}")
    return mean + amp * np.sin(2 * np.pi * s / period + phase)


def _residual_stats(achieved_nm: np.ndarray, target_nm: np.ndarray) -> dict:
    res = np.asarray(achieved_nm, float) - np.asarray(target_nm, float)
    return {"residual_rms_nm": rms(res), "residual_rmsd_nm": rms(res, remove_mean=False)}


def program_peaks_mm(program, mm_per_step: float) -> tuple[float, float]:
    """Top cruise speed (mm/s) and ramp (mm/s^2) of a :class:`~vsibf.core.motion.MotorProgram`."""
    moving = [m for m in program.moves if m.distance_steps != 0]
    if not moving:
        return 0.0, 0.0
    v = max(m.v_cruise_steps_s for m in moving)
    a = max(max(m.accel_steps_s2, m.decel_steps_s2) for m in moving)
    return v * mm_per_step, a * mm_per_step


def compare_processes(
    s_mm: ArrayLike,
    target_removal_nm: ArrayLike,
    *,
    dwell: DwellSolution,
    limited: StageMotion,
    unlimited: StageMotion | None = None,
    variable_spot=None,
    r_etch_max_nm_s: float = 1.0,
) -> list[dict]:
    """Rows comparing conventional and variable-spot processes on one target.

    Each row: ``process``, ``residual_rms_nm`` (CA residual RMS about its mean: a
    piston is no figure error), ``residual_rmsd_nm`` (no piston removed),
    ``process_time_s``, ``moving_axis`` and its largest commanded speed and
    acceleration (``v_peak_mm_s``, ``a_peak_mm_s2``) with the limits
    (``v_limit_mm_s``, ``a_limit_mm_s2``).  For the ideal dwell model the speed is
    ``pitch/dwell`` and the acceleration the speed change between pixel centres (see
    :func:`commanded_kinematics`); for a realised motion they are its own peaks.

    Parameters
    ----------
    s_mm, target_removal_nm : array_like
        Clear aperture (mm) and target removal there (nm), equal to the dwell solution's.
    dwell : DwellSolution
        The dwell map (its discrete model is the "ideal" row).
    limited : StageMotion
        The dwell map's motion within the stage limits (the "realised" row).
    unlimited : StageMotion, optional
        The same without limits (isolates the conversion's own quadrature error).
    variable_spot : optional
        A :class:`vsibf.line.solve.LineTrajectory` on the same ``s_mm`` (its
        ``etching_time_s``, ``duration_s``, ``program`` and ``limits`` are used).
    r_etch_max_nm_s : float
        Peak etch rate, nm/s.
    """
    s = as_float_array("s_mm", s_mm, ndim=1)
    z = as_float_array("target_removal_nm", target_removal_nm, ndim=1)
    check_same_length(s_mm=s, target_removal_nm=z)
    rate = check_scalar("r_etch_max_nm_s", r_etch_max_nm_s, lo=0, lo_open=True)
    if dwell.s_ca_mm.size != s.size or not np.allclose(dwell.s_ca_mm, s):
        raise ValueError("dwell must be solved on s_mm (its clear aperture differs from s_mm)")
    v_cmd, a_cmd = commanded_kinematics(dwell.dwell_s, dwell.pitch_mm)
    lim = limited.limits
    stage = "stage (beam centre)"
    rows = [
        {
            "process": f"{dwell.method} dwell (ideal)",
            **_residual_stats(dwell.removal_ca_nm, z + dwell.piston_nm),
            "process_time_s": dwell.total_dwell_s,
            "moving_axis": stage,
            "v_peak_mm_s": float(np.max(v_cmd)),
            "v_limit_mm_s": lim.v_max_mm_s,
            "a_peak_mm_s2": float(np.nanmax(np.abs(a_cmd))),
            "a_limit_mm_s2": lim.a_max_mm_s2,
        }
    ]
    if unlimited is not None:
        rows.append(
            {
                "process": f"{dwell.method} dwell -> motion, no limits",
                **_residual_stats(unlimited.removal_nm(s, rate), z + dwell.piston_nm),
                "process_time_s": unlimited.duration_s,
                "moving_axis": stage,
                "v_peak_mm_s": unlimited.v_peak_mm_s,
                "v_limit_mm_s": math.inf,
                "a_peak_mm_s2": unlimited.a_peak_mm_s2,
                "a_limit_mm_s2": math.inf,
            }
        )
    rows.append(
        {
            "process": f"{dwell.method} dwell -> motion within stage limits (realised)",
            **_residual_stats(limited.removal_nm(s, rate), z + dwell.piston_nm),
            "process_time_s": limited.duration_s,
            "moving_axis": stage,
            "v_peak_mm_s": limited.v_peak_mm_s,
            "v_limit_mm_s": lim.v_max_mm_s,
            "a_peak_mm_s2": limited.a_peak_mm_s2,
            "a_limit_mm_s2": lim.a_max_mm_s2,
        }
    )
    if variable_spot is not None:
        vs = variable_spot
        if np.size(vs.s_mm) != s.size or not np.allclose(vs.s_mm, s):
            raise ValueError("variable_spot must be optimised on s_mm (its s_mm differs)")
        v_pk, a_pk = program_peaks_mm(vs.program, vs.limits.mm_per_step)
        rows.append(
            {
                "process": "variable spot (optimised, constant scan speed)",
                **_residual_stats(rate * np.asarray(vs.etching_time_s), z),
                "process_time_s": float(vs.duration_s),
                "moving_axis": "diaphragm (Phi1)",
                "v_peak_mm_s": v_pk,
                "v_limit_mm_s": vs.limits.v_max_mm_s,
                "a_peak_mm_s2": a_pk,
                "a_limit_mm_s2": vs.limits.a_max_mm_s2,
            }
        )
    return rows


def acceleration_sweep(
    s_mm: ArrayLike,
    target_removal_nm: ArrayLike,
    dwell: DwellSolution,
    a_max_mm_s2: ArrayLike,
    *,
    v_max_mm_s: float,
    r_etch_max_nm_s: float = 1.0,
) -> dict[str, np.ndarray]:
    """Realised residual RMS (nm, piston removed) and process time (s) versus the stage's ``a_max``.

    Returns a dict of equal-length arrays ``a_max_mm_s2``, ``residual_rms_nm``,
    ``process_time_s``.
    """
    s = as_float_array("s_mm", s_mm, ndim=1)
    z = as_float_array("target_removal_nm", target_removal_nm, ndim=1)
    a_vals = as_float_array("a_max_mm_s2", a_max_mm_s2, ndim=1)
    rate = check_scalar("r_etch_max_nm_s", r_etch_max_nm_s, lo=0, lo_open=True)
    res, dur = [], []
    for a in a_vals:
        m = plan_motion(
            dwell.s_mm,
            dwell.dwell_s,
            fwhm_mm=dwell.fwhm_mm,
            phi0_mm=dwell.phi0_mm,
            limits=StageLimits(v_max_mm_s, float(a)),
        )
        res.append(rms(m.removal_nm(s, rate) - z))
        dur.append(m.duration_s)
    return {
        "a_max_mm_s2": a_vals,
        "residual_rms_nm": np.asarray(res),
        "process_time_s": np.asarray(dur),
    }
