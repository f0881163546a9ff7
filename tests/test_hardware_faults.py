"""Injected faults end in a clear exception or a successful retry, never a hang or a wrong
position."""

import time

import pytest

import vsibf.hardware as hw

pytestmark = pytest.mark.usefixtures("deadline")


FAULTS = {
    "drop_out": "drop_out=0.01",
    "corrupt_out": "corrupt_out=0.01",
    "drop_in": "drop_in=0.02",
    "corrupt_in": "corrupt_in=0.02",
    "garbage": "garbage=0.3",
    "delay": "delay=0.3",
    "drop_ok": "drop_ok=0.2",
    "dup_ok": "dup_ok=0.2",
    "alarm": "alarm_at=20",
    "reset": "reset_at=20",
    "disconnect": "disconnect_at=20",
    "disconnect_lines": "disconnect_after=4",
}


def session(url):
    """Connect and make three moves; every successful move is checked against the plant."""
    with hw.GrblMotor(url, poll_interval_s=0.25, timeout_s=1.0, startup_timeout_s=3.0) as m:
        fw, plant = m.serial.firmware, m.serial.device.plant
        for x in (3.0, 1.0, 4.5):
            st = m.move_to(x, feed_mm_min=36)
            assert st.x_mm == x
            assert fw.engine.steps == round(x * 1000)  # GRBL's counter
            assert abs(plant.y_mm - x) < 1e-9  # the mechanism itself (ideal plant)
        return m.unparsed


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_fault_matrix(fault, seed):
    t0 = time.monotonic()
    try:
        session(f"emulator://?{FAULTS[fault]}&fault_seed={seed}")
        outcome = "ok"
    except hw.GrblError as exc:
        outcome = type(exc).__name__
        assert str(exc)  # a message that says what happened
    assert time.monotonic() - t0 < 10
    expected = {
        "alarm": {"GrblAlarm"},
        "reset": {"GrblAlarm", "GrblResetDetected"},
        "disconnect": {"GrblDisconnected"},
        "disconnect_lines": {"GrblDisconnected"},
        "delay": {"ok"},
        "garbage": {"ok"},
    }
    if fault in expected:
        assert outcome in expected[fault]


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
