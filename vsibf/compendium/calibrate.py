"""How long a full run takes on this host: the expected times scaled by one timed member.

The manifest's expected times (``NotebookEntry.est_minutes``) were measured on one 2-core
AMD EPYC host.  Another host, or this one in a slow hour, takes longer: the issue that made
the ensemble 160 members long measured a host 3-3.6x slower.  Most of a full run is line
solves (notebook 10's ensemble is members x one member; notebooks 11 and 12 solve the same
kind of lines), so one member timed here, against the same member timed in the hour the
expected times were measured (:data:`vsibf.compendium.manifest.REFERENCE_MEMBER_S`), scales
them.  The member is notebook 10's own reference member with the defaults of its
parameters cell (its first surface family, ``reference_corr_length_mm``,
``reference_seed``, every case of ``cases``), run whole on one core in a child process with
the runner's pins, after numba's kernels are compiled (or loaded), untimed once and then
timed ``repeat`` times; the best time is the host's.

``python -m vsibf reproduce --estimate [--only NAME]...`` prints the table and runs nothing
else.  Why by hand: the question is this compendium's own cost model; no library has it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable, Iterable, Sequence
from typing import TextIO

from .. import platform_pins
from . import compiled as _compiled
from .manifest import MANIFEST, REFERENCE_MEMBER_S, NotebookEntry, entry
from .reproduce import notebook_defaults, select

#: The notebook whose reference member calibrates (its parameters cell gives the member).
ENSEMBLE_NOTEBOOK = "10_robustness"
#: Timed members after the untimed one (the best of them is the host's time).
DEFAULT_REPEAT = 2
#: Longest wait for the child that times the members, s (here: about 30 s in all).
CHILD_TIMEOUT_S = 1800.0

#: What the child runs (the runner itself imports no numerical code); argv[1] is the member.
_CHILD = (
    "import json, sys; from vsibf.judge.ensemble import timed_members; "
    "print(json.dumps(timed_members(**json.loads(sys.argv[1]))))"
)


def calibration_member() -> dict:
    """Notebook 10's reference member from the defaults of its parameters cell.

    Returns the keywords of :func:`vsibf.judge.ensemble.timed_members` but ``repeat``:
    ``surface_family`` (its first), ``corr_length_mm`` (mm), ``seed``, ``cases`` and the
    setup of :func:`vsibf.judge.ensemble.ensemble_setup`.
    """
    p = notebook_defaults(entry(ENSEMBLE_NOTEBOOK).path)
    setup = ("margin_mm", "centre_size_mm", "max_iter", "n_cells", "length_mm")
    return {
        "surface_family": p["surface_families"][0],
        "corr_length_mm": float(p["reference_corr_length_mm"]),
        "seed": int(p["reference_seed"]),
        "cases": list(p["cases"]),
        **{k: p[k] for k in setup},
    }


def _check_repeat(repeat: object) -> int:
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
        raise ValueError(f"repeat={repeat!r}: must be a whole number of members >= 1")
    return repeat


def member_times_s(repeat: int = DEFAULT_REPEAT, timeout_s: float = CHILD_TIMEOUT_S) -> list[float]:
    """The calibration member's times (s, one core) on this host, ``repeat`` of them.

    Runs in a child process with the runner's pins (:mod:`vsibf.platform_pins`), as a
    notebook's pool worker would.  Raises ``ValueError`` for a bad ``repeat`` and
    ``RuntimeError`` (with the child's stderr) if the child fails or outlasts ``timeout_s``.
    """
    member = dict(calibration_member(), repeat=_check_repeat(repeat))
    platform_pins.pin_environment()
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _CHILD, json.dumps(member)],
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except (OSError, subprocess.SubprocessError) as exc:
        raise RuntimeError(f"timing the calibration member failed: {exc}") from exc
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        raise RuntimeError(
            f"timing the calibration member failed (exit code {proc.returncode}):\n{tail}"
        )
    return [float(t) for t in json.loads(lines[-1])]


def scaled_minutes(
    entries: Sequence[NotebookEntry], member_s: float, reference_s: float = REFERENCE_MEMBER_S
) -> list[tuple[str, float, float]]:
    """``(name, expected min there, expected min here)`` per entry.

    ``member_s``: the calibration member's time on this host (s); ``reference_s``: its time
    where the expected times were measured (s).  Raises ``ValueError`` naming the argument
    if either is not a positive, finite number of seconds.
    """
    for name, value in (("member_s", member_s), ("reference_s", reference_s)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name}={value!r}: must be a positive, finite number of seconds")
    factor = member_s / reference_s
    return [(e.name, e.est_minutes, e.est_minutes * factor) for e in entries]


def estimate(
    only: Iterable[str] | None = None,
    *,
    repeat: int = DEFAULT_REPEAT,
    manifest: Sequence[NotebookEntry] | None = None,
    stream: TextIO | None = None,
    timer: Callable[[int], list[float]] | None = None,
) -> float:
    """Time the calibration member here and print each selected notebook's expected time.

    Parameters
    ----------
    only : iterable of str, optional
        Notebook names (as ``reproduce --only``); default every notebook.
    repeat : int
        Timed members (>= 1); the best is this host's time.
    manifest : sequence of NotebookEntry, optional
        The entries to choose from (default the compendium's).
    stream : text stream, optional
        Where the table goes (default ``sys.stdout``).
    timer : callable
        ``timer(repeat) -> list of s`` (None: :func:`member_times_s`).

    Returns
    -------
    float
        The selected notebooks' expected minutes on this host, summed.
    """
    stream = sys.stdout if stream is None else stream
    entries = select(only, MANIFEST if manifest is None else tuple(manifest))
    _check_repeat(repeat)
    m = calibration_member()
    print(
        f"calibration: notebook 10's reference member ({m['surface_family']} surface, "
        f"{m['corr_length_mm']:g} mm, seed {m['seed']}; {', '.join(m['cases'])}), one core",
        file=stream,
        flush=True,
    )
    platform_pins.pin_environment()
    _compiled.warm_in_subprocess()
    times = (member_times_s if timer is None else timer)(repeat)
    best = min(times)
    rows = scaled_minutes(entries, best)
    factor = best / REFERENCE_MEMBER_S
    print(
        f"  here: {', '.join(f'{t:.2f} s' for t in times)} (best {best:.2f} s); where the "
        f"expected times were measured: {REFERENCE_MEMBER_S:.2f} s; this host takes "
        f"{factor:.2f}x those times",
        file=stream,
    )
    width = max(len(name) for name, _, _ in rows) + 2
    print(f"  {'notebook':{width}s}{'there':>10s}{'here':>10s}", file=stream)
    for name, there, here in rows:
        print(f"  {name:{width}s}{there:8.1f} min{here:6.1f} min", file=stream)
    total_there = sum(r[1] for r in rows)
    total = sum(r[2] for r in rows)
    print(
        f"  {'sum':{width}s}{total_there:8.1f} min{total:6.1f} min (run two at a time, the "
        "small notebooks overlap; a fresh clone adds its .venv and numba's compile)",
        file=stream,
    )
    if any(name == ENSEMBLE_NOTEBOOK for name, _, _ in rows):
        n = notebook_defaults(entry(ENSEMBLE_NOTEBOOK).path)["n_seeds"]
        print(
            f"  most of notebook {ENSEMBLE_NOTEBOOK[:2]} is its ensemble, n_seeds = {n} seeds "
            f"per surface: --only {ENSEMBLE_NOTEBOOK[:2]} -p n_seeds={n // 2} runs half of it",
            file=stream,
        )
    return total


__all__ = ["calibration_member", "estimate", "member_times_s", "scaled_minutes"]
