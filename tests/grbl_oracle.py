"""The real GRBL 1.1h firmware (grbl-sim) as a test oracle: build it, stream G-code, read its steps.

The sources and the streaming script live in ``../shared/oracles`` beside the repository
(``/work/shared/oracles`` on the development machine; CI copies it next to the clone).  Nothing
of the firmware goes into the project: it is built in a scratch folder and every run boots a
fresh board in its own folder (the simulator writes ``EEPROM.DAT`` into its working directory).

The step log (``-s``) is the firmware's own record on its simulated AVR clock: ``SIM_TIME X, Y,
Z, ...`` in steps, every ``log_dt_s`` of simulated time while a block runs.  Positions over that
clock are what a board does, however slowly the simulator runs on the host.

Streaming: by default :func:`run` drives the simulator with vsibf's own driver
(:class:`vsibf.hardware.GrblMotor`, character counting: GRBL's receive buffer is kept full, as
a lab's host does), so what is measured is our driver and our G-code on the real firmware.
``streaming="ok"`` uses ``../shared/oracles/grbl_sim_run.py`` instead, which sends a line only
after the previous one's ``ok`` and reads each reply with a 0.1 s timeout: every line then
waits about 0.1 s of host time (25-30 ms of the simulator's clock), and a line after a dwell
starts that late (measured: 80 steps/s reversals separated by ``G4 P0`` repeat every
518.8-540.1 ms that way, 527.1 ms every time with the driver).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tarfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _oracle_dir() -> Path:
    """``../shared/oracles`` beside the clone (for a git worktree: beside its main checkout)."""
    here = REPO.parent / "shared" / "oracles"
    dotgit = REPO / ".git"
    if not here.is_dir() and dotgit.is_file():  # a worktree: "gitdir: MAIN/.git/worktrees/NAME"
        gitdir = Path(dotgit.read_text().partition("gitdir:")[2].strip())
        main = gitdir.parents[2] if gitdir.parent.name == "worktrees" else gitdir.parent
        return main.parent / "shared" / "oracles"
    return here


ORACLE_DIR = _oracle_dir()
TARBALL = ORACLE_DIR / "grbl-1.1h-with-grbl-sim.tar.gz"
RUNNER = ORACLE_DIR / "grbl_sim_run.py"


def missing_reason() -> str | None:
    """Why the firmware cannot be built and run here, or None if it can."""
    if not TARBALL.is_file() or not RUNNER.is_file():
        return f"GRBL oracle not found: looked for {TARBALL} and {RUNNER}"
    for tool in ("gcc", "make", "socat", "stdbuf", "taskset"):
        if shutil.which(tool) is None:
            return f"GRBL oracle needs {tool!r} on PATH (apt-get install -y socat for socat)"
    return None


def build(scratch: Path) -> Path:
    """Unpack and compile grbl-sim in ``scratch`` (outside the repository); the executable."""
    with tarfile.open(TARBALL) as tar:
        tar.extractall(scratch, filter="data")
    src = scratch / "grbl" / "grbl" / "grbl-sim"
    _patch_sim_delays(src / "util" / "delay.c")
    subprocess.run(
        ["make", "new", "FLAGS=-g -O2 -fcommon"],
        cwd=src,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        timeout=300,
    )
    exe = src / "grbl_sim.exe"
    if not exe.is_file():
        raise RuntimeError(f"grbl-sim build produced no {exe}")
    return exe


#: grbl-sim's ``_delay_ms``/``_delay_us`` sleep on the *host's* clock (``platform_sleep``), so a
#: ``G4 P1`` dwell lasts 1 s of wall time, which is 0.05-0.3 s of simulated time when the simulator
#: runs slower than real time.  On a board the delay loop takes the board's own time; this makes
#: the simulator's delay wait for the simulated clock instead (the firmware is unchanged).
_SIM_DELAYS = """
#include <stdint.h>
#include <sys/syscall.h>
#include <unistd.h>
#include "platform.h"
#include "../simulator.h"

/* patched by vsibf's tests/grbl_oracle.py: delays run on the simulated AVR clock.  The main
   loop waits for the simulator's clock; a delay inside an interrupt (st_go_idle's
   $1 lock time, called from the stepper ISR in the simulator's own thread) makes that time
   pass at once, as it does on the AVR while the ISR blocks. */
