"""2-D variable-spot figuring (paper sec. 5.2): the pipeline of a case and Table 2.

The pipeline calls the modules that do one job each: :mod:`vsibf.programming.scan` (scan
paths), :mod:`vsibf.pipeline.linejobs` (line jobs on an executor, partial saves),
:mod:`vsibf.prediction.predict` (removal maps from trajectories), :mod:`vsibf.prediction.etchrate`
(etch-rate fine tuning), :mod:`vsibf.pipeline.casefiles` (netCDF files) and :mod:`vsibf.core.paper`
(the paper's published numbers).

Data flow of one case (:func:`run_case`)
---------------------------------------
0. Checks, before any work (:func:`check_case`): the map and geometry
   (:func:`vsibf.programming.scan.check_case_geometry`; NaN = outside the clear aperture,
   any extents and cell counts, crossed too), ``phi_min <= W <= phi0 <= phi_max``
   (:func:`check_machine`), ``pad_mm <= margin_mm`` and a non-empty centre region.
   Optionally the clear aperture's piston and tilt are removed
   (:attr:`FiguringSettings.remove_piston_tilt`); a masked map is then extended once
   past its aperture (:func:`figuring_depth`, Gerchberg with cutoff ``W`` by default),
   so every later step sees a finite map with an ``aperture`` coordinate.
1. Desired etch-depth map ``D = surface - min(surface) + piston`` (:func:`desired_depth`;
   the minimum over the clear aperture).
   The piston makes the smallest target reachable with the smallest aperture: at the
   eq.-6 speed a line's largest aperture delivers ``T_max / r`` and the smallest
   ``(phi_min/phi0)**2`` of that, so targets must not fall below
   ``c = safety * (phi_min/phi0)**2 / r`` times the largest one (:func:`auto_piston_nm`).
2. Scan path programming (:mod:`vsibf.programming.scan`): belt averaging (paper) or the
   bounded deconvolution (improved), once or crossed.
3. Scanning speed (eq. 6, ``v = r * 1.0645 * W / max(T)``).  Decision: ``"global"``
   (the paper's "constant scanning velocity": one speed for every line of the case,
   from the largest target of all lines) is the default; ``"per_line"`` gives each line
   the eq.-6 speed of its own largest target, which cuts the time of lines with little
   to remove.
4. Every line's programmed etching time is optimised with the 1-D optimiser
   (:func:`vsibf.pipeline.linejobs.optimize_line_job`: ``line_problem`` then
   ``optimize_line``, unless another callable is injected); lines are independent and
   run in parallel (:func:`vsibf.pipeline.linejobs.optimize_lines`).
5. Prediction: a line at ``x2 = c`` scanned along ``x1`` with ``phi1(t)`` and fixed
   ``phi2 = W`` removes ``r_etch * T(x1) * exp(-4 ln2 ((x2-c)/W)**2)``, where ``T`` is
   the line's eq.-4 etching time computed from its trajectory on the part's cells.
   Eq. 2 factorises at every instant and ``s2`` is constant along a line, so this
   separable form is the exact time integral of eq. 2 (a test checks it against a
   brute-force 2-D quadrature).  Crossed lines are predicted in the turned frame and
   turned back (they run along ``x2`` and spread along ``x1``).
6. Error map ``desired - predicted`` (with the ``aperture`` coordinate); RMS (piston
   removed) and PV over the whole clear aperture, its centre (240 x 240 mm of the
   paper's 300 x 300 mm; for other maps the aperture eroded by a margin,
   :func:`centre_region`) and the margin; total time ``sum(path_length / v_scan)``.

The machine is a parameter: ``FiguringSettings.limits`` (aperture range, motor limits;
:mod:`vsibf.core.machines`), ``phi0_mm`` (the beam's largest aperture, where the etch rate
peaks at ``r_etch_nm_s``) and the floor ratio that follows from them, so a 50 mm optic
with an 8 mm beam on a 1-20 mm device runs like the paper's 300 mm part with a 36 mm
beam.

Etch-rate fine tuning (sec. 5.2.2): with the trajectories fixed the prediction is
``sum_p rate_p * M_p`` (``M_p``: programming ``p``'s map at unit rate), so
``RMSD(rates)`` (no piston removed: it measures the overall shift) is quadratic in the
rates and its optimum is the least-squares solution
(:func:`vsibf.prediction.etchrate.etch_rate_closed_form`).
"""

from __future__ import annotations

import concurrent.futures as cf
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from ..core.machines import Machine
from ..core.motion import MachineLimits
from ..core.paper import PAPER_TABLE2
from ..core.parameters import TABLE1
from ..core.removal import GAUSS_AREA_PER_FWHM
from ..core.validation import check_choice, check_int, check_scalar
from ..maps.aperture import (
    APERTURE_COORD,
    DEFAULT_EXTENSION,
    EXTENSION_METHODS,
    aperture_mask,
    extend_map,
    is_full,
    map_values,
    remove_piston_tilt,
)
from ..maps.grid import map_coords
from ..maps.metrics import default_region, surface_metrics
from ..prediction.etchrate import (
    etch_rate_closed_form,
)
from ..prediction.predict import (
    SampledTrajectory,
    predict_programming,
    predicted_map,
)
from ..programming.scan import (
    DEFAULT_MARGIN_MM,
    DEFAULT_REGULARIZATION,
    Programming,
    check_case_geometry,
    check_layers,
    profile_extremes,
    program,
    program_deconvolution,
    programmed_map,
    programming_rmsd,
    raster,
)
from .linejobs import (
    LineJob,
    LineOptions,
    default_executor,
    optimize_lines,
)

