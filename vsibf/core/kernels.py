"""Compiled kernels of the Gaussian sums: the inner loops of every etching-time evaluation.

An etching time is a sum of truncated Gaussians, one per quadrature node ``k`` (centre
``c_k`` mm, FWHM ``phi_k`` mm, weight ``w_k`` s), over sorted positions ``s_j`` (mm):
``T_j = sum_k w_k exp(-q_kj)``, ``q_kj = 4 ln2 (s_j - c_k)^2 / phi_k^2``, each node
contributing only within ``cutoff`` FWHMs of its own centre.  A line's optimisation
evaluates this sum (and its derivative in ``phi_k``) tens of thousands of times on small
windows, where numpy spends its time in call overhead, not arithmetic; no library does a
banded sum of Gaussians with per-node widths, so it is written here, compiled by numba.

On evenly spaced positions (every target grid of a line) the Gaussian of one node along
``j`` is a product recurrence, ``E_{j+1} = E_j R_j``, ``R_{j+1} = R_j G`` with
``G = exp(-2 f h^2)``: two multiplications per position instead of an exponential.  It is
re-seeded with exact exponentials every :data:`RESEED` positions, which bounds the
round-off to ~``RESEED^2`` ulp (measured: 5e-15 of the largest value at 32, against one
exponential per pair; ``tests/test_kernels.py`` allows 1e-13).

The kernels are compiled without fast-math (no reassociation, no fused multiply-add), so
the code LLVM makes for this CPU and for a baseline x86-64 give the same bits
(``tests/test_kernels.py`` compiles both); the exponential is the C library's, as numpy's
scalar loops use.  The compiled code is cached beside this module (numba's cache).
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Positions between exact re-seeds of the Gaussian recurrence on even grids.
RESEED = 32

#: Relative tolerance on the spacing under which positions count as evenly spaced.
EVEN_RTOL = 1e-9

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


def even_spacing(s_sorted: np.ndarray) -> float:
    """Spacing (mm) of sorted positions if they are evenly spaced (to :data:`EVEN_RTOL`), else 0."""
    if s_sorted.size < 3:
        return 0.0
    d = np.diff(s_sorted)
    h = (s_sorted[-1] - s_sorted[0]) / (s_sorted.size - 1)
    if h > 0 and float(np.max(np.abs(d - h))) <= EVEN_RTOL * h:
        return float(h)
    return 0.0


@numba.njit(**_JIT)
def _window(s, c, r):
    a = np.searchsorted(s, c - r, side="left")
    b = np.searchsorted(s, c + r, side="right")
    return a, b


@numba.njit(**_JIT)
def _add_gaussians(s, a, b, c, f, h, wk, out, off):  # pragma: no cover - compiled
    # out[j - off] += wk exp(-f (s_j - c)^2) for a <= j < b: the recurrence on an even grid
    # (h > 0), re-seeded every RESEED positions, else one exponential per position.
    # Unsigned indices: no negative-index wraparound test in the inner loops.
    if h > 0.0:
        G = math.exp(-2.0 * f * h * h)
        for r0 in range(a, b, RESEED):
            d = s[r0] - c
            e = math.exp(-f * d * d)
            R = math.exp(-f * (2.0 * d * h + h * h))
            out[r0 - off] += wk * e
            for j in range(numba.uint64(r0 + 1 - off), numba.uint64(min(r0 + RESEED, b) - off)):
                e *= R
                R *= G
                out[j] += wk * e
    else:
        for j in range(numba.uint64(a), numba.uint64(b)):
            d = s[j] - c
            out[j - off] += wk * math.exp(-f * d * d)


@numba.njit(**_JIT)
def gaussian_window_sum(s, c, phi, w, cutoff, four_ln2, h):
    """``(j0, T)``: ``T[j - j0] = sum_k w_k exp(-q_kj)`` on the positions any node reaches.

    ``s`` sorted positions (mm), ``c``/``phi``/``w`` per node (mm, mm, s), ``cutoff`` in
    FWHMs, ``h`` the even spacing of ``s`` (mm) or 0 (then one exponential per pair).
    """
    n = c.size
    if n == 0:
        return 0, np.zeros(0)
    lo = np.inf
    hi = -np.inf
    for k in range(n):
        r = cutoff * phi[k]
        lo = min(lo, c[k] - r)
        hi = max(hi, c[k] + r)
    j0 = np.searchsorted(s, lo, side="left")
    j1 = np.searchsorted(s, hi, side="right")
    out = np.zeros(max(j1 - j0, 0))
    for k in range(n):
        a, b = _window(s, c[k], cutoff * phi[k])
        _add_gaussians(s, a, b, c[k], four_ln2 / (phi[k] * phi[k]), h, w[k], out, j0)
    return j0, out


@numba.njit(**_JIT)
def gaussian_aperture_jacobian(s, c, phi, w, dphi, cutoff, four_ln2, h, Jt):
    """Add ``sum_k w_k E_kj (1 + 2 q_kj) dphi[i, k]`` to ``Jt[i, j]`` (in place).

    The derivative of ``sum_k w_k phi_k E_kj`` through the nodes' FWHMs ``phi_k`` (mm) by
    coordinates ``i`` with node sensitivities ``dphi[i, k]`` (mm per unit); only the
    nonzero ``dphi`` of a node are visited.  ``Jt`` is the transposed Jacobian (one row per
    coordinate, so that a node's update of a coordinate is one contiguous ``axpy``).
    Arguments as :func:`gaussian_window_sum`.
    """
    n = c.size
    nx = dphi.shape[0]
    E = np.empty(s.size)
    for k in range(n):
        any_nonzero = False
        for i in range(nx):
            if dphi[i, k] != 0.0:
                any_nonzero = True
                break
        if not any_nonzero:
            continue
        a, b = _window(s, c[k], cutoff * phi[k])
        f = four_ln2 / (phi[k] * phi[k])
        E[a:b] = 0.0
        _add_gaussians(s, a, b, c[k], f, h, w[k], E, 0)
        for j in range(numba.uint64(a), numba.uint64(b)):
            d = s[j] - c[k]
            E[j] *= 1.0 + 2.0 * (f * d * d)
        for i in range(nx):
            dk = dphi[i, k]
            if dk != 0.0:
                row = Jt[i]
                for j in range(numba.uint64(a), numba.uint64(b)):
                    row[j] += E[j] * dk


__all__ = [
    "EVEN_RTOL",
    "RESEED",
    "even_spacing",
    "gaussian_aperture_jacobian",
    "gaussian_window_sum",
]