static void wait_ticks(uint64_t n) {
  volatile uint64_t *clock = &sim.masterclock;
  if (syscall(SYS_gettid) == getpid()) { *clock += n; return; }
  uint64_t until = *clock + n;
  while (*clock < until) { platform_sleep(0); }
}

void _delay_ms(int i) { wait_ticks((uint64_t)i * (F_CPU / 1000)); }

void _delay_us(int i) { wait_ticks((uint64_t)i * (F_CPU / 1000000)); }
"""


def _patch_sim_delays(path: Path) -> None:
    text = path.read_text()
    if "platform_sleep(i*1000/sim.speedup)" not in text:
        raise RuntimeError(f"{path}: not the grbl-sim delay.c this oracle knows how to patch")
    head = text[: text.index("#include")]  # keep the licence header
    path.write_text(head + _SIM_DELAYS)


@dataclass(frozen=True)
class StepLog:
    """The firmware's step log: simulated time (s) and X position (steps), its replies, and
    the final position (mm) from its last status report."""

    t_s: np.ndarray
    x_steps: np.ndarray
    replies: str
    final_mm: float

    def first_step_s(self) -> float:
        """Simulated time (s) of the first logged sample away from the start (0 steps)."""
        moved = np.flatnonzero(self.x_steps != 0)
        if not moved.size:
            raise AssertionError("the firmware never moved the axis")
        return float(self.t_s[moved[0]])

    def last_step_s(self) -> float:
        """Simulated time (s) of the first sample at the final position."""
        changed = np.flatnonzero(np.diff(self.x_steps))
        return float(self.t_s[changed[-1] + 1]) if changed.size else float(self.t_s[0])


def read_step_log(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and X steps from a grbl-sim ``-s`` file (block markers skipped)."""
    t, x = [], []
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        head, _, rest = line.partition(" ")
        try:
            t.append(float(head))
            x.append(float(rest.split(",")[0]))
        except ValueError:
            continue  # a line split by the simulator's unsynchronised output
    return np.array(t), np.array(x)


