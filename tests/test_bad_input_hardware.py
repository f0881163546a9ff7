"""Bad input to the diaphragm-motor API: a clear typed error naming the parameter, raised
before anything is sent to the controller (or a port is opened, or a file is written)."""

import math

import numpy as np
import pytest

import vsibf.hardware as hw
from vsibf.core import MachineLimits, MotorProgram, fastest_move
from vsibf.hardware.calibration import (
    TraverseConfig,
    fit_linearity,
    fit_trapezoid,
    iso230_2,
    run_traverse,
    save_dataset,
)
from vsibf.hardware.emulator import _DEVICES, parse_url
from vsibf.hardware.gcode import program_to_gcode
from vsibf.hardware.numerics import parse_number, read_float, step_text

TARGETS = (3.0, 10.5, 18.0, 25.5, 33.0)


@pytest.fixture(scope="module")
def motor():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        yield m


# (id, call, error type, message that names the parameter)
MOTOR_CALLS = [
    (
        "move_to_text",
        lambda m: m.move_to("5"),
        ValueError,
        r"x_mm must be a real number \(mm\), got '5'",
    ),
    ("move_to_nan", lambda m: m.move_to(math.nan), ValueError, r"x_mm must be finite \(mm\)"),
    ("move_to_bool", lambda m: m.move_to(True), ValueError, r"x_mm must be a real number"),
    ("move_to_complex", lambda m: m.move_to(1 + 2j), ValueError, r"x_mm must be a real number"),
    (
        "move_to_array",
        lambda m: m.move_to(np.array([1.0, 2.0])),
        ValueError,
        r"x_mm must be a real",
    ),
    ("move_to_outside", lambda m: m.move_to(40.0), hw.TravelLimitError, r"x_mm=40.0 mm is outside"),
    (
        "move_to_feed_text",
        lambda m: m.move_to(1.0, feed_mm_min="36"),
        ValueError,
        r"feed_mm_min must be a real number \(mm/min\)",
    ),
    (
        "move_to_feed_negative",
        lambda m: m.move_to(1.0, feed_mm_min=-1),
        ValueError,
        r"feed_mm_min must be > 0",
    ),
    (
        "move_to_feed_too_fast",
        lambda m: m.move_to(1.0, feed_mm_min=50),
        ValueError,
        r"feed_mm_min=50 exceeds .*\$110=36",
    ),
    (
        "move_to_timeout_zero",
        lambda m: m.move_to(1.0, timeout_s=0),
        ValueError,
        r"timeout_s must be > 0 \(s\)",
    ),
    (
        "move_to_wait_text",
        lambda m: m.move_to(1.0, wait="no"),
        ValueError,
        r"wait must be True or False",
    ),
    ("move_by_text", lambda m: m.move_by("1"), ValueError, r"dx_mm must be a real number \(mm\)"),
    ("move_by_inf", lambda m: m.move_by(math.inf), ValueError, r"dx_mm must be finite"),
    (
        "jog_without_feed",
        lambda m: m.jog_to(1.0, feed_mm_min=None),
        ValueError,
        r"feed_mm_min is required for a jog",
    ),
    (
        "set_setting_value_text",
        lambda m: m.set_setting(120, "x"),
        ValueError,
        r"value for \$120 \(.*\) must be a real number, got 'x'",
    ),
    (
        "set_setting_number_text",
        lambda m: m.set_setting("100", 250),
        ValueError,
        r"number must be a GRBL 1.1 setting",
    ),
    (
        "set_setting_number_bool",
        lambda m: m.set_setting(True, 1),
        ValueError,
        r"number must be a GRBL 1.1 setting",
    ),
    (
        "set_setting_negative",
        lambda m: m.set_setting(100, -1),
        ValueError,
        r"value for \$100 .* must be >= 0",
    ),
    (
        "set_setting_nan",
        lambda m: m.set_setting(100, math.nan),
        ValueError,
        r"value for \$100 .* must be finite",
    ),
    (
        "set_setting_zero_rate",
        lambda m: m.set_setting(110, 0),
        ValueError,
        r"value for \$110 .* must be > 0",
    ),
    ("command_not_text", lambda m: m.command(5), ValueError, r"line must be a str"),
    (
        "command_two_lines",
        lambda m: m.command("G0 X1\nG0 X2"),
        ValueError,
        r"line must not contain line endings",
    ),
    (
        "command_too_long",
        lambda m: m.command("G4 P" + "0" * 80),
        ValueError,
        r"line must be at most 79 characters",
    ),
    (
        "command_non_ascii",
        lambda m: m.command("G0 X1 (\u00b5m)"),
        ValueError,
        r"line must be ASCII",
    ),
    (
        "command_timeout_text",
        lambda m: m.command("$$", timeout_s="1"),
        ValueError,
        r"timeout_s must be a real number",
    ),
    (
        "command_retry_text",
        lambda m: m.command("$$", retry="yes"),
        ValueError,
        r"retry must be True or False",
    ),
    ("wait_negative", lambda m: m.wait_until_idle(-1), ValueError, r"timeout_s must be > 0"),
    (
        "sample_motion_text",
        lambda m: m.sample_motion("1"),
        ValueError,
        r"duration_s must be a real number",
    ),
    (
        "sample_interval_zero",
        lambda m: m.sample_motion(1.0, 0.0),
        ValueError,
        r"interval_s must be > 0",
    ),
    (
        "status_retries_negative",
        lambda m: m.status(retries=-1),
        ValueError,
        r"retries must be >= 0",
    ),
    (
        "settings_one_attempt",
        lambda m: m.settings(attempts=1),
        ValueError,
        r"attempts must be >= 2",
    ),
    (
        "move_time_text",
        lambda m: m.move_time_s("3"),
        ValueError,
        r"distance_mm must be a real number",
    ),
    (
        "check_position_nan",
        lambda m: m.check_position(math.nan),
        ValueError,
        r"x_mm must be finite",
    ),
    (
        "home_timeout_text",
        lambda m: m.home(timeout_s="10"),
        ValueError,
        r"timeout_s must be a real number",
    ),
    ("stop_timeout_zero", lambda m: m.stop(timeout_s=0), ValueError, r"timeout_s must be > 0"),
    (
        "stream_a_string",
        lambda m: m.stream("G1 X1 F36", timeout_s=10),
        ValueError,
        r"lines must be an iterable of str lines",
    ),
    (
        "stream_numbers",
        lambda m: m.stream([1, 2], timeout_s=10),
        ValueError,
        r"lines must contain str lines, got 1",
    ),
    (
        "stream_timeout_zero",
        lambda m: m.stream(["G4 P0"], timeout_s=0),
        ValueError,
        r"timeout_s must be > 0",
    ),
    (
        "run_program_text",
        lambda m: m.run_program("program"),
        ValueError,
        r"program must be a non-empty MotorProgram",
    ),
    (
        "run_program_dt_text",
        lambda m: m.run_program(
            MotorProgram((fastest_move(0, 0, 100, MachineLimits()),)), sample_dt_s="1"
        ),
        ValueError,
        r"sample_dt_s must be a real number",
    ),
]


