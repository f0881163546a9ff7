import numpy as np
import pytest

from vsibf.core import MachineLimits, MotorProgram, fastest_move, program_from_waypoints
from vsibf.core.motion import (
    cruise_speed_for_duration,
    finite_difference_kinematics,
    min_move_time_s,
    timed_move,
)

LIM = MachineLimits()


def test_defaults_are_table1():
    assert (LIM.v_max_steps_s, LIM.a_max_steps_s2, LIM.mm_per_step, LIM.phi_max_mm) == (
        600,
        30,
        0.001,
        36,
    )
    assert LIM.v_max_mm_s == pytest.approx(0.6)
    assert LIM.a_max_mm_s2 == pytest.approx(0.03)
    assert LIM.mm_to_steps(36.0) == pytest.approx(36000)


def test_fastest_trapezoid_kinematics():
    m = fastest_move(0.0, 3000.0, 30000.0, LIM)  # 30 mm of aperture
    assert m.v_cruise_steps_s == pytest.approx(600)
    assert m.t_accel_s == pytest.approx(20.0)  # full-speed ramp takes 20 s
    assert m.move_time_s == pytest.approx(30000 / 600 + 600 / 30)
    assert m.move_time_s == pytest.approx(min_move_time_s(30000, LIM))
    pos, vel, acc = MotorProgram((m,)).sample(
        np.array([0, 10, 20, 40, m.move_time_s, m.move_time_s + 5])
    )
    assert pos[0] == 3000 and pos[-1] == pytest.approx(33000)
    assert pos[1] == pytest.approx(3000 + 0.5 * 30 * 100)
    assert vel[1] == pytest.approx(300) and vel[3] == pytest.approx(600) and vel[-1] == 0
    assert acc[1] == pytest.approx(30) and acc[3] == 0


def test_short_move_is_triangular():
    d = 0.5 * 600**2 / 30  # below v_u^2/a_u = 12000 steps
    m = fastest_move(0.0, 5000.0, -d, LIM)
    assert m.t_cruise_s == pytest.approx(0.0, abs=1e-12)
    assert m.v_cruise_steps_s < 600
    assert m.move_time_s == pytest.approx(2 * np.sqrt(d / 30))
    assert m.x1_steps == pytest.approx(5000 - d)


def test_timed_move_lasts_exactly_and_integrates_distance():
    m = timed_move(2.0, 10000.0, 8000.0, 60.0, 20.0, 10.0)
    assert m.duration_s == pytest.approx(60.0)
    t = np.linspace(2.0, 62.0, 60001)
    pos, vel, acc = MotorProgram((m,)).sample(t)
    assert pos[-1] == pytest.approx(18000.0)
    # velocity integrates to the distance, acceleration to zero net velocity
    assert np.trapezoid(vel, t) == pytest.approx(8000.0, rel=1e-6)
    tm, v_fd, a_fd = finite_difference_kinematics(t, pos)
    assert np.max(np.abs(v_fd)) <= m.v_cruise_steps_s * (1 + 1e-6)
    assert np.max(a_fd) <= 20.0 * 1.01 and np.min(a_fd) >= -10.0 * 1.01
    assert not m.violations(LIM)


def test_cruise_speed_root_and_infeasible():
    v = cruise_speed_for_duration(8000.0, 60.0, 20.0, 10.0)
    c = 0.5 / 20 + 0.5 / 10
    assert v * 60 - c * v * v == pytest.approx(8000.0)
    assert np.isnan(cruise_speed_for_duration(36000.0, 10.0, 30.0, 30.0))
    with pytest.raises(ValueError, match="duration_s"):
        timed_move(0.0, 0.0, 36000.0, 10.0, 30.0, 30.0)