#: Table 2 columns (in order).
TABLE2_COLUMNS = (
    "case",
    "layers",
    "width_mm",
    "crossed",
    "rms_whole_nm",
    "pv_whole_nm",
    "rms_centre_nm",
    "pv_centre_nm",
    "rms_margin_nm",
    "pv_margin_nm",
    "total_time_min",
)

# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class CaseSpec:
    """One row of Table 2.

    Attributes
    ----------
    name : str
        Row label (the ``case`` column).
    layers : int
        ``2n`` (positive even).
    width_mm : float
        Removal width ``W = phi2``, mm.
    crossed : bool
        Program twice, the second time a quarter turn on (each takes half the depth).
    method : str
        ``"belt"`` (the paper's belt averaging) or ``"deconvolution"`` (improved).
    speed : str
        ``"global"`` (one eq.-6 speed per case) or ``"per_line"``.
    fine_tune : bool
        Use the closed-form etch rates (sec. 5.2.2) of its programmings for the
        prediction (otherwise the programmed rate).
    margin_mm : float or None
        Preallocated margin, mm; None: from the beam, :func:`default_margin_mm`
        (``5/6 phi0``: the paper's 30 mm at ``phi0 = 36`` mm), resolved against the
        settings by :func:`resolve_spec` before any work.
    regularization : float
        Ridge weight of the deconvolution (see :func:`vsibf.programming.scan.deconvolve_lines`).
    r : float or None
        Eq.-6 factor for this case (``None``: the settings').  A smaller ``r`` scans more
        slowly, which gives the diaphragm, whose speed and acceleration are limited,
        more time per mm of line, at the cost of total time (``~ 1/r``).
    extra_piston_nm : float
        Added to the piston (auto or given), nm: it raises every target, so the apertures
        are wider and the relative change the diaphragm must make smaller, and the speed
        lower; costs time ``~ (max + P) / max``.
    """

    name: str
    layers: int
    width_mm: float
    crossed: bool = False
    method: str = "belt"
    speed: str = "global"
    fine_tune: bool = False
    margin_mm: float | None = None
    regularization: float = DEFAULT_REGULARIZATION
    r: float | None = None
    extra_piston_nm: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a string, got {self.name!r}")
        for flag in ("crossed", "fine_tune"):
            if not isinstance(getattr(self, flag), (bool, np.bool_)):
                raise ValueError(f"{flag} must be True or False, got {getattr(self, flag)!r}")
        check_scalar("extra_piston_nm", self.extra_piston_nm, lo=0)
        check_layers(self.layers)
        if self.r is not None:
            check_scalar("r", self.r, lo=0, hi=1, lo_open=True)
        check_scalar("width_mm", self.width_mm, lo=0, lo_open=True)
        check_choice("method", self.method, ("belt", "deconvolution"))
        check_choice("speed", self.speed, ("global", "per_line"))
        if self.margin_mm is not None:
            check_scalar("margin_mm", self.margin_mm, lo=0)