@pytest.mark.parametrize(
    "call, kind, message", [c[1:] for c in MOTOR_CALLS], ids=[c[0] for c in MOTOR_CALLS]
)
def test_bad_driver_call_is_refused_before_sending(motor, call, kind, message):
    fw = motor.serial.firmware
    lines, rx = fw.lines_received, len(fw.rx)
    with pytest.raises(kind, match=message) as e:
        call(motor)
    assert type(e.value) is kind
    assert fw.lines_received == lines and len(fw.rx) == rx  # nothing reached GRBL
    assert motor.status().state == "Idle"


CONSTRUCTOR = [
    ("port_none", dict(port=None), r"port must be a non-empty serial port name"),
    ("timeout_text", dict(timeout_s="2"), r"timeout_s must be a real number \(s\), got '2'"),
    ("poll_zero", dict(poll_interval_s=0), r"poll_interval_s must be > 0"),
    ("startup_nan", dict(startup_timeout_s=math.nan), r"startup_timeout_s must be finite"),
    (
        "travel_reversed",
        dict(travel_mm=(5.0, 1.0)),
        r"travel_mm must be \(low, high\) with low < high",
    ),
    ("travel_text", dict(travel_mm=(0.0, "36")), r"travel_mm\[1\] must be a real number \(mm\)"),
    ("travel_scalar", dict(travel_mm=36.0), r"travel_mm must be \(low, high\)"),
    ("baudrate_float", dict(baudrate=115200.0), r"baudrate must be an integer"),
    ("rx_buffer_small", dict(rx_buffer_bytes=64), r"rx_buffer_bytes must be >= 82"),
    ("line_attempts_zero", dict(line_attempts=0), r"line_attempts must be >= 1"),
    ("strict_text", dict(strict="yes"), r"strict must be True or False"),
    ("clock_object", dict(clock=object()), r"clock must have now\(\) and sleep\(dt_s\)"),
]


