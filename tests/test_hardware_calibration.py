"""Calibration traverse: ISO 230-2 statistics, recovery of planted errors, resume, safety."""

import math

import numpy as np
import pandas as pd
import pytest

import vsibf.hardware as hw
from vsibf.hardware.calibration import (
    TraverseConfig,
    fit_linearity,
    fit_trapezoid,
    iso230_2,
    read_readings,
    run_traverse,
    save_dataset,
    trapezoid_position,
)
from vsibf.hardware.emulator import forget_device

TARGETS = (3.0, 10.5, 18.0, 25.5, 33.0)


pytestmark = [pytest.mark.usefixtures("deadline"), pytest.mark.deadline(40)]


def test_iso230_2_hand_computed():
    up = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 3.0]])
    down = np.array([[-1.0, -1.0, -1.0], [2.0, 4.0, 6.0]])
    r3 = math.sqrt(3.0)
    st = iso230_2(up, down)
    np.testing.assert_allclose(st["xbar_up"], [2.0, 1.0])
    np.testing.assert_allclose(st["xbar_down"], [-1.0, 4.0])
    np.testing.assert_allclose(st["s_up"], [1.0, r3])
    np.testing.assert_allclose(st["s_down"], [0.0, 2.0])
    np.testing.assert_allclose(st["B_i"], [3.0, -3.0])
    np.testing.assert_allclose(st["R_i"], [5.0, 2 * r3 + 4 + 3])
    assert st["B"] == 3.0 and st["B_mean"] == 0.0
    assert (
        st["R_up"] == pytest.approx(4 * r3)
        and st["R_down"] == 8.0
        and st["R"] == pytest.approx(7 + 2 * r3)
    )
    assert st["E_up"] == 1.0 and st["E_down"] == 5.0 and st["E"] == 5.0
    assert st["M"] == 2.0
    assert (
        st["A_up"] == pytest.approx(4 * r3)
        and st["A_down"] == 9.0
        and st["A"] == pytest.approx(7 + 2 * r3)
    )
    with pytest.raises(ValueError, match="shape"):
        iso230_2(up, down[:, :2])


def test_fit_linearity_and_trapezoid_exact():
    P = np.repeat([1.0, 5.0, 9.0], 4)
    d = np.tile([1, 1, -1, -1], 3)
    y = 1.003 * P + 0.02 - 0.5 * 0.01 * d
    f = fit_linearity(P, y, d)
    assert f["gear"] == pytest.approx(1.003) and f["offset_mm"] == pytest.approx(0.02)
    assert f["backlash_mm"] == pytest.approx(0.01)
    t = np.linspace(0, 60, 600)
    s = trapezoid_position(t, 20.0, 0.6, 0.03, 0.5)
    assert s[-1] == pytest.approx(20.0) and s[0] == 0.0
    fit = fit_trapezoid(t, s, 20.0, 0.5, 0.02)
    assert fit["v_mm_s"] == pytest.approx(0.6, rel=1e-4) and fit["a_mm_s2"] == pytest.approx(
        0.03, rel=1e-4
    )
    assert fit["latency_s"] == pytest.approx(0.5, abs=1e-3)


def test_trapezoid_with_grbl_step_floor():
    # GRBL steps no slower than 30.52 steps/s: at 1000 steps/mm each ramp's first/last
    # 0.0155 mm (below 0.0305 mm/s) take 0.509 s instead of 1.017 s
    vf = 16e6 / (8 * 65535) / 1000
    t = np.linspace(0, 60, 6001)
    s = trapezoid_position(t, 20.0, 0.6, 0.03, 0.5, vf)
    plain = trapezoid_position(t, 20.0, 0.6, 0.03, 0.5)
    assert s[-1] == pytest.approx(20.0) and s[0] == 0.0 and np.all(np.diff(s) >= -1e-12)
    delta = vf / (2 * 0.03)
    assert delta == pytest.approx(0.5086, abs=1e-4)
    k = np.searchsorted(t, 0.5 + delta)  # the floor part done: the ramp, 0.509 s early
    assert s[k] == pytest.approx(vf * vf / (2 * 0.03), abs=vf * 0.01 + 1e-6)
    mid = (t > 5) & (t < 50)
    np.testing.assert_allclose(s[mid], np.interp(t[mid] + delta, t, plain), atol=1e-6)
    end = t[np.flatnonzero(s >= 20.0 - 1e-12)[0]]
    assert end == pytest.approx(0.5 + 20 / 0.6 + 0.6 / 0.03 - vf / 0.03, abs=0.011)
    # fitted with the floor: the latency is the true one, not -0.509 s
    fit = fit_trapezoid(t, s, 20.0, 0.5, 0.02, vf)
    assert fit["latency_s"] == pytest.approx(0.5, abs=1e-3)
    assert fit["a_mm_s2"] == pytest.approx(0.03, rel=1e-3)
    assert fit_trapezoid(t, s, 20.0, 0.5, 0.02)["latency_s"] < 0.5 - 0.4  # the bias it removes


