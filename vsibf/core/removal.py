"""Normalized variable-spot removal functions (paper eqs. 2 and 3).

The diaphragm aperture ``phi1 x phi2`` (mm) equals the FWHM of a Gaussian removal
function whose peak falls linearly with the aperture area, ``phi1*phi2/phi0**2``,
where ``phi0`` (mm) is the largest aperture.  All lengths are in mm; the functions
broadcast numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .validation import as_float_array, check_positive

#: ``4 ln 2``: a Gaussian ``exp(-FOUR_LN2 * (x/w)**2)`` has FWHM ``w``.
FOUR_LN2 = 4.0 * math.log(2.0)
#: Area of ``exp(-4 ln2 (x/w)^2)`` per unit FWHM: ``sqrt(pi/(4 ln 2)) = 1.0645``.
GAUSS_AREA_PER_FWHM = math.sqrt(math.pi / FOUR_LN2)
#: ``sigma / FWHM`` of a Gaussian: ``1 / sqrt(8 ln 2) = 0.4247``.
SIGMA_PER_FWHM = 1.0 / math.sqrt(8.0 * math.log(2.0))


def check_apertures(phi1: ArrayLike, phi2: ArrayLike, phi0: ArrayLike) -> tuple:
    p0 = check_positive("phi0", phi0)
    p1 = check_positive("phi1", phi1)
    p2 = check_positive("phi2", phi2)
    _broadcast(phi1=p1, phi2=p2, phi0=p0)
    if np.any(p1 > p0 * (1 + 1e-12)):
        raise ValueError(
            f"phi1 must not exceed phi0={float(np.max(p0))!r} mm (the largest aperture), "
            f"got max(phi1)={float(np.max(p1))!r} mm"
        )
    if np.any(p2 > p0 * (1 + 1e-12)):
        raise ValueError(
            f"phi2 must not exceed phi0={float(np.max(p0))!r} mm, got phi2={float(np.max(p2))!r} mm"
        )
    return p1, p2, p0


def _broadcast(**arrays: np.ndarray) -> None:
    """The arrays broadcast together, or a ValueError naming them and their shapes."""
    try:
        np.broadcast_shapes(*(np.shape(a) for a in arrays.values()))
    except ValueError:
        desc = ", ".join(f"{k} {np.shape(a)}" for k, a in arrays.items())
        raise ValueError(f"shapes do not broadcast together: {desc}") from None


def gaussian_profile(x: ArrayLike, fwhm: ArrayLike) -> np.ndarray:
    """Unit-peak Gaussian ``exp(-4 ln2 (x/fwhm)**2)``; ``x`` and ``fwhm`` in mm."""
    x = np.asarray(x, dtype=float)
    return np.exp(-FOUR_LN2 * (x / fwhm) ** 2)


def normalized_removal_1d(
    s: ArrayLike, center: ArrayLike, phi1: ArrayLike, phi2: ArrayLike, phi0: ArrayLike
) -> np.ndarray:
    """Normalized 1-D removal function ``B_n(s; t)`` (paper eq. 3), dimensionless.

    Parameters
    ----------
    s : array_like
        Positions along the scan line, mm.
    center : array_like
        Beam centre ``s1(t)``, mm.
    phi1 : array_like
        Variable aperture (FWHM along the scan), mm, ``0 < phi1 <= phi0``.
    phi2 : array_like
        Fixed transverse aperture, mm, ``0 < phi2 <= phi0``.
    phi0 : array_like
        Largest aperture, mm.

    Returns
    -------
    numpy.ndarray
        ``phi1*phi2/phi0**2 * exp(-4 ln2 ((s-center)/phi1)**2)``, broadcast.
    """
    p1, p2, p0 = check_apertures(phi1, phi2, phi0)
    s = as_float_array("s", s)
    c = as_float_array("center", center)
    _broadcast(s=s, center=c, phi1=p1, phi2=p2, phi0=p0)
    return p1 * p2 / p0**2 * np.exp(-FOUR_LN2 * ((s - c) / p1) ** 2)


def normalized_removal_2d(
    x1: ArrayLike,
    x2: ArrayLike,
    s1: ArrayLike,
    s2: ArrayLike,
    phi1: ArrayLike,
    phi2: ArrayLike,
    phi0: ArrayLike,
) -> np.ndarray:
    """Normalized 2-D removal function ``B_n(x1, x2; t)`` (paper eq. 2), dimensionless.

    Parameters
    ----------
    x1, x2 : array_like
        Surface coordinates, mm.
    s1, s2 : array_like
        Beam centre at time t, mm.
    phi1, phi2 : array_like
        Aperture (FWHM) along ``x1`` and ``x2``, mm, each in ``(0, phi0]``.
    phi0 : array_like
        Largest aperture, mm.

    Returns
    -------
    numpy.ndarray
        The broadcast removal function.
    """
    p1, p2, p0 = check_apertures(phi1, phi2, phi0)
    x1 = as_float_array("x1", x1)
    x2 = as_float_array("x2", x2)
    s1 = as_float_array("s1", s1)
    s2 = as_float_array("s2", s2)
    _broadcast(x1=x1, x2=x2, s1=s1, s2=s2, phi1=p1, phi2=p2, phi0=p0)
    arg = ((x1 - s1) / p1) ** 2 + ((x2 - s2) / p2) ** 2
    return p1 * p2 / p0**2 * np.exp(-FOUR_LN2 * arg)