@pytest.mark.parametrize(
    "kw, message", [c[1:] for c in CONSTRUCTOR], ids=[c[0] for c in CONSTRUCTOR]
)
def test_bad_connect_argument_opens_nothing(kw, message):
    kw = {"port": "emulator://never-opened", **kw}
    with pytest.raises(ValueError, match=message):
        hw.GrblMotor(kw.pop("port"), **kw)
    assert "never-opened" not in _DEVICES  # the port was not opened (the board not reset)


CONFIGS = [
    (
        "targets_text",
        dict(targets_mm=("3", "10", "18", "25", "33")),
        r"targets_mm\[0\] must be a real number \(mm\), got '3'",
    ),
    ("targets_scalar", dict(targets_mm=3.0), r"targets_mm must be a sequence of positions"),
    (
        "targets_string",
        dict(targets_mm="3,10,18,25,33"),
        r"targets_mm must be a sequence of positions",
    ),
    ("targets_nan", dict(targets_mm=(3, 10, 18, 25, math.nan)), r"targets_mm\[4\] must be finite"),
    ("targets_four", dict(targets_mm=(3, 10, 18, 25)), r"targets_mm needs at least 5 targets"),
    (
        "targets_unsorted",
        dict(targets_mm=(3, 18, 10, 25, 33)),
        r"targets_mm must be strictly increasing",
    ),
    ("repetitions_float", dict(repetitions=5.0), r"repetitions must be an integer"),
    ("repetitions_four", dict(repetitions=4), r"repetitions must be >= 5"),
    ("overrun_zero", dict(overrun_mm=0), r"overrun_mm must be > 0"),
    ("feed_text", dict(feed_mm_min="fast"), r"feed_mm_min must be a real number \(mm/min\)"),
    ("dwell_negative", dict(dwell_s=-1), r"dwell_s must be >= 0"),
    ("home_text", dict(home="yes"), r"home must be True or False"),
    ("travel_short", dict(travel_mm=(0.0,)), r"travel_mm must be \(low, high\)"),
    ("poll_zero", dict(poll_s=0), r"poll_s must be > 0"),
    ("retries_negative", dict(retries=-1), r"retries must be >= 0"),
    (
        "overrun_outside",
        dict(overrun_mm=5.0),
        r"targets_mm\[0\] - overrun_mm = -2 mm lies outside travel_mm",
    ),
]


@pytest.mark.parametrize("kw, message", [c[1:] for c in CONFIGS], ids=[c[0] for c in CONFIGS])
def test_bad_traverse_config(kw, message):
    kw = {"targets_mm": TARGETS, **kw}
    with pytest.raises(ValueError, match=message):
        TraverseConfig(**kw)


TRAVERSE = [
    ("motor_url", dict(motor="emulator://"), r"motor must be a connected GrblMotor"),
    ("config_dict", dict(config={"targets_mm": TARGETS}), r"config must be a TraverseConfig"),
    ("workdir_none", dict(workdir=None), r"workdir must be a folder path, got None"),
    (
        "reference_unknown",
        dict(reference="laser"),
        r"reference must be one of \('emulator', 'grbl', 'manual'\)",
    ),
    (
        "reference_number",
        dict(reference=3.0),
        r"reference must be 'emulator', 'grbl', 'manual' or a callable",
    ),
    ("resume_text", dict(resume="yes"), r"resume must be True or False"),
    ("progress_number", dict(progress=5), r"progress must be a callable"),
    (
        "travel_beyond_driver",
        dict(config=TraverseConfig(targets_mm=TARGETS, travel_mm=(0.0, 40.0))),
        r"config.travel_mm=\(0.0, 40.0\) exceeds the driver's travel_mm",
    ),
]