def test_config_checks_travel_before_moving():
    with pytest.raises(
        ValueError, match=r"targets_mm\[-1\] \+ overrun_mm = 36.5 mm lies outside travel_mm"
    ):
        TraverseConfig(targets_mm=(3.0, 10.0, 20.0, 30.0, 35.5), overrun_mm=1.0)
    with pytest.raises(ValueError, match="at least 5 targets"):
        TraverseConfig(targets_mm=(3.0, 10.0, 20.0, 30.0))
    with pytest.raises(ValueError, match="repetitions must be >= 5"):
        TraverseConfig(targets_mm=TARGETS, repetitions=4)
    with pytest.raises(ValueError, match="strictly increasing"):
        TraverseConfig(targets_mm=(3.0, 10.0, 10.0, 30.0, 33.0))


def _cfg(**kw):
    kw.setdefault("dynamics_distance_mm", 13.0)
    kw.setdefault("dwell_s", 0.5)
    return TraverseConfig(targets_mm=TARGETS, **kw)


def test_traverse_recovers_planted_gear_and_backlash(tmp_path):
    url = "emulator://?gear=0.9985&backlash=0.02&noise=0.001&seed=3&homing=1"
    with hw.GrblMotor(url, poll_interval_s=0.25) as m:
        r = run_traverse(m, _cfg(), tmp_path / "w")
    a = r.dataset.attrs
    assert abs(a["gear_ratio"] - 0.9985) < 4 * a["gear_ratio_se"] and a["gear_ratio_se"] < 2e-5
    assert abs(a["backlash_mm"] - 0.02) < 4 * a["backlash_se_mm"] and a["backlash_se_mm"] < 5e-4
    # the dynamics fit models GRBL's step floor: no spurious negative latency (-0.509 s)
    assert abs(a["latency_s"]) < 0.05 and a["a_fit_mm_s2"] == pytest.approx(0.03, rel=0.01)
    assert a["corrected_steps_per_mm"] == pytest.approx(1000 / 0.9985, rel=5e-5)
    assert (
        abs(a["B_mean_um"] + 20.0) < 2.0 and a["R_up_um"] < 12 and a["R_down_um"] < 12
    )  # 4 s, s ~ 1 um, max of 5
    assert a["v_fit_mm_s"] == pytest.approx(0.6, rel=2e-3) and a["a_fit_mm_s2"] == pytest.approx(
        0.03, rel=1e-2
    )
    assert r.dataset["deviation_um"].shape == (5, 2, 5) and len(r.readings) == 50
    t = r.table.set_index("symbol")
    assert t.loc["g", "planted"] == 0.9985 and t.loc["b", "planted"] == pytest.approx(20.0)
    p = save_dataset(r.dataset, tmp_path / "out.nc")
    assert p.read_bytes()[:3] == b"CDF"


def test_corrected_steps_per_mm_closes_the_loop(tmp_path):
    url = "emulator://?gear=1.004&noise=0.0005&seed=5"
    cfg = _cfg(dynamics_distance_mm=0.0, home=False)
    with hw.GrblMotor(url, poll_interval_s=0.25) as m:
        first = run_traverse(m, cfg, tmp_path / "a", reference="emulator")
        m.set_setting(100, round(first.dataset.attrs["corrected_steps_per_mm"], 3))
        second = run_traverse(m, cfg, tmp_path / "b", reference="emulator")
    assert abs(first.dataset.attrs["gear_ratio"] - 1.004) < 1e-4
    assert abs(second.dataset.attrs["gear_ratio"] - 1.0) < 3e-5
    assert second.dataset.attrs["E_um"] < 0.2 * first.dataset.attrs["E_um"]


def test_resume_after_disconnect_loses_and_duplicates_nothing(tmp_path):
    forget_device("bench")
    plant = "gear=1.002&backlash=0.015&noise=0.0005&seed=9&homing=1"
    work = tmp_path / "w"
    with pytest.raises(hw.GrblDisconnected):
        with hw.GrblMotor(
            f"emulator://bench?{plant}&disconnect_after=60", poll_interval_s=0.25
        ) as m:
            run_traverse(m, _cfg(), work)
    before = read_readings(work)
    assert 0 < len(before) < 50
    with hw.GrblMotor(
        f"emulator://bench?{plant}", poll_interval_s=0.25
    ) as m:  # same bench, cable back in
        assert m.alarm_locked  # power-cycled: the traverse re-homes
        r = run_traverse(m, _cfg(), work, resume=True)
    assert r.resumed_from == len(before)
    after = read_readings(work)
    assert len(after) == 50 and list(after["seq"]) == list(range(50))
    plan = _cfg().plan()
    assert list(zip(after["cycle"], after["direction"], after["target_index"])) == plan
    pd.testing.assert_frame_equal(after.iloc[: len(before)], before)
    a = r.dataset.attrs
    assert abs(a["gear_ratio"] - 1.002) < 4 * a["gear_ratio_se"]
    assert abs(a["backlash_mm"] - 0.015) < 4 * a["backlash_se_mm"]
    forget_device("bench")