@dataclass(frozen=True)
class FiguringSettings:
    """Machine and optimiser settings shared by all cases (defaults: paper Table 1).

    Attributes
    ----------
    limits : MachineLimits
        Diaphragm motor limits and aperture range ``[phi_min, phi_max]``, mm
        (e.g. :data:`vsibf.core.machines.NUDT_2025`).
    r : float
        Empirical factor of eq. 6.
    max_iter : int
        Iteration limit of the 1-D optimiser.
    r_etch_nm_s : float
        Peak etch rate (at aperture ``phi0``) the times are programmed for, nm/s.
    piston_nm : float or None
        Piston added to ``surface - min``, nm; ``None``: :func:`auto_piston_nm`.
    floor_safety : float
        Factor on the reachable floor ``(phi_min/phi0)**2 / r`` (>= 1).
    centre_size_mm : float or None
        Side of the centre square of the metrics, mm.
    optimizer_options : dict
        Extra keyword arguments for the line optimiser (for the default,
        :func:`vsibf.pipeline.linejobs.optimize_line_job`: ``division``, a
        :class:`vsibf.line.problem.DivisionOptions`, and the keywords of
        :func:`vsibf.line.solve.optimize_line`).
    phi0_mm : float or None
        Largest aperture the beam is used at (the removal model's ``phi0``, where the
        etch rate peaks at ``r_etch_nm_s``), mm; ``None``: ``limits.phi_max_mm``.  An
        8 mm beam on a 1-20 mm device: ``phi0_mm=8``; the lines then use apertures in
        ``[phi_min, phi0]`` (:attr:`line_limits`).  Must satisfy
        ``phi_min < phi0 <= phi_max``.
    remove_piston_tilt : bool
        Remove the clear aperture's piston and tilt (least-squares plane,
        :func:`vsibf.maps.aperture.remove_piston_tilt`) before the desired map: a shop
        aligns tilt away rather than etching it.  What was removed is kept in
        :attr:`CaseResult.piston_tilt`.
    extension : str or None
        How a masked map is extended past its clear aperture (one of
        :data:`vsibf.maps.aperture.EXTENSION_METHODS`); ``None``:
        :data:`vsibf.maps.aperture.DEFAULT_EXTENSION` (Gerchberg, cutoff ``W``).
    pad_mm : float or None
        Masked map: the programmed grid is the aperture's bounding box grown by
        ``pad_mm`` (mm) on every side (``None``: the map's own grid); at most the
        case's ``margin_mm``.
    centre_margin_mm : float or None
        Centre of the metrics = the clear aperture eroded by this width, mm (any
        shape).  When neither this nor ``centre_size_mm`` is given: a full map's centre
        is the centred square of 0.8 x its extent (the paper's 240 of 300 mm), a masked
        map's the aperture eroded by 0.1 x the aperture's smaller extent
        (:func:`vsibf.maps.metrics.default_region`).
    """

    limits: MachineLimits = TABLE1.limits
    r: float = TABLE1.r
    max_iter: int = TABLE1.n_iter_max
    r_etch_nm_s: float = TABLE1.r_etch_max_nm_s
    piston_nm: float | None = None
    floor_safety: float = 1.5
    centre_size_mm: float | None = None
    optimizer_options: dict = field(default_factory=dict)
    phi0_mm: float | None = None
    remove_piston_tilt: bool = False
    extension: str | None = None
    pad_mm: float | None = None
    centre_margin_mm: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.limits, MachineLimits):
            raise ValueError(f"limits must be a MachineLimits, got {type(self.limits).__name__}")
        check_scalar("r", self.r, lo=0, hi=1, lo_open=True)
        check_int("max_iter", self.max_iter, lo=0)
        if not isinstance(self.optimizer_options, dict):
            raise ValueError(f"optimizer_options must be a dict, got {self.optimizer_options!r}")
        check_scalar("r_etch_nm_s", self.r_etch_nm_s, lo=0, lo_open=True)
        if self.piston_nm is not None:
            check_scalar("piston_nm", self.piston_nm, lo=0)
        check_scalar("floor_safety", self.floor_safety, lo=1)
        if self.centre_size_mm is not None:
            check_scalar("centre_size_mm", self.centre_size_mm, lo=0, lo_open=True)
        if self.centre_margin_mm is not None:
            check_scalar("centre_margin_mm", self.centre_margin_mm, lo=0)
            if self.centre_size_mm is not None:
                raise ValueError(
                    f"give centre_size_mm ({self.centre_size_mm!r}) or centre_margin_mm "
                    f"({self.centre_margin_mm!r}), not both"
                )
        if self.phi0_mm is not None:
            lim = self.limits
            check_scalar("phi0_mm", self.phi0_mm, lo=0, lo_open=True)
            if self.phi0_mm > lim.phi_max_mm * (1 + 1e-12) or self.phi0_mm <= lim.phi_min_mm:
                raise ValueError(
                    f"phi0_mm={self.phi0_mm!r} must lie in the diaphragm's range "
                    f"(phi_min_mm={lim.phi_min_mm:g}, phi_max_mm={lim.phi_max_mm:g}] mm: the "
                    "beam cannot be used at an aperture the machine does not open to"
                )
        if not isinstance(self.remove_piston_tilt, (bool, np.bool_)):
            raise ValueError(
                f"remove_piston_tilt must be True or False, got {self.remove_piston_tilt!r}"
            )
        if self.extension is not None:
            check_choice("extension", self.extension, EXTENSION_METHODS)
        if self.pad_mm is not None:
            check_scalar("pad_mm", self.pad_mm, lo=0)

    @classmethod
    def for_machine(cls, machine: Machine, **kwargs: Any) -> FiguringSettings:
        """Settings for a :class:`vsibf.core.machines.Machine` (its diaphragm, beam and rate).

        ``kwargs`` set the other fields (``r``, ``max_iter``, ``pad_mm`` ...).
        """
        if not isinstance(machine, Machine):
            raise ValueError(f"machine must be a Machine, got {type(machine).__name__}")
        for k in ("limits", "phi0_mm", "r_etch_nm_s"):
            if k in kwargs:
                raise ValueError(f"{k} comes from the machine; do not pass it (got {kwargs[k]!r})")
        return cls(
            limits=machine.diaphragm,
            phi0_mm=machine.phi0_mm,
            r_etch_nm_s=machine.peak_rate_nm_s,
            **kwargs,
        )

    @property
    def phi0_eff_mm(self) -> float:
        """The removal model's ``phi0`` in use, mm (``phi0_mm`` or ``limits.phi_max_mm``)."""
        return self.limits.phi_max_mm if self.phi0_mm is None else float(self.phi0_mm)

    @property
    def line_limits(self) -> MachineLimits:
        """The limits the lines are optimised with: the apertures ``[phi_min, phi0]``."""
        if self.phi0_eff_mm >= self.limits.phi_max_mm:
            return self.limits
        return replace(self.limits, phi_max_mm=self.phi0_eff_mm)

    def line_options(self) -> LineOptions:
        """How every line is optimised (:class:`vsibf.pipeline.linejobs.LineOptions`)."""
        return LineOptions(
            limits=self.line_limits,
            phi0_mm=self.phi0_eff_mm,
            r=self.r,
            max_iter=self.max_iter,
            extra=dict(self.optimizer_options),
        )

    @property
    def floor_ratio(self) -> float:
        """Smallest reachable target over the line's largest: ``safety (phi_min/phi0)^2 / r``."""
        return self.floor_safety * (self.limits.phi_min_mm / self.phi0_eff_mm) ** 2 / self.r


#: Default margin over the beam's ``phi0``: the paper's 30 mm at 36 mm (5/6).
MARGIN_PER_PHI0 = (5.0, 6.0)


