"""Our G-code on the real GRBL 1.1h firmware (grbl-sim): the motion follows the plan.

The firmware is built once per session from ``../shared/oracles`` (skipped with the reason
where the sources, gcc, make or socat are missing).  The simulator runs at about 0.05-0.3x
real time on a loaded 2-core machine, so the program here is short: two moves, one reversal,
the slow ends of four ramps (where GRBL's step generator cannot go below 30.5 steps/s) and
dwells (GRBL's 50 ms grid); and a slow program GRBL can follow only in bursts.  Tolerances are
the issue's: 0.05 mm RMS, 0.15 mm max, last step within 0.5 s (for a program ending in a
``$120`` ramp to rest: within 0.05 s of the 0.509 s GRBL's floor takes off it), measured from
the first step on the firmware's own clock.
"""

from __future__ import annotations

import numpy as np
import pytest
from grbl_oracle import build, compare, missing_reason, run

import vsibf.hardware as hw
from vsibf.core import MachineLimits, MotorProgram, fastest_move
from vsibf.core.motion import timed_move
from vsibf.hardware.gcode import program_to_gcode
from vsibf.hardware.numerics import GRBL_MIN_STEP_RATE_HZ

SETTINGS = {
    100: 1000.0,
    110: 36.0,
    120: 0.03,
}  # Table 1's motor: 1000 steps/mm, 600 steps/s, 30/s^2

pytestmark = [
    pytest.mark.skipif(missing_reason() is not None, reason=str(missing_reason())),
    pytest.mark.slow,  # builds the firmware and streams to it in simulated real time
]


@pytest.fixture(scope="session")
def firmware(tmp_path_factory):
    return build(tmp_path_factory.mktemp("grbl_build"))


def _short_program() -> MotorProgram:
    lim = MachineLimits()
    m1 = fastest_move(0.0, 10000, 120, lim)  # 4.0 s, peak 60 steps/s
    m2 = timed_move(m1.t1_s, 10120, -80, 3.5, 30.0, 30.0)  # reversal, peak 39 steps/s
    return MotorProgram((m1, m2))


def _gcode(program: MotorProgram) -> list[str]:
    return program_to_gcode(
        program,
        SETTINGS[100],
        sample_dt_s=1.0,
        max_rate_mm_min=SETTINGS[110],
        accel_mm_s2=SETTINGS[120],
        travel_mm=(0.0, 36.0),
    )


def run_on_firmware(firmware, prog: MotorProgram, workdir, timeout_s: float = 900.0):
    """``prog``'s G-code (:func:`_gcode`) on a fresh board in ``workdir``; its step log."""
    return run(
        firmware,
        _gcode(prog),
        workdir,
        settings=SETTINGS,
        start_mm=prog.moves[0].x0_steps / SETTINGS[100],
        timeout_s=timeout_s,
    )


@pytest.fixture(scope="module")
def firmware_log(firmware, tmp_path_factory):
    prog = _short_program()
    return prog, run_on_firmware(firmware, prog, tmp_path_factory.mktemp("grbl_run"), 600.0)


def test_firmware_follows_the_plan(firmware_log):
    prog, log = firmware_log
    # the final status report (the step log stops with the last block, a few steps early);
    # a refused line or an alarm would have raised in the driver
    final_mm = log.final_mm
    assert final_mm * SETTINGS[100] == pytest.approx(prog.moves[-1].x1_steps - 10000, abs=1e-6)
    r = compare(log, prog, _gcode(prog), final_steps=final_mm * SETTINGS[100])
    print(f"firmware vs plan: {r}")
    assert r["n_samples"] > 100
    assert r["rms_steps"] / SETTINGS[100] < 0.05  # mm
    assert r["max_steps"] / SETTINGS[100] < 0.15  # mm
    # The program ends with a $120 ramp to rest, whose slow end GRBL runs at its floor: the
    # last step comes 30.52 / (2 x 30) = 0.509 s early whatever the G-code says (measured
    # 0.511 s).  The 0.5 s cannot be met by this program; within 0.05 s of the floor's
    # own advance is what the G-code controls.
    floor_advance_s = GRBL_MIN_STEP_RATE_HZ / (2 * SETTINGS[120] * SETTINGS[100])
    assert abs(r["lag_s"] + floor_advance_s) < 0.05


