"""FROZEN REFERENCE: the 1-D optimiser as it was before issue 9 (commit d21c0e1).

Kept only so that ``benchmarks/bench_line.py`` and ``bench_2d.py`` can time today's code
against the old one in the same process.  Not part of the package; never edit it.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from vsibf.core import (
    FOUR_LN2,
    GAUSS_AREA_PER_FWHM,
    MachineLimits,
    MotorProgram,
    as_float_array,
    beam_scanning_velocity,
    check_choice,
    check_increasing,
    check_int,
    check_same_length,
    check_scalar,
    etching_time,
    plateau_etching_time,
    program_from_waypoints,
)
from vsibf.line import PatternSearchResult, division_points, pattern_search, target_spline

#: Smallest ramp fraction (keeps accelerations finite).
RAMP_FRACTION_MIN = 0.02


class UnreachableTargetWarning(UserWarning):
    """The optimised trajectory stays far from the target (shape not reachable)."""


@dataclass
class LineTrajectory:
    """Result of :func:`optimize_line`: the diaphragm trajectory of one scan line.

    Attributes
    ----------
    s_mm, target_etching_time_s : numpy.ndarray
        Target grid (mm) and target etching time (s).
    etching_time_s : numpy.ndarray
        Etching time (s) on ``s_mm`` computed from exactly ``(t_s, center_mm, phi1_mm)``.
    rmsd_s : float
        RMSD of ``etching_time_s`` against the target, s.
    t_s, center_mm, phi1_mm : numpy.ndarray
        The trajectory sampled every ``dt_out_s`` (s, mm, mm).
    v_scan_mm_s : float
        Constant scan speed, mm/s.
    phi2_mm, phi0_mm : float
        Fixed transverse aperture and largest aperture, mm.
    limits : MachineLimits
        The limits it respects.
    program : MotorProgram
        The chain of trapezoids in steps, steps/s, steps/s^2 (what a controller runs).
    division_center_mm, division_t_s, division_phi1_mm : numpy.ndarray
        Division points (ends included): beam position (mm), time (s), aperture (mm).
    start_mm, end_mm : float
        Where the beam centre starts and ends, mm.
    direction : int
        +1 (towards increasing s) or -1.
    history : numpy.ndarray
        Objective (RMSD, s) per pattern-search iteration, index 0 = start.
    search : PatternSearchResult
        The full pattern-search record.
    initial_rmsd_s : float
        RMSD of the starting pattern, s.
    stationary_s_mm : numpy.ndarray
        The target spline's stationary points that defined the S-curves, mm.
    """

    s_mm: np.ndarray
    target_etching_time_s: np.ndarray
    etching_time_s: np.ndarray
    rmsd_s: float
    t_s: np.ndarray
    center_mm: np.ndarray
    phi1_mm: np.ndarray
    v_scan_mm_s: float
    phi2_mm: float
    phi0_mm: float
    limits: MachineLimits
    program: MotorProgram
    division_center_mm: np.ndarray
    division_t_s: np.ndarray
    division_phi1_mm: np.ndarray
    start_mm: float
    end_mm: float
    direction: int
    history: np.ndarray
    search: PatternSearchResult = field(repr=False)
    initial_rmsd_s: float = float("nan")
    stationary_s_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def path_length_mm(self) -> float:
        """Length of the scan path, mm."""
        return abs(self.end_mm - self.start_mm)

    @property
    def duration_s(self) -> float:
        """Scan time of the line, s."""
        return self.path_length_mm / self.v_scan_mm_s

    @property
    def residual_s(self) -> np.ndarray:
        """Target minus computed etching time on ``s_mm``, s."""
        return self.target_etching_time_s - self.etching_time_s

    @property
    def relative_rmsd(self) -> float:
        """RMSD as a fraction of the target's range."""
        span = float(np.ptp(self.target_etching_time_s))
        return self.rmsd_s / span if span > 0 else float("nan")