def default_margin_mm(phi0_mm: float) -> float:
    """Preallocated margin of a case, mm: ``5/6 phi0`` (the paper's 30 mm at ``phi0 = 36`` mm).

    The lines run this far past the part so the beam (of size up to ``phi0``) enters and
    leaves it at the programmed speed.
    """
    phi0 = check_scalar("phi0_mm", phi0_mm, lo=0, lo_open=True)
    return phi0 * MARGIN_PER_PHI0[0] / MARGIN_PER_PHI0[1]


def resolve_spec(spec: CaseSpec, settings: FiguringSettings) -> CaseSpec:
    """The spec with every length it leaves to the machine filled in (``margin_mm``)."""
    if not isinstance(spec, CaseSpec):
        raise ValueError(f"spec must be a CaseSpec, got {type(spec).__name__}")
    if spec.margin_mm is not None:
        return spec
    return replace(spec, margin_mm=default_margin_mm(settings.phi0_eff_mm))


def check_machine(spec: CaseSpec, settings: FiguringSettings) -> None:
    """``ValueError`` unless the case's removal width fits the machine: ``phi_min <= W <= phi0``.

    ``W = phi2`` is a fixed aperture of the same diaphragm, so it must be one the
    machine opens to (``phi_min <= W <= phi_max``) and no wider than the beam's
    ``phi0`` (the removal model's largest aperture).
    """
    lim = settings.limits
    w = float(spec.width_mm)
    if w < lim.phi_min_mm * (1 - 1e-12) or w > lim.phi_max_mm * (1 + 1e-12):
        raise ValueError(
            f"width_mm={spec.width_mm!r} (case {spec.name!r}) is outside the diaphragm's "
            f"aperture range [{lim.phi_min_mm:g}, {lim.phi_max_mm:g}] mm "
            "(settings.limits.phi_min_mm/phi_max_mm)"
        )
    if w > settings.phi0_eff_mm * (1 + 1e-12):
        raise ValueError(
            f"width_mm={spec.width_mm!r} (case {spec.name!r}) is larger than the beam's "
            f"phi0_mm={settings.phi0_eff_mm:g} mm; use W <= phi0"
        )


# --------------------------------------------------------------------------- desired map


def desired_depth(surface: xr.DataArray, piston_nm: float = 0.0) -> xr.DataArray:
    """Desired etch-depth map (nm): ``surface - min(surface) + piston_nm``.

    The minimum is over the clear aperture (the ``aperture`` coordinate, else the
    finite cells): cells outside it (NaN, or an extension) do not set the depth.  NaN
    and the ``aperture`` coordinate are kept.
    """
    map_coords(surface)
    p = check_scalar("piston_nm", piston_nm, lo=0)
    lo = float(map_values(surface)[aperture_mask(surface)].min())
    d = surface.transpose("x1", "x2") - lo + p
    d.name, d.attrs = "desired_nm", {"units": "nm", "piston_nm": p}
    return d


def centre_region(
    surface: xr.DataArray, settings: FiguringSettings
) -> tuple[float | None, float | None]:
    """``(centre_size_mm, centre_margin_mm)`` of the metrics for a map (one is None).

    The settings' value when given; otherwise the map's own
    (:func:`vsibf.maps.metrics.default_region`: a full square map's centred square of
    0.8 x its extent, the paper's 240 of 300 mm; any other map's clear aperture eroded by
    0.1 x its smaller extent).
    """
    if settings.centre_margin_mm is not None:
        return None, float(settings.centre_margin_mm)
    if settings.centre_size_mm is not None:
        return float(settings.centre_size_mm), None
    region = default_region(surface)
    return region.get("centre_size_mm"), region.get("centre_margin_mm")


def check_case(surface: xr.DataArray, spec: CaseSpec, settings: FiguringSettings) -> dict:
    """Everything about a case that can be wrong, checked before any work (``ValueError``).

    The map and geometry (:func:`vsibf.programming.scan.check_case_geometry`: NaN means
    outside the clear aperture, any extents and cell counts, crossed too), the centre
    region of the metrics, the removal width against the machine
    (:func:`check_machine`) and ``pad_mm <= margin_mm``.  Returns the geometry dict.
    """
    spec = resolve_spec(spec, settings)
    if spec.r is not None:
        settings = replace(settings, r=spec.r)
    if settings.floor_ratio >= 1:
        raise ValueError(
            f"floor ratio {settings.floor_ratio!r} >= 1: phi_min too close to phi0 for "
            f"r={settings.r!r}"
        )
    check_machine(spec, settings)
    size, margin = centre_region(surface, settings)
    geo = check_case_geometry(
        surface,
        spec.width_mm,
        spec.layers,
        margin_mm=spec.margin_mm,
        crossed=spec.crossed,
        centre_size_mm=size,
        centre_margin_mm=margin,
    )
    if settings.pad_mm is not None and settings.pad_mm > spec.margin_mm * (1 + 1e-12):
        raise ValueError(
            f"pad_mm={settings.pad_mm!r} must not exceed the case's margin_mm="
            f"{spec.margin_mm!r} (case {spec.name!r}): the lines reach margin_mm past the "
            "aperture"
        )
    return geo


