"""GrblMotor against the emulator on its virtual clock: every command, errors, alarms, streaming."""

import math

import numpy as np
import pytest

import vsibf.hardware as hw
from vsibf.hardware.grbl import TravelLimitError, program_to_gcode
from vsibf.motion import MachineLimits, MotorProgram, fastest_move, timed_move

pytestmark = pytest.mark.usefixtures("deadline")


@pytest.fixture
def motor():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        yield m


def test_connect_reads_banner_and_settings(motor):
    assert motor.version == "1.1h" and motor.clock.virtual
    s = motor.settings()
    assert s[100] == 1000 and s[110] == 36 and s[120] == 0.03
    assert motor.steps_per_mm == 1000 and motor.max_rate_mm_min == 36 and motor.accel_mm_s2 == 0.03
    st = motor.status()
    assert st.state == "Idle" and st.x_mm == 0.0 and st.feed_mm_min == 0.0


def test_set_setting_round_trip_and_validation(motor):
    motor.set_setting(120, 0.05)
    assert motor.settings()[120] == 0.05 and motor.accel_mm_s2 == 0.05
    motor.set_setting(10, 3)
    assert motor.status().planner_blocks_free == 15
    with pytest.raises(ValueError, match="number must be a GRBL 1.1 setting"):
        motor.set_setting(99, 1)
    with pytest.raises(ValueError, match=r"value for \$110 .* must be > 0"):
        motor.set_setting(110, 0)
    with pytest.raises(hw.GrblErrorReply, match=r"error:10 \(Homing not enabled"):
        motor.set_setting(20, 1)


def test_move_to_takes_grbl_trapezoid_time(motor):
    t0 = motor.clock.now()
    st = motor.move_to(20.0)  # G0 at $110: 20/0.6 + 0.6/0.03 s
    assert st.state == "Idle" and st.x_mm == 20.0
    assert motor.clock.now() - t0 == pytest.approx(20 / 0.6 + 0.6 / 0.03, abs=0.35)
    assert motor.move_time_s(20.0) == pytest.approx(53.333, abs=1e-3)
    assert motor.position_mm() == 20.0


def test_move_by_and_jog_to(motor):
    motor.move_to(10.0, feed_mm_min=36)
    assert motor.move_by(-2.5, feed_mm_min=20).x_mm == 7.5
    assert motor.jog_to(9.0, feed_mm_min=30).x_mm == 9.0
    assert motor.move_by(1.0).x_mm == 10.0  # G90 restored after G91


def test_travel_limits_never_sent(motor):
    n = motor.serial.firmware.lines_received
    with pytest.raises(
        TravelLimitError, match=r"x_mm=36.5 mm is outside the configured travel \[0.0, 36.0\]"
    ):
        motor.move_to(36.5)
    with pytest.raises(TravelLimitError):
        motor.move_by(-1.0)
    with pytest.raises(ValueError, match="feed_mm_min=50 exceeds"):
        motor.move_to(1.0, feed_mm_min=50)
    assert motor.serial.firmware.lines_received == n


def test_feed_hold_and_resume(motor):
    motor.move_to(20.0, feed_mm_min=36, wait=False)
    motor.clock.sleep(15.0)
    motor.feed_hold()
    motor.clock.sleep(0.3)
    assert motor.status().state == "Hold" and motor.status().substate == 1
    motor.clock.sleep(20.0)
    held = motor.status()
    assert held.hold_complete and 0 < held.x_mm < 20.0
    motor.clock.sleep(10.0)
    assert motor.status().x_mm == held.x_mm
    motor.resume()
    assert motor.wait_until_idle(90.0).x_mm == 20.0


def test_soft_reset_mid_move_raises_alarm3_then_unlock(motor):
    motor.move_to(5.0, wait=False)
    motor.clock.sleep(5.0)
    st = motor.soft_reset()
    assert st.state == "Alarm" and motor.alarm_locked
    with pytest.raises(hw.GrblErrorReply, match=r"error:9 \(G-code lock"):
        motor.move_to(1.0)
    motor.unlock()
    assert not motor.alarm_locked
    assert motor.move_to(1.0).x_mm == 1.0