def test_resume_with_other_parameters_is_refused(tmp_path):
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        run_traverse(m, _cfg(dynamics_distance_mm=0.0), tmp_path / "w")
        with pytest.raises(ValueError, match="parameters differ"):
            run_traverse(
                m, _cfg(dynamics_distance_mm=0.0, repetitions=6), tmp_path / "w", resume=True
            )


def test_interrupt_stops_motion_and_keeps_readings(tmp_path):
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        calls = {"n": 0}
        orig = m._wait  # every wait for motion (move_to, wait_until_idle) goes through it

        def interrupted(timeout_s, move):
            calls["n"] += 1
            if calls["n"] == 12:
                m.clock.sleep(3.0)  # the axis is moving now
                raise KeyboardInterrupt
            return orig(timeout_s, move)

        m._wait = interrupted
        with pytest.raises(KeyboardInterrupt):
            run_traverse(m, _cfg(dynamics_distance_mm=0.0), tmp_path / "w")
        fw = m.serial.firmware
        assert (
            fw.state == "Idle" and fw.engine.empty() and fw.engine.v == 0.0
        )  # stopped, queue flushed
        # waits: datum 2, reading 0: 2, readings 1-4: 4, overrun 1, readings 5-6: 2;
        # the 12th is the 8th approach
        assert len(read_readings(tmp_path / "w")) == 7


def test_traverse_retries_a_garbled_reply(tmp_path):
    # corrupted status reports and lost oks: re-approach from the overrun, or a clear error
    url = "emulator://?gear=1.001&noise=0.0005&seed=2&drop_ok=0.03&fault_seed=4"
    with hw.GrblMotor(url, poll_interval_s=0.25, timeout_s=1.0) as m:
        try:
            r = run_traverse(m, _cfg(dynamics_distance_mm=0.0), tmp_path / "w")
        except hw.GrblError as exc:
            pytest.fail(f"expected the retries to succeed: {exc}")
    assert r.faults_recovered and all("GrblTimeout" in f for f in r.faults_recovered)
    assert abs(r.dataset.attrs["gear_ratio"] - 1.001) < 4 * r.dataset.attrs["gear_ratio_se"]


# --------------------------------------------------------------------------------------
# Torn rows, line noise, a board that lost its settings
# --------------------------------------------------------------------------------------
def _interrupted_traverse(work, cfg):
    """A traverse cut off by a disconnect after some readings (named bench 'torn')."""
    forget_device("torn")
    plant = "gear=1.002&backlash=0.015&noise=0.0005&seed=9"
    with pytest.raises(hw.GrblDisconnected):
        with hw.GrblMotor(
            f"emulator://torn?{plant}&disconnect_after=60", poll_interval_s=0.25
        ) as m:
            run_traverse(m, cfg, work)
    return f"emulator://torn?{plant}"


@pytest.mark.parametrize("tear", ["partial_row", "no_final_newline"])
def test_resume_after_a_torn_last_row_redoes_exactly_the_missing_reading(tmp_path, tear):
    cfg = _cfg(dynamics_distance_mm=0.0)
    work = tmp_path / "w"
    url = _interrupted_traverse(work, cfg)
    log_path = work / "readings.csv"
    before = read_readings(work)
    k = len(before)
    assert 0 < k < 50
    if tear == "partial_row":  # killed while appending reading k
        torn = f"{k},{cfg.plan()[k][0]},{cfg.plan()[k][1]},{cfg.plan()[k][2]},18.0,18.0"
        with open(log_path, "a") as f:
            f.write(torn)
        intact = k
    else:  # killed just before the line ending of reading k-1: its last field may be cut
        data = log_path.read_bytes()
        log_path.write_bytes(data[:-1])
        torn = data[:-1].decode().rsplit("\n", 1)[1]
        intact = k - 1
    assert len(read_readings(work)) == intact  # the torn row is not taken as done
    taken = []
    with hw.GrblMotor(url, poll_interval_s=0.25) as m:
        r = run_traverse(m, cfg, work, resume=True, progress=taken.append)
    forget_device("torn")
    assert r.resumed_from == intact
    assert (
        len(r.repaired) == 1 and repr(torn) in r.repaired[0] and "no line ending" in r.repaired[0]
    )
    readings_taken = [t for t in taken if t.startswith("reading ")]
    assert len(readings_taken) == 50 - intact  # the missing reading and the rest, once each
    lines = log_path.read_text().splitlines()
    assert len(lines) == 51 and all(len(ln.split(",")) == 8 for ln in lines)
    after = read_readings(work)
    assert list(after["seq"]) == list(range(50))
    assert list(zip(after["cycle"], after["direction"], after["target_index"])) == cfg.plan()
    pd.testing.assert_frame_equal(after.iloc[:intact], before.iloc[:intact])
    assert abs(r.dataset.attrs["gear_ratio"] - 1.002) < 4 * r.dataset.attrs["gear_ratio_se"]