def figuring_depth(
    surface: xr.DataArray, spec: CaseSpec, settings: FiguringSettings
) -> tuple[xr.DataArray, dict | None]:
    """Depth map to figure before the piston, and the piston/tilt removed (or None).

    Optional piston/tilt removal (:attr:`FiguringSettings.remove_piston_tilt`), then
    ``surface - min`` over the clear aperture (:func:`desired_depth`), then, for a
    masked map, one extension past the aperture
    (:func:`vsibf.maps.aperture.extend_map`, method ``settings.extension``, cutoff ``W``,
    ``pad_mm``): the returned map is finite and carries the ``aperture`` coordinate.
    """
    info = None
    s = surface
    if settings.remove_piston_tilt:
        s, info = remove_piston_tilt(surface, tilt=True)
    base = desired_depth(s, 0.0)
    if APERTURE_COORD not in base.coords and not is_full(base):
        base = extend_map(
            base,
            settings.extension or DEFAULT_EXTENSION,
            cutoff_mm=spec.width_mm,
            pad_mm=settings.pad_mm,
        )
    return base, info


def auto_piston_nm(depth: xr.DataArray, spec: CaseSpec, settings: FiguringSettings) -> float:
    """Smallest piston (nm) that keeps every programmed target above the reachable floor.

    With floor ratio ``c`` (:attr:`FiguringSettings.floor_ratio`) a line needs
    ``min + P >= c (max + P)``, i.e. ``P >= (c max - min) / (1 - c)``, over the
    relevant maximum: the case's largest belt profile for a global speed, each line's
    own for per-line speeds (profiles of the belt programming of ``depth``; a masked
    map is extended first, :func:`figuring_depth`).
    """
    spec = resolve_spec(spec, settings)
    c = settings.floor_ratio
    if c >= 1:
        raise ValueError(f"floor ratio {c!r} >= 1: phi_min too close to phi0 for r={settings.r!r}")
    progs = program(
        depth,
        spec.width_mm,
        spec.layers,
        crossed=spec.crossed,
        margin_mm=spec.margin_mm,
        extension=settings.extension or DEFAULT_EXTENSION,
    )
    lo, hi = profile_extremes(progs)
    top = hi.max() if spec.speed == "global" else hi
    # Crossed programmings each take half of depth + P: the condition scales, P does not change.
    need = (c * top - lo) * (1.0 if not spec.crossed else 2.0) / (1 - c)
    return float(max(0.0, np.max(need)))


# --------------------------------------------------------------------------- cases


@dataclass
class CaseResult:
    """Everything one case produced (maps in nm on the part, workpiece frame).

    For a masked part the maps are on the programmed (extended) grid and carry the
    ``aperture`` coordinate; :attr:`predicted` and :attr:`error` are NaN outside the
    clear aperture (the unit maps keep the whole grid); every metric is over the clear
    aperture.  ``centre_size_mm``
    or ``centre_margin_mm`` (mm, one of them set) define the centre region of the
    metrics (:func:`vsibf.maps.metrics.region_masks`); ``piston_tilt`` is what
    :func:`vsibf.maps.aperture.remove_piston_tilt` removed (None when it was not asked for).
    """

    spec: CaseSpec
    desired: xr.DataArray
    programmed: xr.DataArray
    predicted: xr.DataArray
    unit_maps: list[xr.DataArray]
    rates_nm_s: np.ndarray
    programmings: list[Programming]
    trajectories: list[list[SampledTrajectory]]
    v_scan_mm_s: list[np.ndarray]
    piston_nm: float
    centre_size_mm: float | None
    centre_margin_mm: float | None = None
    piston_tilt: dict | None = None
    #: The diaphragm's limits the lines were optimised with (``settings.line_limits``).
    limits: MachineLimits | None = None

    @property
    def aperture(self) -> np.ndarray:
        """Clear aperture on the maps' grid, ``(x1, x2)`` boolean (all True for a full map)."""
        return aperture_mask(self.desired)

    @property
    def error(self) -> xr.DataArray:
        """Error map ``desired - predicted`` (nm); keeps a masked map's ``aperture`` coordinate."""
        d = self.desired.transpose("x1", "x2")
        e = d - self.predicted.transpose("x1", "x2")
        if e.shape != d.shape:
            raise ValueError(
                f"predicted map {self.predicted.shape} does not align with the desired map "
                f"{d.shape} (coordinates differ)"
            )
        if APERTURE_COORD in d.coords:
            e = e.assign_coords({APERTURE_COORD: d.coords[APERTURE_COORD]})
            e = e.where(d.coords[APERTURE_COORD])  # a measured part: NaN off its CA
        e.name, e.attrs = "error_nm", {"units": "nm"}
        return e

    @property
    def path_length_mm(self) -> float:
        return float(sum(p.path.path_length_mm for p in self.programmings))

    @property
    def n_lines(self) -> int:
        return sum(len(p.path.lines) for p in self.programmings)

    @property
    def total_time_s(self) -> float:
        """``sum over lines of path_length / v_scan``, s."""
        return float(
            sum(
                np.sum(p.path.path_lengths_mm / v)
                for p, v in zip(self.programmings, self.v_scan_mm_s)
            )
        )

    @property
    def line_rmsd_s(self) -> np.ndarray:
        """Each line's RMSD of achieved vs programmed etching time, s."""
        return np.concatenate(
            [[float(getattr(t, "rmsd_s", np.nan)) for t in ts] for ts in self.trajectories]
        )

    @property
    def regions(self) -> dict[str, float]:
        """The centre region of the metrics as keywords of
        :func:`vsibf.maps.metrics.surface_metrics`: ``{"centre_size_mm": ...}`` or
        ``{"centre_margin_mm": ...}`` (mm)."""
        if self.centre_margin_mm is not None:
            return {"centre_margin_mm": float(self.centre_margin_mm)}
        if self.centre_size_mm is None:
            raise ValueError("a CaseResult needs centre_size_mm or centre_margin_mm, got neither")
        return {"centre_size_mm": float(self.centre_size_mm)}

    def region_metrics(self, da: xr.DataArray) -> dict[str, float]:
        """RMS/PV (map units, nm) of any map on the case's grid over its regions."""
        return surface_metrics(da, **self.regions)

    def metrics(self) -> dict[str, float]:
        """RMS/PV (nm) of the error over the clear aperture, its centre and margin."""
        return self.region_metrics(self.error)

    def initial_metrics(self) -> dict[str, float]:
        """RMS/PV (nm) of the map to figure (the desired map) over the same regions."""
        return self.region_metrics(self.desired)

    def row(self) -> dict:
        """Table 2 row (:data:`TABLE2_COLUMNS`)."""
        m = self.metrics()
        return {
            "case": self.spec.name,
            "layers": self.spec.layers,
            "width_mm": float(self.spec.width_mm),
            "crossed": bool(self.spec.crossed),
            **m,
            "total_time_min": self.total_time_s / 60.0,
        }

    def to_dataset(self, *, float32: bool = True) -> xr.Dataset:
        """Maps and per-line data for netCDF (``engine="scipy"``)."""
        dt = np.float32 if float32 else np.float64
        ds = xr.Dataset(
            {
                "desired_nm": self.desired.astype(dt),
                "programmed_nm": self.programmed.astype(dt),
                "predicted_nm": self.predicted.astype(dt),
            }
        )
        for i, m in enumerate(self.unit_maps, 1):
            ds[f"unit_map_{i}_nm"] = m.transpose("x1", "x2").astype(dt)
            ds[f"unit_map_{i}_nm"].attrs = {
                "units": "nm",
                "long_name": f"removal of programming {i} at 1 nm/s",
            }
        for v in ds.data_vars:
            ds[v].attrs.setdefault("units", "nm")
        if APERTURE_COORD in self.desired.coords:
            # netCDF-3 has no boolean type: xarray writes int8 and reads it back as bool.
            ap = self.desired.coords[APERTURE_COORD].transpose("x1", "x2")
            ds = ds.assign_coords({APERTURE_COORD: (("x1", "x2"), np.asarray(ap.values, bool))})
        extra: dict[str, Any] = {}
        if self.centre_size_mm is not None:
            extra["centre_size_mm"] = float(self.centre_size_mm)
        if self.centre_margin_mm is not None:
            extra["centre_margin_mm"] = float(self.centre_margin_mm)
        for k, v in (self.piston_tilt or {}).items():
            extra[f"removed_{k}"] = float(v)
        ds.attrs = {
            "case": self.spec.name,
            "layers": self.spec.layers,
            "width_mm": float(self.spec.width_mm),
            "crossed": int(self.spec.crossed),
            "method": self.spec.method,
            "speed": self.spec.speed,
            "margin_mm": float(self.spec.margin_mm),
            "piston_nm": self.piston_nm,
            "rates_nm_s": np.asarray(self.rates_nm_s, float),
            "total_time_s": self.total_time_s,
            "path_length_mm": self.path_length_mm,
            **extra,
        }
        return ds


