"""A plan as a lab job (vsibf.hardware.job): G-code per line, stage path, manifest."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

import vsibf.hardware as hw
from vsibf.core import NUDT_2025_MACHINE, TABLE1, MotorProgram
from vsibf.hardware.job import JOB_FORMAT, MANIFEST_NAME
from vsibf.judge import ensemble_surface
from vsibf.pipeline import case as f2
from vsibf.pipeline import line_schedule, paper_cases, process_time


@pytest.fixture(scope="module")
def result():
    # Paper case 2 on a 96 mm map at 3 mm cells (Table 1's motor), 4 optimiser iterations.
    z = ensemble_surface(3, 16.0, n_cells=32, length_mm=96.0)
    spec = next(s for s in paper_cases(15.0) if s.name == "case 2")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return f2.run_case(z, spec, f2.FiguringSettings(centre_size_mm=72.0, max_iter=4),
                           progress=False)  # fmt: skip


@pytest.fixture(scope="module")
def job(result):
    return hw.lab_job(result, machine_name="Table 1")


def test_lab_job_on_a_process_pool_is_the_same_job(result, job):
    # the lines' G-code compiled in worker processes (pickled programs and settings)
    import concurrent.futures as cf

    with cf.ProcessPoolExecutor(max_workers=2) as pool:
        pooled = hw.lab_job(result, machine_name="Table 1", executor=pool)
    assert [ln.gcode for ln in pooled.lines] == [ln.gcode for ln in job.lines]
    assert pooled.manifest() == job.manifest()


def test_grbl_settings_of_table1_motor():
    s = hw.grbl_settings(TABLE1.limits)
    # 1000 steps/mm, 600 steps/s = 36 mm/min, 30 steps/s^2 = 0.03 mm/s^2 (grbl-motor.md)
    assert s.steps_per_mm == pytest.approx(1000.0, rel=1e-12)
    assert s.max_rate_mm_min == pytest.approx(36.0, rel=1e-12)
    assert s.accel_mm_s2 == pytest.approx(0.03, rel=1e-12)
    assert s.travel_mm == (3.0, 36.0)
    assert s.lines() == ["$1=25", "$100=1000", "$110=36", "$120=0.03"]


def test_grbl_refuses_a_diaphragm_faster_than_30khz_and_names_the_gear_that_fits():
    lim = NUDT_2025_MACHINE.diaphragm  # 19 mm in 0.45 s at 1000 steps/mm: 63 kHz
    with pytest.raises(ValueError, match=r"v_max_steps_s=63333.*30000.*mm_per_step >= ") as e:
        hw.grbl_settings(lim)
    k_min = float(str(e.value).split("mm_per_step >= ")[1].split()[0])
    # the same motor in mm/s with the suggested gear fits (the message's number is usable)
    coarse = dataclasses.replace(
        lim,
        mm_per_step=k_min * 1.001,
        v_max_steps_s=lim.v_max_steps_s * lim.mm_per_step / (k_min * 1.001),
        a_max_steps_s2=lim.a_max_steps_s2 * lim.mm_per_step / (k_min * 1.001),
    )
    s = hw.grbl_settings(coarse)
    assert s.steps_per_mm * s.max_rate_mm_min / 60 <= 30000.0
    slow = dataclasses.replace(TABLE1.limits, v_max_steps_s=20.0)
    with pytest.raises(ValueError, match=r"below GRBL 1.1h's slowest step rate"):
        hw.grbl_settings(slow)


def test_job_lines_follow_the_schedule_and_times_add_up(result, job):
    sched = line_schedule(result)
    assert len(job.lines) == len(sched) == result.n_lines
    pt = process_time(result)
    # the job's clock is process_time's: scans plus line changes (same arithmetic)
    assert job.scan_s == pytest.approx(pt.scan_s, rel=1e-12)
    assert job.process_s == pytest.approx(pt.process_s, rel=1e-12)
    assert [ln.change_before_s for ln in job.lines[1:]] == pytest.approx(
        list(pt.change_s), rel=1e-12
    )
    for ln, s in zip(job.lines, sched):
        prog = s.trajectory.program
        assert ln.phi1_start_mm == pytest.approx(float(s.trajectory.phi1_mm[0]), abs=1e-12)
        assert ln.program_s == pytest.approx(prog.t_end_s, rel=1e-12)
        # the stage's scan ends where the next line change starts
        assert np.linalg.norm(np.subtract(ln.end_mm, ln.start_mm)) / ln.v_scan_mm_s == (
            pytest.approx(ln.scan_s, rel=1e-12)
        )
        assert ln.gcode[0] == "G90 G93" and ln.gcode[-1] == "G94"
        assert all(len(g) < 80 for g in ln.gcode)  # GRBL's line buffer
        last = [g for g in ln.gcode if " X" in g][-1]
        end_mm = float(last.split(" X")[1].split()[0])
        assert end_mm * 1000 == pytest.approx(round(prog.moves[-1].x1_steps), abs=1e-6)


def test_written_job_round_trips_and_replaces_only_its_own_files(job, tmp_path):
    folder = tmp_path / "job"
    man = hw.write_lab_job(job, folder)
    assert man == folder / MANIFEST_NAME
    data = json.loads(man.read_text())
    assert data["format"] == JOB_FORMAT and data["n_lines"] == len(job.lines)
    assert data["grbl"]["setup_lines"] == ["$1=25", "$100=1000", "$110=36", "$120=0.03"]
    assert data["process_s"] == pytest.approx(job.process_s, rel=1e-12)
    first = data["lines"][0]
    assert first["file"] == "line_0001.nc" and first["order"] == 1
    text = (folder / first["file"]).read_text().splitlines()
    assert text == list(job.lines[0].gcode)
    # written twice: fine (its own job); a shorter job removes the stale line files
    short = dataclasses.replace(job, lines=job.lines[:2])
    hw.write_lab_job(short, folder)
    assert sorted(p.name for p in folder.glob("line_*.nc")) == ["line_0001.nc", "line_0002.nc"]
    # someone else's folder, or a symbolic link: refused, nothing touched
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not a vsibf lab job"):
        hw.write_lab_job(job, other)
    assert [p.name for p in other.iterdir()] == ["notes.txt"]
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="did not write"):
        hw.write_lab_job(job, folder)
    assert (folder / "notes.txt").read_text() == "mine"
    link = tmp_path / "link"
    link.symlink_to(other, target_is_directory=True)
    with pytest.raises(FileExistsError, match="symbolic link"):
        hw.write_lab_job(job, link)


def test_lab_job_refuses_a_line_without_a_motor_program(result):
    broken = dataclasses.replace(
        result,
        trajectories=[[dataclasses.replace(t, program=None) for t in ts] if i == 0 else ts
                      for i, ts in enumerate(result.trajectories)],
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"line 1 \(programming 1, line 0\) has no motor program"):
        hw.lab_job(broken)


def test_emulated_motor_follows_a_real_figuring_line(job, result):
    """The issue's goal on a line of the plan: within 0.05 mm RMS, 0.15 mm max, end 0.5 s."""
    k = max(range(len(job.lines)), key=lambda j: job.lines[j].moves)  # the busiest line
    ln = job.lines[k]
    prog: MotorProgram = line_schedule(result)[k].trajectory.program
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        for line in job.settings.lines():  # the job's settings ($1 = 25 ms as on a fresh board)
            n, v = line[1:].split("=")
            m.set_setting(int(n), float(v))
        m.move_to(ln.phi1_start_mm)
        m.status_log = []
        t0 = m.clock.now()
        m.poll_interval_s = 0.05
        m.stream(list(ln.gcode), timeout_s=10 * ln.program_s)
        m.wait_until_idle(10 * ln.program_s)
        t = np.array([s.t_s for s in m.status_log]) - t0
        x = np.array([s.x_mm for s in m.status_log])
    ref = prog.sample(t)[0] / 1000
    dev = np.abs(x - ref)
    moving = np.flatnonzero(np.diff(x))
    assert np.sqrt(np.mean(dev**2)) < 0.05 and dev.max() < 0.15
    assert abs(t[moving[-1] + 1] - prog.t_end_s) < 0.5