def test_stop_halts_and_flushes(motor):
    motor.move_to(10.0, wait=False)
    motor.clock.sleep(10.0)
    st = motor.stop()
    assert st.state == "Idle" and 0 < st.x_mm < 10.0
    motor.clock.sleep(30.0)
    assert motor.status().x_mm == st.x_mm  # nothing left in the planner


def test_home_clears_power_up_alarm():
    with hw.GrblMotor("emulator://?homing=1", poll_interval_s=0.25) as m:
        assert m.alarm_locked and m.status().state == "Alarm"
        st = m.home()
        assert st.state == "Idle" and st.x_mm == 0.0 and not m.alarm_locked
        assert m.move_to(2.0).x_mm == 2.0


def test_home_disabled_is_error5(motor):
    with pytest.raises(
        hw.GrblErrorReply, match=r"error:5 \(Setting disabled: Homing cycle failure"
    ):
        motor.home()


def test_error_reply_names_code_and_meaning(motor):
    with pytest.raises(hw.GrblErrorReply) as e:
        motor.command("G5")
    assert e.value.code == 20 and "Unsupported command" in str(e.value) and "'G5'" in str(e.value)
    with pytest.raises(hw.GrblErrorReply, match=r"error:22 \(Undefined feed rate"):
        motor.command("G1 X1")
    assert motor.command("$G")[0].startswith(
        "[GC:G0 G54 G17 G21 G90 G94"
    )  # a rejected block changes nothing
    assert motor.command("$I")[0].startswith("[VER:1.1h")


def test_unsolicited_alarm_raises_and_recovers():
    with hw.GrblMotor("emulator://?alarm_at=10", poll_interval_s=0.25) as m:
        with pytest.raises(hw.GrblAlarm, match=r"ALARM:1 \(Hard limit") as e:
            m.move_to(5.0)
        assert e.value.code == 1
        m.soft_reset()
        m.unlock()
        assert m.move_to(1.0).x_mm == 1.0


def test_no_banner_times_out():
    # loop:// echoes what is sent: never a banner.
    with pytest.raises(hw.GrblTimeout, match="no GRBL banner"):
        hw.GrblMotor("loop://", startup_timeout_s=0.2)


def test_parse_status_all_fields():
    st = hw.parse_status(
        "<Hold:0|WPos:1.000,2.000,3.000|Bf:14,100|Ln:99|F:500|Pn:XZ|WCO:0.500,0.000,0.000|"
        "Ov:100,90,80|A:SFM>",
        t_s=1.5,
    )
    assert st.state == "Hold" and st.substate == 0 and st.hold_complete
    assert st.wpos_mm == (1.0, 2.0, 3.0) and st.mpos_mm == (1.5, 2.0, 3.0) and st.x_mm == 1.5
    assert st.planner_blocks_free == 14 and st.rx_bytes_free == 100 and st.line_number == 99
    assert st.feed_mm_min == 500 and st.spindle_rpm is None and st.pins == "XZ"
    assert st.overrides_pct == (100, 90, 80) and st.accessories == "SFM" and st.t_s == 1.5
    st2 = hw.parse_status("<Run|MPos:3.210,0.000,0.000|FS:36,0>")
    assert st2.x_mm == 3.21 and st2.feed_mm_min == 36 and st2.spindle_rpm == 0
    assert hw.parse_status("<Jog|WPos:1.000,0,0>", wco_mm=(2.0, 0, 0)).x_mm == 3.0
    for bad in (
        "<Flying|MPos:0,0,0>",
        "<Idle|FS:0,0>",
        "<Idle|MPos:a,b,c>",
        "Idle|MPos:0,0,0",
        "<Idle|Bf:1>",
    ):
        with pytest.raises(hw.GrblProtocolError):
            hw.parse_status(bad)


