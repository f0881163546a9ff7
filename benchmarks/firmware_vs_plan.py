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
GRBL's 30.52 steps/s floor, then a ``$120`` move).
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import test_hardware_firmware as fw  # noqa: E402
from grbl_oracle import build, compare, missing_reason  # noqa: E402

from vsibf.core import TABLE1, MotorProgram, fastest_move  # noqa: E402
from vsibf.core.motion import timed_move  # noqa: E402

SETTINGS = fw.SETTINGS  # Table 1's motor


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
    print(f"{'program':12s} " + " ".join(f"{h:>8s}" for h in head))
    for name in args.program or ["two-move", "slow-two"]:
        prog = progs[name]()
        lines = fw._gcode(prog)
        t0 = time.perf_counter()
        log = fw.run_on_firmware(exe, prog, work / name, timeout_s=4 * 3600)
        r = compare(log, prog, lines, final_steps=log.final_mm * SETTINGS[100])
        spm = SETTINGS[100]
        print(
            f"{name:12s} {prog.t_end_s:8.1f} {r['rms_steps'] / spm:8.4f} "
            f"{r['max_steps'] / spm:8.4f} {r['lag_s']:8.3f} {time.perf_counter() - t0:8.0f}"
        )


if __name__ == "__main__":
    main()
