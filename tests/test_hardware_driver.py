"""GrblMotor against the emulator on its virtual clock: every command, errors, alarms, streaming."""

import math

import numpy as np
import pytest

import vsibf.hardware as hw
from vsibf.core import MachineLimits, MotorProgram, fastest_move
from vsibf.core.motion import timed_move
from vsibf.hardware.gcode import TravelLimitError, program_to_gcode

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
    st = motor.move_to(20.0)  # G0 at $110: 20/0.6 + 0.6/0.03 s, less the AMASS floor's saving
    assert st.state == "Idle" and st.x_mm == 20.0
    v_floor = 16e6 / (8 * 65535) / 1000  # mm/s: GRBL never steps slower (30.52 steps/s)
    expected = 20 / 0.6 + 0.6 / 0.03 - v_floor / 0.03  # each ramp's slow part in half the time
    assert expected == pytest.approx(52.316, abs=1e-3)
    assert motor.clock.now() - t0 == pytest.approx(expected, abs=0.3)  # polled every 0.25 s
    assert motor.move_time_s(20.0) == pytest.approx(expected, abs=1e-9)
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
    motor.set_setting(1, 25)  # GRBL's default $1 (a fresh board), which the G-code allows for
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
    dev = np.abs(x - ref)
    return lines, dev.max(), t_end, min(s.rx_bytes_free for s in log), np.sqrt(np.mean(dev**2))


def test_stream_motor_program_g93_compensated(motor):
    prog = _program()
    lines, dev, t_end, rx_free, rms = _stream_and_compare(motor, prog, compensate=True)
    assert lines[0] == "G90 G93" and lines[-1] == "G94"
    # dwells on GRBL's 50 ms grid (the middle of a step): the 5 s rest plus the two ramp ends
    # the AMASS floor shortens (2 x 0.509 s), less the stop (GRBL's $1 = 25 ms stepper lock and
    # the 2.5 ms restart, GRBL_RESTART_S) -> about 5.99 s, sent as P5.925 with the rounding
    # carried from the earlier dwells; between moves ~1.0 s
    assert "G4 P5.925" in lines and lines[1] == "G4 P0.475"
    assert all(len(ln) < 80 for ln in lines)
    # mm, over a 190 s program with 6 moves (the goal on the firmware); the largest
    # deviation is the first block of the 10 steps/s^2 ramp, which GRBL cannot run below
    # 30.5 steps/s and ramps at $120 = 30 steps/s^2
    assert dev < 0.15 and rms < 0.05
    # the end: 0.5 s early (the last ramp's slow end at the AMASS floor)
    assert abs(t_end - prog.t_end_s) < 0.6
    assert rx_free >= 1  # character counting never overfilled GRBL's 128-byte buffer
    assert motor.position_mm() == prog.moves[-1].x1_steps / 1000


def test_stream_uncompensated_lags(motor):
    # Plain F = 60/dt lets GRBL's $120 transitions eat into each segment: the axis falls behind.
    _, dev, t_end, _, _ = _stream_and_compare(motor, _program(), compensate=False)
    assert dev > 1.0 and t_end > _program().t_end_s + 5


def test_run_program_checks_and_moves_to_start(motor):
    prog = MotorProgram((fastest_move(0.0, 5000, 3000, MachineLimits()),))
    lines = motor.run_program(prog)
    # a move ramping at $120 both ways is GRBL's own trapezoid: one G94 block at its peak
    # speed (3000 steps, triangular: peak sqrt(30 * 3000) = 300 steps/s = 18 mm/min)
    assert motor.position_mm() == 8.0 and "G94 G1 X8 F18" in lines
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


# --------------------------------------------------------------------------------------
# Boot output, GRBL's step rounding, transmission-error retries
# --------------------------------------------------------------------------------------
def test_boot_error7_warns_with_read_back_settings_and_the_stream_goes_on():
    with pytest.warns(
        hw.GrblSettingsRestored,
        match=r"error:7 .* read back: \$100=250 steps/mm, \$110=500 mm/min, \$120=10 mm/s\^2",
    ) as rec:
        m = hw.GrblMotor("emulator://?eeprom=blank", poll_interval_s=0.25)
    with m:
        assert m.settings_restored and m.boot_output == ["error:7"]
        assert rec[0].message.settings[100] == 250.0 and m.steps_per_mm == 250.0
        assert m.version == "1.1h" and m.unparsed == []
        assert m.move_to(3.0).x_mm == 3.0  # replies are in step with the lines
        m.set_setting(100, 1000)
        assert m.move_to(3.0).x_mm == 3.0 and m.serial.firmware.engine.steps == 3000


def test_settings_version_change_warns_once_then_connects_quietly():
    import warnings

    from vsibf.hardware.emulator import forget_device

    forget_device("upgrade")
    with hw.GrblMotor("emulator://upgrade", poll_interval_s=0.25) as m:
        assert not m.settings_restored and m.steps_per_mm == 1000
    with pytest.warns(hw.GrblSettingsRestored, match=r"\$100=250 steps/mm"):
        m = hw.GrblMotor("emulator://upgrade?eeprom=old_version", poll_interval_s=0.25)
    with m:
        m.set_setting(100, 1000)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean boot must not warn
        with hw.GrblMotor("emulator://upgrade", poll_interval_s=0.25) as m:
            assert not m.settings_restored and m.boot_output == [] and m.steps_per_mm == 1000
    forget_device("upgrade")


HALF_STEPS_250 = [26.17, 27.17, 8.962, 21.042, 0.002, 1.234]  # x * 250 = k + 1/2 exactly