def _slow_program() -> MotorProgram:
    from vsibf.core import fastest_move
    from vsibf.core.motion import timed_move

    lim = TABLE1.limits
    m1 = timed_move(0.0, 10000, 200, 20.0, 30.0, 30.0)  # ~10 steps/s: below GRBL's floor
    m2 = timed_move(m1.t1_s, 10200, -300, 12.0, 30.0, 30.0)  # 27 steps/s peak
    m3 = timed_move(m2.t1_s, 9900, 150, 40.0, 0.4, 30.0)  # a creeping ramp up to ~4 steps/s
    m4 = fastest_move(m3.t1_s, 10050, 2000, lim)  # a fast move at $120 after it
    return MotorProgram((m1, m2, m3, m4))


def _on_emulator(prog, lines, steps_per_mm, settings, timeout_s):
    """Stream ``lines`` on the emulator from the program's start (``$1=25``, GRBL's default,
    as the G-code assumes, and ``settings``): status times (s), positions and |deviation|
    from the plan (mm)."""
    with hw.GrblMotor("emulator://?seed=1", poll_interval_s=0.25) as m:
        for key, value in {1: 25, **settings}.items():
            m.set_setting(key, value)
        m.move_to(prog.moves[0].x0_steps / steps_per_mm)
        m.status_log = []
        t0 = m.clock.now()
        m.poll_interval_s = 0.05
        m.stream(lines, timeout_s=timeout_s)
        m.wait_until_idle(timeout_s)
        t = np.array([s.t_s for s in m.status_log]) - t0
        x = np.array([s.x_mm for s in m.status_log])
    return t, x, np.abs(x - prog.sample(t)[0] / steps_per_mm)