def clip_to_aperture(pred: xr.DataArray, desired: xr.DataArray) -> xr.DataArray:
    """``pred`` on ``desired``'s grid, NaN outside a measured part's clear aperture.

    A full map (no ``aperture`` coordinate) is returned as it is.  The unit maps keep the
    whole programmed grid (the etch-rate fit uses them on the aperture only).
    """
    p = pred.transpose("x1", "x2")
    d = desired.transpose("x1", "x2")
    if APERTURE_COORD not in d.coords:
        return p
    out = p.assign_coords({APERTURE_COORD: d.coords[APERTURE_COORD]})
    out = out.where(d.coords[APERTURE_COORD])
    out.name, out.attrs = pred.name, dict(pred.attrs)
    return out


def _speeds(
    progs: Sequence[Programming], spec: CaseSpec, settings: FiguringSettings
) -> list[np.ndarray]:
    """Eq.-6 scanning speed of every line, mm/s (global or per line)."""
    k = settings.r * GAUSS_AREA_PER_FWHM * spec.width_mm
    tmax = [np.max(p.target_etching_time_s.values, axis=1) for p in progs]
    if np.min(np.concatenate(tmax)) <= 0:
        raise ValueError("a line has no positive target etching time; add a piston (piston_nm > 0)")
    if spec.speed == "global":
        g = max(float(t.max()) for t in tmax)
        return [np.full(t.size, k / g) for t in tmax]
    return [k / t for t in tmax]


def scan_speeds(
    progs: Sequence[Programming], spec: CaseSpec, settings: FiguringSettings
) -> list[np.ndarray]:
    """Eq.-6 scanning speed of every line of ``progs``, mm/s (as :func:`run_case` uses)."""
    return _speeds(progs, spec, settings)


def build_programmings(
    surface: xr.DataArray, spec: CaseSpec, settings: FiguringSettings
) -> tuple[xr.DataArray, list[Programming], float]:
    """Desired map (with piston) and the case's programmings: ``(desired, progs, piston_nm)``.

    The case is checked first (:func:`check_case`); a masked map is extended once
    (:func:`figuring_depth`), and the desired map carries its ``aperture`` coordinate.
    """
    desired, progs, piston, _ = _build(surface, spec, settings)
    return desired, progs, piston