def test_limit_violations_are_reported():
    m = timed_move(0.0, 3000.0, 70000.0, 100.0, 30.0, 30.0)
    assert any("v_cruise" in v for v in m.violations(LIM))  # 70 mm in 100 s needs > 600 steps/s
    fast = timed_move(0.0, 3000.0, 1000.0, 10.0, 50.0, 50.0)
    assert any("accel" in v for v in fast.violations(LIM))
    out = timed_move(0.0, 35000.0, 2000.0, 60.0, 10.0, 10.0)
    assert any("outside" in v for v in out.violations(LIM))


def test_program_chain_is_continuous_and_feasible():
    prog = program_from_waypoints(
        [0, 70, 150, 200], [5000, 20000, 8000, 8000], [30, 20, 1], [25, 20, 1]
    )
    assert prog.is_feasible(LIM)
    t = np.linspace(0, 200, 20001)
    pos, vel, _ = prog.sample(t)
    assert (
        np.max(np.abs(np.diff(pos))) <= LIM.v_max_steps_s * (t[1] - t[0]) * 1.001
    )  # no jumps at the joints
    for tk, xk in [(70, 20000), (150, 8000), (200, 8000)]:
        assert pos[np.searchsorted(t, tk)] == pytest.approx(xk, abs=1e-6)
    assert len(prog.as_table()) == 3


def test_program_rejects_discontinuity():
    a = timed_move(0.0, 5000.0, 1000.0, 20.0, 10.0, 10.0)
    b = timed_move(20.0, 7000.0, 1000.0, 20.0, 10.0, 10.0)
    with pytest.raises(ValueError, match="moves\\[1\\]"):
        MotorProgram((a, b))


def test_limits_validation():
    with pytest.raises(ValueError, match="phi_min_mm"):
        MachineLimits(phi_min_mm=40.0)
    with pytest.raises(ValueError, match="a_max_steps_s2"):
        MachineLimits(a_max_steps_s2=0.0)


# ------------------------------------------------------------ the shared trapezoid kinematics
from vsibf.core import (  # noqa: E402
    block_duration_s,
    block_speed_for_duration,
    fraction_trapezoid,
    max_rest_to_rest_distance,
    trapezoid_distance,
    trapezoid_duration_s,
    trapezoid_phases,
    trapezoid_time_s,
)
from vsibf.core.motion import trapezoid_velocity  # noqa: E402


def test_trapezoid_phases_analytic_and_triangular_peak():
    v, ta, tc, td = trapezoid_phases(30000.0, 600.0, 30.0, 15.0)
    assert (v, ta, td) == (600.0, 20.0, 40.0)
    assert tc == pytest.approx((30000 - 0.5 * 600 * 60) / 600)
    # Too short to reach 600 steps/s: the peak is sqrt(2 D a d / (a + d)).
    v, ta, tc, td = trapezoid_phases(1000.0, 600.0, 30.0, 15.0)
    assert v == pytest.approx(np.sqrt(2 * 1000 * 30 * 15 / 45)) and tc == 0.0
    assert 0.5 * v * (ta + td) == pytest.approx(1000.0)
    assert trapezoid_phases(0.0, 600.0, 30.0) == (0.0, 0.0, 0.0, 0.0)


def test_distance_time_round_trip_and_velocity_integral():
    D, v, a, d = 12345.0, 500.0, 25.0, 40.0
    T = float(trapezoid_duration_s(D, v, a, d))
    u = np.linspace(-1.0, T + 1.0, 20001)
    s = trapezoid_distance(u, D, v, a, d)
    assert s[0] == 0.0 and s[-1] == pytest.approx(D) and np.all(np.diff(s) >= -1e-9)
    inside = (u > 0) & (u < T)
    np.testing.assert_allclose(trapezoid_time_s(s[inside], D, v, a, d), u[inside], atol=1e-6)
    vel = trapezoid_velocity(u, D, v, a, d)
    assert np.trapezoid(vel, u) == pytest.approx(D, rel=1e-6)
    assert vel.max() <= v and np.max(np.diff(vel) / np.diff(u)) <= a * (1 + 1e-6)
    assert np.min(np.diff(vel) / np.diff(u)) >= -d * (1 + 1e-6)