def run(
    exe: Path,
    lines: list[str],
    workdir: Path,
    *,
    settings: dict[int, float],
    start_mm: float = 0.0,
    timeout_s: float = 1800.0,
    streaming: str = "driver",
    log_dt_s: float = 0.005,
) -> StepLog:
    """Boot a fresh board in ``workdir``, set ``settings``, stream ``lines``, return its step log.

    The axis starts at machine position 0; ``G92 X<start_mm>`` makes that the program's start
    so no positioning move runs first (the step log counts from 0 steps = ``start_mm``).
    ``streaming``: ``"driver"`` (:class:`vsibf.hardware.GrblMotor`) or ``"ok"`` (the shared
    send-and-wait script, whose step log is every 0.02 s); see the module docstring.
    """
    workdir.mkdir(parents=True, exist_ok=True)
    if streaming == "ok":
        return _run_ok_waiting(exe, lines, workdir, settings, start_mm, timeout_s)
    if streaming != "driver":
        raise ValueError(f"streaming must be 'driver' or 'ok', got {streaming!r}")
    import warnings

    import vsibf.hardware as hw

    out = workdir / "out"
    out.mkdir(exist_ok=True)
    link = out / "tty"
    sim = (
        f"taskset -c 0 stdbuf -i0 -o0 {exe.resolve()} -n -t 1 -s {out.resolve()}/step.out "
        f"-r {log_dt_s:g} -b /dev/null"
    )
    # Its own session, so that the end of the run stops socat and the simulator together.
    proc = subprocess.Popen(
        ["socat", f"PTY,raw,link={link},echo=0", f"EXEC:'{sim}',pty,raw,echo=0"],
        cwd=out,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        for _ in range(400):
            if link.exists():
                break
            time.sleep(0.05)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", hw.GrblSettingsRestored)  # a fresh board: error:7
            # The simulator runs 3-20x slower than real time: timeouts in host seconds are long.
            motor = hw.GrblMotor(
                str(link),
                timeout_s=120.0,
                startup_timeout_s=60.0,
                poll_interval_s=0.5,
                travel_mm=(-1e4, 1e4),
            )
        with motor as m:
            for n, v in settings.items():
                m.set_setting(n, v)
            m.stream([f"G92 X{start_mm:.4f}"], timeout_s=120.0)
            m.wait_until_idle(120.0)
            m.stream(list(lines), timeout_s=timeout_s)
            final_mm = float(m.wait_until_idle(timeout_s).x_mm)
            replies = "\n".join([*m.boot_output, *m.messages])
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
    t, x = read_step_log(out / "step.out")
    return StepLog(t, x, replies, final_mm)


def _run_ok_waiting(exe, lines, workdir, settings, start_mm, timeout_s) -> StepLog:
    prog = [f"${n}={v:g}" for n, v in settings.items()] + [f"G92 X{start_mm:.4f}", *lines]
    nc = workdir / "program.nc"
    nc.write_text("\n".join(prog) + "\n")
    out = workdir / "out"
    # Its own session, so that a timeout ends the runner, socat and the simulator together.
    proc = subprocess.Popen(
        [sys.executable, str(RUNNER), str(exe), str(nc), str(out)],
        cwd=workdir,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        _, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.communicate()
        raise
    if proc.returncode:
        raise RuntimeError(f"{RUNNER.name} failed ({proc.returncode}): {err.decode()[-500:]}")
    t, x = read_step_log(out / "step.out")
    replies = (out / "replies.txt").read_text(errors="replace")
    answers = replies.split("Grbl 1.1h", 1)[-1]
    if "error" in answers or "ALARM" in answers:
        raise RuntimeError(f"the firmware refused a line: {answers[-500:]}")
    final_mm = float(answers.rsplit("MPos:", 1)[1].split(",")[0])
    return StepLog(t, x, replies, final_mm)


def compare(
    log: StepLog, program, lines: list[str], final_steps: float | None = None
) -> dict[str, float]:
    """Executed vs planned position from the first step: RMS and max (steps), last-step lag (s).

    ``program`` is the :class:`vsibf.core.MotorProgram` that ``lines`` (the G-code) came from.
    Both clocks start at the first step.  The firmware's is its first logged sample away from
    the start.  The plan's is where the G-code puts it: the first move's start plus the dwell
    before it (``G4 P``, on GRBL's 50 ms grid) plus one step at the AMASS floor (GRBL's first
    steps run at 30.52 steps/s, not from rest; the dwell makes up for that).  ``lag_s`` is the
    firmware's last step minus the plan's end, both from the first step.  The step log stops
    when the last block leaves the planner, a few steps before the end: with ``final_steps``
    (the final position from the status report, steps from the start) the missing steps are
    added at the AMASS floor rate, the rate GRBL runs the end of a ramp to rest at
    (``lag_logged_s`` is the last logged step's).
    """
    from vsibf.hardware.numerics import GRBL_MIN_STEP_RATE_HZ, grbl_dwell_s

    x0 = float(program.moves[0].x0_steps)
    moving = next(m for m in program.moves if m.distance_steps != 0)
    dwell = 0.0
    for ln in lines[1:]:
        if not ln.startswith("G4 P"):
            break
        dwell += grbl_dwell_s(float(ln[4:]))
    t_fw_first = dwell + 1.0 / GRBL_MIN_STEP_RATE_HZ  # after the first move's start
    t0 = log.first_step_s()
    sel = log.t_s >= t0 - 1e-9
    t = log.t_s[sel] - t0 + moving.t0_s + t_fw_first  # on the plan's clock
    planned = program.sample(t)[0]
    err = x0 + log.x_steps[sel] - planned
    lag_logged = (log.last_step_s() - t0 + moving.t0_s + t_fw_first) - program.t_end_s
    missing = 0.0 if final_steps is None else abs(final_steps - log.x_steps[-1])
    return {
        "rms_steps": float(np.sqrt(np.mean(err**2))),
        "max_steps": float(np.max(np.abs(err))),
        "lag_s": lag_logged + missing / GRBL_MIN_STEP_RATE_HZ,
        "lag_logged_s": lag_logged,
        "missing_steps": missing,
        "n_samples": int(t.size),
    }
