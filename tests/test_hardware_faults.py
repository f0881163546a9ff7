"""Every injected fault has one right outcome: a specific exception and message, or success
at the right position after the driver's retries -- never a hang or a wrong position.

Faults whose effect does not depend on the byte they hit are drawn at random over four
seeds; line noise, whose effect depends entirely on the byte, is aimed at one known byte
(a :class:`~vsibf.hardware.emulator.TargetedFault`) so that its one outcome is known.
"""

import re
import time

import pytest

import vsibf.hardware as hw
from vsibf.hardware.emulator import TargetedFault, device, forget_device

pytestmark = pytest.mark.usefixtures("deadline")


#: Faults drawn at random (4 seeds each) whose effect does not depend on which byte they
#: hit: fault -> (URL parameters, the one right outcome).  "ok" means every move succeeds
#: at the right position, checked against GRBL's counter and the mechanism itself; a
#: probability is set high enough that every seed injects the fault early.
RANDOM_FAULTS = {
    "alarm": ("alarm_at=20", (hw.GrblAlarm, r"ALARM:1 \(Hard limit")),
    "reset": ("reset_at=20", (hw.GrblAlarm, r"ALARM:3 \(Abort during cycle")),
    "disconnect": ("disconnect_at=20", (hw.GrblDisconnected, "failed while reading")),
    "disconnect_lines": ("disconnect_after=4", (hw.GrblDisconnected, "failed while writing")),
    "delay": ("delay=0.3", "ok"),
    "garbage": ("garbage=0.3", "ok"),
    "drop_ok": ("drop_ok=0.5", (hw.GrblTimeout, r"no reply to '")),
    "dup_ok": (
        "dup_ok=0.5",
        (hw.GrblProtocolError, r"unexpected 'ok' with no command outstanding"),
    ),
}


def session(url, before_moves=None):
    """Connect and make three moves; every successful move is checked against the plant.

    ``before_moves(motor)`` runs after the connect (to aim a targeted fault).  Returns the
    motor (closed) for inspection.
    """
    with hw.GrblMotor(url, poll_interval_s=0.25, timeout_s=1.0, startup_timeout_s=3.0) as m:
        fw, plant = m.serial.firmware, m.serial.device.plant
        if before_moves:
            before_moves(m)
        for x in (3.0, 1.0, 4.5):
            st = m.move_to(x, feed_mm_min=36)
            assert st.x_mm == x
            assert fw.engine.steps == round(x * 1000)  # GRBL's counter
            assert abs(plant.y_mm - x) < 1e-9  # the mechanism itself (ideal plant)
        return m


def _outcome(params, before_moves=None):
    """(outcome, motor or None) of a session on a fresh named device, and its firmware."""
    forget_device("faulty")
    t0 = time.monotonic()
    try:
        result = "ok", session(f"emulator://faulty?{params}", before_moves)
    except hw.GrblError as exc:
        result = exc, None
    assert time.monotonic() - t0 < 10  # never a hang
    fw = device("faulty").firmware
    forget_device("faulty")
    return result, fw


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("fault", sorted(RANDOM_FAULTS))
def test_random_fault_has_one_outcome(fault, seed):
    params, expected = RANDOM_FAULTS[fault]
    (outcome, motor), fw = _outcome(f"{params}&fault_seed={seed}")
    if expected == "ok":
        assert outcome == "ok", f"expected success, got {outcome!r}"
        if fault == "garbage":
            assert motor.unparsed  # lines of random characters were seen and skipped
    else:
        kind, message = expected
        assert type(outcome) is kind, f"expected {kind.__name__}, got {outcome!r}"
        assert re.search(message, str(outcome)), str(outcome)
    if fault in ("drop_ok", "dup_ok", "garbage"):
        assert any(f[1] == fault for f in fw.fault_log)  # the fault really was injected


def _aim(direction, match, offset=0, action="drop", bit=0):
    def aim(m):
        m.serial.firmware.faults.targeted.append(
            TargetedFault(direction, match, offset, action, bit)
        )

    return aim


