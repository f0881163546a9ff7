"""Close the loop: a line's etching time from the executed aperture history (a step log)."""

import numpy as np
import pytest

import vsibf.hardware as hw
from vsibf.core import MachineLimits, MotorProgram, fastest_move

SPM = 1000.0  # steps/mm: aperture mm = steps / 1000


def _line():
    lim = MachineLimits()
    prog = MotorProgram((fastest_move(0.0, 3000, 5000, lim),))  # aperture 3 -> 8 mm in ~28 s
    t = np.linspace(0.0, prog.t_end_s, 401)
    center = np.linspace(-20.0, 20.0, t.size)  # stage at constant speed
    phi1 = prog.sample(t)[0] / SPM
    return prog, t, center, phi1


def test_a_log_of_the_plan_gives_the_planned_etching_time():
    prog, t, c, p = _line()
    log_t = np.arange(0.0, prog.t_end_s + 0.02, 0.02)
    r = hw.executed_etching_time(
        log_t,
        prog.sample(log_t)[0],
        SPM,
        t,
        c,
        p,
        np.linspace(-25, 25, 101),
        phi2_mm=4.0,
        phi0_mm=8.0,
    )
    assert r.planned_s.max() > 1.0  # the line etches
    # the log is the plan sampled every 0.02 s: the same history within interpolation
    assert r.rms_difference_s < 1e-3 * r.planned_s.max()
    np.testing.assert_allclose(r.phi1_executed_mm, p, atol=2e-3)


def test_a_late_axis_changes_the_etching_time_where_the_aperture_differs():
    prog, t, c, p = _line()
    log_t = np.arange(0.0, prog.t_end_s + 5, 0.02)
    late = prog.sample(np.clip(log_t - 2.0, 0, None))[0]  # the motor 2 s behind the plan
    s = np.linspace(-25, 25, 101)
    r = hw.executed_etching_time(log_t, late, SPM, t, c, p, s, phi2_mm=4.0, phi0_mm=8.0)
    assert r.rms_difference_s > 0.01 * r.planned_s.max()
    # smaller aperture than planned while opening: less etching in the middle of the line
    mid = np.abs(s) < 5
    assert np.all(r.executed_s[mid] < r.planned_s[mid])
    # a log put on the plan's clock with the right offset is the plan again
    r0 = hw.executed_etching_time(
        log_t, late, SPM, t, c, p, s, phi2_mm=4.0, phi0_mm=8.0, t_offset_s=-2.0
    )
    assert r0.rms_difference_s < 1e-3 * r0.planned_s.max()


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"steps_per_mm": 0.0}, "steps_per_mm"),
        ({"steps_per_mm": 100.0}, r"executed aperture spans .* outside \(0, phi0_mm=8.0\]"),
        ({"step_t_s": np.array([0.0])}, "step_t_s"),
    ],
)
def test_bad_input(kw, message):
    prog, t, c, p = _line()
    log_t = np.arange(0.0, prog.t_end_s, 0.5)
    args = {"step_t_s": log_t, "step_x_steps": prog.sample(log_t)[0], "steps_per_mm": SPM}
    args.update(kw)
    if args["step_t_s"].size != args["step_x_steps"].size:
        args["step_x_steps"] = args["step_x_steps"][: args["step_t_s"].size]
    with pytest.raises(ValueError, match=message):
        hw.executed_etching_time(
            args["step_t_s"],
            args["step_x_steps"],
            args["steps_per_mm"],
            t,
            c,
            p,
            np.linspace(-25, 25, 11),
            phi2_mm=4.0,
            phi0_mm=8.0,
        )