@pytest.mark.parametrize("kw, message", [c[1:] for c in TRAVERSE], ids=[c[0] for c in TRAVERSE])
def test_bad_traverse_call_moves_nothing_and_writes_nothing(motor, tmp_path, kw, message):
    fw = motor.serial.firmware
    lines = fw.lines_received
    args = {"motor": motor, "config": TraverseConfig(targets_mm=TARGETS), "workdir": tmp_path / "w"}
    args.update(kw)
    with pytest.raises(ValueError, match=message):
        run_traverse(args.pop("motor"), args.pop("config"), args.pop("workdir"), **args)
    assert fw.lines_received == lines and not (tmp_path / "w").exists()


OTHER = [
    (
        "gcode_steps_text",
        lambda: program_to_gcode(MotorProgram((fastest_move(0, 0, 100, MachineLimits()),)), "1000"),
        r"steps_per_mm must be a real number \(steps/mm\)",
    ),
    (
        "gcode_no_accel",
        lambda: program_to_gcode(MotorProgram((fastest_move(0, 0, 100, MachineLimits()),)), 1000),
        r"accel_mm_s2 \(\$120\) must be given",
    ),
    (
        "gcode_empty",
        lambda: program_to_gcode(MotorProgram(()), 1000),
        r"moves must hold at least one TrapezoidalMove",
    ),
    ("step_text_zero_spm", lambda: step_text(5, 0), r"steps_per_mm must be finite and > 0"),
    ("parse_exponent", lambda: parse_number("1e3"), r"text must be a number as GRBL reads it"),
    (
        "read_float_build",
        lambda: read_float("1", build="arm"),
        r"build must be one of \('avr', 'host'\)",
    ),
    (
        "url_build",
        lambda: parse_url("emulator://?build=arm"),
        r"build='arm' must be one of \('avr', 'host'\)",
    ),
    ("url_eeprom", lambda: parse_url("emulator://?eeprom=empty"), r"eeprom='empty' must be one of"),
    ("url_negative_noise", lambda: parse_url("emulator://?noise=-1"), r"noise='-1' must be >= 0"),
    (
        "fit_linearity_sizes",
        lambda: fit_linearity([1, 2, 3, 4], [1, 2, 3], [1, 1, -1, -1]),
        r"target_mm, measured_mm and direction must have the same size",
    ),
    (
        "fit_trapezoid_lengths",
        lambda: fit_trapezoid(np.arange(10.0), np.arange(9.0), 1.0, 0.6, 0.03),
        r"t_s and travelled_mm must have the same length",
    ),
    (
        "fit_trapezoid_distance",
        lambda: fit_trapezoid(np.arange(10.0), np.arange(10.0), -1.0, 0.6, 0.03),
        r"distance_mm must be > 0",
    ),
    (
        "iso230_shapes",
        lambda: iso230_2(np.zeros((5, 5)), np.zeros((5, 4))),
        r"dev_up and dev_down must both have shape",
    ),
    ("save_not_dataset", lambda: save_dataset({"a": 1}, "out.nc"), r"ds must be an xarray.Dataset"),
]


@pytest.mark.parametrize("call, message", [c[1:] for c in OTHER], ids=[c[0] for c in OTHER])
def test_bad_helper_argument(call, message):
    with pytest.raises(ValueError, match=message):
        call()


# --------------------------------------------------------------------------------------
# Issue 21: hostile input to the driver, the emulator URL and the traverse's working files
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "line, target",
    [
        ("G91 G0 X500", "500.0000"),  # relative from 0: far beyond 36 mm
        ("G91G1X-0.5F36", "-0.5000"),
        ("G90 G0 X45", "45.0000"),
        ("G53 G1 X36.5 F30", "36.5000"),
        ("$J=G91 G21 X37 F30", "37.0000"),
        ("G20 G90 G0 X2", "50.8000"),  # inches
    ],
)
def test_raw_command_outside_travel_is_refused_before_sending(line, target):
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        n = m.serial.firmware.lines_received
        with pytest.raises(
            hw.TravelLimitError, match=rf"targets X={target} mm, outside .*not sent"
        ):
            m.command(line)
        assert m.serial.firmware.lines_received == n and m.position_mm() == 0.0