@pytest.mark.filterwarnings("ignore::vsibf.hardware.GrblSettingsRestored")
@pytest.mark.parametrize("build", ["avr", "host"])
def test_half_step_targets_at_250_steps_per_mm_land_where_predicted(build):
    from decimal import Decimal

    with hw.GrblMotor(f"emulator://?eeprom=blank&build={build}", poll_interval_s=0.25) as m:
        fw = m.serial.firmware
        for x in HALF_STEPS_250:
            exact = Decimal(str(x)) * 250  # k + 0.5
            n = m.target_step(x)
            assert n == int(exact + Decimal("0.5"))  # half a step away from zero (lround)
            assert n != round(x * 250)  # Python's half-to-even: the old driver's prediction
            st = m.move_to(x)  # no GrblPositionError
            assert fw.engine.steps == n and st.x_mm == pytest.approx(n / 250, abs=1e-9)
        m.move_to(26.17)
        assert m.move_by(0.002).x_mm == pytest.approx(26.176)  # +0.5 step rounds to +1 step
        assert m.move_by(-0.002).x_mm == pytest.approx(26.172)  # -0.5 step rounds to -1 step
        assert m.recovered == []


def test_position_check_names_the_predicted_step():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        m.move_to(2.0)
        m.serial.firmware.engine.steps += 3  # GRBL's counter off by three steps
        with pytest.raises(
            hw.GrblPositionError, match=r"X=2.0030 mm after a move to 2.0000 mm.*step 2000"
        ):
            m.check_position(2.0)


def _targeted(m, match, offset=0, action="drop", bit=0):
    from vsibf.hardware.emulator import TargetedFault

    m.serial.firmware.faults.targeted.append(TargetedFault("in", match, offset, action, bit))


def test_error_reply_to_an_absolute_move_is_resent():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        fw = m.serial.firmware
        n0 = fw.lines_received
        _targeted(m, b"X4.5")  # "G90 G94 G0 4.5" reaches GRBL: G04.5 -> error:20
        assert m.move_to(4.5).x_mm == 4.5
        assert fw.engine.steps == 4500 and abs(fw.plant.y_mm - 4.5) < 1e-9
        assert len(m.recovered) == 1 and "error:20" in m.recovered[0]
        assert "sent again (2 of 3)" in m.recovered[0]
        assert fw.lines_received - n0 == 3  # the move twice, then G4 P0


def test_relative_move_is_never_resent():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        fw = m.serial.firmware
        m.move_to(2.0)
        n0 = fw.lines_received
        _targeted(m, b"G91")  # "91 G94 G0 X1": error:1, the line is not executed
        with pytest.raises(hw.GrblErrorReply, match=r"error:1 .*'G91 G94 G0 X1'") as e:
            m.move_by(1.0)
        assert e.value.attempts == 1 and fw.lines_received - n0 == 1 and m.recovered == []
        assert m.status().x_mm == 2.0 and fw.engine.steps == 2000


def test_garbled_sync_dwell_and_homing_are_resent():
    with hw.GrblMotor("emulator://?homing=1", poll_interval_s=0.25) as m:
        _targeted(m, b"$H", offset=1)  # "$": GRBL prints its help text and 'ok'
        assert m.home().state == "Idle"
        _targeted(m, b"G4 P0", offset=3)  # "G40": error:20 in the emulator
        assert m.move_to(1.0).x_mm == 1.0
        assert len(m.recovered) == 2
        assert "help text" in m.recovered[0] and "'G4 P0'" in m.recovered[1]


def test_runaway_past_the_target_is_stopped():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        m.move_to(1.0)
        _targeted(m, b"X4.5", offset=2)  # "X45": a valid target the driver never sent
        with pytest.raises(hw.GrblPositionError, match="past the commanded end 4.5000 mm") as e:
            m.move_to(4.5, timeout_s=200.0)
        st = m.status()
        brake = 0.6**2 / (2 * 0.03)  # v^2 / 2a at $110 = 36 mm/min, $120 = 0.03 mm/s^2: 6 mm
        # detected by the second report past the end that is further out (polled every
        # 0.25 s, at 0.6 mm/s), then braked
        assert st.state == "Idle" and 4.5 < st.x_mm < 4.5 + 2 * 0.25 * 0.6 + brake + 0.01
        assert f"stopped at X={st.x_mm:.4f} mm" in str(e.value)
        m.soft_reset()


def test_runaway_beyond_travel_is_stopped_while_waiting():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        _targeted(m, b"X4.5", offset=2)  # "X45": a target beyond travel the driver never sent
        m.move_to(4.5, wait=False)
        with pytest.raises(hw.GrblPositionError, match=r"beyond travel_mm=\(0.0, 36.0\)"):
            m.wait_until_idle(200.0)
        assert 36.0 < m.status().x_mm < 36.0 + 0.3 + 6.0 + 0.01


@pytest.mark.parametrize(
    "line, ok",
    [
        ("G90 G94 G0 X3", True),
        ("G90G1X1F36", True),
        ("G53 G0 X0", True),
        ("$J=G90 G21 X1 F30", True),
        ("$100=250", True),
        ("$$", True),
        ("$H", True),
        ("G4 P0", True),
        ("G90", True),
        ("G91 G94 G0 X1", False),
        ("G1 X1 F36", False),  # distance mode not in the line
        ("$J=G91 X1 F30", False),
        ("$J=X1 F30", False),
        ("G92 X0", False),
        ("G10 L20 P1 X0", False),
        ("$RST=*", False),
    ],
)
def test_resendable_lines(line, ok):
    from vsibf.hardware.driver import resendable

    assert resendable(line) is ok
