"""Scan path programming (paper sec. 4.1, fig. 4): rastering, grouping, superposing.

Geometry
--------
A map is an ``xarray.DataArray`` over cell-centred coordinates ``x1``, ``x2`` (mm); the
part spans each coordinate's cells, i.e. half a cell beyond the first and last centre.
Lines run along ``x1`` (boustrophedon: the direction alternates from one line to the
next) and are spaced ``p = W/(2n)`` along ``x2``, with ``W = phi2`` the removal width
and ``2n`` (a positive even number) the number of lines within one ``W``.

* Rastering: line centres ``x2 = mid + k p`` (``mid`` the part's centre, ``k`` an
  integer) out to ``margin_mm`` beyond both ``x2`` edges, so the Gaussian
  cross-profiles of the lines outside the part complete the coverage of its edges;
  every line runs from ``margin_mm`` before the part to ``margin_mm`` after it along
  ``x1`` (the preallocated margins: the beam starts and stops outside the part).
  The default margin, 30 mm, is the paper's: its case-1 total time (220.6 min) is
  what 30 lines of 360 mm at the eq.-6 speed take (see :mod:`vsibf.pipeline.case`).
* Grouping: line ``i`` belongs to layer ``i mod 2n``; a layer's lines are ``W`` apart.
* Belt-like surfaces: each line's band ``[c - W/2, c + W/2]`` is averaged across
  ``x2`` (over the part only, with exact fractional cell overlaps) into the line's 1-D
  profile; a layer's bands tile the part, and filling each band with its profile gives
  the layer's belt map.  A band that misses the part entirely takes the nearest edge
  column (targets outside the part are extended by edge values).
* Superposing: the programmed map is the point-to-point mean of the ``2n`` belt maps.
  Because each layer tiles the part and each band average is over exactly the cells
  the band covers, every belt map, and so the programmed map, has the desired map's
  volume (mean) exactly.
* Crossing: the workpiece is turned a quarter turn (:func:`rotate_quarter`), programmed
  again and the result turned back and superposed.  Decision: each of the two crossed
  programmings takes half the depth, so the crossed programmed map is
  ``program(D/2) + unrotate(program(rotate(D/2)))``.

Masked and non-square maps
--------------------------
A measured map's clear aperture is its finite cells (or its ``aperture`` coordinate,
see :mod:`vsibf.maps.aperture`); any shape, any ``x1``/``x2`` extents and cell counts.

* Before programming, a map with NaN is extended over its grid
  (:func:`prepare_depth`: :func:`vsibf.maps.aperture.extend_map`, default Gerchberg with the
  removal width as cutoff); the aperture travels with it as the ``aperture``
  coordinate, through the quarter turn and into the programmed map.
* Rastering covers the aperture's bounding box plus the margins (for a full map: the
  part, as before).
* Belt averaging weights only aperture cells: a band's profile at ``x1`` is the mean
  of the desired map over the band's aperture cells there, so every belt map, and so
  the programmed map, conserves the desired volume *over the aperture* exactly, column
  by column; where a band has no aperture cell at that ``x1`` (the beam's path past the
  edge) the profile is the band average of the extended map, so the line times
  continue past the edge as planned by the extension.
* The deconvolution fits aperture cells with weight 1 and extension cells with
  ``outside_weight`` (default :data:`DEFAULT_OUTSIDE_WEIGHT` = 0.1): the aperture is
  what is measured and figured, the extension only keeps the line times continuous
  past the edge.  Measured (``benchmarks/bench_aperture.py``, 48 mm disc, W = 8 mm):
  weight 0 leaves only the ridge past the edge, so the line times drop to their floor
  there (RMSD 3.28 nm once the times are smoothed along ``x1`` by the beam's width);
  0.1 gives 0.019 nm exact and 0.930 nm smoothed, 1 gives 0.025 and 0.930 nm.
* :func:`programming_rmsd` is over the aperture; :func:`check_case_geometry` checks a
  whole case (map, width, margins, crossing, centre region) before any work.

For a full map (every cell finite, no mask) all of this reduces to the code path and
the numbers of the square case.

Programmed etching times
------------------------
A line at ``x2 = c`` with etching time ``T(x1)`` removes
``r_etch * T(x1) * exp(-4 ln2 ((x2-c)/W)**2)`` (eq. 2 factorises, ``s2`` is constant
along a line).  Lines ``p`` apart sum their cross-profiles to ``1.0645 W/p =
1.0645 * 2n`` (ripple ~1e-6 for ``p <= W/2``), so belt averaging programs
``T_line = belt_profile_nm / (r_etch * 1.0645 * 2n)``.  The improved programming
(:func:`program_deconvolution`) instead solves, column by column along ``x1``, for the
line times whose superposed Gaussian cross-profiles best reproduce the map
(bounded least squares, ``T >= T_floor``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import xarray as xr
from scipy.optimize import nnls

from ..core.removal import FOUR_LN2, GAUSS_AREA_PER_FWHM
from ..core.validation import check_scalar
from ..maps.aperture import (
    APERTURE_COORD,
    DEFAULT_EXTENSION,
    aperture_bounds,
    aperture_mask,
    extend_map,
    map_aperture,
    map_values,
)
from ..maps.grid import (
    cell_edges,
    make_map,
    map_coords,
    mask_coord,
    rotate_quarter,
    unrotate_quarter,
)
from ..maps.metrics import region_masks

#: Default preallocated margin around the part, mm (paper-consistent, see module docstring).
DEFAULT_MARGIN_MM = 30.0
#: Default Tikhonov weight of the line-time deconvolution (relative to the normal matrix's
#: scale; see :func:`deconvolve_lines`).
DEFAULT_REGULARIZATION = 1e-4
#: Default weight of extension cells (outside the aperture) in the deconvolution.
DEFAULT_OUTSIDE_WEIGHT = 0.1


def prepare_depth(
    depth: xr.DataArray,
    *,
    extension: str = DEFAULT_EXTENSION,
    cutoff_mm: float | None = None,
    name: str = "depth",
) -> xr.DataArray:
    """The map a programming works on: the map itself when full, else its extension.

    A map with NaN (cells outside the clear aperture) is extended over its own grid by
    :func:`vsibf.maps.aperture.extend_map` (``extension``, ``cutoff_mm``); a map that
    already carries an ``aperture`` coordinate (an extended map) is used as it is.
    Infinite values and an empty aperture are refused (``ValueError``).
    """
    map_coords(depth, name)
    v = map_values(depth, name)
    aperture_mask(depth, name)  # empty aperture, NaN inside a declared aperture
    d = depth.transpose("x1", "x2")
    if APERTURE_COORD in d.coords or np.isfinite(v).all():
        return d
    return extend_map(d, extension, cutoff_mm=cutoff_mm)


# --------------------------------------------------------------------------- rastering


def check_layers(layers) -> int:
    """``2n``: a positive even integer (else ``ValueError`` naming ``layers``)."""
    if (
        isinstance(layers, bool)
        or not isinstance(layers, (int, np.integer))
        or layers < 2
        or layers % 2
    ):
        raise ValueError(
            f"layers (2n) must be a positive even integer (2, 4, 6, ...), got {layers!r}"
        )
    return int(layers)


@dataclass(frozen=True)
class ScanLine:
    """One linear path of the raster (in its programming's frame).

    Attributes
    ----------
    index : int
        Position in the raster, ordered along ``x2`` (0 first).
    layer : int
        Group ``index mod 2n``.
    center_mm : float
        Transverse position ``s2`` of the beam centre, mm.
    direction : int
        +1 scans towards increasing ``x1``, -1 the reverse (boustrophedon).
    start_mm, end_mm : float
        ``x1`` of the beam centre at the start and at the end of the line, mm.
    """

    index: int
    layer: int
    center_mm: float
    direction: int
    start_mm: float
    end_mm: float

    @property
    def path_length_mm(self) -> float:
        """Length of the line, mm."""
        return abs(self.end_mm - self.start_mm)


@dataclass(frozen=True)
class ScanPath:
    """A boustrophedon raster grouped into layers.

    Attributes
    ----------
    width_mm : float
        Removal width ``W = phi2``, mm.
    layers : int
        ``2n``, lines per ``W``.
    margin_mm : float
        Preallocated margin around the part, mm.
    x1_extent_mm, x2_extent_mm : tuple of float
        The part's ``(lo, hi)`` along ``x1`` and ``x2``, mm.
    lines : tuple of ScanLine
        All lines, ordered along ``x2``.
    """

    width_mm: float
    layers: int
    margin_mm: float
    x1_extent_mm: tuple[float, float]
    x2_extent_mm: tuple[float, float]
    lines: tuple[ScanLine, ...] = field(repr=False)

    @property
    def pitch_mm(self) -> float:
        """Raster spacing ``W/(2n)``, mm."""
        return self.width_mm / self.layers

    @property
    def centers_mm(self) -> np.ndarray:
        return np.array([ln.center_mm for ln in self.lines])

    @property
    def path_lengths_mm(self) -> np.ndarray:
        """Length of every line, mm."""
        return np.array([ln.path_length_mm for ln in self.lines])

    @property
    def path_length_mm(self) -> float:
        """Total scan path length (sum over lines), mm."""
        return float(self.path_lengths_mm.sum())

    def layer_lines(self, layer: int) -> list[ScanLine]:
        """The lines of one layer."""
        return [ln for ln in self.lines if ln.layer == layer]


def raster(
    depth: xr.DataArray, width_mm: float, layers: int, margin_mm: float = DEFAULT_MARGIN_MM
) -> ScanPath:
    """Boustrophedon raster along ``x1`` over a map, grouped into ``2n`` layers.

    Parameters
    ----------
    depth : xarray.DataArray
        The map to be programmed (its coordinates and clear aperture are used).
    width_mm : float
        Removal width ``W = phi2``, mm; must not exceed the part (the clear aperture's
        bounding box) along ``x2``.
    layers : int
        ``2n``, a positive even number.
    margin_mm : float
        Margin beyond the part, mm, at least ``W/2`` (so that every layer's bands cover
        the part).  Lines start and end ``margin_mm`` outside the part along ``x1`` and
        are placed out to ``margin_mm`` beyond its ``x2`` edges.  The part is the map's
        extent for a full map, the aperture's bounding box for a masked one.

    Returns
    -------
    ScanPath
    """
    layers = check_layers(layers)
    (lo1, hi1), (lo2, hi2) = aperture_bounds(depth)
    w = check_scalar("width_mm", width_mm, lo=0, lo_open=True)
    if w > (hi2 - lo2) * (1 + 1e-12):
        what = "part" if map_aperture(depth) is None else "clear aperture"
        raise ValueError(
            f"width_mm={width_mm!r} is larger than the {what} ({hi2 - lo2:g} mm along x2)"
        )
    m = check_scalar("margin_mm", margin_mm, lo=0)
    if m < w / 2 * (1 - 1e-12):
        raise ValueError(
            f"margin_mm must be >= width_mm/2 = {w / 2:g} mm (layers must cover the part), got "
            f"{margin_mm!r}"
        )
    p = w / layers
    mid = 0.5 * (lo2 + hi2)
    kmax = int(math.floor(((hi2 - lo2) / 2 + m) / p + 1e-9))
    centers = mid + p * np.arange(-kmax, kmax + 1)
    lines = []
    for i, c in enumerate(centers):
        d = 1 if i % 2 == 0 else -1
        start, end = (lo1 - m, hi1 + m) if d > 0 else (hi1 + m, lo1 - m)
        lines.append(ScanLine(i, i % layers, float(c), d, float(start), float(end)))
    return ScanPath(w, layers, m, (lo1, hi1), (lo2, hi2), tuple(lines))


# --------------------------------------------------------------------------- belts


def band_overlaps(x2: np.ndarray, centers_mm: np.ndarray, width_mm: float) -> np.ndarray:
    """Overlap (mm) of each line's band ``[c - W/2, c + W/2]`` with each ``x2`` cell.

    Returns an array ``(n_lines, n_x2)``; rows of a layer sum to the cell size on every
    cell the layer's bands cover.
    """
    e = cell_edges(x2)
    a = np.asarray(centers_mm)[:, None] - width_mm / 2
    b = np.asarray(centers_mm)[:, None] + width_mm / 2
    return np.clip(np.minimum(b, e[None, 1:]) - np.maximum(a, e[None, :-1]), 0.0, None)


def belt_profiles(depth: xr.DataArray, path: ScanPath) -> xr.DataArray:
    """Band-averaged 1-D profile of every line (nm), dims ``(line, x1)``.

    The average is over the part's cells inside the band (exact overlaps); a band that
    misses the part takes the nearest edge column.  On a masked map (``aperture``
    coordinate) only aperture cells count where the band meets the aperture at that
    ``x1``; elsewhere the band average of the (extended) map is used.  The map must be
    finite (see :func:`prepare_depth`).
    """
    x1, x2 = map_coords(depth)
    v = np.asarray(depth.transpose("x1", "x2").values, dtype=float)
    if not np.isfinite(v).all():
        raise ValueError(
            "belt_profiles needs a finite map; extend a masked map first "
            "(vsibf.programming.scan.prepare_depth or vsibf.maps.aperture.extend_map)"
        )
    A = band_overlaps(x2, path.centers_mm, path.width_mm)
    tot = A.sum(axis=1)
    prof = np.empty((len(path.lines), x1.size))
    inside = tot > 0
    prof[inside] = (A[inside] @ v.T) / tot[inside, None]
    ap = map_aperture(depth)
    if ap is not None:
        w = ap.astype(float)
        den = A @ w.T  # (lines, x1): aperture length of each band at each x1, mm
        num = A @ (w * v).T
        hit = den > 1e-12 * float(x2[1] - x2[0])
        prof[hit] = num[hit] / den[hit]
    for j in np.flatnonzero(~inside):
        col = 0 if path.lines[j].center_mm < x2[0] else -1
        prof[j] = v[:, col]
    return xr.DataArray(
        prof,
        dims=("line", "x1"),
        coords={
            "line": np.arange(len(path.lines)),
            "x1": ("x1", x1, {"units": "mm"}),
            "center_mm": ("line", path.centers_mm),
        },
        name="belt_profile_nm",
        attrs={"units": "nm"},
    )


def belt_map(profiles: xr.DataArray, path: ScanPath, layer: int, x2: np.ndarray) -> np.ndarray:
    """Belt-like surface of one layer on the part (nm), array ``(x1, x2)``."""
    A = band_overlaps(x2, path.centers_mm, path.width_mm)
    dx = float(x2[1] - x2[0])
    sel = np.array([ln.layer == layer for ln in path.lines])
    return (np.asarray(profiles.values)[sel].T @ A[sel]) / dx


def belt_maps(depth: xr.DataArray, path: ScanPath) -> xr.DataArray:
    """All ``2n`` belt-like surfaces (nm), dims ``(layer, x1, x2)``."""
    x1, x2 = map_coords(depth)
    prof = belt_profiles(depth, path)
    maps = np.stack([belt_map(prof, path, k, x2) for k in range(path.layers)])
    return xr.DataArray(
        maps,
        dims=("layer", "x1", "x2"),
        coords={
            "layer": np.arange(path.layers),
            "x1": ("x1", x1, {"units": "mm"}),
            "x2": ("x2", x2, {"units": "mm"}),
        },
        name="belt_nm",
        attrs={"units": "nm"},
    )


def line_cross_profiles(x2: np.ndarray, path: ScanPath) -> np.ndarray:
    """Gaussian cross-profiles ``exp(-4 ln2 ((x2 - c)/W)**2)`` of the lines, ``(n_lines, n_x2)``."""
    return np.exp(
        -FOUR_LN2 * ((np.asarray(x2)[None, :] - path.centers_mm[:, None]) / path.width_mm) ** 2
    )


# --------------------------------------------------------------------------- programmings


@dataclass(frozen=True)
class Programming:
    """One scan path programming of a map.

    Attributes
    ----------
    path : ScanPath
        The raster, in this programming's frame.
    rotated : bool
        True for the crossed programming (frame turned a quarter turn).
    method : str
        ``"belt"`` (paper) or ``"deconvolution"`` (improved).
    depth : xarray.DataArray
        The depth map it programs (nm), in its own frame: finite everywhere; for a
        masked map the extended map with its ``aperture`` coordinate.
    profiles_nm : xarray.DataArray
        Per-line programmed etch-depth profile (``line, x1``), nm: the belt profile for
        ``"belt"``; ``r_etch * 1.0645 * 2n * T`` for ``"deconvolution"``.
    target_etching_time_s : xarray.DataArray
        Per-line programmed etching time on the part's ``x1`` cells (``line, x1``), s.
    programmed : xarray.DataArray
        Programmed map in the workpiece frame (nm): belt-map mean for ``"belt"``, the
        superposed Gaussian cross-profiles of the line times for ``"deconvolution"``.
    r_etch_nm_s : float
        Maximum etch rate the times were programmed for, nm/s.
    workpiece_coords : tuple of ndarray
        The workpiece frame's ``x1`` and ``x2`` cell centres (mm), so that maps turned
        back from a crossed frame get exactly the workpiece's coordinates
        (:meth:`to_workpiece`).
    """

    path: ScanPath
    rotated: bool
    method: str
    depth: xr.DataArray = field(repr=False)
    profiles_nm: xr.DataArray = field(repr=False)
    target_etching_time_s: xr.DataArray = field(repr=False)
    programmed: xr.DataArray = field(repr=False)
    r_etch_nm_s: float = 1.0
    workpiece_coords: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def to_workpiece(self, values: np.ndarray, name: str, units: str = "nm") -> xr.DataArray:
        """A map given in this programming's frame (``(x1, x2)`` array), in the workpiece frame.

        Turned back for a crossed programming, with the workpiece's coordinates set
        exactly (``unrotate_quarter`` alone rounds them in the last bits for pitches
        that are not binary fractions, and xarray would then misalign the maps); the
        ``aperture`` coordinate is attached for a masked map.
        """
        x1, x2 = map_coords(self.depth)
        m = make_map(values, x1, x2, name, units, aperture=mask_coord(self.depth))
        return _from_frame(m, self.rotated, self.workpiece_coords)

    @property
    def aperture(self) -> np.ndarray | None:
        """Clear aperture in this programming's frame (``(x1, x2)``), None for a full map."""
        return map_aperture(self.depth)


def _to_frame(depth: xr.DataArray, rotated: bool) -> xr.DataArray:
    return rotate_quarter(depth) if rotated else depth.transpose("x1", "x2")


def _from_frame(
    da: xr.DataArray, rotated: bool, coords: tuple[np.ndarray, np.ndarray] | None = None
) -> xr.DataArray:
    if not rotated:
        return da
    out = unrotate_quarter(da)
    if coords is not None:
        # Exact workpiece coordinates (the turn back rounds them in the last bits).
        w1, w2 = coords
        u1, u2 = map_coords(out)
        if (
            u1.shape != w1.shape
            or u2.shape != w2.shape
            or not (
                np.allclose(u1, w1, rtol=1e-9, atol=1e-9)
                and np.allclose(u2, w2, rtol=1e-9, atol=1e-9)
            )
        ):
            raise ValueError("workpiece coordinates do not match the turned-back map")
        out = out.assign_coords(
            x1=("x1", np.asarray(w1, float), {"units": "mm"}),
            x2=("x2", np.asarray(w2, float), {"units": "mm"}),
        )
    return out


def program_belt(
    depth: xr.DataArray,
    width_mm: float,
    layers: int,
    *,
    margin_mm: float = DEFAULT_MARGIN_MM,
    r_etch_nm_s: float = 1.0,
    rotated: bool = False,
    extension: str = DEFAULT_EXTENSION,
) -> Programming:
    """The paper's belt-averaging programming of ``depth`` (nm), optionally turned.

    The per-line programmed etching time is ``belt_profile / (r_etch * 1.0645 * 2n)``
    (the lines' cross-profiles sum to ``1.0645 * 2n``).  A map with NaN outside its
    clear aperture is extended first (:func:`prepare_depth`, ``extension``, cutoff
    ``W``); the programmed map then carries the ``aperture`` coordinate.
    """
    r = check_scalar("r_etch_nm_s", r_etch_nm_s, lo=0, lo_open=True)
    w = check_scalar("width_mm", width_mm, lo=0, lo_open=True)
    ref = prepare_depth(depth, extension=extension, cutoff_mm=w)
    wc = map_coords(ref)
    d = _to_frame(ref, rotated)
    path = raster(d, width_mm, layers, margin_mm)
    prof = belt_profiles(d, path)
    x1, x2 = map_coords(d)
    bm = np.stack([belt_map(prof, path, k, x2) for k in range(path.layers)])
    prog = make_map(bm.mean(axis=0), x1, x2, "programmed_nm", aperture=mask_coord(d))
    T = prof / (r * GAUSS_AREA_PER_FWHM * path.layers)
    T.name, T.attrs = "target_etching_time_s", {"units": "s"}
    return Programming(path, rotated, "belt", d, prof, T, _from_frame(prog, rotated, wc), r, wc)


def deconvolve_lines(
    depth: np.ndarray,
    x2: np.ndarray,
    path: ScanPath,
    *,
    r_etch_nm_s: float,
    floor_s: float | np.ndarray = 0.0,
    regularization: float = DEFAULT_REGULARIZATION,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Line etching times (s) whose superposed cross-profiles reproduce ``depth`` (nm).

    For every ``x1`` column, ``min ||r G T - d||_w^2 + lam ||T - floor||^2`` subject to
    ``T >= floor`` (non-negative least squares on ``T - floor``), with ``G`` the lines'
    Gaussian cross-profiles on the part's ``x2`` cells, ``lam = regularization *
    mean(diag((rG)^T rG))`` (ridge: it keeps the lines far outside the part, which the
    part barely sees, from taking arbitrary values) and ``||e||_w^2 = sum w e^2``.

    Parameters
    ----------
    depth : ndarray (n_x1, n_x2)
        Depth map in the programming's frame, nm (finite).
    x2 : ndarray
        Cell centres across the lines, mm.
    path : ScanPath
    r_etch_nm_s : float
        Maximum etch rate, nm/s.
    floor_s : float or ndarray (n_lines,)
        Smallest etching time each line can deliver, s.
    regularization : float
        Relative ridge weight (>= 0).
    weights : ndarray (n_x1, n_x2), optional
        Non-negative weight of every cell in the fit (default 1 everywhere).

    Returns
    -------
    ndarray (n_lines, n_x1)
    """
    reg = check_scalar("regularization", regularization, lo=0)
    depth = np.asarray(depth, dtype=float)
    if not np.isfinite(depth).all():
        raise ValueError(
            "deconvolve_lines needs a finite depth map; extend a masked map first "
            "(vsibf.programming.scan.prepare_depth) and pass its aperture as weights"
        )
    G = r_etch_nm_s * line_cross_profiles(x2, path).T  # (n_x2, n_lines)
    nl = G.shape[1]
    floor = np.broadcast_to(np.asarray(floor_s, dtype=float), (nl,))
    lam = reg * float(np.mean(np.sum(G * G, axis=0)))
    Ga = np.vstack([G, math.sqrt(lam) * np.eye(nl)]) if lam > 0 else G
    base = G @ floor
    out = np.empty((nl, depth.shape[0]))
    rhs_pad = np.zeros(nl) if lam > 0 else np.zeros(0)
    if weights is None:
        for i in range(depth.shape[0]):
            u, _ = nnls(Ga, np.concatenate([depth[i] - base, rhs_pad]), maxiter=50 * nl)
            out[:, i] = floor + u
        return out
    wts = np.asarray(weights, dtype=float)
    if wts.shape != depth.shape or not np.isfinite(wts).all() or np.any(wts < 0):
        raise ValueError(
            f"weights must be finite, >= 0 and shaped like depth {depth.shape}, got shape "
            f"{wts.shape}"
        )
    sw = np.sqrt(wts)
    for i in range(depth.shape[0]):
        Gi = Ga.copy()
        Gi[: G.shape[0]] *= sw[i][:, None]
        rhs = np.concatenate([sw[i] * (depth[i] - base), rhs_pad])
        u, _ = nnls(Gi, rhs, maxiter=50 * nl)
        out[:, i] = floor + u
    return out


def program_deconvolution(
    depth: xr.DataArray,
    width_mm: float,
    layers: int,
    *,
    margin_mm: float = DEFAULT_MARGIN_MM,
    r_etch_nm_s: float = 1.0,
    floor_s: float | np.ndarray = 0.0,
    regularization: float = DEFAULT_REGULARIZATION,
    rotated: bool = False,
    extension: str = DEFAULT_EXTENSION,
    outside_weight: float = DEFAULT_OUTSIDE_WEIGHT,
) -> Programming:
    """Improved programming: line times from a bounded deconvolution across ``x2``.

    See :func:`deconvolve_lines`.  The programmed map is the superposition
    ``r * sum_j T_j(x1) exp(-4 ln2 ((x2-c_j)/W)^2)`` on the part, i.e. what lines that
    met their 1-D targets exactly would remove.  A masked map is extended first
    (:func:`prepare_depth`); its aperture cells are fitted with weight 1, extension
    cells with ``outside_weight`` (0 to 1).
    """
    r = check_scalar("r_etch_nm_s", r_etch_nm_s, lo=0, lo_open=True)
    w = check_scalar("width_mm", width_mm, lo=0, lo_open=True)
    ow = check_scalar("outside_weight", outside_weight, lo=0, hi=1)
    ref = prepare_depth(depth, extension=extension, cutoff_mm=w)
    wc = map_coords(ref)
    d = _to_frame(ref, rotated)
    path = raster(d, width_mm, layers, margin_mm)
    x1, x2 = map_coords(d)
    ap = map_aperture(d)
    T = deconvolve_lines(
        np.asarray(d.values, float),
        x2,
        path,
        r_etch_nm_s=r,
        floor_s=floor_s,
        regularization=regularization,
        weights=None if ap is None else np.where(ap, 1.0, ow),
    )
    coords = {
        "line": np.arange(len(path.lines)),
        "x1": ("x1", x1, {"units": "mm"}),
        "center_mm": ("line", path.centers_mm),
    }
    Tda = xr.DataArray(
        T, dims=("line", "x1"), coords=coords, name="target_etching_time_s", attrs={"units": "s"}
    )
    prof = xr.DataArray(
        T * r * GAUSS_AREA_PER_FWHM * path.layers,
        dims=("line", "x1"),
        coords=coords,
        name="line_profile_nm",
        attrs={"units": "nm"},
    )
    prog = make_map(
        superpose_lines(T, x2, path, r), x1, x2, "programmed_nm", aperture=mask_coord(d)
    )
    return Programming(
        path, rotated, "deconvolution", d, prof, Tda, _from_frame(prog, rotated, wc), r, wc
    )


def superpose_lines(
    times_s: np.ndarray, x2: np.ndarray, path: ScanPath, r_etch_nm_s: float
) -> np.ndarray:
    """``r * sum_j T_j(x1) * exp(-4 ln2 ((x2-c_j)/W)^2)`` (nm), array ``(n_x1, n_x2)``."""
    return r_etch_nm_s * np.asarray(times_s).T @ line_cross_profiles(x2, path)


def program(
    depth: xr.DataArray,
    width_mm: float,
    layers: int,
    *,
    crossed: bool = False,
    method: str = "belt",
    margin_mm: float = DEFAULT_MARGIN_MM,
    r_etch_nm_s: float = 1.0,
    extension: str = DEFAULT_EXTENSION,
    **kwargs,
) -> list[Programming]:
    """Program ``depth`` once, or twice crossed (each crossed programming takes half).

    Returns the list of programmings (one, or two: workpiece frame then quarter turn);
    :func:`programmed_map` superposes them.  ``kwargs`` go to
    :func:`program_deconvolution` for ``method="deconvolution"``.  A masked map is
    extended once, in the workpiece frame, before both programmings
    (:func:`prepare_depth`).
    """
    if method not in ("belt", "deconvolution"):
        raise ValueError(f"method must be 'belt' or 'deconvolution', got {method!r}")
    if not isinstance(crossed, (bool, np.bool_)):
        raise ValueError(f"crossed must be True or False, got {crossed!r}")
    check_layers(layers)
    w = check_scalar("width_mm", width_mm, lo=0, lo_open=True)
    depth = prepare_depth(depth, extension=extension, cutoff_mm=w)
    d = depth * 0.5 if crossed else depth
    turns = (False, True) if crossed else (False,)
    if method == "belt":
        if kwargs:
            raise ValueError(f"belt programming takes no options {sorted(kwargs)}")
        return [
            program_belt(
                d, width_mm, layers, margin_mm=margin_mm, r_etch_nm_s=r_etch_nm_s, rotated=t
            )
            for t in turns
        ]
    return [
        program_deconvolution(
            d, width_mm, layers, margin_mm=margin_mm, r_etch_nm_s=r_etch_nm_s, rotated=t, **kwargs
        )
        for t in turns
    ]


def programmed_map(programmings: list[Programming]) -> xr.DataArray:
    """Superposition (sum) of the programmings' programmed maps (nm), workpiece frame.

    Keeps the ``aperture`` coordinate of a masked map.
    """
    out = programmings[0].programmed.copy()
    for p in programmings[1:]:
        out = out + p.programmed.transpose(*out.dims)
    out.name, out.attrs = "programmed_nm", {"units": "nm"}
    return out


def profile_extremes(programmings: list[Programming]) -> tuple[np.ndarray, np.ndarray]:
    """Smallest and largest programmed profile (nm) of every line of every programming.

    Concatenated over the programmings in order (works when the frames' ``x1`` cell
    counts differ, i.e. crossed programmings of a non-square map).
    """
    lo = np.concatenate([p.profiles_nm.values.min(axis=1) for p in programmings])
    hi = np.concatenate([p.profiles_nm.values.max(axis=1) for p in programmings])
    return lo, hi


def programming_rmsd(
    depth: xr.DataArray,
    width_mm: float,
    layers: int,
    *,
    crossed: bool = False,
    margin_mm: float = DEFAULT_MARGIN_MM,
    superposed: bool = False,
    extension: str = DEFAULT_EXTENSION,
) -> float:
    """RMSD (nm) of the desired map and its belt-programmed map (fig. 9), over the aperture.

    ``superposed=True`` uses instead what the lines deliver if every 1-D target is met:
    the Gaussian superposition of the programmed line times (a finer measure of what
    the programming alone costs).  For a masked map only aperture cells count.
    """
    progs = program(
        depth, width_mm, layers, crossed=crossed, margin_mm=margin_mm, extension=extension
    )
    if superposed:
        maps = []
        for p in progs:
            x1, x2 = map_coords(p.depth)
            m = make_map(
                superpose_lines(p.target_etching_time_s.values, x2, p.path, p.r_etch_nm_s),
                x1,
                x2,
                "m",
            )
            maps.append(_from_frame(m, p.rotated, p.workpiece_coords))
        prog = sum(maps[1:], maps[0])
    else:
        prog = programmed_map(progs)
    diff = np.asarray(depth.transpose("x1", "x2").values) - np.asarray(
        prog.transpose("x1", "x2").values
    )
    ap = map_aperture(depth)
    if ap is not None:
        diff = diff[ap]
    return float(np.sqrt(np.mean(diff * diff)))


def check_case_geometry(
    depth: xr.DataArray,
    width_mm: float,
    layers: int,
    *,
    margin_mm: float = DEFAULT_MARGIN_MM,
    crossed: bool = False,
    centre_size_mm: float | None = None,
    centre_margin_mm: float | None = None,
    name: str = "surface",
) -> dict:
    """Check a whole case's geometry before any work; ``ValueError`` naming what is wrong.

    Checks the map (an ``(x1, x2)`` DataArray with uniform, increasing mm coordinates,
    no infinities, a non-empty clear aperture), ``layers`` (2n), ``width_mm`` (> 0, at
    least two pixels across the lines, not wider than the clear aperture along ``x2``,
    and for ``crossed`` along ``x1`` too: the turned frame's ``x2``), ``margin_mm``
    (>= W/2) and, when given, the centre region of the metrics
    (:func:`vsibf.maps.metrics.region_masks`: it must not be empty).  Non-square maps (any
    extents and cell counts) are allowed everywhere.

    Returns
    -------
    dict
        ``full`` (bool), ``aperture_cells``, ``cells`` (``(n_x1, n_x2)``), ``pitch_mm``
        (``(dx1, dx2)``), ``aperture_x1_mm``, ``aperture_x2_mm`` (bounding box edges).
    """

    if not isinstance(crossed, (bool, np.bool_)):
        raise ValueError(f"crossed must be True or False, got {crossed!r}")
    layers = check_layers(layers)
    x1, x2 = map_coords(depth, name)
    ap = aperture_mask(depth, name)
    w = check_scalar("width_mm", width_mm, lo=0, lo_open=True)
    m = check_scalar("margin_mm", margin_mm, lo=0)
    if m < w / 2 * (1 - 1e-12):
        raise ValueError(
            f"margin_mm must be >= width_mm/2 = {w / 2:g} mm (layers must cover the part), got "
            f"{margin_mm!r}"
        )
    (lo1, hi1), (lo2, hi2) = aperture_bounds(depth, name)
    d1, d2 = float(x1[1] - x1[0]), float(x2[1] - x2[0])
    what = "part" if ap.all() else "clear aperture"
    checks = [("x2", hi2 - lo2, d2, "")]
    if crossed:
        checks.append(("x1", hi1 - lo1, d1, " (the crossed programming's lines run along x2)"))
    for dim, extent, pitch, why in checks:
        if w > extent * (1 + 1e-12):
            raise ValueError(
                f"width_mm={width_mm!r} is larger than the {what} of {name} ({extent:g} mm "
                f"along {dim}){why}; use a narrower removal width or a larger part"
            )
        if w < 2 * pitch * (1 - 1e-12):
            raise ValueError(
                f"width_mm={width_mm!r} is less than two pixels of {name} along {dim} "
                f"({pitch:g} mm each); the bands and cross-profiles would not be resolved"
            )
    if centre_size_mm is not None or centre_margin_mm is not None:
        kw = {"centre_margin_mm": centre_margin_mm}
        if centre_size_mm is not None:
            kw["centre_size_mm"] = centre_size_mm
        reg = region_masks(depth, **kw)
        if not reg["centre"].any():
            raise ValueError(
                f"the centre region of {name} is empty (centre_size_mm={centre_size_mm!r}, "
                f"centre_margin_mm={centre_margin_mm!r}, clear aperture "
                f"{hi1 - lo1:g} x {hi2 - lo2:g} mm)"
            )
    return {
        "full": bool(ap.all()),
        "aperture_cells": int(ap.sum()),
        "cells": (int(x1.size), int(x2.size)),
        "pitch_mm": (d1, d2),
        "aperture_x1_mm": (lo1, hi1),
        "aperture_x2_mm": (lo2, hi2),
    }


__all__ = [
    "DEFAULT_MARGIN_MM",
    "DEFAULT_REGULARIZATION",
    "DEFAULT_OUTSIDE_WEIGHT",
    "aperture_bounds",
    "check_case_geometry",
    "map_aperture",
    "prepare_depth",
    "profile_extremes",
    "Programming",
    "ScanLine",
    "ScanPath",
    "band_overlaps",
    "belt_map",
    "belt_maps",
    "belt_profiles",
    "check_layers",
    "deconvolve_lines",
    "line_cross_profiles",
    "program",
    "program_belt",
    "program_deconvolution",
    "programmed_map",
    "programming_rmsd",
    "raster",
    "superpose_lines",
]