def test_raw_command_inside_travel_is_sent():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        m.command("G91 G0 X2")
        m.command("G90")
        assert m.wait_until_idle(60).x_mm == 2.0


@pytest.mark.parametrize("n", [127, 200, 1000])
def test_command_longer_than_the_receive_buffer_is_refused(motor, n):
    sent = motor.serial.firmware.lines_received
    with pytest.raises(ValueError, match=rf"at most 126 characters .* got {n} characters"):
        motor.command("G4 P0" + " " * (n - 5))
    assert motor.serial.firmware.lines_received == sent


def test_command_with_a_line_break_is_refused(motor):
    with pytest.raises(ValueError, match="must not contain line endings"):
        motor.command("G4 P0\nG91 G0 X500")


@pytest.mark.parametrize(
    "query, message",
    [
        ("seed=inf", r"seed='inf' must be a finite integer"),
        ("seed=-inf", r"seed='-inf' must be a finite integer"),
        ("seed=nan", r"seed='nan' must be a finite integer"),
        ("seed=1.5", r"seed='1.5' must be a finite integer"),
        ("fault_seed=1e400", r"fault_seed='1e400' must be a finite integer"),
        ("speedup=1e-9", r"speedup must be in \[0.01, 1e\+06\].*got 1e-09"),
        ("speedup=0.001", r"speedup must be in \[0.01, 1e\+06\]"),
        ("speedup=1e9", r"speedup must be in \[0.01, 1e\+06\]"),
    ],
)
def test_bad_emulator_url_number_is_a_clear_error(query, message):
    with pytest.raises(ValueError, match=message):
        parse_url(f"emulator://?{query}")
    with pytest.raises(hw.GrblDisconnected, match=rf"cannot open .*{message}"):
        hw.GrblMotor(f"emulator://?{query}")  # refused at open: no port, no hang


@pytest.mark.slow  # about a minute of emulated time at 1 % speed
def test_emulator_at_the_slowest_allowed_speedup_answers_in_time():
    with hw.GrblMotor("emulator://?speedup=0.01", poll_interval_s=0.25, timeout_s=5.0) as m:
        assert m.status().state == "Idle"


@pytest.fixture(scope="module")
def interrupted_workdir(tmp_path_factory):
    """Working files of a traverse cut off by a disconnect after some readings."""
    from vsibf.hardware.emulator import forget_device

    work = tmp_path_factory.mktemp("traverse") / "w"
    forget_device("hostile")
    cfg = TraverseConfig(targets_mm=TARGETS, dynamics_distance_mm=0.0, dwell_s=0.5)
    with pytest.raises(hw.GrblDisconnected):
        with hw.GrblMotor(
            "emulator://hostile?seed=9&disconnect_after=40", poll_interval_s=0.25
        ) as m:
            run_traverse(m, cfg, work)
    forget_device("hostile")
    assert (work / "datum.json").exists() and (work / "readings.csv").exists()
    return work, cfg


def _edit_readings(text: str, column: str, value: str) -> str:
    lines = text.splitlines(keepends=True)
    header = lines[0].strip().split(",")
    row = lines[1].rstrip("\n").split(",")
    row[header.index(column)] = value
    lines[1] = ",".join(row) + "\n"
    return "".join(lines)