def _build(
    surface: xr.DataArray, spec: CaseSpec, settings: FiguringSettings
) -> tuple[xr.DataArray, list[Programming], float, dict | None]:
    spec = resolve_spec(spec, settings)
    check_case(surface, spec, settings)
    base, tilt = figuring_depth(surface, spec, settings)
    piston = (
        settings.piston_nm
        if settings.piston_nm is not None
        else auto_piston_nm(base, spec, settings)
    )
    piston += spec.extra_piston_nm
    desired = desired_depth(base, piston)
    ext = settings.extension or DEFAULT_EXTENSION
    if spec.method == "belt":
        progs = program(
            desired,
            spec.width_mm,
            spec.layers,
            crossed=spec.crossed,
            margin_mm=spec.margin_mm,
            r_etch_nm_s=settings.r_etch_nm_s,
            extension=ext,
        )
    else:
        # Floor of each line = floor ratio x the largest target (the case's or the line's);
        # the largest comes from the previous solve (first unbounded), repeated twice.
        share = 0.5 if spec.crossed else 1.0
        turns = (False, True) if spec.crossed else (False,)

        def solve(floors):
            return [
                program_deconvolution(
                    desired * share,
                    spec.width_mm,
                    spec.layers,
                    margin_mm=spec.margin_mm,
                    r_etch_nm_s=settings.r_etch_nm_s,
                    floor_s=f,
                    regularization=spec.regularization,
                    rotated=t,
                    extension=ext,
                )
                for t, f in zip(turns, floors)
            ]

        progs = solve([0.0] * len(turns))
        for _ in range(2):
            tmax = [np.max(p.target_etching_time_s.values, axis=1) for p in progs]
            top = max(float(t.max()) for t in tmax)
            progs = solve(
                [
                    settings.floor_ratio * (np.full(t.size, top) if spec.speed == "global" else t)
                    for t in tmax
                ]
            )
    return desired, progs, piston, tilt


def line_jobs(
    progs: Sequence[Programming], speeds: Sequence[np.ndarray], settings: FiguringSettings
) -> list[LineJob]:
    """One :class:`LineJob` per line of every programming."""
    options = settings.line_options()
    jobs = []
    for pi, (p, v) in enumerate(zip(progs, speeds)):
        x1, _ = map_coords(p.depth)
        T = p.target_etching_time_s.values
        for ln in p.path.lines:
            jobs.append(
                LineJob(
                    key=(pi, ln.index),
                    s_mm=x1,
                    target_etching_time_s=np.array(T[ln.index]),
                    phi2_mm=p.path.width_mm,
                    v_scan_mm_s=float(v[ln.index]),
                    start_mm=ln.start_mm,
                    end_mm=ln.end_mm,
                    direction=ln.direction,
                    options=options,
                )
            )
    return jobs


def run_case(
    surface: xr.DataArray,
    spec: CaseSpec,
    settings: FiguringSettings = FiguringSettings(),
    *,
    optimizer: Callable | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    partial_dir: str | Path | None = None,
) -> CaseResult:
    """Program, optimise every line, predict and measure one case (see the module docstring).

    Parameters
    ----------
    surface : xarray.DataArray
        Surface height map (nm) over ``x1, x2`` (mm); the desired depth is derived from it.
    spec : CaseSpec
    settings : FiguringSettings
    optimizer : callable, optional
        Line optimiser with the signature of
        :func:`vsibf.pipeline.linejobs.optimize_line_job` (the default).
    executor : concurrent.futures.Executor, optional
        Where lines run (default: a process pool on the available cores).
    progress : bool
        Show a tqdm progress bar.
    partial_dir : path, optional
        Folder where finished lines are streamed as they complete
        (``partial_<case>.lines/``) and gathered into ``partial_<case>.nc`` if a line fails
        or the run is interrupted (see :mod:`vsibf.pipeline.linejobs`).
    """
    spec = resolve_spec(spec, settings)
    if spec.r is not None:
        settings = replace(settings, r=spec.r)
    desired, progs, piston, tilt = _build(surface, spec, settings)
    speeds = _speeds(progs, spec, settings)
    jobs = line_jobs(progs, speeds, settings)
    safe = "".join(ch if ch.isalnum() else "_" for ch in spec.name)
    partial = Path(partial_dir) / f"partial_{safe}.nc" if partial_dir is not None else None
    res = optimize_lines(
        jobs,
        optimizer=optimizer,
        executor=executor,
        progress=progress,
        desc=spec.name,
        partial_path=partial,
    )
    trajs = [[res[(pi, ln.index)] for ln in p.path.lines] for pi, p in enumerate(progs)]
    unit = [
        predict_programming(p, t, settings.phi0_eff_mm).transpose("x1", "x2")
        for p, t in zip(progs, trajs)
    ]
    if spec.fine_tune:
        rates, _ = etch_rate_closed_form(desired, unit, nonnegative=True)
    else:
        rates = np.full(len(unit), settings.r_etch_nm_s)
    pred = clip_to_aperture(predicted_map(unit, rates), desired)
    size, margin = centre_region(surface, settings)
    return CaseResult(
        spec,
        desired,
        programmed_map(progs),
        pred,
        unit,
        np.asarray(rates, float),
        progs,
        trajs,
        speeds,
        piston,
        size,
        margin,
        tilt,
        settings.line_limits,
    )