def test_a_move_cruising_above_the_floor_with_slow_ramps_keeps_up():
    # Found with the compiled line solver (issue 19): 275 steps in 7.75 s at 400 steps/mm,
    # ramps of 21.7 and 32.9 steps/s^2 from and to rest, cruise 46 steps/s. Its ramps dip
    # below GRBL's floor, so it runs as bursts; at the floor rate (30.52 steps/s) they took
    # 9.0 s and the axis fell 0.73 mm behind the plan. They now run a quarter faster than
    # the move's peak.
    from vsibf.core.motion import timed_move

    m1 = timed_move(0.0, 1261.0, 275.0, 7.746, 21.7, 32.9)
    prog = MotorProgram((m1, timed_move(m1.t1_s, 1536.0, -400.0, 4.0, 400.0, 400.0)))
    peak = abs(m1.v_cruise_steps_s)
    assert peak > 30.52  # it cruises above the floor
    lines = hw.program_to_gcode(prog, 400.0, max_rate_mm_min=3800.0, accel_mm_s2=422.222,
                                travel_mm=(0.0, 21.0))  # fmt: skip
    feed = f"F{60 * 1.25 * peak / 400:.7g}"
    bursts = [g for g in lines if g.startswith("G94 G1") and g.endswith(feed)]
    assert len(bursts) >= 3
    t, x, dev = _on_emulator(prog, lines, 400.0, {100: 400, 110: 3800, 120: 422.222}, 100)
    # the executed-motion goal: 0.05 mm RMS, 0.15 mm at most, the end within 0.5 s
    assert np.sqrt(np.mean(dev**2)) < 0.05 and dev.max() < 0.15
    moving = np.flatnonzero(np.diff(x))
    assert abs(t[moving[-1] + 1] - prog.t_end_s) < 0.5


def test_slow_moves_run_as_bursts_that_follow_the_plan():
    from vsibf.hardware.numerics import GRBL_MIN_STEP_RATE_HZ

    prog = _slow_program()
    lines = hw.program_to_gcode(prog, 1000.0, max_rate_mm_min=36.0, accel_mm_s2=0.03,
                                travel_mm=(3.0, 36.0))  # fmt: skip
    bursts = [g for g in lines if g.startswith("G94 G1") and "F1.83" in g]
    # each burst runs at the floor (30.52 steps/s = 1.831 mm/min) and moves 0.1 mm
    assert len(bursts) >= 5 and all(
        g.endswith(f"F{60 * GRBL_MIN_STEP_RATE_HZ / 1000:.7g}") for g in bursts
    )
    t, x, dev = _on_emulator(prog, lines, 1000.0, {}, 400)
    # within half a burst (0.05 mm) of the plan, the last burst of a move up to a whole one
    assert np.sqrt(np.mean(dev**2)) < 0.03 and dev.max() < 0.105
    moving = np.flatnonzero(np.diff(x))
    assert abs(t[moving[-1] + 1] - prog.t_end_s) < 0.5