def test_sampled_program_matches_the_kinematics():
    m = timed_move(3.0, 1000.0, -8000.0, 60.0, 20.0, 10.0)
    t = np.linspace(3.0, 63.0, 301)
    pos, vel, _ = MotorProgram((m,)).sample(t)
    np.testing.assert_allclose(1000.0 - pos, m.travelled_steps(t), atol=1e-9)
    np.testing.assert_allclose(m.time_at_s(1000.0 - pos[1:-1]), t[1:-1], atol=1e-6)


def test_max_rest_to_rest_distance_is_the_fastest_move():
    for T in (5.0, 40.0, 100.0):
        D = float(max_rest_to_rest_distance(T, 600.0, 30.0))
        assert min_move_time_s(D, LIM) == pytest.approx(T)


def test_fraction_trapezoid_lasts_its_duration():
    v, acc, dec = fraction_trapezoid(5000.0, 40.0, 0.25, 0.5)
    assert acc == pytest.approx(v / 10.0) and dec == pytest.approx(v / 15.0)
    assert trapezoid_duration_s(5000.0, v, acc, dec) == pytest.approx(40.0)


def test_block_duration_rest_to_rest_equals_trapezoid():
    assert block_duration_s(30.0, 0.0, 0.0, 0.6, 0.03) == pytest.approx(
        float(trapezoid_duration_s(30.0, 0.6, 0.03))
    )
    # Entered and left at the nominal speed: pure cruise.
    assert block_duration_s(2.0, 0.5, 0.5, 0.5, 0.03) == pytest.approx(4.0)


@pytest.mark.parametrize("entry, exit_", [(0.0, 0.0), (0.2, 0.0), (0.1, 0.3), (0.6, 0.6)])
def test_block_speed_for_duration_round_trip(entry, exit_):
    L, a = 5.0, 0.03
    fastest = float(block_duration_s(L, entry, exit_, 0.6, a))
    dt = 1.3 * fastest
    c = block_speed_for_duration(L, dt, entry, exit_, a, v_max=0.6)
    assert float(block_duration_s(L, entry, exit_, c, a)) == pytest.approx(dt, rel=1e-9)
    # Asking for less time than the fastest profile gives the fastest profile.
    c = block_speed_for_duration(L, 0.5 * fastest, entry, exit_, a, v_max=0.6)
    assert c <= 0.6 and float(block_duration_s(L, entry, exit_, c, a)) == pytest.approx(fastest)


def test_waypoints_a_round_off_apart_are_a_hold():
    # Found with the compiled line solver (issue 19): two equal apertures, converted to
    # steps, 7.3e-11 steps apart, with the slowest ramps the shape numbers give for that
    # distance; another rounding of the distance needed 91.9 s of the 90.9 s move.
    from vsibf.core.motion import HOLD_STEPS, program_from_waypoints, timed_move

    t = [0.0, 90.90092881300234, 100.0]
    x = [1000.0, 1000.0 + 7.275957614183426e-11, 1500.0]
    acc, dec = [1.7215437739630068e-11, 30.0], [1.7232670410050007e-14, 30.0]
    with pytest.raises(ValueError, match="too short"):
        timed_move(t[0], x[0], x[1] - x[0], t[1] - t[0], acc[0], dec[0])
    prog = program_from_waypoints(t, x, acc, dec)
    hold = prog.moves[0]
    assert hold.distance_steps == 0.0 and hold.hold_s == pytest.approx(t[1], rel=1e-12)
    assert prog.moves[1].x0_steps == x[1]
    # A real move, however short, stays a move.
    short = program_from_waypoints([0.0, 1.0], [0.0, 10 * HOLD_STEPS], [30.0], [30.0])
    assert short.moves[0].distance_steps == pytest.approx(10 * HOLD_STEPS, rel=1e-12)
