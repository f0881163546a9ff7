"""Bad input to the core models: each is a clear ValueError naming the parameter.

Never a raw numpy traceback, never a NaN result (issue 10, item 8, and the floor of item
1).  Every case asserts that the offending parameter's name appears in the message.
"""

import numpy as np
import pytest

from vsibf.core import (
    MachineLimits,
    MotorProgram,
    beam_scanning_velocity,
    etching_time,
    fastest_move,
    normalized_removal_1d,
    normalized_removal_2d,
    plateau_etching_time,
    program_from_waypoints,
)
from vsibf.core.motion import TrapezoidalMove, timed_move
from vsibf.line import (
    division_points,
    fig5_demo_target,
    optimize_line,
    pattern_search,
    target_spline,
)
from vsibf.line.problem import DivisionOptions, LinePattern, line_problem
from vsibf.line.solve import solve
from vsibf.pipeline import case as f2
from vsibf.pipeline.linejobs import LineOptions
from vsibf.prediction import SampledLine

S = np.arange(0.0, 120.5, 1.0)
T = fig5_demo_target(S, length_mm=120.0)
LIM = MachineLimits()
MOVE = dict(t0_s=0.0, x0_steps=5000.0, distance_steps=1000.0, v_cruise_steps_s=100.0)


#: Keywords of optimize_line (the others describe the line: line_problem).
SOLVE_KW = {"method", "max_iter", "mesh_tol", "init_iterations", "dt_out_s", "options"}


def _line(**kw):
    args = dict(phi2_mm=36.0) | kw
    s = args.pop("s", S)
    target = args.pop("target", T)
    solve_kw = {k: args.pop(k) for k in SOLVE_KW & set(args)}
    return optimize_line(line_problem(s, target, **args), **solve_kw)


def _problem():
    return line_problem(S, T, phi2_mm=36.0)


