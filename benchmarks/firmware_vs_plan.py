"""Executed vs planned motion on the real GRBL 1.1h firmware (grbl-sim), for named programs.

Each program is compiled with :func:`vsibf.hardware.program_to_gcode` (as the tests do),
streamed to a freshly built and booted grbl-sim (``tests/grbl_oracle.py``: sources in
``../shared/oracles``; needs gcc, make, socat) and compared with its plan from the first
step on the firmware's own clock (``grbl_oracle.compare``): RMS and max deviation (mm), last
step against the plan's end (s).
The simulator runs at about 0.25x real time on a 2-core host, so ``six-move`` takes ~13 min.

    .venv/bin/python benchmarks/firmware_vs_plan.py [--program NAME ...] [--workdir DIR]

Programs: ``two-move`` and ``slow-two`` (the ones ``tests/test_hardware_firmware.py`` runs),
``six-move`` (``tests/test_hardware_driver.py::_program``), ``slow-three`` (three moves below
GRBL's 30.52 steps/s floor, then a ``$120`` move), all on Table 1's motor; and two figuring
lines on the NUDT device's gear (``$100=400``, ``$110=3800``, ``$120=422.2``, travel 1-8 mm),
their programs in ``benchmarks/data/figuring_lines.json``: ``standin-line`` (a 76 s line of
notebook 11's quick stand-in plan, ten fast moves as G93 chains; about 6 min) and
``strip-line-1-excerpt`` (the first move, 488 s, of line 1 of the measured strip's best plan:
bursts; about 26 min).
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import test_hardware_firmware as fw  # noqa: E402
from grbl_oracle import build, compare, missing_reason, run  # noqa: E402

from vsibf.core import TABLE1, MotorProgram, fastest_move  # noqa: E402
from vsibf.core.motion import TrapezoidalMove, timed_move  # noqa: E402
from vsibf.hardware import DEFAULT_TRAVEL_MM  # noqa: E402
from vsibf.hardware.gcode import program_to_gcode  # noqa: E402

SETTINGS = fw.SETTINGS  # Table 1's motor
#: The NUDT device's gear and limits (notebook 11's lab job), for the figuring lines.
NUDT = {100: 400.0, 110: 3800.0, 120: 422.2222222222222}
NUDT_TRAVEL_MM = (1.0, 8.0)
LINES = HERE / "data" / "figuring_lines.json"


def _figuring_line(name: str):
    def make() -> MotorProgram:
        rows = json.loads(LINES.read_text())[name]
        return MotorProgram(tuple(TrapezoidalMove(**r) for r in rows))

    return make


def _slow_three() -> MotorProgram:
    m1 = timed_move(0.0, 10000, 150, 15.0, 30.0, 30.0)
    m2 = timed_move(m1.t1_s, 10150, -120, 25.0, 0.6, 30.0)
    m3 = fastest_move(m2.t1_s, 10030, 600, TABLE1.limits)
    return MotorProgram((m1, m2, m3))


def programs() -> dict:
    import test_hardware_driver as drv

    return {
        "two-move": fw._short_program,
        "slow-two": fw._slow_program,
        "six-move": drv._program,
        "slow-three": _slow_three,
        "standin-line": _figuring_line("standin-line"),
        "strip-line-1-excerpt": _figuring_line("strip-line-1-excerpt"),
    }


def main() -> None:
    progs = programs()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--program", action="append", choices=sorted(progs))
    ap.add_argument("--workdir", help="scratch folder (default: a new temporary one)")
    args = ap.parse_args()
    why = missing_reason()
    if why:
        sys.exit(why)
    work = Path(args.workdir or tempfile.mkdtemp(prefix="grbl_"))
    exe = build(work / "build")
    head = ("plan s", "RMS mm", "max mm", "last s", "wall s")
    print(f"{'program':20s} " + " ".join(f"{h:>8s}" for h in head))
    for name in args.program or ["two-move", "slow-two"]:
        prog = progs[name]()
        settings = NUDT if name.startswith(("standin", "strip")) else SETTINGS
        spm = settings[100]
        lines = program_to_gcode(
            prog,
            spm,
            sample_dt_s=1.0,
            max_rate_mm_min=settings[110],
            accel_mm_s2=settings[120],
            travel_mm=NUDT_TRAVEL_MM if settings is NUDT else DEFAULT_TRAVEL_MM,
        )
        t0 = time.perf_counter()
        log = run(
            exe,
            lines,
            work / name,
            settings=settings,
            start_mm=round(prog.moves[0].x0_steps) / spm,
            timeout_s=4 * 3600,
        )
        r = compare(log, prog, lines, final_steps=log.final_mm * spm)
        print(
            f"{name:20s} {prog.t_end_s:8.1f} {r['rms_steps'] / spm:8.4f} "
            f"{r['max_steps'] / spm:8.4f} {r['lag_s']:8.3f} {time.perf_counter() - t0:8.0f}"
        )


if __name__ == "__main__":
    main()