def _program():
    lim = MachineLimits()
    m1 = fastest_move(0.0, 10000, 15000, lim)  # ramps at a_u = $120
    m2 = fastest_move(m1.t1_s, 25000, -10000, lim)
    m3 = timed_move(m2.t1_s, 15000, 3000, 40.0, 10.0, 20.0)  # gentler ramps
    m4 = timed_move(m3.t1_s, 18000, 2000, 30.0, 30.0, 30.0)
    m5 = timed_move(m4.t1_s, 20000, 0, 5.0, 30.0, 30.0)  # a rest
    m6 = fastest_move(m5.t1_s, 20000, -8000, lim)
    return MotorProgram((m1, m2, m3, m4, m5, m6))


def _stream_and_compare(motor, program, compensate):
    motor.set_setting(10, 3)  # Bf field: check the character counting
    motor.move_to(program.moves[0].x0_steps / 1000)
    lines = program_to_gcode(
        program,
        motor.steps_per_mm,
        sample_dt_s=1.0,
        max_rate_mm_min=motor.max_rate_mm_min,
        accel_mm_s2=motor.accel_mm_s2,
        travel_mm=motor.travel_mm,
        compensate=compensate,
    )
    motor.status_log = []
    t0 = motor.clock.now()
    motor.poll_interval_s = 0.05
    motor.stream(lines, timeout_s=400)
    motor.wait_until_idle(300)
    log = motor.status_log
    t = np.array([s.t_s for s in log]) - t0
    x = np.array([s.x_mm for s in log])
    ref = program.sample(t)[0] / 1000
    moving = np.flatnonzero(np.diff(x))
    t_end = t[moving[-1] + 1]
    return lines, np.max(np.abs(x - ref)), t_end, min(s.rx_bytes_free for s in log)


def test_stream_motor_program_g93_compensated(motor):
    prog = _program()
    lines, dev, t_end, rx_free = _stream_and_compare(motor, prog, compensate=True)
    assert lines[0] == "G90 G93" and lines[-1] == "G94" and "G4 P5" in lines and "G4 P0" in lines
    assert all(len(ln) < 80 for ln in lines)
    assert dev < 0.06  # mm, over a 190 s program with 6 moves
    assert abs(t_end - prog.t_end_s) < 0.5
    assert rx_free >= 1  # character counting never overfilled GRBL's 128-byte buffer
    assert motor.position_mm() == prog.moves[-1].x1_steps / 1000


def test_stream_uncompensated_lags(motor):
    # Plain F = 60/dt lets GRBL's $120 transitions eat into each segment: the axis falls behind.
    _, dev, t_end, _ = _stream_and_compare(motor, _program(), compensate=False)
    assert dev > 1.0 and t_end > _program().t_end_s + 5


def test_run_program_checks_and_moves_to_start(motor):
    prog = MotorProgram((fastest_move(0.0, 5000, 3000, MachineLimits()),))
    lines = motor.run_program(prog)
    assert motor.position_mm() == 8.0 and len(lines) > 5
    fast = MotorProgram((timed_move(0.0, 5000, 3000, 4.0, 3000.0, 3000.0),))
    with pytest.raises(ValueError, match=r"mm/min > max_rate_mm_min=36"):
        motor.run_program(fast)
    far = MotorProgram((fastest_move(0.0, 30000, 10000, MachineLimits()),))
    with pytest.raises(TravelLimitError):
        motor.run_program(far)


def test_stream_error_stops_and_raises(motor):
    motor.move_to(1.0)
    with pytest.raises(hw.GrblErrorReply, match="error:20"):
        motor.stream(["G1 X10 F36", "G5", "G1 X20"], timeout_s=100)
    st = motor.status()
    assert st.state == "Idle" and st.x_mm < 10.0
    assert not math.isnan(st.t_s)