def test_emulator_agrees_with_the_firmware_on_the_same_gcode(firmware_log):
    """The emulator's planner and step generator give the firmware's positions over time."""
    prog, log = firmware_log
    lines = _gcode(prog)
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        m.set_setting(1, 25)  # the firmware's board is fresh: GRBL's default $1
        m.move_to(prog.moves[0].x0_steps / SETTINGS[100])
        x0_mm = m.position_mm()
        m.status_log = []
        m.poll_interval_s = 0.02
        m.stream(lines, timeout_s=100)
        m.wait_until_idle(60)
        t = np.array([s.t_s for s in m.status_log])
        x = np.array([s.x_mm for s in m.status_log]) - x0_mm
    moved = np.flatnonzero(np.abs(x) > 0.5 / SETTINGS[100])
    t_emu = t - t[moved[0]]
    t_fw = log.t_s - log.first_step_s()
    sel = (t_fw >= 0) & (t_fw <= t_emu[-1])
    emu_at_fw = np.interp(t_fw[sel], t_emu, x)
    diff_mm = emu_at_fw - log.x_steps[sel] / SETTINGS[100]
    # status polled every 0.02 s at <= 0.06 mm/s: sampling alone differs by ~2 steps
    assert np.sqrt(np.mean(diff_mm**2)) < 0.01
    assert np.max(np.abs(diff_mm)) < 0.03
    assert (
        abs((t_emu[np.flatnonzero(np.diff(x))[-1] + 1]) - log.last_step_s() + log.first_step_s())
        < 0.3
    )


def _slow_program() -> MotorProgram:
    # 10 steps/s, a third of GRBL's slowest step rate: the compiler sends bursts and dwells
    m1 = timed_move(0.0, 10000, 150, 15.0, 30.0, 30.0)
    m2 = timed_move(m1.t1_s, 10150, -60, 14.0, 0.8, 30.0)  # a creeping ramp, then a stop
    return MotorProgram((m1, m2))


@pytest.fixture(scope="module")
def slow_log(firmware, tmp_path_factory):
    prog = _slow_program()
    return prog, run_on_firmware(firmware, prog, tmp_path_factory.mktemp("grbl_slow"))


def test_firmware_follows_a_plan_slower_than_it_can_step(slow_log):
    prog, log = slow_log
    lines = _gcode(prog)
    assert sum(ln.startswith("G94 G1") for ln in lines) == 3  # 0.1 mm bursts, not slow blocks
    final_mm = log.final_mm
    assert final_mm * SETTINGS[100] == pytest.approx(prog.moves[-1].x1_steps - 10000, abs=1e-6)
    r = compare(log, prog, lines, final_steps=final_mm * SETTINGS[100])
    print(f"firmware vs plan (bursts): {r}")
    assert r["rms_steps"] / SETTINGS[100] < 0.05  # mm
    assert r["max_steps"] / SETTINGS[100] < 0.15  # mm
    assert abs(r["lag_s"]) < 0.5


def _chain_starts(t: np.ndarray, x: np.ndarray, rest_s: float = 0.02) -> np.ndarray:
    """Times (s) of the first step after each rest longer than ``rest_s``."""
    moved = np.flatnonzero(np.diff(x) != 0)
    starts = [t[moved[0] + 1]]
    for a, b in zip(moved[:-1], moved[1:]):
        if t[b + 1] - t[a + 1] > rest_s:
            starts.append(t[b + 1])
    return np.array(starts)


def test_a_stop_costs_the_emulator_what_it_costs_the_firmware(firmware, tmp_path):
    """Reversals separated by ``G4 P0`` (synchronised stops): the same period on both.

    40 steps at 80 steps/s (0.5 s) then a stop, eight times, on the stand-in's gear
    ($100=400, $120=422 mm/s^2, so the ramps take no time).  The firmware repeats every
    527.1 ms (0.5 s + $1's 25 ms + 2.1 ms to start the next block); the emulator modelled
    a further step period (12.5 ms) until the stop was measured this way.
    """
    settings = {1: 25, 100: 400.0, 110: 3800.0, 120: 422.2222222222222}
    lines = ["G90 G93"]
    for i in range(8):
        lines += [f"G1 X{0.1 if i % 2 == 0 else 0.0:.3f} F120", "G4 P0"]
    lines.append("G94")
    log = run(firmware, lines, tmp_path / "fw", settings=settings, timeout_s=600.0)
    fw = np.diff(_chain_starts(log.t_s, log.x_steps))[1:]  # the first start is from boot
    assert fw.size == 6 and np.ptp(fw) < 0.001
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        for n, v in settings.items():
            m.set_setting(n, v)
        m.status_log = []
        m.poll_interval_s = 0.001
        m.stream(lines, timeout_s=100)
        m.wait_until_idle(60)
        t = np.array([s.t_s for s in m.status_log])
        x = np.array([s.x_mm for s in m.status_log]) * settings[100]
    emu = np.diff(_chain_starts(t, x))[1:]
    print(f"period: firmware {1e3 * fw.mean():.1f} ms, emulator {1e3 * emu.mean():.1f} ms")
    assert abs(emu.mean() - fw.mean()) < 0.003