CORRUPT = [
    (
        "traverse_not_json",
        "traverse.json",
        lambda t: t[: len(t) // 2],
        r"traverse.json is not valid JSON",
    ),
    ("traverse_binary", "traverse.json", lambda t: "\udcff", r"traverse.json is not valid JSON"),
    (
        "traverse_list",
        "traverse.json",
        lambda t: "[1, 2]\n",
        r"must be a JSON object with the keys",
    ),
    ("traverse_no_key", "traverse.json", lambda t: '{"config": {}}\n', r"must be a JSON object"),
    ("datum_not_json", "datum.json", lambda t: "{reference_mm: 3", r"datum.json is not valid JSON"),
    ("datum_no_key", "datum.json", lambda t: '{"target_mm": 3.0}\n', r"keys \['reference_mm'\]"),
    ("datum_huge", "datum.json", lambda t: '{"reference_mm": 1e300}\n', r"reference_mm=1e\+300"),
    ("datum_text", "datum.json", lambda t: '{"reference_mm": "3"}\n', r"reference_mm='3'"),
    ("datum_nan", "datum.json", lambda t: '{"reference_mm": NaN}\n', r"reference_mm=nan"),
    (
        "reading_huge",
        "readings.csv",
        lambda t: _edit_readings(t, "reference_mm", "1e300"),
        r"readings.csv line 2 is malformed",
    ),
    (
        "reading_inf",
        "readings.csv",
        lambda t: _edit_readings(t, "grbl_mm", "inf"),
        r"readings.csv line 2 is malformed",
    ),
    (
        "reading_direction",
        "readings.csv",
        lambda t: _edit_readings(t, "direction", "3"),
        r"readings.csv line 2 is malformed",
    ),
    (
        "reading_fraction",
        "readings.csv",
        lambda t: _edit_readings(t, "target_index", "1.5"),
        r"readings.csv line 2 is malformed",
    ),
]


@pytest.mark.parametrize(
    "name, edit, message", [c[1:] for c in CORRUPT], ids=[c[0] for c in CORRUPT]
)
def test_corrupt_working_file_is_a_clear_error_on_resume(
    interrupted_workdir, tmp_path, name, edit, message
):
    import shutil

    src, cfg = interrupted_workdir
    work = tmp_path / "w"
    shutil.copytree(src, work)
    p = work / name
    p.write_text(edit(p.read_text()), errors="surrogateescape")
    with hw.GrblMotor("emulator://hostile?seed=9", poll_interval_s=0.25) as m:
        with pytest.raises(ValueError, match=message):
            run_traverse(m, cfg, work, resume=True)
        assert m.position_mm() == 0.0  # refused before the axis moved
    from vsibf.hardware.emulator import forget_device

    forget_device("hostile")


def test_a_move_slower_than_the_firmware_can_step_runs_as_bursts_at_its_floor():
    from vsibf.core.motion import timed_move

    # 100 steps in 10 s: cruise 10.3 steps/s, below AMASS's 30.52 steps/s at $100=1000: GRBL
    # would run one block faster than planned, so the move goes as 0.1 mm bursts at the floor
    slow = MotorProgram((timed_move(0.0, 5000, 100, 10.0, 30.0, 30.0),))
    lines = program_to_gcode(slow, 1000, max_rate_mm_min=36, accel_mm_s2=0.03)
    assert [ln for ln in lines if ln.startswith("G94 G1")] == ["G94 G1 X5.1 F1.831083"]
    # the same at $100=100 (0.01 mm/step): 10.4 steps/s = 6.2 mm/min, above MINIMUM_FEED_RATE
    # (1 mm/min) but below AMASS's 30.52 steps/s = 18.3 mm/min: bursts of 10 steps at 18.31
    lines = program_to_gcode(slow, 100, max_rate_mm_min=360, accel_mm_s2=0.3)
    bursts = [ln for ln in lines if ln.startswith("G94 G1")]
    assert len(bursts) == 10 and all(ln.endswith("F18.31083") for ln in bursts)
    with pytest.raises(ValueError, match=r"stair_step_mm must be"):
        program_to_gcode(slow, 1000, max_rate_mm_min=36, accel_mm_s2=0.03, stair_step_mm=0.0)


def test_firmware_time_limits():
    from vsibf.hardware.numerics import GRBL_MIN_STEP_RATE_HZ, grbl_dwell_s, grbl_min_speed_mm_s

    assert GRBL_MIN_STEP_RATE_HZ == pytest.approx(30.518, abs=1e-3)
    assert grbl_min_speed_mm_s(1000) == pytest.approx(0.030518, abs=1e-6)
    assert grbl_min_speed_mm_s(4000) == pytest.approx(1 / 60, abs=1e-12)  # MINIMUM_FEED_RATE
    assert grbl_min_speed_mm_s(10) == pytest.approx(3.0518, abs=1e-4)  # AMASS: coarse steps
    for p, s in ((0, 0.0), (0.001, 0.05), (0.05, 0.05), (0.975, 1.0), (1.025, 1.05), (5, 5.0)):
        assert grbl_dwell_s(p) == pytest.approx(s, abs=1e-12)
    with pytest.raises(ValueError, match="steps_per_mm must be finite and > 0"):
        grbl_min_speed_mm_s(0)