#: Line noise hitting one known byte: scenario -> (the fault, the one right outcome, the
#: number of recoveries the driver must report).  The byte decides the outcome, so each
#: is aimed (a random rate would give different outcomes on different seeds).
TARGETED = {
    # -- host -> GRBL: a lost byte ----------------------------------------------------
    "drop_in_letter": (  # "G90 G94 G1 3 F36": G13 -> error:20 -> re-sent
        _aim("in", b"X3 F36"),
        "ok",
        1,
    ),
    "drop_in_status_request": (_aim("in", b"?"), "ok", 0),  # re-asked
    "drop_in_line_end": (  # GRBL waits for the rest of the line: no reply
        _aim("in", b"F36\n", offset=3),
        (hw.GrblTimeout, r"no reply to 'G90 G94 G1 X3 F36' within 1 s"),
        0,
    ),
    "drop_in_decimal_point": (  # "X45": a valid target the driver never sent
        _aim("in", b"X4.5", offset=2),
        (hw.GrblPositionError, r"past the commanded end 4.5000 mm"),
        0,
    ),
    # -- host -> GRBL: a flipped bit ---------------------------------------------------
    "corrupt_in_syntax": (  # '9' ^ 0x01 = '8': "G80 G94 ...": error:20 -> re-sent
        _aim("in", b"G90", offset=1, action="flip", bit=0),
        "ok",
        1,
    ),
    "corrupt_in_to_reset": (  # 'X' ^ 0x40 = 0x18: a soft reset in the middle of a line
        _aim("in", b"X3 F36", action="flip", bit=6),
        (hw.GrblResetDetected, r"GRBL restarted unexpectedly"),
        0,
    ),
    "corrupt_in_to_feed_hold": (  # ' ' ^ 0x01 = '!': GRBL holds; the move never starts
        _aim("in", b" G1 X3", action="flip", bit=0),
        (hw.GrblTimeout, r"motion not finished .*Hold:0"),
        0,
    ),
    # -- GRBL -> host -------------------------------------------------------------------
    "drop_out_ok": (  # "k": the move's reply is lost
        _aim("out", b"ok"),
        (hw.GrblTimeout, r"no reply to 'G90 G94 G1 X3 F36' within 1 s"),
        0,
    ),
    "drop_out_status_digit": (  # "MPos:3000": a fresh report settles it
        _aim("out", b"Idle|MPos:3.000", offset=11),
        "ok",
        1,
    ),
    "corrupt_out_status_digit": (  # '3' ^ 0x04 = '7': "MPos:7.000", contradicted
        _aim("out", b"Idle|MPos:3.000", offset=10, action="flip", bit=2),
        "ok",
        1,
    ),
    "corrupt_out_ok": (  # "oK": not a reply
        _aim("out", b"ok", offset=1, action="flip", bit=5),
        (hw.GrblTimeout, r"no reply to 'G90 G94 G1 X3 F36' within 1 s"),
        0,
    ),
}


@pytest.mark.parametrize("scenario", sorted(TARGETED))
def test_targeted_line_noise_has_one_outcome(scenario):
    aim, expected, n_recovered = TARGETED[scenario]
    (outcome, motor), fw = _outcome("seed=1", aim)
    assert [f[1] for f in fw.fault_log] == [f"targeted_{scenario.split('_')[1]}"]  # it fired
    if expected == "ok":
        assert outcome == "ok", f"expected success, got {outcome!r}"
        assert len(motor.recovered) == n_recovered, motor.recovered
    else:
        kind, message = expected
        assert type(outcome) is kind, f"expected {kind.__name__}, got {outcome!r}"
        assert re.search(message, str(outcome)), str(outcome)


def test_alarm_message_names_code():
    with pytest.raises(hw.GrblAlarm, match=r"ALARM:1 \(Hard limit: Hard limit has been triggered"):
        session("emulator://?alarm_at=20")


def test_reset_mid_move_is_alarm3():
    with pytest.raises(hw.GrblAlarm, match=r"ALARM:3 \(Abort during cycle"):
        session("emulator://?reset_at=20")


def test_missing_ok_times_out():
    with pytest.raises(hw.GrblTimeout, match="no reply to"):
        session("emulator://?drop_ok=1")


def test_duplicated_ok_is_detected():
    with pytest.raises(hw.GrblProtocolError, match="unexpected 'ok'"):
        session("emulator://?dup_ok=1")


def test_reply_later_than_timeout_raises():
    with pytest.raises(hw.GrblTimeout):
        session("emulator://?delay=3")


def test_garbage_is_skipped_and_recorded():
    unparsed = session("emulator://?garbage=0.5&fault_seed=1")
    assert unparsed  # lines of random characters were seen and ignored


def test_lost_status_requests_are_retried():
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        m.serial.firmware.faults.drop_in = 0.4  # from now on, lose 40 % of the bytes sent
        writes = []
        orig = m._write
        m._write = lambda data: (writes.append(data), orig(data))[1]
        ok = 0
        for _ in range(40):
            try:
                assert m.status().state == "Idle"
                ok += 1
            except hw.GrblTimeout:
                pass
        assert ok > 30 and len(writes) > 40  # retries happened and succeeded


def test_disconnect_then_reconnect_named_device():
    from vsibf.hardware.emulator import device, forget_device

    forget_device("cable")
    with pytest.raises(hw.GrblDisconnected, match="failed"):
        with hw.GrblMotor("emulator://cable?disconnect_at=20", poll_interval_s=0.25) as m:
            m.move_to(10.0)
    y = device("cable").plant.y_mm
    assert 0 < y < 10  # the axis stopped where the power went
    with hw.GrblMotor("emulator://cable", poll_interval_s=0.25) as m:
        assert m.position_mm() == 0.0  # controller power-cycled: position lost
        assert device("cable").plant.y_mm == y
    forget_device("cable")
