"""How long a full run takes on this host: the expected times scaled by one timed round.

The manifest's expected times (``NotebookEntry.est_minutes``) were measured on one 2-core
AMD EPYC host.  Another host, or this one in a slow hour, takes longer: the issue that made
the ensemble 160 members long measured a host 3-3.6x slower.  Most of a full run is line
solves on a process pool (notebook 10's ensemble is members / workers rounds of one member
each; notebooks 11 and 12 solve the same kind of lines on a pool), so one round timed here
against the same round timed where the expected times were measured
(:data:`~vsibf.compendium.manifest.REFERENCE_ROUND_S` on
:data:`~vsibf.compendium.manifest.REFERENCE_WORKERS` workers) scales them: every notebook by
the ratio of the rounds, and a pool notebook (``NotebookEntry.pool``) also by the ratio of
the workers (a host with more cores runs more members at once).

A round is notebook 10's reference member (the defaults of its parameters cell: its first
surface family, ``reference_corr_length_mm``, ``reference_seed``, every case of ``cases``)
on every worker of notebook 10's default pool at once
(:func:`vsibf.judge.ensemble.timed_rounds`), in a child process with the runner's pins,
after numba's kernels are compiled (or loaded); one untimed round, then ``repeat`` timed
ones, the best of which is the host's.  On a host slowed uniformly 3.4-3.6x (the README's
emulation: a busy loop beside each core, autogroup scheduling off) the estimate was 7 %
long (30.9 min of notebooks predicted, 28.9 measured).  Timing the pool, not one process,
matters where the cores are shared unevenly: with the busy loops and autogroup on, one
member alone took 3.8-4.2x its time here, a round 2.6-2.7x, notebooks 11 and 12 1.75-2.4x
theirs.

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
from .manifest import (
    MANIFEST,
    REFERENCE_ROUND_S,
    REFERENCE_WORKERS,
    NotebookEntry,
    entry,
)
from .reproduce import notebook_defaults, select

#: The notebook whose reference member calibrates (its parameters cell gives the member).
ENSEMBLE_NOTEBOOK = "10_robustness"
#: Timed rounds after the untimed one (the best of them is the host's time).
DEFAULT_REPEAT = 2
#: Longest wait for the child that times the rounds, s (here: about 30 s in all).
CHILD_TIMEOUT_S = 1800.0

#: What the child runs (the runner itself imports no numerical code); argv[1] is the member.
_CHILD = (
    "import json, sys; from vsibf.judge.ensemble import timed_rounds; "
    "print(json.dumps(timed_rounds(**json.loads(sys.argv[1]))))"
)


def calibration_member() -> dict:
    """Notebook 10's reference member from the defaults of its parameters cell.

    Returns the keywords of :func:`vsibf.judge.ensemble.timed_rounds` but ``repeat``:
    ``surface_family`` (its first), ``corr_length_mm`` (mm), ``seed``, ``cases``,
    ``workers`` (its pool's: None for the default) and the setup of
    :func:`vsibf.judge.ensemble.ensemble_setup`.
    """
    p = notebook_defaults(entry(ENSEMBLE_NOTEBOOK).path)
    setup = ("margin_mm", "centre_size_mm", "max_iter", "n_cells", "length_mm")
    return {
        "surface_family": p["surface_families"][0],
        "corr_length_mm": float(p["reference_corr_length_mm"]),
        "seed": int(p["reference_seed"]),
        "cases": list(p["cases"]),
        "workers": p["workers"] or None,  # notebook 10: default_executor(workers or None)
        **{k: p[k] for k in setup},
    }


def _check_repeat(repeat: object) -> int:
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
        raise ValueError(f"repeat={repeat!r}: must be a whole number of rounds >= 1")
    return repeat


def round_times_s(repeat: int = DEFAULT_REPEAT, timeout_s: float = CHILD_TIMEOUT_S) -> dict:
    """The calibration round's times on this host: ``{"workers": n, "round_s": [s, ...]}``.

    Runs :func:`vsibf.judge.ensemble.timed_rounds` in a child process with the runner's
    pins (:mod:`vsibf.platform_pins`), as a notebook would.  Raises ``ValueError`` for a
    bad ``repeat`` and ``RuntimeError`` (with the child's stderr) if the child fails or
    outlasts ``timeout_s``.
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
        raise RuntimeError(f"timing the calibration round failed: {exc}") from exc
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        raise RuntimeError(
            f"timing the calibration round failed (exit code {proc.returncode}):\n{tail}"
        )
    out = json.loads(lines[-1])
    return {"workers": int(out["workers"]), "round_s": [float(t) for t in out["round_s"]]}


def _factors(
    round_s: float, workers: int, reference_s: float, reference_workers: int
) -> tuple[float, float]:
    """``(every notebook's, a pool notebook's)`` time here over there; inputs checked."""
    for name, value in (("round_s", round_s), ("reference_s", reference_s)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name}={value!r}: must be a positive, finite number of seconds")
    for name, value in (("workers", workers), ("reference_workers", reference_workers)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}={value!r}: must be a whole number of workers >= 1")
    factor = round_s / reference_s
    return factor, factor * reference_workers / workers


def scaled_minutes(
    entries: Sequence[NotebookEntry],
    round_s: float,
    workers: int,
    *,
    reference_s: float = REFERENCE_ROUND_S,
    reference_workers: int = REFERENCE_WORKERS,
) -> list[tuple[str, float, float]]:
    """``(name, expected min there, expected min here)`` per entry.

    ``round_s`` (s) on ``workers`` workers: the calibration round here; ``reference_s`` on
    ``reference_workers``: where the expected times were measured.  Every time scales by
    ``round_s / reference_s``, a pool notebook's also by ``reference_workers / workers``.
    Raises ``ValueError`` naming the argument for a time that is not a positive, finite
    number of seconds or a worker count that is not a whole number >= 1.
    """
    factor, pool = _factors(round_s, workers, reference_s, reference_workers)
    return [(e.name, e.est_minutes, e.est_minutes * (pool if e.pool else factor)) for e in entries]


def estimate(
    only: Iterable[str] | None = None,
    *,
    repeat: int = DEFAULT_REPEAT,
    manifest: Sequence[NotebookEntry] | None = None,
    stream: TextIO | None = None,
    timer: Callable[[int], dict] | None = None,
) -> float:
    """Time the calibration round here and print each selected notebook's expected time.

    Parameters
    ----------
    only : iterable of str, optional
        Notebook names (as ``reproduce --only``); default every notebook.
    repeat : int
        Timed rounds (>= 1); the best is this host's time.
    manifest : sequence of NotebookEntry, optional
        The entries to choose from (default the compendium's).
    stream : text stream, optional
        Where the table goes (default ``sys.stdout``).
    timer : callable, optional
        ``timer(repeat) -> {"workers", "round_s"}`` (None: :func:`round_times_s`).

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
        f"calibration: notebook {ENSEMBLE_NOTEBOOK[:2]}'s reference member "
        f"({m['surface_family']} surface, {m['corr_length_mm']:g} mm, seed {m['seed']}; "
        f"{', '.join(m['cases'])}) on every worker of its pool at once",
        file=stream,
        flush=True,
    )
    platform_pins.pin_environment()
    _compiled.warm_in_subprocess()
    timed = (round_times_s if timer is None else timer)(repeat)
    times, n = timed["round_s"], timed["workers"]
    best = min(times)
    rows = scaled_minutes(entries, best, n)
    factor, pool = _factors(best, n, REFERENCE_ROUND_S, REFERENCE_WORKERS)
    print(
        f"  here: {', '.join(f'{t:.2f} s' for t in times)} on {n} worker(s) (best "
        f"{best:.2f} s); where the expected times were measured: {REFERENCE_ROUND_S:.2f} s on "
        f"{REFERENCE_WORKERS}; this host takes {factor:.2f}x those times, "
        f"{pool:.2f}x for a pool notebook (*)",
        file=stream,
    )
    pools = {e.name for e in entries if e.pool}
    width = max(len(name) for name, _, _ in rows) + 4
    print(f"  {'notebook':{width}s}{'there':>10s}{'here':>10s}", file=stream)
    for name, there, here in rows:
        label = f"{name} (*)" if name in pools else name
        print(f"  {label:{width}s}{there:8.1f} min{here:6.1f} min", file=stream)
    total_there = sum(r[1] for r in rows)
    total = sum(r[2] for r in rows)
    print(
        f"  {'sum':{width}s}{total_there:8.1f} min{total:6.1f} min (run two at a time, the "
        "small notebooks overlap; a fresh clone adds its .venv and numba's compile)",
        file=stream,
    )
    if ENSEMBLE_NOTEBOOK in {name for name, _, _ in rows}:
        k = notebook_defaults(entry(ENSEMBLE_NOTEBOOK).path)["n_seeds"]
        print(
            f"  most of notebook {ENSEMBLE_NOTEBOOK[:2]} is its ensemble, n_seeds = {k} seeds "
            f"per surface: --only {ENSEMBLE_NOTEBOOK[:2]} -p n_seeds={k // 2} runs half of it",
            file=stream,
        )
    return total


__all__ = ["calibration_member", "estimate", "round_times_s", "scaled_minutes"]
