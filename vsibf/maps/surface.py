"""Random rough surfaces: the paper's Gaussian-autocorrelation family and a power-law family.

The construction follows D. Bergstrom's RSG code (``rsgeng2D``), which the paper
uses: white Gaussian noise convolved (periodically, by FFT) with the filter
``exp(-(x**2 + y**2) / (cl**2 / 2))``, scaled by ``2/sqrt(pi) * (L/N) / cl``.  The
result has Gaussian height statistics and the Gaussian autocorrelation
``exp(-r**2 / cl**2)`` (it falls to 1/e at the correlation length ``cl``).  We then
set the RMS exactly; when a PV is also requested, a monotone cubic stretch
``u + beta*u**3`` of the standardized heights adjusts the tails so that PV/RMS is
exact too (``beta`` is small when the seed's natural PV/RMS is close; its value is
stored in the attributes).

Power-law family (:func:`power_law_surface`): real polished optics do not have a Gaussian
(band-limited) spectrum but a power-law ("fractal") one over the mid spatial frequencies.  We
use Church's ABC (K-correlation) model, the form used to fit measured optics PSDs, with a
roll-off at ``1/corr_length_mm`` so that the map's size does not set the RMS::

    PSD_2D(f) = A / (1 + (corr_length_mm * f)**2) ** ((1 + alpha) / 2)

which falls as ``f**-(1 + alpha)`` in 2-D, i.e. ``f**-alpha`` for a 1-D profile PSD, above
the roll-off.  Default ``alpha = 1.55``: the 1-D PSD slope of the NIF large-optics
specification, ``PSD_1D(f) = 1.0 nm^2 mm * f**-1.55`` (f in 1/mm), fitted to measured
polished optics (D. M. Aikens, C. R. Wolfe, J. K. Lawson, "The use of power spectral
density (PSD) functions in specifying optics for the National Ignition Facility", Proc.
SPIE 2576, 281-292, 1995; the model: E. L. Church, "Fractal surface finish", Appl. Opt. 27,
1518-1526, 1988).  Heights are Gaussian; RMS and PV are then met exactly as for the RSG
family (same monotone stretch).
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr
from scipy.optimize import brentq

from ..core.validation import check_int, check_scalar
from .aperture import circular_mask
from .metrics import centre_mask, pv, rms, surface_metrics  # noqa: F401  (public API)


def grid_coords(n: int, length_mm: float) -> np.ndarray:
    """Cell-centred coordinates (mm) of ``n`` cells over ``length_mm``: ``(i + 1/2) L/n``."""
    return (np.arange(n) + 0.5) * (length_mm / n)


def _rsg_field(
    n: int, length_mm: float, corr_length_mm: float, rng: np.random.Generator
) -> np.ndarray:
    x = np.linspace(-length_mm / 2, length_mm / 2, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    Z = rng.standard_normal((n, n))
    F = np.exp(-(X**2 + Y**2) / (corr_length_mm**2 / 2))
    f = (
        2
        / math.sqrt(math.pi)
        * length_mm
        / n
        / corr_length_mm
        * np.fft.ifft2(np.fft.fft2(Z) * np.fft.fft2(F))
    )
    return np.real(f)


def _stretch_to_ratio(u: np.ndarray, ratio: float) -> tuple[np.ndarray, float]:
    """Monotone ``u + beta u^3`` (then re-standardized) with PV/RMS = ``ratio``."""
    umax = float(np.max(np.abs(u)))

    def ratio_of(beta: float) -> float:
        w = u + beta * u**3
        return pv(w) / rms(w)

    r0 = ratio_of(0.0)
    if math.isclose(r0, ratio, rel_tol=1e-12):
        return u, 0.0
    # Monotone for beta > -1/(3 umax^2); search the bracket that holds the target.
    beta_lo = -1.0 / (3.0 * umax**2) * (1 - 1e-6)
    beta_hi = 10.0
    f = lambda b: ratio_of(b) - ratio  # noqa: E731
    if f(beta_lo) * f(beta_hi) > 0:
        raise ValueError(
            f"pv_nm/rms_nm={ratio:.4g} cannot be reached from this seed's natural ratio {r0:.4g} "
            f"by a monotone stretch (reachable about [{ratio_of(beta_lo):.4g}, "
            f"{ratio_of(beta_hi):.4g}]);"
            " choose another seed or correlation length"
        )
    beta = brentq(f, beta_lo, beta_hi, xtol=1e-14, rtol=1e-13, maxiter=200)
    return u + beta * u**3, float(beta)


#: 1-D PSD slope of polished optics (NIF specification; see the module docstring).
POWER_LAW_ALPHA = 1.55
#: The surface families (``surface_family`` in the ensemble CSVs).
SURFACE_FAMILIES = ("gaussian", "power-law")


def _power_law_field(
    n: int, length_mm: float, corr_length_mm: float, alpha: float, rng: np.random.Generator
) -> np.ndarray:
    """White noise filtered to the ABC power-law PSD (periodic, zero mean, unit-free)."""
    f = np.fft.fftfreq(n, d=length_mm / n)  # 1/mm
    f2 = f[:, None] ** 2 + f[None, :] ** 2
    amp = (1.0 + corr_length_mm**2 * f2) ** (-(1.0 + alpha) / 4.0)  # sqrt of the PSD
    amp[0, 0] = 0.0  # no piston
    z = rng.standard_normal((n, n))
    return np.real(np.fft.ifft2(np.fft.fft2(z) * amp))


def _finish(z: np.ndarray, rms_nm: float, pv_nm: float | None) -> tuple[np.ndarray, float, float]:
    """Standardize, meet PV/RMS by the monotone stretch (if asked), scale to ``rms_nm``."""
    u = (z - z.mean()) / z.std()
    natural_ratio = pv(u) / rms(u)
    beta = 0.0
    if pv_nm is not None:
        u, beta = _stretch_to_ratio(u, pv_nm / rms_nm)
        u = (u - u.mean()) / u.std()
    return u * rms_nm, natural_ratio, beta


def _check_recipe(n, length_mm, rms_nm, corr_length_mm, seed, pv_nm):
    n = check_int("n", n, lo=8)
    length_mm = check_scalar("length_mm", length_mm, lo=0, lo_open=True)
    rms_nm = check_scalar("rms_nm", rms_nm, lo=0, lo_open=True)
    corr_length_mm = check_scalar("corr_length_mm", corr_length_mm, lo=0, lo_open=True)
    seed = check_int("seed", seed, lo=0)
    if pv_nm is not None:
        pv_nm = check_scalar("pv_nm", pv_nm, lo=0, lo_open=True)
        if pv_nm <= 2 * rms_nm:
            raise ValueError(
                f"pv_nm must exceed 2*rms_nm={2 * rms_nm!r} for a surface, got {pv_nm!r}"
            )
    dx = length_mm / n
    if corr_length_mm < dx:
        raise ValueError(
            f"corr_length_mm must be >= the cell size {dx!r} mm, got {corr_length_mm!r}"
        )
    return n, length_mm, rms_nm, corr_length_mm, seed, pv_nm


def _map(h: np.ndarray, n: int, length_mm: float, attrs: dict) -> xr.DataArray:
    x = grid_coords(n, length_mm)
    return xr.DataArray(
        h,
        dims=("x1", "x2"),
        coords={
            "x1": ("x1", x, {"units": "mm", "long_name": "x1"}),
            "x2": ("x2", x, {"units": "mm", "long_name": "x2"}),
        },
        name="height_nm",
        attrs=attrs,
    )


def power_law_surface(
    n: int,
    length_mm: float,
    rms_nm: float,
    corr_length_mm: float,
    seed: int,
    pv_nm: float | None = None,
    *,
    alpha: float = POWER_LAW_ALPHA,
) -> xr.DataArray:
    """Random rough surface map (nm) with a power-law (fractal) PSD, Gaussian heights.

    Parameters
    ----------
    n, length_mm, rms_nm, seed, pv_nm
        As :func:`random_rough_surface` (RMS met exactly; PV too when given).
    corr_length_mm : float
        Roll-off length of the ABC PSD, mm: the spectrum is flat below ``1/corr_length_mm``
        and falls as ``f**-(1 + alpha)`` (2-D) above it.
    alpha : float
        1-D PSD slope (> 0); default the NIF specification's 1.55 (module docstring).

    Returns
    -------
    xarray.DataArray
        ``height_nm`` over ``(x1, x2)`` cell-centred coordinates in mm, zero mean.
    """
    n, length_mm, rms_nm, corr_length_mm, seed, pv_nm = _check_recipe(
        n, length_mm, rms_nm, corr_length_mm, seed, pv_nm
    )
    alpha = check_scalar("alpha", alpha, lo=0, lo_open=True)
    z = _power_law_field(n, length_mm, corr_length_mm, alpha, np.random.default_rng(seed))
    h, natural_ratio, beta = _finish(z, rms_nm, pv_nm)
    attrs = {
        "long_name": "surface height",
        "units": "nm",
        "rms_nm": rms_nm,
        "corr_length_mm": corr_length_mm,
        "seed": seed,
        "surface_family": "power-law",
        "psd_alpha_1d": alpha,
        "natural_pv_over_rms": natural_ratio,
        "tail_stretch_beta": beta,
        "construction": "white noise * sqrt(ABC PSD (1 + (cl f)^2)^-((1+alpha)/2)), FFT-periodic",
    }
    if pv_nm is not None:
        attrs["pv_nm"] = pv_nm
    return _map(h, n, length_mm, attrs)


def random_rough_surface(
    n: int,
    length_mm: float,
    rms_nm: float,
    corr_length_mm: float,
    seed: int,
    pv_nm: float | None = None,
) -> xr.DataArray:
    """Random rough surface map (nm) with Gaussian statistics and autocorrelation.

    Parameters
    ----------
    n : int
        Cells per side (square map).
    length_mm : float
        Side length, mm; cell size ``length_mm / n``.
    rms_nm : float
        RMS height (about the mean), nm; met exactly.
    corr_length_mm : float
        Gaussian autocorrelation length (1/e), mm.
    seed : int
        Seed of ``numpy.random.default_rng``.
    pv_nm : float, optional
        Peak-to-valley, nm; met exactly when given (see module docstring).

    Returns
    -------
    xarray.DataArray
        ``height_nm`` over ``(x1, x2)`` cell-centred coordinates in mm, zero mean.
    """
    n, length_mm, rms_nm, corr_length_mm, seed, pv_nm = _check_recipe(
        n, length_mm, rms_nm, corr_length_mm, seed, pv_nm
    )

    rng = np.random.default_rng(seed)
    z = _rsg_field(n, length_mm, corr_length_mm, rng)
    u = (z - z.mean()) / z.std()
    natural_ratio = pv(u) / rms(u)
    beta = 0.0
    if pv_nm is not None:
        u, beta = _stretch_to_ratio(u, pv_nm / rms_nm)
        u = (u - u.mean()) / u.std()
    h = u * rms_nm
    attrs = {
        "long_name": "surface height",
        "units": "nm",
        "rms_nm": rms_nm,
        "corr_length_mm": corr_length_mm,
        "seed": seed,
        "natural_pv_over_rms": natural_ratio,
        "tail_stretch_beta": beta,
        "construction": "RSG (Bergstrom): white noise * Gaussian filter, FFT-periodic",
    }
    if pv_nm is not None:
        attrs["pv_nm"] = pv_nm
    return _map(h, n, length_mm, attrs)


def masked_rough_surface(
    n: int,
    length_mm: float,
    rms_nm: float,
    corr_length_mm: float,
    seed: int,
    *,
    diameter_mm: float,
    inner_diameter_mm: float = 0.0,
) -> xr.DataArray:
    """A random rough surface (nm) on a round or annular clear aperture, NaN outside.

    The field of :func:`random_rough_surface` on the ``n x n`` grid of side
    ``length_mm``, kept on the cells whose centres lie within ``diameter_mm/2`` of the
    grid's centre (and outside ``inner_diameter_mm/2``), then shifted and scaled so that
    its mean over the aperture is 0 and its RMS there is ``rms_nm`` exactly: what an
    interferometer reports for a round part (a stand-in for a measured map).
    """

    diameter_mm = check_scalar("diameter_mm", diameter_mm, lo=0, lo_open=True)
    z = random_rough_surface(n, length_mm, rms_nm, corr_length_mm, seed)
    if diameter_mm > length_mm * (1 + 1e-12):
        raise ValueError(
            f"diameter_mm={diameter_mm!r} is larger than the grid (length_mm={length_mm!r})"
        )
    ap = circular_mask(z.x1.values, z.x2.values, diameter_mm, inner_diameter_mm=inner_diameter_mm)
    v = z.values[ap]
    scale = rms_nm / rms(v)
    h = np.where(ap, (z.values - v.mean()) * scale, np.nan)
    out = z.copy(data=h)
    out.attrs.update(
        {
            "aperture": "annulus" if inner_diameter_mm > 0 else "disc",
            "aperture_diameter_mm": diameter_mm,
            "aperture_inner_diameter_mm": float(inner_diameter_mm),
            "rms_nm": rms_nm,
            "construction": z.attrs["construction"] + "; masked to the aperture, RMS set on it",
        }
    )
    out.attrs.pop("tail_stretch_beta", None)
    return out


def natural_pv_over_rms(n: int, length_mm: float, corr_length_mm: float, seed: int) -> float:
    """PV/RMS of the unstretched RSG field for a seed (to choose seeds near a target ratio)."""
    z = _rsg_field(n, length_mm, corr_length_mm, np.random.default_rng(seed))
    return pv(z) / rms(z)


def autocorrelation_length_mm(da: xr.DataArray) -> float:
    """1/e autocorrelation length (mm), from the periodic ACF along x1 and x2 (mean of both)."""
    v = np.asarray(da.values, dtype=float)
    v = v - v.mean()
    spec = np.abs(np.fft.fft2(v)) ** 2
    acf = np.real(np.fft.ifft2(spec))
    acf /= acf[0, 0]
    out = []
    for axis, dim in ((0, "x1"), (1, "x2")):
        prof = acf[:, 0] if axis == 0 else acf[0, :]
        prof = prof[: prof.size // 2]
        dx = float(np.median(np.diff(da[dim].values)))
        below = np.flatnonzero(prof < math.exp(-1))
        if below.size == 0:
            raise ValueError(
                "autocorrelation never falls below 1/e: map too small for its correlation length"
            )
        i = int(below[0])
        # Linear interpolation of the 1/e crossing between lags i-1 and i.
        f0, f1 = prof[i - 1], prof[i]
        out.append(dx * (i - 1 + (f0 - math.exp(-1)) / (f0 - f1)))
    return float(np.mean(out))