def aperture_guess_mm(
    target_s: ArrayLike, v_scan_mm_s: float, phi2_mm: float, phi0_mm: float, limits: MachineLimits
) -> np.ndarray:
    """Plateau inversion ``phi1 = sqrt(T v phi0^2 / (1.0645 phi2))`` clipped to the range (mm)."""
    T = np.maximum(np.asarray(target_s, dtype=float), 0.0)
    phi = np.sqrt(T * v_scan_mm_s * phi0_mm**2 / (GAUSS_AREA_PER_FWHM * phi2_mm))
    return np.clip(phi, limits.phi_min_mm, limits.phi_max_mm)


def ramps_from_fractions(
    A_mm, div_t_s, p, q, limits: MachineLimits
) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations and decelerations (steps/s^2) of the moves through apertures ``A_mm``."""
    acc, dec = np.empty(len(p)), np.empty(len(p))
    for i in range(len(p)):
        dist = abs(A_mm[i + 1] - A_mm[i]) / limits.mm_per_step
        tau = div_t_s[i + 1] - div_t_s[i]
        r = move_ramps(max(dist, 1e-9), tau, p[i], q[i], limits)
        if r is None:
            raise ValueError(f"move {i} is infeasible at the limits (p={p[i]!r}, q={q[i]!r})")
        acc[i], dec[i] = r[1], r[2]
    return acc, dec


def max_rest_to_rest_distance_steps(duration_s: ArrayLike, limits: MachineLimits) -> np.ndarray:
    """Longest rest-to-rest move (steps) that fits in ``duration_s`` at the limits."""
    T = np.asarray(duration_s, dtype=float)
    a, v = limits.a_max_steps_s2, limits.v_max_steps_s
    return np.where(T <= 2 * v / a, a * T * T / 4, v * (T - v / a))


def move_ramps(dist_steps: float, duration_s: float, p: float, q: float, limits: MachineLimits):
    """Trapezoid of a rest-to-rest move from its shape fractions, or None if infeasible.

    The acceleration phase lasts ``t_a = p * duration`` and the deceleration phase
    ``t_d = q * (1 - p) * duration`` (so ``t_a + t_d <= duration`` by construction);
    the cruise speed follows from the distance:
    ``v = dist / (duration - (t_a + t_d) / 2)``, ``accel = v / t_a``, ``decel = v / t_d``.
    For a given move, ``(p, q)`` and ``(accel, decel)`` are in one-to-one
    correspondence; the fractions decouple the ramp shape from the move's length,
    so a change of the apertures never makes a shape infeasible unless the limits
    themselves are hit.  Returns ``(v_cruise, accel, decel, t_a, t_cruise)`` in
    steps/s, steps/s^2 and s.
    """
    ta = p * duration_s
    td = q * (1.0 - p) * duration_s
    v = dist_steps / (duration_s - 0.5 * (ta + td))
    acc, dec = v / ta, v / td
    tol = 1 + 1e-12
    if (
        v > limits.v_max_steps_s * tol
        or acc > limits.a_max_steps_s2 * tol
        or dec > limits.a_max_steps_s2 * tol
    ):
        return None
    return v, acc, dec, ta, duration_s - ta - td


class _LineModel:
    """Incremental forward model of one line for the pattern search (see module doc)."""

    def __init__(
        self,
        s,
        target,
        v,
        start,
        direction,
        div_t,
        A0_mm,
        phi2,
        phi0,
        limits,
        node_spacing,
        cutoff,
        shift_times=False,
    ):
        self.s, self.target = s, target
        self.n_seg = div_t.size - 1
        self.div_t = div_t
        self.A0 = A0_mm
        self.limits = limits
        self.k = limits.mm_per_step
        self.amp = phi2 / phi0**2
        t_total = div_t[-1]
        n_nodes = max(3, int(math.ceil(t_total * v / node_spacing)) + 1)
        self.t_nodes = np.linspace(0.0, t_total, n_nodes)
        dt = self.t_nodes[1] - self.t_nodes[0]
        self.w_nodes = np.full(n_nodes, dt)
        self.w_nodes[[0, -1]] = dt / 2
        self.c_nodes = start + direction * v * self.t_nodes
        # -4 ln2 (s - c)^2 for every (node, position): the exp argument before / phi^2.
        self.neg_d2 = -FOUR_LN2 * (s[None, :] - self.c_nodes[:, None]) ** 2
        self.cutoff = cutoff
        self.tau = np.diff(div_t)
        self.shift_times = shift_times
        self.cache: dict[tuple, tuple[int, int, np.ndarray] | None] = {}
        self.base_x: np.ndarray | None = None
        self.base_parts: list | None = None
        self.base_T: np.ndarray | None = None
        self.base_f = np.inf
        self.n_segment_evals = 0
        # Which moves each pattern coordinate touches: aperture j -> moves j-1 and j;
        # the ramp fractions of move i -> move i.
        m = self.n_seg
        self.coord_segments = [tuple(i for i in (j - 1, j) if 0 <= i < m) for j in range(m + 1)]
        self.coord_segments += [(i,) for i in range(m)] * 2
        if shift_times:  # interior division j moves the ends of moves j-1 and j
            self.coord_segments += [(j - 1, j) for j in range(1, m)]

    # decoding ------------------------------------------------------------------
    def split(self, x):
        """Pattern -> (division apertures mm, ramp fractions p, q, division times s)."""
        m = self.n_seg
        t = self.div_t.copy()
        if self.shift_times:
            t[1:-1] += x[3 * m + 1 :]
        return self.A0 + x[: m + 1], x[m + 1 : 2 * m + 1], x[2 * m + 1 : 3 * m + 1], t

    def segment_phi(self, A_a, A_b, p, q, T, u):
        """Aperture (mm) at local times ``u`` of a move lasting ``T`` s, or None if infeasible."""
        dist = abs(A_b - A_a) / self.k
        if dist < 1e-9:
            return np.full(u.size, A_a)
        if T <= 0:
            return None
        ramps = move_ramps(dist, T, p, q, self.limits)
        if ramps is None:
            return None
        v, acc, dec, ta, tc = ramps
        pos = np.where(
            u < ta,
            0.5 * acc * u * u,
            np.where(
                u < ta + tc,
                0.5 * acc * ta * ta + v * (u - ta),
                dist - 0.5 * dec * np.maximum(T - u, 0.0) ** 2,
            ),
        )
        return A_a + math.copysign(self.k, A_b - A_a) * pos

    def segment_part(self, i, key):
        hit = self.cache.get(key)
        if hit is not None or key in self.cache:
            return hit
        _, A_a, A_b, p, q, t_a, t_b = key
        k0 = int(np.searchsorted(self.t_nodes, t_a, side="left"))
        # Nodes t_a <= t < t_b belong to this move; the last move keeps the end node.
        k1 = (
            self.t_nodes.size
            if i == self.n_seg - 1
            else int(np.searchsorted(self.t_nodes, t_b, side="left"))
        )
        u = self.t_nodes[k0:k1] - t_a
        phi = self.segment_phi(A_a, A_b, p, q, t_b - t_a, u)
        if phi is None:
            self.cache[key] = None
            return None
        if k1 <= k0:
            self.cache[key] = (0, 0, np.zeros(0))
            return self.cache[key]
        reach = self.cutoff * max(A_a, A_b)
        c0, c1 = self.c_nodes[k0], self.c_nodes[k1 - 1]
        j0 = int(np.searchsorted(self.s, min(c0, c1) - reach, side="left"))
        j1 = int(np.searchsorted(self.s, max(c0, c1) + reach, side="right"))
        if j1 <= j0:
            part = (0, 0, np.zeros(0))
        else:
            E = np.exp(self.neg_d2[k0:k1, j0:j1] / (phi * phi)[:, None])
            part = (j0, j1, (self.w_nodes[k0:k1] * phi * self.amp) @ E)
        self.n_segment_evals += 1
        if len(self.cache) > 200_000:  # bound memory on very long runs
            self.cache.clear()
        self.cache[key] = part
        return part

    def key(self, x, i):
        """Cache key of move ``i`` under pattern ``x`` (a hold ignores its ramp shape)."""
        m = self.n_seg
        a, b = self.A0[i] + x[i], self.A0[i + 1] + x[i + 1]
        ta, tb = self.div_t[i], self.div_t[i + 1]
        if self.shift_times:
            if 0 < i:
                ta += x[3 * m + i]
            if i + 1 < m:
                tb += x[3 * m + 1 + i]
        if abs(b - a) <= 1e-12:
            return (i, a, a, 0.0, 0.0, ta, tb)
        return (i, a, b, x[m + 1 + i], x[2 * m + 1 + i], ta, tb)

    def full(self, x):
        """Etching time on ``s`` (s) for pattern ``x``, or None if infeasible.

        The aperture bounds are not checked here: the pattern search's barrier (and
        the clipping in the start refinement) keep the apertures in range.
        """
        T = np.zeros(self.s.size)
        parts = []
        for i in range(self.n_seg):
            p = self.segment_part(i, self.key(x, i))
            if p is None:
                return None
            parts.append(p)
            T[p[0] : p[1]] += p[2]
        return T, parts

    def rmsd(self, T):
        r = T - self.target
        return math.sqrt(float(np.dot(r, r)) / r.size)

    def __call__(self, x) -> float:
        if self.base_x is None:
            res = self.full(x)
            if res is None:
                return np.inf
            T, parts = res
            f = self.rmsd(T)
            self.base_x, self.base_parts, self.base_T, self.base_f = x.copy(), parts, T, f
            return f
        changed = np.flatnonzero(x != self.base_x)
        if changed.size == 0:
            return self.base_f
        segs = sorted({i for j in changed for i in self.coord_segments[j]})
        T = self.base_T.copy()
        new_parts = {}
        for i in segs:
            p = self.segment_part(i, self.key(x, i))
            if p is None:
                return np.inf
            old = self.base_parts[i]
            T[old[0] : old[1]] -= old[2]
            T[p[0] : p[1]] += p[2]
            new_parts[i] = p
        f = self.rmsd(T)
        if f < self.base_f:
            # The incumbent moves: make it the base of the incremental updates.
            for i, p in new_parts.items():
                self.base_parts[i] = p
            self.base_x, self.base_T, self.base_f = x.copy(), T, f
        return f


def _project_feasible(A_mm: np.ndarray, tau_s: np.ndarray, lim: MachineLimits) -> np.ndarray:
    """Division apertures (mm) moved, in order, so each move fits its time at the limits.

    A 2 % margin keeps the result strictly inside the feasible set.
    """
    dmax_mm = 0.98 * max_rest_to_rest_distance_steps(tau_s, lim) * lim.mm_per_step
    A = np.array(A_mm, dtype=float)
    for i in range(tau_s.size):
        A[i + 1] = A[i] + np.clip(A[i + 1] - A[i], -dmax_mm[i], dmax_mm[i])
    return A


def _end_rests(end_rest, spline, s, T, dp) -> tuple[bool, bool]:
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


def _refine_start(model, x0, div_c, s, T, A0, tau, lim, n_iter):
    """Fixed-point correction of the starting division apertures (mm).

    ``T ~ phi^2`` locally, so ``A <- A * sqrt(T_target / T_computed)`` at the division
    points undoes most of the blur of the plateau guess; each step is projected back
    onto the feasible set and kept only if the RMSD falls.
    """
    m = tau.size
    best_A, best_f = A0.copy(), model(x0)
    # Divisions outside the target (run-in/run-out ends) follow the nearest target end.
    probe = np.clip(div_c, s[0], s[-1])
    for _ in range(n_iter):
        res = model.full(np.concatenate([best_A - model.A0, x0[m + 1 :]]))
        if res is None:
            break
        Tc = res[0]
        tgt = np.interp(probe, s, T)
        got = np.interp(probe, s, Tc)
        ratio = np.sqrt(np.clip(tgt / np.maximum(got, 1e-12), 0.25, 4.0))
        A = _project_feasible(np.clip(best_A * ratio, lim.phi_min_mm, lim.phi_max_mm), tau, lim)
        f = model(np.concatenate([A - model.A0, x0[m + 1 :]]))
        if not f < best_f:
            break
        best_A, best_f = A, f
    return best_A


def optimize_line(
    s_mm: ArrayLike,
    target_etching_time_s: ArrayLike,
    *,
    phi2_mm: float,
    phi0_mm: float | None = None,
    limits: MachineLimits | None = None,
    v_scan_mm_s: float | None = None,
    r: float = 0.9,
    max_iter: int = 240,
    start_mm: float | None = None,
    end_mm: float | None = None,
    direction: int = 1,
    margin_mm: float | None = None,
    smoothing: float | str | None = None,
    min_segment_mm: float = 15.0,
    min_prominence: float = 0.01,
    shoulder_slope_ratio: float = 1.0,
    search: str | None = "sweep",
    poll_basis: str = "2n",
    mesh_tol: float = 1e-3,
    node_spacing_mm: float | None = None,
    cutoff_fwhm: float = 3.0,
    dt_out_s: float = 0.1,
    warn_relative_rmsd: float = 0.03,
    init_iterations: int = 8,
    end_rest: bool | str = "auto",
    shift_divisions: bool = True,
) -> LineTrajectory:
    """Optimise the diaphragm trajectory of one scan line (paper sec. 4.2).

    Parameters
    ----------
    s_mm : array_like
        Increasing positions where the target is given, mm.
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
        Empirical factor of eq. 6 (Table 1: 0.9).
    max_iter : int
        Pattern-search iterations (Table 1: ``N_iter,max`` = 240).
    start_mm, end_mm : float, optional
        Beam-centre positions at the start and end of the line (defaults: the target's
        ends extended by ``margin_mm``, in the scan ``direction``).
    direction : {1, -1}
        Scan towards increasing (+1) or decreasing (-1) s.
    margin_mm : float, optional
        Run-out beyond each end of the target, mm (default ``limits.phi_max_mm``,
        one largest FWHM, so the spot fully passes the ends).
    smoothing : float or "gcv", optional
        Smoothing ``lam`` of the target spline (mm^3); ``"gcv"``: generalized
        cross-validation (slower); None: damp wavelengths below half of
        ``min_segment_mm``.
    min_segment_mm, min_prominence : float
        Division-point simplification (see :func:`vsibf.line.scurve.division_points`).
    shoulder_slope_ratio : float
        If > 0, monotone stretches are also divided at shoulders (inflection points
        whose slope is below this fraction of the stretch's mean slope); see
        :func:`vsibf.line.scurve.division_points`.  Beyond the paper (0 = extrema only):
        on the 2-D lines of notebook 07 the default 1.0 more than halves the fit error.
    search : {"sweep", None}
        Pattern-search SEARCH step (``"sweep"``: coordinate sweep on the mesh).
    poll_basis : {"2n", "n+1"}
        Positive spanning set of the poll.
    mesh_tol : float
        Stop when the mesh falls below this (in units of 1 mm of aperture; 1e-3 = 1 step).
    node_spacing_mm : float, optional
        Quadrature node spacing of the forward model (default ``phi_min/3``).
    cutoff_fwhm : float
        Kernel truncation, FWHMs.
    dt_out_s : float
        Sampling interval of the returned trajectory, s.
    end_rest : bool or "auto"
        Make the target's ends division points (the diaphragm rests there) in
        addition to the run-in and run-out ends of the path; ``"auto"`` does so where
        the target is nearly flat at that end.
    shift_divisions : bool
        Add the times of the interior division points to the pattern (each may move
        by up to 40 % of its shorter neighbouring move), beyond the paper's pattern.
    init_iterations : int
        Fixed-point corrections of the starting apertures before the search
        (``A <- A sqrt(T_target/T)`` at the division points; 0 disables).
    warn_relative_rmsd : float
        Warn (``UnreachableTargetWarning``) when the final RMSD exceeds this fraction of
        the target's range.

    Returns
    -------
    LineTrajectory

    Raises
    ------
    ValueError
        Malformed input, or a target no feasible trajectory can reach (negative, or
        deeper than the largest aperture gives at this speed), before optimising.
    """
    lim = MachineLimits() if limits is None else limits
    if not isinstance(lim, MachineLimits):
        raise ValueError(f"limits must be a MachineLimits, got {type(lim).__name__}")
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
    max_iter = check_int("max_iter", max_iter, lo=0)
    init_iterations = check_int("init_iterations", init_iterations, lo=0)
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}")
    check_choice("search", search, ("sweep", None))
    check_choice("end_rest", end_rest, (True, False, "auto"))
    mesh_tol = check_scalar("mesh_tol", mesh_tol, lo=0, lo_open=True)
    dt_out_s = check_scalar("dt_out_s", dt_out_s, lo=0, lo_open=True)
    min_segment_mm = check_scalar("min_segment_mm", min_segment_mm, lo=0)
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
    T_top = plateau_etching_time(lim.phi_max_mm, phi2, phi0, v)
    if T.max() > T_top * (1 + 1e-9):
        raise ValueError(
            f"target_etching_time_s reaches {T.max():.6g} s, deeper than the largest aperture "
            f"phi_max={lim.phi_max_mm:g} mm gives at v_scan_mm_s={v:.6g} ({T_top:.6g} s); "
            "lower v_scan_mm_s (or r), or scale the target"
        )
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

    # Division points: the target spline's extrema plus both ends of the path.
    if smoothing is None:
        # A smoothing spline damps wavelengths below ~2 pi (lam/h)^(1/4); put that
        # cutoff at half the shortest S-curve (cheap, unlike cross-validation).
        h_s = float(np.median(np.diff(s)))
        lam = h_s * (0.5 * min_segment_mm / (2 * np.pi)) ** 4
    elif smoothing == "gcv":
        lam = None
    else:
        lam = check_scalar("smoothing", smoothing, lo=0)
    spline = target_spline(s, T, lam)
    dp = division_points(
        spline,
        s[0],
        s[-1],
        min_segment_mm=min_segment_mm,
        min_prominence=min_prominence,
        shoulder_slope_ratio=shoulder_slope_ratio,
    )
    # Division points along the path: beam start, [target end], extrema, [other
    # target end], beam end.  The run-in and run-out are moves of their own; a target
    # end is a rest point only where the target is nearly flat there (see end_rest).
    rest_lo, rest_hi = _end_rests(end_rest, spline, s, T, dp)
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
    div_c, T_at = [start], [end_T[0]]
    for c, tv in zip(inner, inner_T):
        if abs(c - div_c[-1]) > 1e-9:
            div_c.append(c)
            T_at.append(tv)
    if abs(end - div_c[-1]) > 1e-9:
        div_c.append(end)
        T_at.append(end_T[1])
    div_c, T_at = np.asarray(div_c), np.asarray(T_at)
    div_t = np.abs(div_c - start) / v
    A0 = aperture_guess_mm(T_at, v, phi2, phi0, lim)
    # Make the starting pattern feasible: each move must fit in its time at the limits.
    tau = np.diff(div_t)
    A0 = _project_feasible(A0, tau, lim)
    # Starting ramps: symmetric trapezoids with ramp fraction f = t_ramp/tau, the
    # feasible one closest to thirds (accelerate, cruise, decelerate).
    m = tau.size
    dist_steps = np.abs(np.diff(A0)) / lim.mm_per_step
    f_grid = np.linspace(RAMP_FRACTION_MIN, 0.5, 97)
    f0 = np.empty(m)
    for i in range(m):
        v_c = dist_steps[i] / (tau[i] * (1 - f_grid))
        a_c = dist_steps[i] / (tau[i] ** 2 * f_grid * (1 - f_grid))
        ok = (v_c <= lim.v_max_steps_s) & (a_c <= lim.a_max_steps_s2)
        f0[i] = f_grid[ok][np.argmin(np.abs(f_grid[ok] - 1 / 3))] if np.any(ok) else 0.5
    p0 = f0
    q0 = np.minimum(f0 / (1 - f0), 1.0)
    x0 = np.concatenate([np.zeros(m + 1), p0, q0])
    lower = np.concatenate([lim.phi_min_mm - A0, np.full(2 * m, RAMP_FRACTION_MIN)])
    upper = np.concatenate([lim.phi_max_mm - A0, np.full(m, 1 - RAMP_FRACTION_MIN), np.ones(m)])
    scale = np.concatenate([np.ones(m + 1), np.full(2 * m, 0.1)])
    if shift_divisions and m > 1:
        # Interior division times may move by up to 40 % of their shorter neighbour.
        room = 0.4 * np.minimum(tau[:-1], tau[1:])
        x0 = np.concatenate([x0, np.zeros(m - 1)])
        lower = np.concatenate([lower, -room])
        upper = np.concatenate([upper, room])
        scale = np.concatenate([scale, np.full(m - 1, 2.0 / v)])  # 2 mm of scan path
    shift = bool(shift_divisions and m > 1)

    model = _LineModel(s, T, v, start, direction, div_t, A0, phi2, phi0, lim, h, cutoff_fwhm, shift)
    if init_iterations:
        A0 = _refine_start(model, x0, div_c, s, T, A0, tau, lim, init_iterations)
        model = _LineModel(
            s, T, v, start, direction, div_t, A0, phi2, phi0, lim, h, cutoff_fwhm, shift
        )
        lower[: m + 1] = lim.phi_min_mm - A0
        upper[: m + 1] = lim.phi_max_mm - A0
    f0 = model(x0)
    if not np.isfinite(f0):  # pragma: no cover - the projection above guarantees feasibility
        raise RuntimeError("internal error: starting pattern is infeasible")
    res = pattern_search(
        model,
        x0,
        lower=lower,
        upper=upper,
        scale=scale,
        mesh_size=1.0,
        max_mesh_size=2.0,
        mesh_tol=mesh_tol,
        max_iter=max_iter,
        poll_basis=poll_basis,
        search=search,
    )
    A, p_frac, q_frac, div_t = model.split(res.x)
    div_c = start + direction * v * div_t
    acc, dec = ramps_from_fractions(A, div_t, p_frac, q_frac, lim)
    program = program_from_waypoints(div_t, A / lim.mm_per_step, acc, dec)
    bad = program.violations(lim)
    if bad:  # pragma: no cover - the barrier guarantees feasibility
        raise RuntimeError(f"internal error: optimised program violates the limits: {bad[:3]}")
    n_out = max(2, int(math.ceil(div_t[-1] / dt_out_s)) + 1)
    t_out = np.linspace(0.0, div_t[-1], n_out)
    pos, _, _ = program.sample(t_out)
    phi1 = np.clip(pos * lim.mm_per_step, lim.phi_min_mm, lim.phi_max_mm)
    center = start + direction * v * t_out
    T_out = etching_time(s, t_out, center, phi1, phi2=phi2, phi0=phi0, cutoff_fwhm=cutoff_fwhm)
    rmsd = float(np.sqrt(np.mean((T_out - T) ** 2)))
    traj = LineTrajectory(
        s_mm=s,
        target_etching_time_s=T,
        etching_time_s=T_out,
        rmsd_s=rmsd,
        t_s=t_out,
        center_mm=center,
        phi1_mm=phi1,
        v_scan_mm_s=v,
        phi2_mm=phi2,
        phi0_mm=phi0,
        limits=lim,
        program=program,
        division_center_mm=div_c,
        division_t_s=div_t,
        division_phi1_mm=A,
        start_mm=start,
        end_mm=end,
        direction=direction,
        history=res.history["fun"],
        search=res,
        initial_rmsd_s=f0,
        stationary_s_mm=dp.s_mm,
    )
    span = float(np.ptp(T))
    if span > 0 and rmsd > warn_relative_rmsd * span:
        warnings.warn(
            f"target not reached: RMSD {rmsd:.4g} s = {100 * rmsd / span:.2f} % of the target's "
            "range "
            f"after {res.n_iter} iterations (the motor limits or the smallest aperture "
            f"{lim.phi_min_mm:g} mm cannot follow this shape at v_scan={v:.4g} mm/s)",
            UnreachableTargetWarning,
            stacklevel=2,
        )
    return traj