def run_cases(
    surface: xr.DataArray,
    specs: Sequence[CaseSpec],
    settings: FiguringSettings = FiguringSettings(),
    *,
    optimizer: Callable | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    partial_dir: str | Path | None = None,
) -> list[CaseResult]:
    """:func:`run_case` for several cases, sharing one executor (all checked up front)."""
    for s in specs:
        check_case(surface, s, settings)
    own = executor is None
    ex = default_executor() if own else executor
    try:
        return [
            run_case(
                surface,
                s,
                settings,
                optimizer=optimizer,
                executor=ex,
                progress=progress,
                partial_dir=partial_dir,
            )
            for s in specs
        ]
    finally:
        if own:
            ex.shutdown()


def fine_tuned(
    result: CaseResult, name: str | None = None, *, nonnegative: bool = True
) -> CaseResult:
    """The same case with its programmings' etch rates set to the closed-form optimum.

    The trajectories stay as they are (sec. 5.2.2: only the source-workpiece distance
    changes), so the total time is unchanged; the rates are kept non-negative.
    """
    rates, _ = etch_rate_closed_form(result.desired, result.unit_maps, nonnegative=nonnegative)
    pred = clip_to_aperture(predicted_map(result.unit_maps, rates), result.desired)
    spec = replace(result.spec, name=name or f"{result.spec.name} fine-tuned", fine_tune=True)
    return replace(result, spec=spec, predicted=pred, rates_nm_s=np.asarray(rates, float))


def table2(results: Sequence[CaseResult]) -> pd.DataFrame:
    """Table 2 (one row per case, :data:`TABLE2_COLUMNS`)."""
    return pd.DataFrame([r.row() for r in results], columns=list(TABLE2_COLUMNS))


def compare_with_paper(table: pd.DataFrame) -> pd.DataFrame:
    """Side-by-side table of the paper's three cases: ``case, quantity, ours, paper, ratio``."""
    rows = []
    for name, ref in PAPER_TABLE2.items():
        ours = table[table["case"] == name]
        if ours.empty:
            continue
        o = ours.iloc[0]
        for q in TABLE2_COLUMNS[4:]:
            rows.append(
                {
                    "case": name,
                    "quantity": q,
                    "ours": float(o[q]),
                    "paper": float(ref[q]),
                    "ratio": float(o[q]) / float(ref[q]),
                }
            )
    return pd.DataFrame(rows, columns=["case", "quantity", "ours", "paper", "ratio"])


def programming_rmsd_grid(
    surface: xr.DataArray,
    widths_mm: Sequence[float],
    layers: Sequence[int],
    *,
    margin_mm: float = DEFAULT_MARGIN_MM,
) -> pd.DataFrame:
    """Fig. 9 data: RMSD (nm) of desired and programmed maps over ``W`` and ``2n``, crossed or not.

    Columns ``width_mm, layers, crossed, rmsd_programmed_nm, rmsd_superposed_nm`` (see
    :func:`vsibf.programming.scan.programming_rmsd`).
    """

    d = desired_depth(surface)
    for w in widths_mm:
        for n in layers:
            raster(d, w, n, margin_mm)
    rows = []
    for w in widths_mm:
        for n in layers:
            for crossed in (False, True):
                rows.append(
                    {
                        "width_mm": float(w),
                        "layers": int(n),
                        "crossed": crossed,
                        "rmsd_programmed_nm": programming_rmsd(
                            d, w, n, crossed=crossed, margin_mm=margin_mm
                        ),
                        "rmsd_superposed_nm": programming_rmsd(
                            d, w, n, crossed=crossed, margin_mm=margin_mm, superposed=True
                        ),
                    }
                )
    return pd.DataFrame(rows)


def case_details(results: Sequence[CaseResult], reference: str | None = None) -> pd.DataFrame:
    """Per-case details: method, lines, path length, speeds, piston, rates, line fits, time ratio.

    ``time_ratio`` is the total time over that of the case named ``reference``.
    """
    ref = next((r.total_time_s for r in results if r.spec.name == reference), None)
    rows = []
    for r in results:
        v = np.concatenate(r.v_scan_mm_s)
        rates = list(np.asarray(r.rates_nm_s, float)) + [float("nan")]
        rows.append(
            {
                "case": r.spec.name,
                "method": r.spec.method,
                "speed": r.spec.speed,
                "fine_tune": bool(r.spec.fine_tune),
                "lines": r.n_lines,
                "path_length_mm": r.path_length_mm,
                "v_scan_min_mm_s": float(v.min()),
                "v_scan_max_mm_s": float(v.max()),
                "piston_nm": r.piston_nm,
                "rate1_nm_s": rates[0],
                "rate2_nm_s": rates[1],
                "line_rmsd_mean_s": float(np.mean(r.line_rmsd_s)),
                "line_rmsd_max_s": float(np.max(r.line_rmsd_s)),
                "time_ratio": r.total_time_s / ref if ref else float("nan"),
            }
        )
    return pd.DataFrame(rows)


__all__ = [
    "CaseResult",
    "CaseSpec",
    "FiguringSettings",
    "TABLE2_COLUMNS",
    "auto_piston_nm",
    "build_programmings",
    "MARGIN_PER_PHI0",
    "case_details",
    "clip_to_aperture",
    "default_margin_mm",
    "compare_with_paper",
    "desired_depth",
    "fine_tuned",
    "line_jobs",
    "programming_rmsd_grid",
    "resolve_spec",
    "run_case",
    "run_cases",
    "table2",
]
