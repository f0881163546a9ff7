"""The GRBL 1.1h emulator at the byte level (through pyserial's URL handler)."""

import time

import pytest
import serial

import vsibf.hardware  # noqa: F401  (registers emulator://)
from vsibf.hardware.emulator import BANNER, device, forget_device

pytestmark = pytest.mark.usefixtures("deadline")


def open_port(url="emulator://", timeout=1.0):
    s = serial.serial_for_url(url, timeout=timeout)
    assert s.read_until(b"help]\r\n") == b"\r\n" + BANNER.encode() + b"\r\n"
    return s


def lines(s, n, timeout=2.0):
    s.timeout = timeout
    out = []
    for _ in range(n):
        ln = s.read_until(b"\r\n")
        if not ln:
            break
        out.append(ln.decode().rstrip("\r\n"))
    return out


def ask(s, cmd: bytes, n=1, timeout=2.0):
    s.write(cmd)
    return lines(s, n, timeout)


def test_banner_on_open_and_realtime_speedup():
    t0 = time.monotonic()
    s = open_port("emulator://?speedup=200")
    assert time.monotonic() - t0 < 1.0  # boot 0.5 emulated s / 200
    assert not s.clock.virtual and s.clock.speedup == 200
    s.close()


def test_settings_listing_has_table1_machine():
    s = open_port()
    out = ask(s, b"$$\n", 40)
    assert out[-1] == "ok"
    st = dict(ln[1:].split("=") for ln in out[:-1])
    assert st["100"] == "1000.000" and st["110"] == "36.000" and st["120"] == "0.030"
    assert st["0"] == "10" and st["10"] == "1" and st["130"] == "40.000"
    assert len(st) == 34


@pytest.mark.parametrize(
    "line, code",
    [
        (b"G5", 20),
        (b"X", 2),
        (b"1", 1),
        (b"G1 X1 X2", 25),
        (b"G0 G1 X1", 21),
        (b"G4", 28),
        (b"G4 P-1", 4),
        (b"G1 P1", 36),
        (b"$H", 5),
        (b"$99=1", 3),
        (b"$100=-1", 4),
        (b"$0=2", 6),
        (b"$20=1", 10),
        (b"G1 X5", 22),
        (b"G93 G1 X1", 22),
        (b"$J=X1", 22),
        (b"$J=G4 X1 F10", 16),
        (b"$J=F10", 26),
        (b"G1 Y1 F10", 20),
        (b"N99999999 G0 X1", 27),
        (b"G0 X" + b"1" * 90, 11),
        (b"$Q", 3),
        (b"$100=x", 2),
    ],
)
def test_malformed_or_unsupported_lines(line, code):
    s = open_port()
    assert ask(s, line + b"\n") == [f"error:{code}"]


def test_empty_and_comment_lines_are_ok_and_crlf_gives_two():
    s = open_port()
    assert ask(s, b"\n") == ["ok"]
    assert ask(s, b"(comment) ; more\n") == ["ok"]
    assert ask(s, b"g90 g0 x0\r\n", 2) == ["ok", "ok"]  # GRBL treats \r and \n as line ends


def test_status_fields_follow_10_and_refresh_counters():
    s = open_port()
    first = ask(s, b"?")[0]
    second = ask(s, b"?")[0]
    third = ask(s, b"?")[0]
    assert first == "<Idle|MPos:0.000,0.000,0.000|FS:0,0|WCO:0.000,0.000,0.000>"
    assert second == "<Idle|MPos:0.000,0.000,0.000|FS:0,0|Ov:100,100,100>"
    assert third == "<Idle|MPos:0.000,0.000,0.000|FS:0,0>"
    assert ask(s, b"$10=3\n") == ["ok"]
    assert "|Bf:15,128|" in ask(s, b"?")[0]
    assert ask(s, b"$10=0\n") == ["ok"]
    assert ask(s, b"?")[0].startswith("<Idle|WPos:")