CASES = [
    # removal functions (eqs. 2, 3)
    ("phi1", lambda: normalized_removal_1d([0, 1, 2], 0.0, [10.0, 12.0], 24.0, 36.0)),
    ("s", lambda: normalized_removal_1d(np.zeros(3), np.zeros(4), 10.0, 24.0, 36.0)),
    ("phi2", lambda: normalized_removal_1d(0.0, 0.0, 10.0, "24", 36.0)),
    ("phi0", lambda: normalized_removal_1d(0.0, 0.0, 10.0, 24.0, "big")),
    ("s", lambda: normalized_removal_1d(np.array([True, False]), 0.0, 10.0, 24.0, 36.0)),
    ("s", lambda: normalized_removal_1d(np.array([1 + 2j]), 0.0, 10.0, 24.0, 36.0)),
    ("x1", lambda: normalized_removal_2d(np.zeros((2, 3)), np.zeros((4, 2)), 0, 0, 10, 24, 36)),
    ("phi1", lambda: normalized_removal_2d(0, 0, 0, 0, 40.0, 24.0, 36.0)),
    ("phi2", lambda: normalized_removal_2d(0, 0, 0, 0, 10.0, -1.0, 36.0)),
    # etching time (eq. 4) and speed (eq. 6)
    ("phi0", lambda: etching_time(S, [0, 1], [0, 1], 10.0, phi2=24.0, phi0=np.array([36.0, 30]))),
    ("phi2", lambda: etching_time(S, [0, 1], [0, 1], 10.0, phi2="24", phi0=36.0)),
    ("t", lambda: etching_time(S, [1, 0], [0, 1], 10.0, phi2=24.0, phi0=36.0)),
    ("center", lambda: etching_time(S, [0, 1], [0, 1, 2], 10.0, phi2=24.0, phi0=36.0)),
    ("s", lambda: etching_time([True, False], [0, 1], [0, 1], 10.0, phi2=24.0, phi0=36.0)),
    (
        "max_step_fwhm",
        lambda: etching_time(S, [0, 1], [0, 1], 10.0, phi2=24, phi0=36, max_step_fwhm=0),
    ),
    (
        "quadrature nodes",
        lambda: etching_time(
            S,
            np.r_[np.linspace(0, 1, 200_000), 2.0],
            np.r_[np.zeros(200_000), 1e8],
            3.0,
            phi2=24.0,
            phi0=36.0,
        ),
    ),
    ("target_etching_time_s", lambda: beam_scanning_velocity([-1.0, 5.0], 24.0, 36.0)),
    ("target_etching_time_s", lambda: beam_scanning_velocity([0.0, 0.0], 24.0, 36.0)),
    ("phi0", lambda: beam_scanning_velocity([5.0], 24.0, np.array([36.0, 30.0]))),
    ("phi2", lambda: beam_scanning_velocity([5.0], "24", 36.0)),
    ("r", lambda: beam_scanning_velocity([5.0], 24.0, 36.0, r=1.5)),
    ("v_mm_s", lambda: plateau_etching_time(10.0, 24.0, 36.0, 0.0)),
    # motion
    ("v_max_steps_s", lambda: MachineLimits(v_max_steps_s="600")),
    ("a_max_steps_s2", lambda: MachineLimits(a_max_steps_s2=True)),
    ("phi_min_mm", lambda: MachineLimits(phi_min_mm=40.0)),
    ("accel_steps_s2", lambda: TrapezoidalMove(**MOVE, accel_steps_s2=0.0, decel_steps_s2=30.0)),
    ("decel_steps_s2", lambda: TrapezoidalMove(**MOVE, accel_steps_s2=30.0, decel_steps_s2=np.nan)),
    ("v_cruise_steps_s", lambda: TrapezoidalMove(0.0, 0.0, 100.0, 0.0, 30.0, 30.0)),
    (
        "hold_s",
        lambda: TrapezoidalMove(**MOVE, accel_steps_s2=30.0, decel_steps_s2=30.0, hold_s=-1),
    ),
    ("moves", lambda: MotorProgram(())),
    ("moves", lambda: MotorProgram(("not a move",))),
    ("distance_steps", lambda: fastest_move(0.0, 0.0, np.nan, LIM)),
    ("limits", lambda: fastest_move(0.0, 0.0, 10.0, "Table 1")),
    ("duration_s", lambda: timed_move(0.0, 0.0, 30000.0, 5.0, 30.0, 30.0)),
    ("times_s", lambda: program_from_waypoints([0, 2, 1], [0, 1, 2], [30, 30], [30, 30])),
    # target spline and division points
    ("s_mm", lambda: target_spline(S[:4], T[:4])),
    ("smoothing", lambda: target_spline(S, T, -1.0)),
    (
        "min_prominence",
        lambda: division_points(target_spline(S, T), 0, 120, min_segment_mm=15.0, min_prominence=2),
    ),
    # the line problem and its solution
    ("target_etching_time_s", lambda: _line(target=-T)),
    ("target_etching_time_s", lambda: _line(target=np.r_[np.nan, T[1:]])),
    ("target_etching_time_s", lambda: _line(target=T.astype(complex))),
    ("target_etching_time_s", lambda: _line(target=np.full(S.size, 1e-3), v_scan_mm_s=1.0)),
    ("s_mm", lambda: _line(s=S[::-1].copy())),
    ("s_mm", lambda: _line(s=np.array(["a"] * S.size))),
    ("phi2_mm", lambda: _line(phi2_mm="36")),
    ("phi2_mm", lambda: _line(phi2_mm=40.0)),
    ("phi0_mm", lambda: _line(phi0_mm=np.array([36.0, 30.0]))),
    ("v_scan_mm_s", lambda: _line(v_scan_mm_s=-1.0)),
    ("direction", lambda: _line(direction=True)),
    ("direction", lambda: _line(direction=0)),
    ("max_iter", lambda: _line(max_iter=2.5)),
    ("limits", lambda: _line(limits={"v_max_steps_s": 600})),
    ("end_mm", lambda: _line(start_mm=0.0, end_mm=-10.0)),
    ("dt_out_s", lambda: _line(dt_out_s=0.0)),
    ("dt_out_s", lambda: _line(dt_out_s=1e-8)),
    ("node_spacing_mm", lambda: _line(node_spacing_mm=1e-6)),
    ("method", lambda: _line(method="BFGS")),
    ("mesh_tol", lambda: _line(mesh_tol=1e-2, method="trf")),
    ("init_iterations", lambda: _line(init_iterations=-1)),
    ("problem", lambda: optimize_line(S)),
    ("shift_divisions", lambda: DivisionOptions(shift_divisions="yes")),
    ("end_rest", lambda: DivisionOptions(end_rest="sometimes")),
    ("x", lambda: LinePattern(3, 3.0, 36.0).unpack(np.zeros(5))),
    ("problem", lambda: solve("a line")),
    ("x0", lambda: solve(_problem(), x0=np.zeros(3))),
    ("options['ftol']", lambda: solve(_problem(), "gps", options={"ftol": 1e-3})),
    # 2-D settings and jobs
    ("crossed", lambda: f2.CaseSpec("c", 2, 24.0, crossed="no")),
    ("fine_tune", lambda: f2.CaseSpec("c", 2, 24.0, fine_tune=1)),
    ("name", lambda: f2.CaseSpec(2, 2, 24.0)),
    ("width_mm", lambda: f2.CaseSpec("c", 2, "24")),
    ("limits", lambda: f2.FiguringSettings(limits=None)),
    ("optimizer_options", lambda: f2.FiguringSettings(optimizer_options=[("method", "gps")])),
    ("r", lambda: LineOptions(r=0.0)),
    ("t_s", lambda: SampledLine([0.0, 1.0], [0.0, 1.0], [10.0])),
    # the pattern search
    ("x0", lambda: pattern_search(lambda x: 0.0, [np.nan])),
    ("mesh_tol", lambda: pattern_search(lambda x: 0.0, [0.0], mesh_tol=0)),
]


@pytest.mark.parametrize("name, call", CASES, ids=[f"{i}-{c[0]}" for i, c in enumerate(CASES)])
def test_bad_input_is_a_clear_error_naming_the_parameter(name, call):
    with pytest.raises(ValueError) as info:
        call()
    assert name in str(info.value), str(info.value)


def test_there_are_enough_cases():
    assert len(CASES) >= 40
