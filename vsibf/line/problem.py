"""One scan line as an optimisation problem: the description, the pattern, the forward model.

A line is scanned at constant speed ``v_scan`` (mm/s) from ``start_mm`` to ``end_mm``
while the diaphragm motor runs a chain of rest-to-rest trapezoids (the S-curve
transformation, paper sec. 4.2): one move per S-curve of the target spline, from the
aperture at one division point to the next, starting and ending when the beam passes
them.  Three objects describe it:

:class:`LineProblem`
    Everything fixed: target (s over mm), spline, division points, limits, speed, path
    ends, quadrature settings.  Built by :func:`line_problem`, which validates the input
    before any work.  Frozen and picklable (a line job can carry it to a worker).
:class:`LinePattern`
    The layout of the decision vector ``x``: the aperture at every division point (mm),
    two shape numbers of every move in ``[0, 1]`` (:func:`vsibf.core.motion.shaped_trapezoid`)
    and, optionally, the shift of every interior division time (s).  ``pack``,
    ``unpack``, ``bounds``, ``scale`` and the slices of each part; no other code indexes
    ``x``.
:class:`LineModel`
    The etching time (s) on the target grid for a pattern: a pure function of ``x``.

Feasibility by construction
---------------------------
Every point of the pattern's box is a feasible trajectory: the shape numbers map the unit
square onto the ramps that respect ``v_u`` and ``a_u`` for the move's distance and
duration, and :meth:`LineProblem.moves` projects the apertures onto the range and, in
scan order, onto the distances each move can cover in its time
(:func:`vsibf.core.motion.max_rest_to_rest_distance`).  So a bounded optimiser (pattern
search, ``least_squares``, Powell, Nelder-Mead) needs no barrier, and the returned
program passes ``MotorProgram.violations``.

Forward model
-------------
The etching time is the trapezoid rule in time over nodes spaced ``node_spacing_mm`` of
scan path (default a third of the smallest aperture: the Gaussian integrand is resolved
to ~1e-10, see :mod:`vsibf.core.etching`).  A move only changes the aperture at the nodes it
spans, so each move's contribution (positions within ``cutoff_fwhm`` apertures of its
nodes) is computed once per distinct set of move parameters and memoised (by the
compiled kernel :func:`vsibf.core.kernels.gaussian_window_sum`); an evaluation sums the
moves' parts.  The memo is a cache of a pure function: the value of
a pattern does not depend on what was evaluated before.  Without a memo
(``LineModel(problem, cache_size=0)``, what ``least_squares`` uses: its every step moves
all coordinates, so nothing would be found in it) one compiled call sums the same parts in
the same order, bit for bit.  The feasible moves of a pattern (:meth:`LineProblem.moves`)
are compiled too, bit for bit the array formulas of :mod:`vsibf.core.motion`.  The Jacobian
(:meth:`LineModel.jacobian`) is the chain rule through the apertures at the nodes:
analytic in the Gaussians, a forward difference of the kinematics alone.  The reported
etching time of a solution is recomputed independently with
:func:`vsibf.core.etching.etching_time`.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import BSpline

from ..core.etching import DEFAULT_CUTOFF_FWHM, beam_scanning_velocity, plateau_etching_time
from ..core.kernels import even_spacing, gaussian_aperture_jacobian, gaussian_window_sum
from ..core.motion import (
    MachineLimits,
    MotorProgram,
    chain_positions,
    fraction_trapezoid,
    program_from_waypoints,
    scalar_max_rest_to_rest,
    scalar_phases,
    scalar_shaped_trapezoid,
    scalar_travel,
    shaped_trapezoid,
    trapezoid_distance,
    trapezoid_shape,
)
from ..core.parameters import TABLE1
from ..core.removal import FOUR_LN2, GAUSS_AREA_PER_FWHM
from ..core.validation import (
    as_float_array,
    check_choice,
    check_increasing,
    check_int,
    check_same_length,
    check_scalar,
)
from .scurve import division_points, target_spline

#: Largest number of quadrature nodes of the forward model, or samples of a returned
#: trajectory, accepted for one line (a 300 mm line has ~400 nodes and ~3500 samples).
MAX_LINE_SAMPLES = 5_000_000

#: Fraction of the longest feasible move an aperture step may use (round-off headroom).
_REACH_FRACTION = 1.0 - 1e-9

#: Interior division times may move by up to this fraction of their shorter neighbour.
SHIFT_ROOM = 0.4

# Lengths of the line problem, each a fraction of the beam's largest aperture ``phi0`` (mm),
# so that a line scaled in every length (positions, apertures, motor gear) with its times
# unchanged is the same problem.  The fractions are the paper's values at its phi0 = 36 mm:
# 15 mm shortest S-curve, 1 mm and 2 mm the optimiser's units of aperture and path.
#: Shortest S-curve (division-point spacing) over ``phi0``: 15 mm at 36 mm (5/12).
MIN_SEGMENT_PER_PHI0 = (5.0, 12.0)
#: The optimiser's unit of aperture over the largest aperture: 1 mm at 36 mm.
APERTURE_UNIT_PER_PHI_MAX = (1.0, 36.0)
#: The optimiser's unit of division-time shift, as path over the largest aperture: 2 mm at 36 mm.
SHIFT_UNIT_PER_PHI_MAX = (2.0, 36.0)
#: Distance under which two division centres coincide, over ``phi0``: 1e-9 mm at 36 mm.
COINCIDE_PER_PHI0 = (1e-9, 36.0)


def _fraction(length_mm: float, ratio: tuple[float, float]) -> float:
    """``length_mm * num / den`` in that order (exact for the paper's lengths)."""
    return float(length_mm) * ratio[0] / ratio[1]


def default_min_segment_mm(phi0_mm: float) -> float:
    """Shortest S-curve of a line, mm: ``5/12 phi0`` (the paper's 15 mm at ``phi0 = 36`` mm).

    The beam cannot etch a feature much narrower than its own size, so the shortest
    division of a line's target is a fixed fraction of the beam's largest aperture.
    """
    phi0 = check_scalar("phi0_mm", phi0_mm, lo=0, lo_open=True)
    return _fraction(phi0, MIN_SEGMENT_PER_PHI0)


def smoothing_lambda(h_mm: float, min_segment_mm: float) -> float:
    """Smoothing ``lam`` (scipy's, mm^3) that damps wavelengths below half the shortest S-curve.

    ``sum (y - f)^2 + lam * int f''^2`` over samples ``h_mm`` apart is ``(1/h) int (y - f)^2
    + lam int f''^2``: the cutoff wavelength ``lc`` is where ``lam h (2 pi / lc)^4 = 1``, so
    ``lam = (lc / 2 pi)^4 / h`` with ``lc = min_segment_mm / 2``.  It does not depend on the
    sampling, and scales as length^3 (so a line scaled in every length keeps its cutoff at the
    same fraction of it).  On the paper's 1 mm grid it equals the former ``h (lc / 2 pi)^4``.
    """
    h = check_scalar("h_mm", h_mm, lo=0, lo_open=True)
    seg = check_scalar("min_segment_mm", min_segment_mm, lo=0)
    return (0.5 * seg / (2 * np.pi)) ** 4 / h


class UnreachableTargetWarning(UserWarning):
    """The target cannot be met closely (shape or level out of the machine's reach)."""


# --------------------------------------------------------------------------- pattern


@dataclass(frozen=True)
class PatternParts:
    """A decoded pattern: apertures (mm), move shapes, division-time shifts (s)."""

    aperture_mm: np.ndarray
    sigma: np.ndarray
    omega: np.ndarray
    shift_s: np.ndarray


@dataclass(frozen=True)
class LinePattern:
    """Layout of the decision vector of a line with ``n_moves`` moves.

    ``x = [aperture (n_moves + 1, mm), sigma (n_moves), omega (n_moves),
    shift (n_moves - 1, s; only with shifts)]``.  ``sigma`` and ``omega`` are the shape
    numbers of :func:`vsibf.core.motion.shaped_trapezoid` (ramp length and its split between
    acceleration and deceleration); a shift moves an interior division time within
    ``+-shift_room_s``.

    Attributes
    ----------
    n_moves : int
        Moves of the chain (division points minus one).
    phi_min_mm, phi_max_mm : float
        Aperture range, mm.
    shift_room_s : numpy.ndarray
        Largest shift of each interior division time, s (empty: no shifts).
    v_scan_mm_s : float
        Scan speed (sets the shifts' scale: 2 mm of path), mm/s.
    """

    n_moves: int
    phi_min_mm: float
    phi_max_mm: float
    shift_room_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v_scan_mm_s: float = 1.0

    def __post_init__(self) -> None:
        check_int("n_moves", self.n_moves, lo=1)
        check_scalar("phi_min_mm", self.phi_min_mm, lo=0, lo_open=True)
        check_scalar("phi_max_mm", self.phi_max_mm, lo=self.phi_min_mm, lo_open=True)
        check_scalar("v_scan_mm_s", self.v_scan_mm_s, lo=0, lo_open=True)
        room = as_float_array("shift_room_s", self.shift_room_s, ndim=1)
        if room.size not in (0, self.n_moves - 1) or np.any(room < 0):
            raise ValueError(
                f"shift_room_s must be empty or hold n_moves - 1 = {self.n_moves - 1} values "
                f">= 0, got {room!r}"
            )
        object.__setattr__(self, "shift_room_s", room)

    @property
    def shifts(self) -> bool:
        """Whether the interior division times are part of the pattern."""
        return self.shift_room_s.size > 0

    @property
    def size(self) -> int:
        m = self.n_moves
        return 3 * m + 1 + (m - 1 if self.shifts else 0)

    @property
    def aperture_slice(self) -> slice:
        """Where the division apertures (mm) are in ``x``."""
        return slice(0, self.n_moves + 1)

    @property
    def sigma_slice(self) -> slice:
        """Where the moves' ramp-length numbers are in ``x``."""
        return slice(self.n_moves + 1, 2 * self.n_moves + 1)

    @property
    def omega_slice(self) -> slice:
        """Where the moves' ramp-split numbers are in ``x``."""
        return slice(2 * self.n_moves + 1, 3 * self.n_moves + 1)

    @property
    def shift_slice(self) -> slice:
        """Where the interior division-time shifts (s) are in ``x`` (empty without shifts)."""
        return slice(3 * self.n_moves + 1, self.size)

    def pack(
        self,
        aperture_mm: ArrayLike,
        sigma: ArrayLike,
        omega: ArrayLike,
        shift_s: ArrayLike | None = None,
    ) -> np.ndarray:
        """Decision vector from its parts (``shift_s`` defaults to zeros)."""
        m = self.n_moves
        # Filled in place (a scalar or a part's length broadcasts, anything else raises):
        # a line's solve packs thousands of vectors, and broadcast_to + concatenate cost
        # more than the copy.
        x = np.empty(self.size)
        x[: m + 1] = np.asarray(aperture_mm, float)
        x[m + 1 : 2 * m + 1] = np.asarray(sigma, float)
        x[2 * m + 1 : 3 * m + 1] = np.asarray(omega, float)
        if self.shifts:
            x[3 * m + 1 :] = 0.0 if shift_s is None else np.asarray(shift_s, float)
        return x

    def unpack(self, x: ArrayLike) -> PatternParts:
        """Parts of a decision vector (views; shifts are zeros without shifts)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.size,):
            raise ValueError(f"x must have shape ({self.size},), got {x.shape}")
        shift = x[self.shift_slice] if self.shifts else np.zeros(max(self.n_moves - 1, 0))
        return PatternParts(x[self.aperture_slice], x[self.sigma_slice], x[self.omega_slice], shift)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` of every coordinate: the feasible box."""
        lo = self.pack(self.phi_min_mm, 0.0, 0.0, -self.shift_room_s if self.shifts else None)
        hi = self.pack(self.phi_max_mm, 1.0, 1.0, self.shift_room_s if self.shifts else None)
        return lo, hi

    def scale(self) -> np.ndarray:
        """Natural unit of every coordinate: ``phi_max/36`` of aperture, 0.1 of shape, and the
        time to scan ``phi_max/18`` of path (1 mm and 2 mm on the paper's 36 mm machine)."""
        v = self.v_scan_mm_s
        a = _fraction(self.phi_max_mm, APERTURE_UNIT_PER_PHI_MAX)
        sh = _fraction(self.phi_max_mm, SHIFT_UNIT_PER_PHI_MAX) / v
        return self.pack(a, 0.1, 0.1, np.full(self.n_moves - 1, sh) if self.shifts else None)


# --------------------------------------------------------------------------- problem


@dataclass(frozen=True)
class DivisionOptions:
    """How a target is divided into S-curves (the pattern's layout).

    Attributes
    ----------
    smoothing : float, "gcv" or None
        Smoothing ``lam`` of the target spline (mm^3); ``"gcv"``: generalized
        cross-validation (slower); None: damp wavelengths below half of
        ``min_segment_mm`` (:func:`smoothing_lambda`).
    min_segment_mm : float or None
        Shortest S-curve, mm (see :func:`vsibf.line.scurve.division_points`); None: from the
        beam, :func:`default_min_segment_mm` (``5/12 phi0``, the paper's 15 mm at 36 mm).
    min_prominence : float
        Division-point simplification (fraction of the target's range).
    shoulder_slope_ratio : float
        If > 0, monotone stretches are also divided at shoulders (beyond the paper;
        0 = extrema only).
    end_rest : bool or "auto"
        Make the target's ends division points (the diaphragm rests there) in addition
        to the run-in and run-out ends; ``"auto"``: where the target is nearly flat.
    shift_divisions : bool
        Add the interior division times to the pattern (each may move by up to 40 % of
        its shorter neighbouring move), beyond the paper's pattern.
    """

    smoothing: float | str | None = None
    min_segment_mm: float | None = None
    min_prominence: float = 0.01
    shoulder_slope_ratio: float = 1.0
    end_rest: bool | str = "auto"
    shift_divisions: bool = True

    def __post_init__(self) -> None:
        if self.min_segment_mm is not None:
            check_scalar("min_segment_mm", self.min_segment_mm, lo=0)
        check_scalar("min_prominence", self.min_prominence, lo=0, hi=1)
        check_scalar("shoulder_slope_ratio", self.shoulder_slope_ratio, lo=0)
        check_choice("end_rest", self.end_rest, (True, False, "auto"))
        if not isinstance(self.shift_divisions, (bool, np.bool_)):
            raise ValueError(f"shift_divisions must be True or False, got {self.shift_divisions!r}")
        if self.smoothing is not None and self.smoothing != "gcv":
            check_scalar("smoothing", self.smoothing, lo=0)


@dataclass(frozen=True)
class LineMoves:
    """The trajectory of a pattern in closed form: one timed trapezoid per move.

    Apertures in mm, times in s, ramps in steps, steps/s, steps/s^2.
    """

    aperture_mm: np.ndarray
    t_s: np.ndarray
    v_steps_s: np.ndarray
    accel_steps_s2: np.ndarray
    decel_steps_s2: np.ndarray


@dataclass(frozen=True)
class LineProblem:
    """Everything fixed about one line's trajectory optimisation (see the module doc).

    Build it with :func:`line_problem`.  Attributes are in mm, s and the limits' units.

    Attributes
    ----------
    s_mm, target_s : numpy.ndarray
        Target grid (mm, increasing) and target etching time (s).
    v_scan_mm_s : float
        Constant scan speed, mm/s.
    phi2_mm, phi0_mm : float
        Fixed transverse aperture and largest aperture of the removal model, mm.
    limits : MachineLimits
        Motor limits and aperture range.
    start_mm, end_mm : float
        Beam centre at the start and the end of the line, mm.
    direction : int
        +1 (towards increasing s) or -1.
    spline : scipy.interpolate.BSpline
        Target spline.
    stationary_s_mm : numpy.ndarray
        Interior division points of the spline (extrema and shoulders), mm.
    division_center_mm, division_target_s : numpy.ndarray
        Division points along the path, ends included (mm), and the target there (s).
    pattern : LinePattern
        Layout of the decision vector.
    node_spacing_mm, cutoff_fwhm : float
        Quadrature of the forward model: node spacing along the path (mm), kernel
        truncation (FWHMs).
    """

    s_mm: np.ndarray
    target_s: np.ndarray
    v_scan_mm_s: float
    phi2_mm: float
    phi0_mm: float
    limits: MachineLimits
    start_mm: float
    end_mm: float
    direction: int
    spline: BSpline
    stationary_s_mm: np.ndarray
    division_center_mm: np.ndarray
    division_target_s: np.ndarray
    pattern: LinePattern
    node_spacing_mm: float
    cutoff_fwhm: float

    @property
    def n_moves(self) -> int:
        return self.pattern.n_moves

    @property
    def division_t_s(self) -> np.ndarray:
        """Nominal times (s) at which the beam passes the division points."""
        return self._division_t_s.copy()

    @functools.cached_property
    def _division_t_s(self) -> np.ndarray:
        return np.abs(self.division_center_mm - self.start_mm) / self.v_scan_mm_s

    @property
    def duration_s(self) -> float:
        """Scan time of the line, s."""
        return abs(self.end_mm - self.start_mm) / self.v_scan_mm_s

    @property
    def floor_s(self) -> float:
        """Plateau etching time (s) of the smallest aperture: nothing etches less."""
        lim = self.limits
        return plateau_etching_time(lim.phi_min_mm, self.phi2_mm, self.phi0_mm, self.v_scan_mm_s)

    def center_mm(self, t_s: ArrayLike) -> np.ndarray:
        """Beam centre (mm) at times ``t_s`` (s)."""
        return self.start_mm + self.direction * self.v_scan_mm_s * np.asarray(t_s, float)

    def division_times(self, x: ArrayLike) -> np.ndarray:
        """Division times (s) of pattern ``x`` (nominal plus shifts); batched like ``x``."""
        x = np.asarray(x, dtype=float)
        t = np.broadcast_to(self.division_t_s, x.shape[:-1] + (self.n_moves + 1,)).copy()
        if self.pattern.shifts:
            t[..., 1:-1] += x[..., self.pattern.shift_slice]
        return t

    def moves(self, x: ArrayLike) -> LineMoves:
        """The feasible trajectory of pattern ``x`` (see "Feasibility by construction").

        Apertures are clipped to the range and then, in scan order, each one is moved
        so that the step from the previous one fits in its move's time.  ``x`` may be a
        batch of patterns (leading dimensions).
        """
        lim = self.limits
        x = np.asarray(x, dtype=float)
        pat = self.pattern
        if x.shape[-1:] != (pat.size,):
            raise ValueError(f"x must have {pat.size} entries in its last axis, got {x.shape}")
        batch, m = x.shape[:-1], pat.n_moves
        xb = np.ascontiguousarray(x.reshape(-1, pat.size))
        A, t = np.empty((xb.shape[0], m + 1)), np.empty((xb.shape[0], m + 1))
        v, acc, dec = (np.empty((xb.shape[0], m)) for _ in range(3))
        moves_kernel(
            xb,
            self._division_t_s,
            pat.shift_slice.start if pat.shifts else -1,
            pat.sigma_slice.start,
            pat.omega_slice.start,
            lim.phi_min_mm,
            lim.phi_max_mm,
            lim.mm_per_step,
            lim.v_max_steps_s,
            lim.a_max_steps_s2,
            A,
            t,
            v,
            acc,
            dec,
        )
        return LineMoves(
            A.reshape(batch + (m + 1,)),
            t.reshape(batch + (m + 1,)),
            v.reshape(batch + (m,)),
            acc.reshape(batch + (m,)),
            dec.reshape(batch + (m,)),
        )

    def program(self, x: ArrayLike) -> MotorProgram:
        """The motor program (steps, s) of pattern ``x``."""
        mv = self.moves(x)
        return program_from_waypoints(
            mv.t_s, mv.aperture_mm / self.limits.mm_per_step, mv.accel_steps_s2, mv.decel_steps_s2
        )

    def initial_pattern(self, shapes: str = "fit") -> np.ndarray:
        """Analytic start: the plateau inversion of the target along the path.

        Locally ``T(s) ~ 1.0645 phi1(s)^2 phi2 / (phi0^2 v)``, so the aperture that
        would give the target on a plateau is ``phi*(s) = sqrt(T v phi0^2 / (1.0645
        phi2))`` (:func:`aperture_guess_mm`).  The division apertures are ``phi*`` there
        (made feasible); each move's shape numbers are the ones whose aperture curve best
        fits ``phi*^2`` (least squares on a grid of shapes, kinematics only) with
        ``shapes="fit"``, or give the symmetric trapezoid closest to ramps of a third of
        its time with ``shapes="thirds"``.
        """
        check_choice("shapes", shapes, ("fit", "thirds"))
        lim = self.limits
        A = aperture_guess_mm(
            self.division_target_s, self.v_scan_mm_s, self.phi2_mm, self.phi0_mm, lim
        )
        pat = self.pattern
        A = self.moves(pat.pack(A, 0.5, 0.5)).aperture_mm
        # No exact holds (equal guesses at the path's start and the target's end, say):
        # a hold's shape numbers do nothing, so a local optimiser would leave them where
        # they start.  A hair of travel (within the range) makes every coordinate act.
        nudge = 1e-3 * (lim.phi_max_mm - lim.phi_min_mm)
        for i in range(A.size - 1):
            if A[i + 1] == A[i]:
                A[i] += nudge if A[i] + nudge <= lim.phi_max_mm else -nudge
        A = self.moves(pat.pack(A, 0.5, 0.5)).aperture_mm
        t = self.division_t_s
        sigma, omega = self._third_shapes(A, t) if shapes == "thirds" else self._fit_shapes(A, t)
        return pat.pack(A, sigma, omega)

    def _third_shapes(self, A_mm: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lim = self.limits
        dist = np.abs(np.diff(A_mm)) / lim.mm_per_step
        tau = np.diff(t_s)
        third = 1.0 / 3.0
        _, acc, dec = fraction_trapezoid(np.maximum(dist, 1e-9), tau, third, third / (1 - third))
        sigma, omega = trapezoid_shape(dist, tau, acc, dec, lim.v_max_steps_s, lim.a_max_steps_s2)
        # A hold has no shape; start it mid-range, where both numbers act once it moves.
        hold = dist == 0
        return np.where(hold, 0.5, sigma), np.where(hold, 0.5, omega)

    def _fit_shapes(
        self, A_mm: np.ndarray, t_s: np.ndarray, n_grid: int = 11, n_t: int = 32
    ) -> tuple[np.ndarray, np.ndarray]:
        lim = self.limits
        grid = np.linspace(0.0, 1.0, n_grid)
        sg, om = (g.ravel() for g in np.meshgrid(grid, grid, indexing="ij"))
        frac = (np.arange(n_t) + 0.5) / n_t
        tau = np.diff(t_s)
        u = frac[None, :] * tau[:, None]  # (move, time)
        c = np.clip(self.center_mm(t_s[:-1, None] + u), self.s_mm[0], self.s_mm[-1])
        want = aperture_guess_mm(
            np.interp(c, self.s_mm, self.target_s),
            self.v_scan_mm_s,
            self.phi2_mm,
            self.phi0_mm,
            lim,
        )
        dist = np.diff(A_mm) / lim.mm_per_step
        v, acc, dec = shaped_trapezoid(
            dist[:, None],
            tau[:, None],
            sg[None, :],
            om[None, :],
            lim.v_max_steps_s,
            lim.a_max_steps_s2,
        )  # (move, candidate)
        travelled = trapezoid_distance(
            u[:, None, :], dist[:, None, None], v[..., None], acc[..., None], dec[..., None]
        )
        phi = A_mm[:-1, None, None] + np.sign(dist)[:, None, None] * lim.mm_per_step * travelled
        err = np.sum((phi**2 - want[:, None, :] ** 2) ** 2, axis=-1)
        best = np.argmin(err, axis=1)
        hold = dist == 0
        return np.where(hold, 0.5, sg[best]), np.where(hold, 0.5, om[best])

    def with_apertures(self, x: ArrayLike, aperture_mm: ArrayLike) -> np.ndarray:
        """Pattern ``x`` with its division apertures replaced (mm)."""
        p = self.pattern.unpack(x)
        return self.pattern.pack(aperture_mm, p.sigma, p.omega, p.shift_s)


@numba.njit(cache=True, nogil=True)
def moves_kernel(
    x, t_nominal, shift0, sigma0, omega0, phi_min, phi_max, k, v_max, a_max, A, t, v, acc, dec
):  # pragma: no cover - compiled
    """:meth:`LineProblem.moves` of a batch ``x[b]`` into ``A, t, v, acc, dec`` (in place).

    Division times: nominal plus the shifts at ``x[b, shift0:]`` (``shift0 < 0``: none);
    apertures clipped to the range and then, in scan order, each moved within its move's
    reach (``_REACH_FRACTION`` of the longest rest-to-rest move, touching only what must
    move: ``A[i] + (A[i+1] - A[i])`` is not always ``A[i+1]``); each move's trapezoid from
    its shape numbers.  The operations and their order are those of the array formulas.
    """
    m = t_nominal.size - 1
    for b in range(x.shape[0]):
        for i in range(m + 1):
            t[b, i] = t_nominal[i]
            A[b, i] = min(max(x[b, i], phi_min), phi_max)
        if shift0 >= 0:
            for i in range(1, m):
                t[b, i] += x[b, shift0 + i - 1]
        for i in range(m):
            reach = _REACH_FRACTION * scalar_max_rest_to_rest(t[b, i + 1] - t[b, i], v_max, a_max)
            reach = reach * k
            step = A[b, i + 1] - A[b, i]
            if step > reach:
                A[b, i + 1] = A[b, i] + reach
            elif step < -reach:
                A[b, i + 1] = A[b, i] - reach
        for i in range(m):
            v[b, i], acc[b, i], dec[b, i] = scalar_shaped_trapezoid(
                (A[b, i + 1] - A[b, i]) / k,
                t[b, i + 1] - t[b, i],
                x[b, sigma0 + i],
                x[b, omega0 + i],
                v_max,
                a_max,
            )


@numba.njit(cache=True, nogil=True)
def _move_part(
    s, t_nodes, c_nodes, w_amp, last, A_a, A_b, v, acc, dec, t_a, t_b, k, cutoff, four_ln2, h
):  # pragma: no cover - compiled
    """``(j0, values)``: move ``A_a -> A_b`` (mm) from ``t_a`` to ``t_b`` (s) on the nodes it
    covers (``t_a <= t < t_b``; the ``last`` move keeps the end node), as the Gaussian sum's
    ``T[j0:j0 + values.size]`` (s); empty where it covers no node.  A hold (``A_a == A_b``)
    ignores its ramps.
    """
    k0 = np.searchsorted(t_nodes, t_a, side="left")
    k1 = t_nodes.size if last else np.searchsorted(t_nodes, t_b, side="left")
    if k1 <= k0:
        return 0, np.zeros(0)
    dist = (A_b - A_a) / k
    phi = np.empty(k1 - k0)
    if dist == 0:
        phi[:] = A_a
    else:
        D = abs(dist)
        vp, ta, tc, td = scalar_phases(D, v, acc, dec)
        sg = math.copysign(k, dist)
        for q in range(k1 - k0):
            phi[q] = A_a + sg * scalar_travel(t_nodes[k0 + q] - t_a, D, vp, ta, tc, td, acc, dec)
    return gaussian_window_sum(s, c_nodes[k0:k1], phi, w_amp[k0:k1] * phi, cutoff, four_ln2, h)


@numba.njit(cache=True, nogil=True)
def moves_etching_time(
    s, t_nodes, c_nodes, w_amp, A, t, v, acc, dec, k, cutoff, four_ln2, h, T
):  # pragma: no cover - compiled
    """Add every move's part (:func:`_move_part`) to ``T`` (s), in move order, each summed on
    its own and then added, as the memoised path does: bit for bit.  Returns the number of
    moves (every part is computed)."""
    m = v.size
    for i in range(m):
        j0, vals = _move_part(
            s,
            t_nodes,
            c_nodes,
            w_amp,
            i == m - 1,
            A[i],
            A[i + 1],
            v[i],
            acc[i],
            dec[i],
            t[i],
            t[i + 1],
            k,
            cutoff,
            four_ln2,
            h,
        )
        for q in range(vals.size):
            T[j0 + q] += vals[q]
    return m


def aperture_guess_mm(
    target_s: ArrayLike, v_scan_mm_s: float, phi2_mm: float, phi0_mm: float, limits: MachineLimits
) -> np.ndarray:
    """Plateau inversion ``phi1 = sqrt(T v phi0^2 / (1.0645 phi2))`` clipped to the range (mm)."""
    T = np.maximum(np.asarray(target_s, dtype=float), 0.0)
    phi = np.sqrt(T * v_scan_mm_s * phi0_mm**2 / (GAUSS_AREA_PER_FWHM * phi2_mm))
    return np.clip(phi, limits.phi_min_mm, limits.phi_max_mm)


def _end_rests(end_rest, spline, s, dp) -> tuple[bool, bool]:
    """Whether each end of the target is a rest (division) point.

    ``"auto"``: an end is a rest point when the target's slope there is below half
    the mean slope of the S-curve it starts (nearly stationary); a rest where the
    target is steep would force the aperture to stop where it should be moving.
    """
    if end_rest in (True, False):
        return bool(end_rest), bool(end_rest)
    out = []
    d1 = spline.derivative()
    for end, nxt in (
        (s[0], dp.s_mm[0] if dp.s_mm.size else s[-1]),
        (s[-1], dp.s_mm[-1] if dp.s_mm.size else s[0]),
    ):
        mean_slope = abs(float(spline(nxt) - spline(end))) / max(abs(nxt - end), 1e-9)
        out.append(abs(float(d1(end))) <= 0.5 * mean_slope)
    return out[0], out[1]


def _check_reach(T, lim, phi2, phi0, v, stacklevel) -> None:
    """The target must lie between what the smallest and the largest aperture give."""
    import warnings

    T_top = plateau_etching_time(lim.phi_max_mm, phi2, phi0, v)
    if T.max() > T_top * (1 + 1e-9):
        raise ValueError(
            f"target_etching_time_s reaches {T.max():.6g} s, deeper than the largest aperture "
            f"phi_max={lim.phi_max_mm:g} mm gives at v_scan_mm_s={v:.6g} ({T_top:.6g} s); "
            "lower v_scan_mm_s (or r), or scale the target"
        )
    T_floor = plateau_etching_time(lim.phi_min_mm, phi2, phi0, v)
    if T.max() < T_floor * (1 - 1e-9):
        raise ValueError(
            f"target_etching_time_s is at most {T.max():.6g} s, shallower everywhere than the "
            f"smallest aperture phi_min={lim.phi_min_mm:g} mm gives at v_scan_mm_s={v:.6g} "
            f"({T_floor:.6g} s, {T_floor / T.max():.3g} x the target); raise v_scan_mm_s, or "
            "add a constant (piston) to the target"
        )
    below = T < T_floor * (1 - 1e-9)
    if np.any(below):
        warnings.warn(
            f"target_etching_time_s falls below the smallest aperture's etching time "
            f"{T_floor:.4g} s (phi_min={lim.phi_min_mm:g} mm at v_scan_mm_s={v:.4g}) at "
            f"{int(below.sum())} of {T.size} points (down to {T.min():.4g} s): it will be "
            "over-etched there; raise v_scan_mm_s or add a piston",
            UnreachableTargetWarning,
            stacklevel=stacklevel,
        )


def _divisions(s, T, div, direction, start, end, phi0):
    """Target spline, its division points, and the division points along the path.

    Along the path: beam start, [target end], extrema (and shoulders), [other target
    end], beam end.  The run-in and run-out are moves of their own; a target end is a rest
    point only where the target is nearly flat there (``end_rest``).  Returns
    ``(spline, division_points, centres_mm, target_there_s)``.
    """
    # Division points: the target spline's extrema (and shoulders) plus both path ends.
    seg = default_min_segment_mm(phi0) if div.min_segment_mm is None else div.min_segment_mm
    if div.smoothing is None:
        # Damp wavelengths below half the shortest S-curve (cheap, unlike cross-validation).
        lam = smoothing_lambda(float(np.median(np.diff(s))), seg)
    elif div.smoothing == "gcv":
        lam = None
    else:
        lam = float(div.smoothing)
    spline = target_spline(s, T, lam)
    dp = division_points(
        spline,
        s[0],
        s[-1],
        min_segment_mm=seg,
        min_prominence=div.min_prominence,
        shoulder_slope_ratio=div.shoulder_slope_ratio,
    )
    rest_lo, rest_hi = _end_rests(div.end_rest, spline, s, dp)
    inner = np.concatenate([[s[0]] if rest_lo else [], dp.s_mm, [s[-1]] if rest_hi else []])
    inner_T = np.concatenate(
        [[T[0]] if rest_lo else [], np.maximum(dp.value_s, 0.0), [T[-1]] if rest_hi else []]
    )
    if inner.size == 0:  # a monotone target without rest points: rest half-way
        inner = np.array([0.5 * (s[0] + s[-1])])
        inner_T = np.array([float(np.interp(inner[0], s, T))])
    if direction == -1:
        inner, inner_T = inner[::-1], inner_T[::-1]
    end_T = (T[0], T[-1]) if direction == 1 else (T[-1], T[0])
    tol = _fraction(phi0, COINCIDE_PER_PHI0)
    div_c, T_at = [start], [end_T[0]]
    for c, tv in zip(inner, inner_T):
        if abs(c - div_c[-1]) > tol:
            div_c.append(c)
            T_at.append(tv)
    if abs(end - div_c[-1]) > tol:
        div_c.append(end)
        T_at.append(end_T[1])
    return spline, dp, np.asarray(div_c), np.asarray(T_at)


def line_problem(
    s_mm: ArrayLike,
    target_etching_time_s: ArrayLike,
    *,
    phi2_mm: float,
    phi0_mm: float | None = None,
    limits: MachineLimits | None = None,
    v_scan_mm_s: float | None = None,
    r: float = TABLE1.r,
    start_mm: float | None = None,
    end_mm: float | None = None,
    direction: int = 1,
    margin_mm: float | None = None,
    division: DivisionOptions | None = None,
    node_spacing_mm: float | None = None,
    cutoff_fwhm: float = DEFAULT_CUTOFF_FWHM,
    stacklevel: int = 2,
) -> LineProblem:
    """Describe one line: validate, fit the spline, place the division points.

    Parameters
    ----------
    s_mm : array_like
        Increasing positions where the target is given, mm (at least 5).
    target_etching_time_s : array_like
        Target etching time on ``s_mm``, s (``>= 0``, positive maximum).
    phi2_mm : float
        Fixed transverse aperture, mm.
    phi0_mm : float, optional
        Largest aperture of the removal model (default ``limits.phi_max_mm``).
    limits : MachineLimits, optional
        Motor limits (default Table 1).
    v_scan_mm_s : float, optional
        Constant scan speed, mm/s (default eq. 6 with ``r``).
    r : float
        Empirical factor of eq. 6 (Table 1).
    start_mm, end_mm : float, optional
        Beam-centre positions at the start and end of the line (defaults: the target's
        ends extended by ``margin_mm``, in the scan ``direction``).
    direction : {1, -1}
        Scan towards increasing (+1) or decreasing (-1) s.
    margin_mm : float, optional
        Run-out beyond each end of the target, mm (default ``limits.phi_max_mm``).
    division : DivisionOptions, optional
        How the target is divided into S-curves (defaults of :class:`DivisionOptions`).
    node_spacing_mm : float, optional
        Quadrature node spacing of the forward model along the path (default
        ``phi_min / 3``), mm.
    cutoff_fwhm : float
        Kernel truncation, FWHMs.
    stacklevel : int
        Where a warning points (2: the caller; wrappers add their own frames).

    Raises
    ------
    ValueError
        Malformed input, or a target no feasible trajectory can reach: negative, deeper
        than the largest aperture gives at this speed, or shallower everywhere than the
        smallest aperture gives.  A target partly below that floor is accepted with an
        :class:`UnreachableTargetWarning` (it is over-etched there).
    """
    lim = TABLE1.limits if limits is None else limits
    if not isinstance(lim, MachineLimits):
        raise ValueError(f"limits must be a MachineLimits, got {type(lim).__name__}")
    div = DivisionOptions() if division is None else division
    if not isinstance(div, DivisionOptions):
        raise ValueError(f"division must be a DivisionOptions, got {type(div).__name__}")
    s = as_float_array("s_mm", s_mm, ndim=1)
    T = as_float_array("target_etching_time_s", target_etching_time_s, ndim=1)
    check_same_length(s_mm=s, target_etching_time_s=T)
    check_increasing("s_mm", s)
    if s.size < 5:
        raise ValueError(f"s_mm must hold at least 5 points, got {s.size}")
    if np.any(T < 0):
        i = int(np.argmin(T))
        raise ValueError(
            f"target_etching_time_s must be >= 0 (etching cannot deposit), got {T[i]!r} s at "
            f"s_mm={s[i]!r}"
        )
    if T.max() <= 0:
        raise ValueError("target_etching_time_s must have a positive maximum, got all zeros")
    phi0 = (
        lim.phi_max_mm if phi0_mm is None else check_scalar("phi0_mm", phi0_mm, lo=0, lo_open=True)
    )
    if lim.phi_max_mm > phi0 * (1 + 1e-12):
        raise ValueError(f"limits.phi_max_mm={lim.phi_max_mm!r} must not exceed phi0_mm={phi0!r}")
    phi2 = check_scalar("phi2_mm", phi2_mm, lo=0, hi=phi0, lo_open=True)
    r = check_scalar("r", r, lo=0, hi=1, lo_open=True)
    if isinstance(direction, bool) or direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}")
    direction = int(direction)
    cutoff_fwhm = check_scalar("cutoff_fwhm", cutoff_fwhm, lo=1.0)
    h = (
        lim.phi_min_mm / 3
        if node_spacing_mm is None
        else check_scalar("node_spacing_mm", node_spacing_mm, lo=0, lo_open=True)
    )
    margin = lim.phi_max_mm if margin_mm is None else check_scalar("margin_mm", margin_mm, lo=0)
    if v_scan_mm_s is None:
        v = beam_scanning_velocity(T, phi2, phi0, r)
    else:
        v = check_scalar("v_scan_mm_s", v_scan_mm_s, lo=0, lo_open=True)
    _check_reach(T, lim, phi2, phi0, v, stacklevel + 1)
    lo_end, hi_end = (s[0] - margin, s[-1] + margin)
    start = (
        (lo_end if direction == 1 else hi_end)
        if start_mm is None
        else check_scalar("start_mm", start_mm)
    )
    end = (
        (hi_end if direction == 1 else lo_end) if end_mm is None else check_scalar("end_mm", end_mm)
    )
    if direction * (end - start) <= 0:
        raise ValueError(
            f"with direction={direction}, end_mm={end!r} must lie beyond start_mm={start!r}"
        )
    if min(start, end) > s[0] or max(start, end) < s[-1]:
        raise ValueError(
            f"the beam path [{min(start, end)!r}, {max(start, end)!r}] mm must cover s_mm "
            f"[{s[0]!r}, {s[-1]!r}] mm"
        )
    n_nodes = abs(end - start) / h
    if n_nodes > MAX_LINE_SAMPLES:
        raise ValueError(
            f"node_spacing_mm={h!r} over a {abs(end - start):.6g} mm path asks for "
            f"{n_nodes:.3g} quadrature nodes (at most {MAX_LINE_SAMPLES:.0e}); use a larger "
            "node_spacing_mm"
        )

    spline, dp, div_c, T_at = _divisions(s, T, div, direction, start, end, phi0)
    m = div_c.size - 1
    tau = np.diff(np.abs(div_c - start) / v)
    room = SHIFT_ROOM * np.minimum(tau[:-1], tau[1:]) if div.shift_divisions and m > 1 else None
    pattern = LinePattern(
        n_moves=m,
        phi_min_mm=lim.phi_min_mm,
        phi_max_mm=lim.phi_max_mm,
        shift_room_s=np.zeros(0) if room is None else room,
        v_scan_mm_s=v,
    )
    return LineProblem(
        s_mm=s,
        target_s=T,
        v_scan_mm_s=float(v),
        phi2_mm=phi2,
        phi0_mm=float(phi0),
        limits=lim,
        start_mm=float(start),
        end_mm=float(end),
        direction=direction,
        spline=spline,
        stationary_s_mm=dp.s_mm,
        division_center_mm=div_c,
        division_target_s=T_at,
        pattern=pattern,
        node_spacing_mm=float(h),
        cutoff_fwhm=cutoff_fwhm,
    )


# --------------------------------------------------------------------------- forward model


class LineModel:
    """Etching time (s) on the target grid as a pure function of the pattern.

    Parameters
    ----------
    problem : LineProblem
    cache_size : int
        Move contributions kept (least recently used are dropped first); 0: no memo, every
        evaluation sums all moves in one compiled call (the same bits).

    Attributes
    ----------
    n_evals : int
        Trajectories evaluated, Jacobian columns included (bookkeeping only; values
        never depend on it).
    n_move_evals : int
        Move contributions actually computed (cache misses).
    """

    def __init__(self, problem: LineProblem, cache_size: int = 20_000):
        self.problem = problem
        p = problem
        self.s = p.s_mm
        self.target = p.target_s
        self.m = p.n_moves
        t_total = p.duration_s
        n_nodes = max(3, int(math.ceil(t_total * p.v_scan_mm_s / p.node_spacing_mm)) + 1)
        self.t_nodes = np.linspace(0.0, t_total, n_nodes)
        dt = self.t_nodes[1] - self.t_nodes[0]
        self.w_nodes = np.full(n_nodes, dt)
        self.w_nodes[[0, -1]] = dt / 2
        self.c_nodes = p.center_mm(self.t_nodes)
        self.amp = p.phi2_mm / p.phi0_mm**2
        self.k = p.limits.mm_per_step
        # Node weight times the Gaussian's amplitude (s/mm); a node's weight is this x phi.
        self.w_amp = self.w_nodes * self.amp
        # Even spacing of the target grid (mm), or 0: the kernels' exponential recurrence.
        self.h_mm = even_spacing(self.s)
        # The first node the moves cover (etching_time sums from the first move's start,
        # the first division time, which no pattern shifts): where the Jacobian starts.
        self._k_first = int(np.searchsorted(self.t_nodes, p.division_t_s[0], side="left"))
        # The box's upper bound and the coordinates' scale (the Jacobian's steps): fixed.
        self._upper = p.pattern.bounds()[1]
        self._scale = p.pattern.scale()
        self._cache: OrderedDict[tuple, tuple[int, int, np.ndarray]] = OrderedDict()
        self._cache_size = cache_size
        self.n_evals = 0
        self.n_move_evals = 0

    # ------------------------------------------------------------------ moves
    def keys(self, mv: LineMoves) -> list[tuple]:
        """Cache key of every move of one pattern (a hold ignores its ramps)."""
        A, t = mv.aperture_mm.tolist(), mv.t_s.tolist()
        v, a, d = mv.v_steps_s.tolist(), mv.accel_steps_s2.tolist(), mv.decel_steps_s2.tolist()
        return [
            (i, A[i], A[i], 0.0, 0.0, 0.0, t[i], t[i + 1])
            if A[i + 1] == A[i]
            else (i, A[i], A[i + 1], v[i], a[i], d[i], t[i], t[i + 1])
            for i in range(self.m)
        ]

    def part(self, key: tuple) -> tuple[int, int, np.ndarray]:
        """Contribution ``(j0, j1, values)`` of one move to ``T[j0:j1]`` (s)."""
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        i, A_a, A_b, v, acc, dec, t_a, t_b = key
        j0, vals = _move_part(
            self.s,
            self.t_nodes,
            self.c_nodes,
            self.w_amp,
            i == self.m - 1,
            A_a,
            A_b,
            v,
            acc,
            dec,
            t_a,
            t_b,
            self.k,
            self.problem.cutoff_fwhm,
            FOUR_LN2,
            self.h_mm,
        )
        part = (j0, j0 + vals.size, vals) if vals.size else (0, 0, np.zeros(0))
        self.n_move_evals += 1
        self._cache[key] = part
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return part

    def node_apertures(self, mv: LineMoves) -> np.ndarray:
        """Aperture (mm) at every quadrature node; batched like ``mv``."""
        k = self.k
        return k * chain_positions(
            self.t_nodes,
            mv.t_s,
            mv.aperture_mm / k,
            mv.v_steps_s,
            mv.accel_steps_s2,
            mv.decel_steps_s2,
        )

    # ------------------------------------------------------------------ values
    def etching_time(self, x: ArrayLike) -> np.ndarray:
        """Etching time (s) on ``problem.s_mm`` for pattern ``x``."""
        self.n_evals += 1
        T = np.zeros(self.s.size)
        mv = self.problem.moves(x)
        if self._cache_size == 0:
            self.n_move_evals += moves_etching_time(
                self.s,
                self.t_nodes,
                self.c_nodes,
                self.w_amp,
                mv.aperture_mm,
                mv.t_s,
                mv.v_steps_s,
                mv.accel_steps_s2,
                mv.decel_steps_s2,
                self.k,
                self.problem.cutoff_fwhm,
                FOUR_LN2,
                self.h_mm,
                T,
            )
            return T
        for key in self.keys(mv):
            j0, j1, vals = self.part(key)
            T[j0:j1] += vals
        return T

    def residual(self, x: ArrayLike) -> np.ndarray:
        """Computed minus target etching time (s) on ``problem.s_mm``."""
        return self.etching_time(x) - self.target

    def rmsd(self, x: ArrayLike) -> float:
        """RMSD (s) of the etching time of pattern ``x`` against the target."""
        r = self.residual(x)
        return math.sqrt(float(np.dot(r, r)) / r.size)

    def jacobian(self, x: ArrayLike, step: float = 1e-6) -> np.ndarray:
        """Jacobian of :meth:`residual` (s per unit of each coordinate), shape ``(n_s, n_x)``.

        Chain rule through the apertures at the nodes: ``dT_j/dphi_k`` is analytic,
        ``w_k (phi2/phi0^2) E_kj (1 + 8 ln2 d_kj^2 / phi_k^2)`` with the Gaussian ``E`` of
        the node (:func:`vsibf.core.kernels.gaussian_aperture_jacobian`), and
        ``dphi_k/dx`` is a forward difference of the kinematics alone (steps
        ``step * scale``, into the box at an upper bound), for all coordinates at once.
        """
        x = np.asarray(x, dtype=float)
        h = step * self._scale
        h = np.where(x + h <= self._upper, h, -h)
        # The pattern and its perturbations in one batch (row 0 is x itself).
        phi = self.node_apertures(self.problem.moves(x[None, :] + np.vstack([0 * h, np.diag(h)])))
        dphi = (phi[1:] - phi[:1]) / h[:, None]
        self.n_evals += x.size
        Jt = np.zeros((x.size, self.s.size))
        k0 = self._k_first
        gaussian_aperture_jacobian(
            self.s,
            self.c_nodes[k0:],
            np.ascontiguousarray(phi[0, k0:]),
            self.w_amp[k0:],
            np.ascontiguousarray(dphi[:, k0:]),
            self.problem.cutoff_fwhm,
            FOUR_LN2,
            self.h_mm,
            Jt,
        )
        return Jt.T


__all__ = [
    "APERTURE_UNIT_PER_PHI_MAX",
    "COINCIDE_PER_PHI0",
    "DivisionOptions",
    "LineModel",
    "LineMoves",
    "LinePattern",
    "LineProblem",
    "MAX_LINE_SAMPLES",
    "MIN_SEGMENT_PER_PHI0",
    "PatternParts",
    "SHIFT_UNIT_PER_PHI_MAX",
    "UnreachableTargetWarning",
    "aperture_guess_mm",
    "default_min_segment_mm",
    "line_problem",
    "smoothing_lambda",
]