def test_motion_feed_hold_resume_and_g4_sync():
    s = open_port()
    assert ask(s, b"G1 X2 F36\n") == ["ok"]
    s.clock.sleep(5.0)
    run = ask(s, b"?")[0]
    # 0.5 a (t + dt)^2 at t=5 s: GRBL steps no slower than 30.52 steps/s (AMASS), so the ramp's
    # first 1.017 s (below 0.0305 mm/s) take half that: the axis is dt = 0.509 s ahead
    x = float(run.split("MPos:")[1].split(",")[0])
    dt = 16e6 / (8 * 65535) / 1000 / (2 * 0.03)
    assert run.startswith("<Run|") and abs(x - 0.5 * 0.03 * (5.0 + dt) ** 2) <= 0.0015
    s.write(b"!")
    s.clock.sleep(0.5)
    assert ask(s, b"?")[0].startswith("<Hold:1|")
    s.clock.sleep(10.0)
    held = ask(s, b"?")[0]
    assert held.startswith("<Hold:0|")
    s.write(b"~")
    assert ask(s, b"G4 P0\n", timeout=60.0) == ["ok"]
    assert ask(s, b"?")[0].startswith("<Idle|MPos:2.000,")


def test_soft_reset_during_motion_alarm3_then_unlock():
    s = open_port()
    ask(s, b"G1 X2 F36\n")
    s.clock.sleep(3.0)
    out = ask(s, b"\x18", 4)
    assert out == ["ALARM:3", "", BANNER, "[MSG:'$H'|'$X' to unlock]"]
    assert ask(s, b"G0 X0\n") == ["error:9"]
    assert ask(s, b"$X\n", 2) == ["[MSG:Caution: Unlocked]", "ok"]
    assert ask(s, b"?")[0].startswith("<Idle|")


def test_soft_reset_when_idle_is_not_an_alarm():
    s = open_port()
    assert ask(s, b"\x18", 2) == ["", BANNER]
    assert ask(s, b"?")[0].startswith("<Idle|")


def test_jog_and_jog_cancel():
    s = open_port()
    assert ask(s, b"$J=G91 X5 F36\n") == ["ok"]
    s.clock.sleep(8.0)
    assert ask(s, b"?")[0].startswith("<Jog|")
    assert ask(s, b"G0 X0\n") == ["error:9"]  # G-code locked while jogging
    s.write(b"\x85")
    s.clock.sleep(30.0)
    st = ask(s, b"?")[0]
    assert st.startswith("<Idle|")
    x = float(st.split("MPos:")[1].split(",")[0])
    assert 0.5 < x < 5.0
    assert ask(s, b"G4 P0\n") == ["ok"]  # planner flushed: nothing left to run


def test_rx_buffer_overflow_loses_bytes():
    s = open_port()
    # G4 blocks line processing; 30 lines of 8 bytes exceed the 128-byte buffer.
    s.write(b"G4 P0.5\n" * 30)
    out = lines(s, 30, timeout=30.0)
    assert 0 < out.count("ok") < 30


def test_eeprom_write_blocks_serial_input():
    s = open_port()
    s.write(b"$120=0.03\n")
    s.clock.sleep(0.005)  # the line is being stored (20 ms): interrupts are off
    s.write(b"?G4 P0\n")  # lost
    assert lines(s, 3, timeout=0.5) == ["ok"]
    assert ask(s, b"?")[0].startswith("<Idle|")


def test_homing_cycle_and_power_up_alarm():
    s = serial.serial_for_url("emulator://?homing=1", timeout=1.0)
    assert lines(s, 3) == ["", BANNER, "[MSG:'$H'|'$X' to unlock]"]
    assert ask(s, b"G0 X1\n") == ["error:9"]
    s.write(b"$H\n")
    s.clock.sleep(1.0)
    s.write(b"?")  # not answered while homing
    assert lines(s, 1, timeout=60.0) == ["ok"]
    assert ask(s, b"?")[0].startswith("<Idle|MPos:0.000,")