def test_read_readings_skips_a_torn_row_and_names_a_malformed_one(tmp_path):
    p = tmp_path / "readings.csv"
    head = "seq,cycle,direction,target_index,target_mm,grbl_mm,reference_mm,t_s\n"
    p.write_text(head + "0,0,1,0,3.0,3.0,3.0001,10.0\n1,0,1,1,10.5,10.")
    r = read_readings(tmp_path)
    assert len(r) == 1 and r["reference_mm"][0] == 3.0001
    p.write_text(head + "0,0,1,0,3.0,3.0,3.0001,10.01,0,1,1,10.5,10.5,10.5,20.0\n")
    with pytest.raises(ValueError, match=r"readings.csv line 2 is malformed"):
        read_readings(tmp_path)


@pytest.mark.deadline(90)  # two traverses: 33 s on a loaded 2-core machine
def test_line_noise_at_homing_is_retried_and_the_traverse_completes(tmp_path):
    # Line noise all along (drop_in=0.001) and one byte lost for sure: the '0' of the first
    # 'G4 P0' of the traverse, which GRBL answers with error:2.  The driver sends the dwell
    # again; without that retry (line_attempts=1) the same traverse aborts right there.
    from vsibf.hardware.emulator import TargetedFault

    url = (
        "emulator://?gear=1.002&backlash=0.015&noise=0.0005&seed=9&homing=1"
        "&drop_in=0.001&fault_seed=0"
    )
    lose = TargetedFault("in", b"G4 P0", offset=4, action="drop")
    with hw.GrblMotor(url, poll_interval_s=0.25, line_attempts=1) as m:
        m.serial.firmware.faults.targeted.append(lose)
        with pytest.raises(hw.GrblErrorReply, match=r"error:2 .* in reply to 'G4 P0'"):
            run_traverse(m, _cfg(), tmp_path / "once")
    with hw.GrblMotor(url, poll_interval_s=0.25) as m:
        m.serial.firmware.faults.targeted.append(lose)
        r = run_traverse(m, _cfg(), tmp_path / "w")
        injected = [f for f in m.serial.firmware.fault_log if f[1] == "drop_in"]
    assert len(injected) >= 5  # bytes really were lost all along the traverse
    assert r.faults_recovered and all("sent again" in f for f in r.faults_recovered)
    assert "error:2" in r.faults_recovered[0] and "'G4 P0'; sent again" in r.faults_recovered[0]
    a = r.dataset.attrs
    assert abs(a["gear_ratio"] - 1.002) < 4 * a["gear_ratio_se"]
    assert abs(a["backlash_mm"] - 0.015) < 4 * a["backlash_se_mm"]


@pytest.mark.filterwarnings("ignore::vsibf.hardware.GrblSettingsRestored")
def test_traverse_on_a_board_with_restored_defaults_at_250_steps_per_mm(tmp_path):
    # A blank EEPROM: GRBL runs at its defaults ($100=250 steps/mm) while the mechanism
    # moves 1/1000 mm per step.  Notebook 09's targets include 27.17 mm and its overrun
    # 26.17 mm, half a step from two steps at 250 steps/mm: no GrblPositionError, and the
    # traverse measures the wrong $100 (a gear ratio of 1/4).
    cfg = TraverseConfig(
        targets_mm=(3.0, 8.96, 15.12, 21.04, 27.17, 33.0), dwell_s=0.5, dynamics_distance_mm=0.0
    )
    with hw.GrblMotor("emulator://?eeprom=blank&noise=0.0001&seed=7", poll_interval_s=0.25) as m:
        assert m.steps_per_mm == 250
        r = run_traverse(m, cfg, tmp_path / "w")
    g = r.readings.set_index("target_index")["grbl_mm"]
    assert set(g[4]) == {27.172}  # step 6793 = lround(6792.5), from both directions
    a = r.dataset.attrs
    assert a["gear_ratio"] == pytest.approx(0.25, abs=1e-4)
    assert a["corrected_steps_per_mm"] == pytest.approx(1000.0, rel=4e-4)
    assert a["planted_gear"] == 0.25  # 1 um per step on an axis GRBL thinks moves 4 um
    assert r.table.set_index("symbol").loc["$100", "planted"] == 1000.0
    assert r.faults_recovered == []