def test_soft_limit_alarm_needs_reset():
    s = serial.serial_for_url("emulator://?homing=1", timeout=1.0)
    lines(s, 3)
    assert lines(s, 0) == []
    assert ask(s, b"$H\n", timeout=60.0) == ["ok"]
    assert ask(s, b"$20=1\n") == ["ok"]
    assert ask(s, b"G0 X50\n", 2) == ["ALARM:2", "[MSG:Reset to continue]"]
    assert ask(s, b"?", timeout=0.5) == []  # critical alarm: no status until reset
    assert ask(s, b"\x18", 3) == ["", BANNER, "[MSG:'$H'|'$X' to unlock]"]


def test_virtual_clock_is_fast_and_named_device_persists():
    forget_device("persist")
    s = open_port("emulator://persist?gear=1.01")
    t0 = time.monotonic()
    assert ask(s, b"G1 X20 F36\nG4 P0\n", 2, timeout=100.0) == ["ok", "ok"]
    assert time.monotonic() - t0 < 1.0 and s.clock.now() > 50
    gauge = device("persist").gauge_mm()
    assert abs(gauge - 20 * 1.01) < 1e-3
    s.close()
    s2 = open_port("emulator://persist")  # power cycle: counter 0, plant unchanged
    assert "MPos:0.000," in ask(s2, b"?")[0]
    assert device("persist").gauge_mm() == gauge
    forget_device("persist")


def test_bad_url_parameter_is_named():
    with pytest.raises(serial.SerialException, match="unknown emulator URL parameter 'gears'"):
        serial.serial_for_url("emulator://?gears=1")
    with pytest.raises(serial.SerialException, match="drop_out"):
        serial.serial_for_url("emulator://?drop_out=2")


def test_disconnect_raises_serial_exception():
    s = open_port("emulator://?disconnect_at=2")
    s.clock.sleep(3.0)
    with pytest.raises(serial.SerialException, match="disconnected"):
        s.write(b"?")


# --------------------------------------------------------------------------------------
# Power-up with invalid EEPROM settings (GRBL 1.1h main(): settings_init() before the banner)
# --------------------------------------------------------------------------------------
# What report_grbl_settings() prints for GRBL 1.1h's compiled defaults (defaults.h,
# DEFAULTS_GENERIC), typed in here from the documented defaults, not from the emulator.
DEFAULT_DUMP = (
    "$0=10 $1=25 $2=0 $3=0 $4=0 $5=0 $6=0 $10=1 $11=0.010 $12=0.002 $13=0 $20=0 $21=0 $22=0 "
    "$23=0 $24=25.000 $25=500.000 $26=250 $27=1.000 $30=1000 $31=0 $32=0 $100=250.000 "
    "$101=250.000 $102=250.000 $110=500.000 $111=500.000 $112=500.000 $120=10.000 "
    "$121=10.000 $122=10.000 $130=200.000 $131=200.000 $132=200.000"
).split()


@pytest.mark.parametrize("eeprom", ["blank", "old_version"])
def test_invalid_eeprom_boot_prints_error7_and_defaults_before_banner(eeprom):
    s = serial.serial_for_url(f"emulator://?eeprom={eeprom}", timeout=3.0)
    s.write(b"$$\n?")  # sent while the board boots: lost (interrupts off, buffer reset)
    first = s.read_until(b"\r\n")
    assert first == b"error:7\r\n" and s.clock.now() == pytest.approx(0.5)  # boot_s
    rest = s.read_until(b"help]\r\n").decode()
    assert s.clock.now() == pytest.approx(0.5 + 0.7)  # after the EEPROM rewrite
    assert rest == "\r\n".join(DEFAULT_DUMP) + "\r\n\r\n" + BANNER + "\r\n"
    s.timeout = 0.3
    assert s.read(100) == b""  # nothing answers the bytes sent during the boot
    out = ask(s, b"$$\n", 35)
    assert out[-1] == "ok" and out[:-1] == DEFAULT_DUMP  # the defaults are now the settings


def test_restored_defaults_persist_and_boot_is_clean_afterwards():
    forget_device("flash")
    s = open_port("emulator://flash")  # Table 1 settings, valid EEPROM
    assert ask(s, b"$100=1000\n") == ["ok"]
    s.close()
    s = serial.serial_for_url("emulator://flash?eeprom=old_version", timeout=3.0)  # reflashed
    assert s.read_until(b"help]\r\n").startswith(b"error:7\r\n$0=10\r\n")
    assert "$100=250.000" in ask(s, b"$$\n", 35)
    s.close()
    s = open_port("emulator://flash")  # next power-up: the restored settings are valid
    assert "$100=250.000" in ask(s, b"$$\n", 35)
    forget_device("flash")


def test_half_step_target_rounds_away_from_zero_at_250_steps_per_mm():
    # 26.17 mm * 250 steps/mm = 6542.5 steps: lround gives 6543 (26.172 mm), Python's
    # round would give 6542 (26.168 mm).
    s = serial.serial_for_url("emulator://?eeprom=blank", timeout=3.0)
    s.read_until(b"help]\r\n")
    assert ask(s, b"G90 G1 X26.17 F500\nG4 P0\n", 2, timeout=30) == ["ok", "ok"]
    assert ask(s, b"?")[0].startswith("<Idle|MPos:26.172,")
    # G91 adds to the parser's position (the last target, 26.17), not to the step count:
    # 26.17 + 0.002 = 26.172 is step 6543, where the axis already is.
    assert ask(s, b"G91 G1 X0.002\nG90\nG4 P0\n", 3, timeout=30) == ["ok", "ok", "ok"]
    assert ask(s, b"?")[0].startswith("<Idle|MPos:26.172,")
    assert ask(s, b"G91 G1 X-0.004\nG90\nG4 P0\n", 3, timeout=30) == ["ok", "ok", "ok"]
    assert ask(s, b"?")[0].startswith("<Idle|MPos:26.168,")  # 26.172 - 0.004: step 6542


@pytest.mark.parametrize("build, mpos", [("avr", "0.004"), ("host", "0.000")])
def test_float_build_decides_a_half_step(build, mpos):
    # "0.002" is 2 * 0.01 in float32 on the board (0.0020000001: 0.50000002 steps -> 1)
    # but 2 * 0.01 in double rounded to float on a PC build (0.0019999999 -> 0 steps).
    s = serial.serial_for_url(f"emulator://?eeprom=blank&build={build}", timeout=3.0)
    s.read_until(b"help]\r\n")
    assert ask(s, b"G90 G1 X0.002 F100\nG4 P0\n", 2, timeout=30) == ["ok", "ok"]
    assert ask(s, b"?")[0].startswith(f"<Idle|MPos:{mpos},")


def test_feed_hold_when_idle_holds_the_next_move_until_cycle_start():
    s = open_port()
    assert ask(s, b"!?")[0].startswith("<Hold:0|MPos:0.000,")  # GRBL 1.1: Idle -> Hold:0
    assert ask(s, b"G1 X1 F36\n") == ["ok"]  # accepted, queued, not started
    s.clock.sleep(5.0)
    assert ask(s, b"?")[0].startswith("<Hold:0|MPos:0.000,")
    assert ask(s, b"~G4 P0\n", timeout=30) == ["ok"]
    assert ask(s, b"?")[0].startswith("<Idle|MPos:1.000,")


def test_targeted_fault_hits_one_byte_and_is_logged():
    from vsibf.hardware.emulator import TargetedFault

    s = open_port()
    fw = s.firmware
    fw.faults.targeted.append(TargetedFault("in", b"X1.5", offset=0))  # lose the 'X'
    assert ask(s, b"G90 G0 X1.5\n") == ["error:20"]  # "G90G01.5": G1.5 is no G-code
    assert ask(s, b"G90 G0 X1.5\n") == ["ok"]  # fired once
    assert len(fw.fault_log) == 1 and fw.fault_log[0][1] == "targeted_in"
    with pytest.raises(ValueError, match="offset must index a byte"):
        TargetedFault("in", b"X", offset=3)
