"""Run the compendium's notebooks through papermill (``python -m vsibf reproduce``).

Before anything runs, the runner checks everything it can (:func:`preflight`):

- the per-cell timeout is a positive number of seconds;
- the output root is a folder it can create and write in (``figures/``, ``paper_tables/``,
  ``build/notebooks/`` under it);
- every parameter it will pass exists in the notebook's cell tagged ``parameters``
  (papermill itself only warns on an unknown name): the manifest's quick overrides and the
  user's ``-p NAME=VALUE`` (:func:`parse_assignments`), whose value must also have the
  type of the notebook's default;
- every declared input that no earlier selected notebook writes exists, opens (netCDF
  files are read in full with xarray/scipy, so a truncated file is caught here) and, when
  the run log says which run wrote it, is the file that run wrote (not stale).

Then, for each manifest entry, it executes the notebook with papermill (kernel
``python3``, the output root as working directory, the relative ``figures_dir`` and
``tables_dir`` as the only runner parameters, a per-cell timeout), normalises the
executed copy so two runs give the same bytes (:func:`normalise_executed`), writes it
atomically to ``<out>/build/notebooks/NAME.ipynb`` (``NAME.quick.ipynb`` for ``--quick``),
checks that every declared output was rewritten by this run, and records the run in
``<out>/build/run-log.json`` (parameters, output checksums; written atomically, no
timestamps).  The kernel's own stderr goes to ``build/notebooks/NAME.log``.  Up to
``jobs`` notebooks (default :data:`DEFAULT_JOBS`) run at once, each in a child process and
each only after the notebooks whose outputs it reads; ``jobs=1`` runs them one by one in
manifest order in this process.

A full run passes no parameter but ``figures_dir``/``tables_dir`` and the user's ``-p``:
the defaults are those of the notebook's parameters cell, so an edit there is what runs.

Failures raise :class:`ReproduceError` (a notebook failed, its kernel died, a cell timed
out, an output is missing), :class:`RunnerInputError` (bad input, found before running;
also a ``ValueError``) or :class:`RunInterrupted` (Ctrl-C).  Each message is one line
naming the notebook, what was kept and where the partially executed notebook is.
"""

from __future__ import annotations

import ast
import contextlib
import ctypes
import difflib
import functools
import hashlib
import json
import math
import multiprocessing
import os
import re
import signal
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from .. import platform_pins
from ..core import atomic as _atomic
from ..core.paths import confined as _confined
from . import compiled as _compiled
from . import manifest as _manifest
from .manifest import MANIFEST, REPO_ROOT, NotebookEntry

#: Parameters every notebook takes; set by the runner from ``--out``, never by ``-p``.
RUNNER_PARAMETERS = ("figures_dir", "tables_dir")
#: Output-root-relative values of the runner parameters (the kernel runs in the output root).
RUNNER_VALUES = {"figures_dir": "figures", "tables_dir": "paper_tables"}
#: Where ``--quick`` writes unless ``--out`` is given (never over the committed results).
QUICK_OUT = REPO_ROOT / "build" / "quick"
#: The run log, relative to the output root.
RUN_LOG = Path("build") / "run-log.json"
#: Executed notebooks, relative to the output root.
EXECUTED_DIR = Path("build") / "notebooks"
#: The shortest default per-cell timeout, s (:func:`cell_timeout_for`).
DEFAULT_CELL_TIMEOUT_S = 1800.0
#: By default a cell counts as hung once it has run this many times its notebook's
#: expected full-run time on 2 cores (``NotebookEntry.est_minutes``).  A fixed 30 min
#: stopped a slow host's ensemble cell: one 2-core host ran every notebook 3-3.6x slower
#: than this one, whose own speed drifts by up to 1.5x within an hour, and notebook 10's
#: one ensemble cell takes 8-9 min here.
HUNG_FACTOR = 10.0
#: Notebooks run at once by default, each in its own process (:func:`reproduce`).  Two
#: fill the core that a one-core notebook (papermill's kernel, most of the manifest)
#: leaves idle; the ensemble notebooks use every core through their pools anyway, so more
#: would only add memory.
DEFAULT_JOBS = 2
#: ``prctl`` option: the signal a process gets when its parent dies (Linux).
_PR_SET_PDEATHSIG = 1
#: Seconds the runner waits, after Ctrl-C, for the notebooks still running to stop.
INTERRUPT_GRACE_S = 120.0
#: Types a ``-p`` value may have (what papermill writes as a Python literal and JSON keeps).
_LITERAL_TYPES = (type(None), bool, int, float, str, list, dict)


class ReproduceError(RuntimeError):
    """A notebook failed, or did not write what the manifest promises."""


class RunnerInputError(ReproduceError, ValueError):
    """Bad input to the runner (arguments, parameters, output folder, input files)."""


class RunInterrupted(ReproduceError):
    """The run was interrupted (Ctrl-C); the message says what was kept."""


@dataclass
class RunResult:
    """One executed notebook: name, wall time (s), outputs, executed copy, parameters."""

    name: str
    seconds: float
    outputs: list[Path]
    executed_notebook: Path
    parameters: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- parameters


def parse_value(text: str) -> Any:
    """A ``-p`` value: a Python literal (``ast.literal_eval``), else the bare string.

    Tuples become lists (papermill and JSON know lists).  Raises :class:`RunnerInputError`
    for a literal papermill cannot pass (a set, bytes, a complex number).
    """
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text
    if isinstance(value, tuple):
        value = list(value)
    if not _is_plain(value):
        raise RunnerInputError(
            f"-p value {text!r} is {_kind(value)}; allowed: numbers, strings, "
            "True/False/None, lists and dicts of those"
        )
    return value


def _is_plain(value: Any) -> bool:
    if isinstance(value, list | tuple):
        return all(_is_plain(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _is_plain(v) for k, v in value.items())
    return isinstance(value, _LITERAL_TYPES)


def parse_assignments(assignments: Iterable[str] | None) -> dict[str, Any]:
    """``["NAME=VALUE", ...]`` (the ``-p`` options) to a dict; values via :func:`parse_value`.

    Raises :class:`RunnerInputError` for a missing ``=``, a name that is not a Python
    identifier, a name given twice, or a runner parameter (``figures_dir``/``tables_dir``:
    use ``--out``).
    """
    out: dict[str, Any] = {}
    for item in assignments or ():
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise RunnerInputError(f"-p {item!r}: expected NAME=VALUE (e.g. -p seed=3)")
        if not name.isidentifier():
            raise RunnerInputError(
                f"-p {item!r}: {name!r} is not a parameter name (a Python identifier)"
            )
        if name in RUNNER_PARAMETERS:
            raise RunnerInputError(
                f"-p {item!r}: {name} is set by the runner from --out; use --out DIR"
            )
        if name in out:
            raise RunnerInputError(f"-p {name}=... given twice ({out[name]!r} and {text!r})")
        out[name] = parse_value(text)
    return out


def notebook_parameters(path: Path) -> dict:
    """The notebook's ``parameters`` cell as papermill reads it: ``{name: {default: src}}``.

    Raises :class:`RunnerInputError` if the file is missing or unreadable.
    """
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        raise RunnerInputError(f"notebook file {path} does not exist") from None
    return dict(_inspect(str(path.resolve()), st.st_mtime_ns, st.st_size))


def notebook_defaults(path: Path) -> dict:
    """The defaults of the notebook's ``parameters`` cell as Python values (``...`` where one
    is not a literal); :class:`RunnerInputError` as :func:`notebook_parameters`."""
    return {name: _default_value(spec) for name, spec in notebook_parameters(path).items()}


@functools.lru_cache(maxsize=64)
def _inspect(path: str, _mtime_ns: int, _size: int) -> dict:
    import papermill

    try:
        return dict(papermill.inspect_notebook(path))
    except Exception as exc:  # nbformat/papermill raise many types on a broken file
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise RunnerInputError(
            f"cannot read the parameters cell of {path}: {type(exc).__name__}: {first}"
        ) from None


def _default_value(spec: Mapping) -> Any:
    """The default of one parameter as a Python value, or ``...`` if it is not a literal."""
    try:
        return ast.literal_eval(str(spec.get("default", "")))
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return ...


def _type_ok(value: Any, default: Any) -> bool:
    """Whether ``value`` may replace ``default`` (numbers for numbers, str for str ...)."""
    if default is ... or default is None:
        return True
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, int | float) and not isinstance(value, bool)
    if isinstance(default, list | tuple):
        return isinstance(value, list | tuple)
    return isinstance(value, type(default))


def _kind(value: Any) -> str:
    kinds = {bool: "True/False", int: "an integer", float: "a number", str: "a string"}
    kinds |= {list: "a list", tuple: "a list", dict: "a dict", type(None): "None"}
    return kinds.get(type(value), f"a {type(value).__name__}")


def validate(e: NotebookEntry, params: Mapping[str, Any], *, option: str = "parameter") -> dict:
    """Check ``params`` against the notebook's parameters cell; return that cell's specs.

    Raises :class:`RunnerInputError` naming the notebook and the parameter if a name is
    unknown, a value's type differs from the default's, or the cell lacks the runner
    parameters.
    """
    known = notebook_parameters(e.path)
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise RunnerInputError(
            f"notebook {e.name!r}: unknown {option}(s) {unknown}"
            f"{_did_you_mean(unknown[0], known)}; its parameters cell defines {sorted(known)}"
        )
    missing = [p for p in RUNNER_PARAMETERS if p not in known]
    if missing:
        raise RunnerInputError(f"notebook {e.name!r}: parameters cell must define {missing}")
    for name, value in params.items():
        default = _default_value(known[name])
        if not _type_ok(value, default):
            raise RunnerInputError(
                f"notebook {e.name!r}: {option} {name}={value!r} is {_kind(value)}, "
                f"but its default {known[name]['default']} is {_kind(default)}"
            )
    check_ranges(e, params, option=option)
    return known


def check_ranges(e: NotebookEntry, params: Mapping[str, Any], *, option: str = "parameter") -> None:
    """Check each value against the manifest's :attr:`NotebookEntry.ranges` (one place).

    Raises :class:`RunnerInputError` naming the notebook, the parameter, its value and the
    allowed range (e.g. ``phi1_mm=-18 is outside 3 <= value <= 36 mm``).
    """
    for name, value in params.items():
        rule = e.ranges.get(name)
        bad = rule.problem(value) if rule is not None else None
        if bad:
            shown = repr(value) if len(repr(value)) <= 80 else repr(value)[:80] + "..."
            raise RunnerInputError(f"notebook {e.name!r}: {option} {name}={shown}: {bad}")


def run_parameters(
    e: NotebookEntry, *, quick: bool = False, user: Mapping[str, Any] | None = None
) -> dict:
    """The parameters the runner injects: quick overrides, then ``user``, then the runner's.

    A full run without ``user`` passes only ``figures_dir`` and ``tables_dir``.
    """
    params: dict[str, Any] = dict(e.quick) if quick else {}
    params.update(user or {})
    params.update(RUNNER_VALUES)
    return params


# ----------------------------------------------------------------------------- files


def check_output_root(out_root: Path) -> None:
    """Create the output folders and check that files can be written in them.

    Raises :class:`RunnerInputError` with the OS's reason otherwise (a file given as the
    folder, a parent that is a file, no permission, a read-only file system).
    """
    if out_root.exists() and not out_root.is_dir():
        raise RunnerInputError(f"--out {out_root}: is a file, not a folder")
    subs = ("figures", "paper_tables", "build", EXECUTED_DIR)
    for sub in (out_root, *(out_root / d for d in subs)):
        try:
            if sub.exists() and not sub.is_dir():
                raise RunnerInputError(f"--out {out_root}: {sub} is a file, not a folder")
            if sub != out_root and sub.is_symlink():
                raise RunnerInputError(
                    f"--out {out_root}: {sub} is a symbolic link; the runner writes only "
                    "into real folders inside its output root"
                )
            sub.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=sub, prefix=".vsibf-write-check-"):
                pass
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            raise RunnerInputError(
                f"--out {out_root}: cannot create or write {sub}: {reason}"
            ) from None


def confined(out_root: Path, rel: str | Path, *, what: str = "file") -> Path:
    """``out_root / rel``, refused unless it stays inside ``out_root`` and is no symlink.

    Every path the runner reads or writes under the output root goes through here: an
    absolute ``rel``, one with ``..``, or one whose existing part (the file or a folder
    on the way) is a symbolic link, or that resolves outside the root, raises
    :class:`RunnerInputError` naming it.
    """
    return _confined(out_root, rel, what=what, error=RunnerInputError)


def sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_netcdf(path: Path) -> None:
    """Open ``path`` with xarray (scipy engine) and read every variable.

    Raises :class:`RunnerInputError` if it is not a readable netCDF file (truncated,
    another format, empty).
    """
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="scipy") as ds:
            ds.load()
    except Exception as exc:  # scipy/xarray raise TypeError, ValueError, OSError, ...
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
        raise RunnerInputError(
            f"{path} is not a readable netCDF file ({path.stat().st_size} bytes; {reason})"
        ) from exc


def read_run_log(out_root: Path) -> dict:
    """The run log (``build/run-log.json``) of an output root, ``{}`` if absent or unreadable."""
    path = Path(out_root) / RUN_LOG
    if path.is_symlink():
        return {}
    try:
        log = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return log if isinstance(log, dict) and isinstance(log.get("notebooks"), dict) else {}


def _producer(rel: str, manifest: Sequence[NotebookEntry]) -> NotebookEntry | None:
    return next((x for x in manifest if rel in x.outputs), None)


def check_inputs(
    e: NotebookEntry,
    out_root: Path,
    *,
    quick: bool,
    manifest: Sequence[NotebookEntry] = MANIFEST,
    skip: Iterable[str] = (),
) -> None:
    """Check ``e``'s declared inputs under ``out_root`` before it runs.

    Each must exist and be non-empty; a ``.nc`` must open and load (:func:`check_netcdf`);
    if the run log records the run of the notebook that writes it, the file must have the
    checksum that run recorded (else it is stale or was replaced), and a full run refuses
    an input made by a quick run.  Inputs in ``skip`` (written by an earlier notebook of
    the same run, checked again just before ``e`` runs) are not checked.  Raises
    :class:`RunnerInputError` naming the file and the notebook to rerun.
    """
    log = read_run_log(out_root).get("notebooks", {})
    skip = set(skip)
    for rel in (r for r in e.inputs if r not in skip):
        path = confined(out_root, rel, what=f"notebook {e.name!r} input")
        producer = _producer(rel, manifest)
        rerun = (
            f"; run {producer.name} first (python -m vsibf reproduce --only {producer.name}"
            f"{' --quick' if quick else ''}{'' if out_root == REPO_ROOT else f' --out {out_root}'})"
            if producer
            else ""
        )
        if not path.is_file():
            raise RunnerInputError(
                f"notebook {e.name!r} reads {rel}, which does not exist under {out_root}{rerun}"
            )
        if path.stat().st_size == 0:
            raise RunnerInputError(f"notebook {e.name!r} reads {rel}, which is empty{rerun}")
        if path.suffix == ".nc":
            try:
                check_netcdf(path)
            except RunnerInputError as exc:
                raise RunnerInputError(f"notebook {e.name!r} reads {exc}{rerun}") from None
        record = log.get(producer.name) if producer else None
        if record is not None and not (
            isinstance(record, dict) and isinstance(record.get("outputs", {}), dict)
        ):
            raise RunnerInputError(
                f"notebook {e.name!r} reads {rel}, but the run log {RUN_LOG} holds a malformed "
                f"record for {producer.name} (not a dict of outputs); it is kept as it is: "
                f"rerun {producer.name}{rerun}"
            )
        if record and rel in record.get("outputs", {}):
            if record["outputs"][rel] != sha256(path):
                raise RunnerInputError(
                    f"notebook {e.name!r} reads {rel}, which changed after {producer.name} "
                    f"wrote it (its checksum differs from {RUN_LOG}): stale or replaced{rerun}"
                )
            if not quick and record.get("mode") == "quick":
                raise RunnerInputError(
                    f"notebook {e.name!r} (full run) reads {rel}, which a quick run of "
                    f"{producer.name} wrote{rerun}"
                )


def check_cell_timeout(cell_timeout_s: float | None) -> float | None:
    """The per-cell timeout (s) as a float, or None (each notebook's default,
    :func:`cell_timeout_for`); :class:`RunnerInputError` unless finite and > 0."""
    if cell_timeout_s is None:
        return None
    try:
        t = float(cell_timeout_s)
    except (TypeError, ValueError):
        t = math.nan
    if isinstance(cell_timeout_s, bool) or not (math.isfinite(t) and t > 0):
        raise RunnerInputError(
            f"--cell-timeout {cell_timeout_s!r}: must be a positive number of seconds"
        )
    return t


def cell_timeout_for(e: NotebookEntry, cell_timeout_s: float | None = None) -> float:
    """The per-cell timeout (s) of notebook ``e``: the user's ``cell_timeout_s`` when given,
    else the larger of :data:`DEFAULT_CELL_TIMEOUT_S` and :data:`HUNG_FACTOR` times its
    expected full-run time (``e.est_minutes``, min)."""
    t = check_cell_timeout(cell_timeout_s)
    if t is not None:
        return t
    return max(DEFAULT_CELL_TIMEOUT_S, HUNG_FACTOR * 60.0 * float(e.est_minutes))


# ----------------------------------------------------------------------------- normalising

_KERNEL_TMP = re.compile(r"[^\s'\"()]*ipykernel_\d+[/\\]")
#: A progress bar's update on stderr (tqdm redraws its line after a carriage return); it
#: carries elapsed times and rates, and how many updates land depends on the speed.
_PROGRESS = re.compile(r"\r[^\r\n]*")


def _relative_to(path: Path, root: Path) -> str:
    try:
        return path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return path.name


#: The order of a cell's streams in a run of adjacent stream outputs (fixed; any would do).
_STREAM_ORDER = ("stderr", "stdout")


def _streams_in_fixed_order(outputs: list) -> list:
    """Each run of adjacent stream outputs as at most one stderr, then one stdout output.

    ipykernel sends stdout and stderr through separate buffers, each flushed on its own
    timer, so how a cell's prints and warnings interleave, and where one stream's text is
    cut into outputs, varies from run to run (a fresh clone's ``make test`` saw a print and
    a warning swap); within one stream the text keeps its order.
    """
    merged: list = []
    run: list = []

    def flush() -> None:
        for name in _STREAM_ORDER:
            parts = [o for o in run if o.get("name") == name]
            if parts:
                parts[0]["text"] = "".join(o.get("text", "") for o in parts)
                merged.append(parts[0])
        run.clear()

    for out in outputs:
        if out.get("output_type") == "stream":
            run.append(out)
        else:
            flush()
            merged.append(out)
    flush()
    return merged


def normalise_executed(nb, *, source: Path, executed: Path, out_root: Path):
    """Make an executed notebook byte-stable across runs and machines; returns ``nb``.

    - ``metadata.papermill``: input/output paths relative (to the repository and the
      output root), no start/end time or duration;
    - cells: ids from the source notebook, the injected cell ``injected-parameters``,
      missing or repeated ids ``cell-<index>``; no per-cell timing;
    - text outputs: the output root and repository prefixes removed, ipykernel's per-PID
      cell file names (``/tmp/ipykernel_1234/``) replaced by ``ipykernel/``;
    - progress bars (carriage-return lines on stderr: times, rates) removed, and a stderr
      output left empty by that dropped;
    - each run of adjacent stream outputs merged into one stderr, then one stdout output
      (:func:`_streams_in_fixed_order`: the kernel's two streams interleave by timing).
    """
    pm = nb.metadata.setdefault("papermill", {})
    for k in ("start_time", "end_time", "duration"):
        pm.pop(k, None)
    pm["input_path"] = _relative_to(source, REPO_ROOT)
    pm["output_path"] = _relative_to(executed, out_root)
    prefixes = sorted({str(out_root.resolve()), str(REPO_ROOT)}, key=len, reverse=True)

    def clean(text: str) -> str:
        for p in prefixes:
            text = text.replace(p + os.sep, "").replace(p, ".")
        return _KERNEL_TMP.sub("ipykernel/", text)

    seen: set[str] = set()
    for i, cell in enumerate(nb.cells):
        meta = cell.setdefault("metadata", {})
        meta.pop("execution", None)
        cpm = meta.get("papermill", {})
        for k in ("start_time", "end_time", "duration"):
            cpm.pop(k, None)
        if "injected-parameters" in meta.get("tags", []):
            cid = "injected-parameters"
        else:
            cid = cell.get("id")
            if not cid or cid in seen:
                cid = f"cell-{i}"
        seen.add(cid)
        cell["id"] = cid
        if cell.get("cell_type") == "code":
            outputs = cell.get("outputs", [])
            for out in outputs:
                if out.get("output_type") == "stream" and out.get("name") == "stderr":
                    out["text"] = _PROGRESS.sub("", out.get("text", ""))
            cell["outputs"] = outputs = _streams_in_fixed_order(
                [
                    out
                    for out in outputs
                    if not (out.get("name") == "stderr" and not out.get("text", "").strip())
                ]
            )
            for out in outputs:
                if "text" in out:
                    out["text"] = clean(out["text"])
                if "traceback" in out:
                    out["traceback"] = [clean(t) for t in out["traceback"]]
                if "evalue" in out:
                    out["evalue"] = clean(out["evalue"])
                data = out.get("data", {})
                for mime in ("text/plain", "text/html", "text/markdown"):
                    if mime in data:
                        v = data[mime]
                        data[mime] = clean(v) if isinstance(v, str) else [clean(t) for t in v]
    nb.nbformat_minor = max(nb.get("nbformat_minor", 5), 5)
    return nb


def _write_normalised(
    tmp: Path, dest: Path, *, source: Path, out_root: Path, partial: bool = False
) -> bool:
    """Normalise papermill's working copy ``tmp`` and write it atomically to ``dest``.

    Returns False if there is no working copy.  A ``partial`` copy (of a failed run) that
    cannot be read is kept as it is; after a successful run that is an error.
    """
    import nbformat

    if not tmp.exists():
        return False
    try:
        nb = nbformat.read(tmp, as_version=4)
    except Exception as exc:
        if partial:  # a kill mid-autosave can leave it unreadable: keep it as it is
            os.replace(tmp, dest)
            return True
        raise ReproduceError(
            f"papermill's executed notebook {tmp} is unreadable ({type(exc).__name__})"
        ) from None
    normalise_executed(nb, source=source, executed=dest, out_root=out_root)
    _atomic.write_text(dest, nbformat.writes(nb) + "\n")
    tmp.unlink()
    return True


@contextlib.contextmanager
def _stderr_to(path: Path) -> Iterator[None]:
    """Send file descriptor 2 (the kernel's stderr, papermill's log) to ``path``.

    The kernel inherits it: its warnings and the tracebacks it prints when it is shut down
    mid-cell land in the log, not on the user's terminal.  Written to a temporary file and
    renamed into place at the end (also when the run fails).
    """
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all: nothing to redirect
        yield
        return
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    sys.stderr.flush()
    if tmp.is_symlink() or tmp.exists():  # never write through a planted link
        tmp.unlink()
    try:
        with open(tmp, "xb") as fh:
            os.dup2(fh.fileno(), 2)
            try:
                yield
            finally:
                with contextlib.suppress(Exception):
                    sys.stderr.flush()
                os.dup2(saved, 2)
    finally:
        os.close(saved)
        with contextlib.suppress(FileNotFoundError):  # kept on failure too: it says why
            os.replace(tmp, path)


# ----------------------------------------------------------------------------- running


def executed_path(e: NotebookEntry, out_root: Path, *, quick: bool = False) -> Path:
    """Where the executed copy of ``e`` goes: ``build/notebooks/NAME[.quick].ipynb``."""
    return out_root / EXECUTED_DIR / f"{e.name}{'.quick' if quick else ''}.ipynb"


def _snapshot(paths: Iterable[Path]) -> dict[Path, tuple | None]:
    """``(inode, mtime_ns, size)`` of each path (``None`` if absent), to see what a run rewrote."""
    snap: dict[Path, tuple | None] = {}
    for p in paths:
        try:
            st = p.stat()
            snap[p] = (st.st_ino, st.st_mtime_ns, st.st_size)
        except FileNotFoundError:
            snap[p] = None
    return snap


def _rewritten(before: dict[Path, tuple | None]) -> list[Path]:
    return [p for p, s in before.items() if _snapshot([p])[p] not in (None, s)]


def _shown(paths: Iterable[Path], root: Path) -> str:
    shown = [_relative_to(p, root) for p in paths]
    return ", ".join(shown) if shown else "none"


#: Set for the kernels the runner starts (no frontend will display widgets).
HEADLESS_ENV = "VSIBF_HEADLESS"


@contextlib.contextmanager
def _headless_kernel() -> Iterator[None]:
    """Start kernels with :data:`HEADLESS_ENV` set (they inherit the environment).

    Notebooks that offer widgets (00_explore) then draw their static figures only: no
    frontend will display the widgets.  The runner's own environment is restored after.
    """
    old = os.environ.get(HEADLESS_ENV)
    os.environ[HEADLESS_ENV] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(HEADLESS_ENV, None)
        else:
            os.environ[HEADLESS_ENV] = old


def run_notebook(
    e: NotebookEntry,
    out_root: Path,
    *,
    quick: bool = False,
    parameters: Mapping[str, Any] | None = None,
    cell_timeout_s: float | None = None,
    manifest: Sequence[NotebookEntry] = MANIFEST,
    stream: TextIO | None = None,
    platform: Mapping[str, Any] | None = None,
) -> RunResult:
    """Execute one manifest entry into ``out_root``; see the module docstring.

    ``parameters`` are the user's (``-p``); the quick overrides are added when ``quick``.
    """
    import papermill
    from papermill.exceptions import PapermillExecutionError

    out_root = Path(out_root).resolve()
    timeout = cell_timeout_for(e, cell_timeout_s)
    params = run_parameters(e, quick=quick, user=parameters)
    validate(e, {k: v for k, v in params.items() if k not in RUNNER_PARAMETERS})
    check_output_root(out_root)
    check_inputs(e, out_root, quick=quick, manifest=manifest)

    executed = executed_path(e, out_root, quick=quick)
    failed = executed.with_name(executed.stem + ".failed.ipynb")
    work = executed.with_name(f".{executed.stem}.running{os.getpid()}.ipynb")
    log = executed.with_suffix(".log")
    outputs = [confined(out_root, p, what=f"notebook {e.name!r} output") for p in e.outputs]
    clean_stale_files(out_root, manifest)
    for p in (failed, log):  # the runner's own files: never written through a link
        confined(out_root, p.relative_to(out_root), what=f"notebook {e.name!r} working file")
    if work.is_symlink() or work.exists():
        work.unlink()
    before = _snapshot(outputs)

    def kept() -> str:
        return _shown(_rewritten(before), out_root)

    def save_partial() -> str:
        if _write_normalised(work, failed, source=e.path, out_root=out_root, partial=True):
            return f"partially executed notebook: {failed}"
        return "no executed notebook was saved"

    t0 = time.monotonic()
    try:
        with _stderr_to(log), _headless_kernel():
            papermill.execute_notebook(
                str(e.path),
                str(work),
                parameters=params,
                kernel_name="python3",
                cwd=str(out_root),
                progress_bar=False,
                log_output=False,
                start_timeout=180,
                execution_timeout=max(1, math.ceil(timeout)),
                record_timing=False,
            )
    except KeyboardInterrupt:
        raise RunInterrupted(
            f"interrupted (Ctrl-C) while running notebook {e.name!r}; outputs it had "
            f"already written are kept: {kept()}; {save_partial()}"
        ) from None
    except PapermillExecutionError as exc:
        where = save_partial()
        if exc.ename == "KeyboardInterrupt":
            raise RunInterrupted(
                f"notebook {e.name!r} was interrupted in cell {exc.cell_index}; outputs it "
                f"had already written are kept: {kept()}; {where}"
            ) from None
        evalue = str(exc.evalue).splitlines()[0] if str(exc.evalue) else ""
        raise ReproduceError(
            f"notebook {e.name!r} failed in cell {exc.cell_index} (execution count "
            f"{exc.exec_count}): {exc.ename}: {evalue}; {where}; outputs written before "
            f"the failure: {kept()}"
        ) from None
    except Exception as exc:
        from nbclient.exceptions import CellTimeoutError, DeadKernelError

        where = save_partial()
        if isinstance(exc, DeadKernelError):
            what = "its kernel died (killed, e.g. out of memory?)"
        elif isinstance(exc, CellTimeoutError):
            if cell_timeout_s is not None:
                what = f"a cell ran longer than --cell-timeout {timeout:g} s"
            else:
                what = (
                    f"a cell ran longer than its default timeout {timeout:g} s (the larger of "
                    f"{DEFAULT_CELL_TIMEOUT_S:g} s and {HUNG_FACTOR:g} x the notebook's expected "
                    f"{e.est_minutes:g} min); allow more with --cell-timeout S"
                )
        else:
            first = str(exc).splitlines()[0] if str(exc) else ""
            what = f"{type(exc).__name__}: {first}"
        raise ReproduceError(
            f"notebook {e.name!r} stopped: {what}; {where}; kernel log: {log}; outputs "
            f"written before it stopped: {kept()}"
        ) from None
    seconds = time.monotonic() - t0
    _write_normalised(work, executed, source=e.path, out_root=out_root)
    with contextlib.suppress(FileNotFoundError):
        failed.unlink()

    rewritten = set(_rewritten(before))
    stale = [p for p in outputs if p not in rewritten or p.stat().st_size == 0]
    if stale:
        raise ReproduceError(
            f"notebook {e.name!r} ran but did not write {_shown(stale, out_root)}; executed "
            f"notebook at {executed}"
        )
    for p in outputs:
        if p.suffix == ".nc":
            try:
                check_netcdf(p)
            except RunnerInputError as exc:
                raise ReproduceError(f"notebook {e.name!r} wrote {exc}") from None
    _record_run(
        out_root,
        e,
        quick=quick,
        params=params,
        executed=executed,
        outputs=outputs,
        platform=platform,
    )
    return RunResult(e.name, seconds, outputs, executed, params)


#: Lock file of the run log (``filelock``), next to it.
RUN_LOG_LOCK = Path("build") / ".run-log.json.lock"
#: Seconds a process waits for the run log's lock before giving up.
RUN_LOG_LOCK_TIMEOUT_S = 120.0


def record_in_run_log(
    out_root: Path,
    name: str,
    record: Mapping[str, Any],
    *,
    platforms: Mapping[str, Any] | None = None,
) -> Path:
    """Set ``notebooks[name] = record`` in ``build/run-log.json`` under a lock; returns the log.

    ``platforms`` (``{digest: platform record}``) are added to the log's ``platforms``.

    The read-modify-write is done holding a ``filelock.FileLock`` on
    ``build/.run-log.json.lock``, so runs in parallel processes (two ``--only`` runs into
    one ``--out``) keep each other's entries; the file is replaced atomically (a reader
    never sees half of it).  A log that exists but is not a run log (corrupt JSON, another
    shape) is not overwritten: it is renamed aside to ``run-log.corrupt-N.json`` (N the
    first free counter) and a new log is started.
    """
    from filelock import FileLock, Timeout

    root = Path(out_root)
    path = confined(root, RUN_LOG, what="run log")
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(confined(root, RUN_LOG_LOCK, what="run log lock")))
    try:
        with lock.acquire(timeout=RUN_LOG_LOCK_TIMEOUT_S):
            log = read_run_log(root)
            if not log and path.exists() and path.stat().st_size > 0:
                aside = _free_name(path, "corrupt")
                os.replace(path, aside)
                print(
                    f"vsibf reproduce: {path} was not a readable run log; kept as {aside.name}",
                    file=sys.stderr,
                )
            log = log or {"notebooks": {}}
            log["notebooks"][name] = dict(record)
            for key, value in (platforms or {}).items():
                log.setdefault("platforms", {})[key] = value
            _atomic.write_text(path, json.dumps(log, indent=1, sort_keys=True) + "\n")
    except Timeout:
        raise ReproduceError(
            f"could not lock {path} within {RUN_LOG_LOCK_TIMEOUT_S:g} s (another run holds "
            f"{lock.lock_file}); notebook {name!r} ran but is not recorded"
        ) from None
    return path


def _free_name(path: Path, tag: str) -> Path:
    """``stem.TAG-N.suffix`` next to ``path`` for the first N (1, 2, ...) not taken."""
    n = 1
    while True:
        cand = path.with_name(f"{path.stem}.{tag}-{n}{path.suffix}")
        if not cand.exists() and not cand.is_symlink():
            return cand
        n += 1


#: Working files the runner makes in ``build/notebooks/`` (``pid`` = the process that made it).
_RUNNER_TEMP = (
    re.compile(r"^\.(?P<stem>[\w.-]+)\.running(?P<pid>\d+)\.ipynb$"),
    re.compile(r"^\.(?P<stem>[\w.-]+\.log)\.tmp(?P<pid>\d+)$"),
)


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return pid < 2**22  # someone else's process (or an impossible pid: dead)
    return True


def clean_stale_files(out_root: Path, manifest: Sequence[NotebookEntry] = MANIFEST) -> list[Path]:
    """Remove the runner's working files left by processes that died (SIGKILL); return them.

    Only names the runner makes are touched, and only when the process id in the name is
    no longer running: ``build/notebooks/.NAME[.quick].runningPID.ipynb`` (papermill's
    working copy), ``build/notebooks/.NAME[.quick].log.tmpPID`` (the kernel log being
    written) and the atomic writers' ``.STEM.tmpPID.SUFFIX`` of a manifest output
    (``vsibf.core.atomic``), for the notebooks of ``manifest``.
    """
    root = Path(out_root)
    names = {e.name for e in manifest} | {f"{e.name}.quick" for e in manifest}
    removed: list[Path] = []

    def drop(p: Path, pid: int) -> None:
        if _pid_alive(pid) or not (p.is_file() or p.is_symlink()):
            return
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
            removed.append(p)

    executed_dir = root / EXECUTED_DIR
    if executed_dir.is_dir() and not executed_dir.is_symlink():
        for p in executed_dir.iterdir():
            for pattern in _RUNNER_TEMP:
                m = pattern.match(p.name)
                if m and m["stem"].removesuffix(".log") in names:
                    drop(p, int(m["pid"]))
    for e in manifest:
        for rel in e.outputs:
            out = root / rel
            folder = out.parent
            if not folder.is_dir() or folder.is_symlink():
                continue
            pat = re.compile(rf"^\.{re.escape(out.stem)}\.tmp(?P<pid>\d+){re.escape(out.suffix)}$")
            for p in folder.glob(f".{glob_escape(out.stem)}.tmp*"):
                m = pat.match(p.name)
                if m:
                    drop(p, int(m["pid"]))
    return removed


def glob_escape(text: str) -> str:
    """``text`` with glob's special characters escaped (``[``, ``*``, ``?``)."""
    return re.sub(r"([\[\]*?])", r"[\1]", text)


def _record_run(
    out_root: Path,
    e: NotebookEntry,
    *,
    quick: bool,
    params: Mapping[str, Any],
    executed: Path,
    outputs: Sequence[Path],
    platform: Mapping[str, Any] | None = None,
) -> None:
    """Add ``e``'s run to ``build/run-log.json`` (:func:`record_in_run_log`; no timestamps).

    ``platform`` (:func:`vsibf.platform_pins.platform_record`) is stored once under its
    digest in ``platforms``; the notebook's entry names the digest.
    """
    platform_id = None
    if platform is not None:
        text = json.dumps(platform, sort_keys=True)
        platform_id = hashlib.sha256(text.encode()).hexdigest()[:12]
        platform = json.loads(text)
    record = {
        "platform": platform_id,
        "mode": "quick" if quick else "full",
        "notebook": _relative_to(e.path, REPO_ROOT),
        "notebook_sha256": sha256(e.path),
        "executed": _relative_to(executed, out_root),
        "parameters": dict(params),
        "outputs": {_relative_to(p, out_root): sha256(p) for p in outputs},
    }
    record_in_run_log(
        out_root, e.name, record, platforms={platform_id: platform} if platform_id else None
    )


#: The platform page of a full run's tables (``paper_tables/PLATFORM.md``).
PLATFORM_PAGE = Path("paper_tables") / "PLATFORM.md"


def write_platform_page(out_root: Path) -> Path | None:
    """Write ``paper_tables/PLATFORM.md``: the platform(s) the full runs in the log used.

    One section per platform with the notebooks it ran (a notebook's last full run
    counts); nothing is written when the log has no full run with a platform.
    """
    log = read_run_log(out_root)
    by_platform: dict[str, list[str]] = {}
    platforms = log.get("platforms", {})
    platforms = platforms if isinstance(platforms, dict) else {}
    for name, entry in sorted(log.get("notebooks", {}).items()):
        if not isinstance(entry, dict):
            continue
        if entry.get("mode") == "full" and entry.get("platform") in platforms:
            by_platform.setdefault(entry["platform"], []).append(name)
    if not by_platform:
        return None
    parts = []
    for pid, names in sorted(by_platform.items(), key=lambda kv: (-len(kv[1]), kv[0])):
        page = platform_pins.platform_markdown(log["platforms"][pid])
        if len(by_platform) > 1:
            page += f"\nNotebooks run on it: {', '.join(names)}.\n"
        parts.append(page)
    path = confined(out_root, PLATFORM_PAGE, what="platform page")
    _atomic.write_text(path, "\n".join(parts))
    return path


def resolve_name(name: str, names: Sequence[str]) -> str:
    """The notebook ``name`` stands for: exact, with ``.ipynb``/``.py`` or ``notebooks/``, or a
    unique prefix (``11`` or ``11_measured``).

    Raises :class:`RunnerInputError` for an ambiguous prefix (listing the matches) or an
    unknown name (with ``difflib``'s closest names as "did you mean").
    """
    stem = name.strip()
    stem = stem.removeprefix("notebooks/")
    for suffix in (".ipynb", ".py"):
        stem = stem.removesuffix(suffix)
    if stem in names:
        return stem
    matches = [n for n in names if stem and n.startswith(stem)]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise RunnerInputError(
            f"--only {name!r}: ambiguous, it starts {len(matches)} notebooks: {matches}"
        )
    close = difflib.get_close_matches(stem, names, n=3, cutoff=0.5)
    close += [n for n in names if stem and stem in n and n not in close]
    hint = f"; did you mean {' or '.join(repr(c) for c in close[:3])}?" if close else ""
    raise RunnerInputError(f"--only {name!r}: no such notebook{hint} (known: {list(names)})")


def select(
    only: Iterable[str] | None, manifest: Sequence[NotebookEntry] = MANIFEST
) -> list[NotebookEntry]:
    """Manifest entries in order, restricted to ``only`` names (see :func:`resolve_name`)."""
    if not only:
        return list(manifest)
    names = [e.name for e in manifest]
    wanted = {resolve_name(n, names) for n in only}
    return [e for e in manifest if e.name in wanted]


def resolve_file_parameters(
    entries: Sequence[NotebookEntry],
    parameters: Mapping[str, Any] | None,
    *,
    quick: bool = False,
    cwd: Path | None = None,
) -> dict:
    """``parameters`` with every relative file parameter made absolute; the files checked.

    For each selected notebook's file parameters (``NotebookEntry.file_parameters``): a
    ``-p`` value that is relative resolves against ``cwd`` (default: the current
    directory), the notebook's own default against the repository (absent there, the
    notebook skips it and says so); a file must exist, have an accepted suffix, and the
    parameters its format needs must be set.  Raises
    :class:`RunnerInputError` saying where it looked and the ``-p`` that fixes it.
    """
    user = dict(parameters or {})
    here = Path.cwd() if cwd is None else Path(cwd)
    for e in entries:
        if not e.file_parameters:
            continue
        known = notebook_parameters(e.path)
        effective = {k: _default_value(v) for k, v in known.items()}
        effective.update(e.quick if quick else {})
        effective.update(user)
        for name, fp in e.file_parameters.items():
            value = effective.get(name)
            if value in (None, ""):
                continue
            if not isinstance(value, str):
                raise RunnerInputError(
                    f"notebook {e.name!r}: {name}={value!r} must be a path (a string)"
                )
            given = name in user
            path = Path(value).expanduser()
            if not path.is_absolute():
                path = (here if given else REPO_ROOT) / path
            path = path.absolute()
            if not given and not path.exists():
                continue  # the notebook's own default, absent here: it says so and skips it
            if not path.is_file():
                raise RunnerInputError(
                    f"notebook {e.name!r}: {name}={value!r}: no such file (looked at {path}); "
                    f"give -p {name}=PATH (a relative PATH is taken from the current directory)"
                )
            sfx = path.suffix.lower()
            if sfx not in fp.suffixes:
                raise RunnerInputError(
                    f"notebook {e.name!r}: {name}={value!r}: unknown format {sfx or '(none)'!r}; "
                    f"accepted: {', '.join(fp.suffixes)}"
                )
            for group in fp.needs.get(sfx, ()):
                if all(effective.get(g) is None for g in group):
                    alts = " or ".join(f"-p {g}=..." for g in group)
                    raise RunnerInputError(
                        f"notebook {e.name!r}: {name}={path.name!r}: a {sfx} file carries no "
                        f"{' / '.join(group)}; give {alts} (never guessed)"
                    )
            if given:
                user[name] = str(path)
    return user


def _did_you_mean(name: str, known: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``known`` (``difflib``), else ``""``."""
    close = difflib.get_close_matches(name, sorted(known), n=2, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def preflight(
    entries: Sequence[NotebookEntry],
    out_root: Path,
    *,
    quick: bool = False,
    parameters: Mapping[str, Any] | None = None,
    cell_timeout_s: float | None = None,
    manifest: Sequence[NotebookEntry] = MANIFEST,
) -> None:
    """Every check that can be made before the first notebook runs (module docstring).

    Raises :class:`RunnerInputError`.  A ``-p`` name must be a parameter of every selected
    notebook.
    """
    check_cell_timeout(cell_timeout_s)
    user = dict(parameters or {})
    if user:
        lacking = {
            name: [e.name for e in entries if name not in notebook_parameters(e.path)]
            for name in user
        }
        lacking = {k: v for k, v in lacking.items() if v}
        if lacking:
            name, where = next(iter(lacking.items()))
            having = [e.name for e in manifest if name in notebook_parameters(e.path)]
            everywhere = {p for e in entries for p in notebook_parameters(e.path)}
            hint = (
                f"; it is a parameter of {having}: select them with --only"
                if having
                else f"; no notebook has it{_did_you_mean(name, everywhere)}"
            )
            raise RunnerInputError(f"-p {name}: not a parameter of notebook(s) {where}{hint}")
    for e in entries:
        validate(e, dict(e.quick) if quick else {}, option="quick override")
        validate(e, user, option="-p parameter")
    check_output_root(out_root)
    for e in entries:
        for rel in e.outputs:
            confined(out_root, rel, what=f"notebook {e.name!r} output")
    made_here: set[str] = set()
    for e in entries:
        check_inputs(e, out_root, quick=quick, manifest=manifest, skip=made_here)
        made_here.update(e.outputs)


def _check_jobs(jobs: Any) -> int:
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise RunnerInputError(f"jobs={jobs!r}: must be a whole number of notebooks >= 1")
    return jobs


def _dependencies(
    entries: Sequence[NotebookEntry], manifest: Sequence[NotebookEntry]
) -> dict[str, set[str]]:
    """For each selected entry, the selected entries that write one of its inputs."""
    chosen = {e.name for e in entries}
    deps: dict[str, set[str]] = {}
    for e in entries:
        producers = (_producer(rel, manifest) for rel in e.inputs)
        deps[e.name] = {p.name for p in producers if p is not None and p.name in chosen}
    return deps


def _child(job: dict, conn) -> None:
    """Run one notebook for :func:`_run_parallel`; send ``("ok", RunResult)`` or
    ``("error", class name, message)`` through ``conn``."""
    # A session of its own: a Ctrl-C at the terminal reaches the parent only, which passes
    # exactly one SIGINT on to each running child (a second one would cut its cleanup).
    with contextlib.suppress(OSError):
        os.setsid()
    # Out of the runner's session, the child would outlive a runner that is killed: on
    # Linux it gets a SIGINT then (PR_SET_PDEATHSIG), stops as on Ctrl-C and keeps what
    # its notebook wrote.
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGINT)
        if os.getppid() != job["parent_pid"]:  # it died before the line above
            os._exit(130)
    name = job["e"].name
    # The parent's notebook folder (tests point it elsewhere).
    _manifest.NOTEBOOK_DIR = job.pop("notebook_dir")
    job.pop("parent_pid")
    try:
        outcome: tuple = ("ok", run_notebook(**job))
    except ReproduceError as exc:  # RunnerInputError, RunInterrupted included
        outcome = ("error", type(exc).__name__, str(exc))
    except KeyboardInterrupt:
        outcome = ("error", "RunInterrupted", f"interrupted (Ctrl-C) at notebook {name!r}")
    except Exception as exc:  # reported by the parent, in one line
        outcome = ("error", "ReproduceError", f"notebook {name!r}: {type(exc).__name__}: {exc}")
    conn.send(outcome)
    conn.close()


def _context():
    """Where the children come from: a fork of this process on Linux (it has imported vsibf
    and papermill already; a fresh interpreter would import them again for every notebook,
    about 4 s each, and would re-run a calling script that lacks a ``__main__`` guard);
    spawn elsewhere (macOS, Windows), where forking a process with system frameworks loaded
    is not safe."""
    return multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")


class _Child:
    """One notebook running in a child process, and its outcome once it has ended."""

    def __init__(self, ctx, job: dict, number: int) -> None:
        self.number = number
        self.name = job["e"].name
        self._recv, send = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_child, args=(job, send), name=f"vsibf-{self.name}")
        self.proc.start()
        send.close()
        self.outcome: tuple | None = None

    def _read(self) -> None:
        if self.outcome is None and self._recv.poll():
            with contextlib.suppress(EOFError, OSError):
                self.outcome = self._recv.recv()

    def ended(self) -> bool:
        self._read()
        return self.proc.exitcode is not None

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the child to end, reading its outcome meanwhile (a child blocked on a
        full pipe would never end); ``True`` if it ended."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.ended():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self._recv.poll(0.1)
        return True

    def result(self) -> tuple:
        self.wait()
        self.proc.join()
        self._read()
        self._recv.close()
        if self.outcome is not None:
            return self.outcome
        code = self.proc.exitcode
        why = f"its process ended with code {code} and no result"
        if code is not None and code < 0:
            why += f" (signal {-code})"
        return ("error", "ReproduceError", f"notebook {self.name!r}: {why}")


_ERRORS = {c.__name__: c for c in (ReproduceError, RunnerInputError, RunInterrupted)}


def _run_parallel(
    entries: Sequence[NotebookEntry],
    jobs: int,
    common: dict,
    stream: TextIO,
    t_start: float,
) -> list[RunResult]:
    """Run ``entries`` in up to ``jobs`` child processes, each after the notebooks it reads.

    Of the notebooks that may start, the longest (``est_minutes``) goes first; in a full
    run a pool notebook (:attr:`NotebookEntry.pool`) runs alone.  After a
    failure no notebook starts; those running finish (their outputs are kept) and the first
    failure is raised with what completed.
    """
    deps = _dependencies(entries, common["manifest"])
    order = {e.name: i for i, e in enumerate(entries)}
    waiting = sorted(entries, key=lambda e: (-e.est_minutes, order[e.name]))
    ctx = _context()
    entry_of = {e.name: e for e in entries}
    running: dict[str, _Child] = {}
    results: list[RunResult] = []
    failures: list[tuple[str, str, str]] = []
    interrupted = False
    n = len(entries)
    started = 0

    def finished(child: _Child) -> None:
        name, number, outcome = child.name, child.number, child.result()
        if outcome[0] == "ok":
            r = outcome[1]
            results.append(r)
            print(
                f"      [{number}/{n}] {name}: done in {r.seconds:.1f} s (elapsed "
                f"{time.monotonic() - t_start:.1f} s); wrote {len(r.outputs)} file(s)",
                file=stream,
                flush=True,
            )
        else:
            failures.append((name, outcome[1], outcome[2]))
            what = "stopped" if interrupted else "failed"
            print(f"      [{number}/{n}] {name}: {what}", file=stream, flush=True)

    try:
        while waiting or running:
            done_names = {r.name for r in results}
            while not failures and not interrupted and len(running) < jobs:
                ready = [e for e in waiting if deps[e.name] <= done_names]
                if not common["quick"]:  # a pool notebook runs alone (NotebookEntry.pool)
                    if any(entry_of[name].pool for name in running):
                        break
                    ready = [e for e in ready if not (e.pool and running)]
                if not ready:
                    break
                e = ready[0]
                waiting.remove(e)
                started += 1
                print(f"[{started}/{n}] {e.name}: {e.description} ...", file=stream, flush=True)
                job = dict(common, e=e, notebook_dir=_manifest.NOTEBOOK_DIR, parent_pid=os.getpid())
                running[e.name] = _Child(ctx, job, started)
            if not running:
                break  # a failure stopped the rest
            for name, child in list(running.items()):
                if child.ended():
                    del running[name]
                    finished(child)
            time.sleep(0.05)
    except KeyboardInterrupt:
        interrupted = True
        for child in running.values():
            if child.proc.pid is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(child.proc.pid, signal.SIGINT)
        deadline = time.monotonic() + INTERRUPT_GRACE_S
        try:
            for child in running.values():
                child.wait(max(0.1, deadline - time.monotonic()))
        except KeyboardInterrupt:
            pass  # a second Ctrl-C: stop now
        for child in running.values():
            if child.proc.exitcode is None:
                child.proc.kill()
            finished(child)
        running.clear()
    done = ", ".join(r.name for r in sorted(results, key=lambda r: order[r.name])) or "none"
    not_run = ", ".join(e.name for e in waiting) or "none"
    tail = f"notebooks completed: {done} (their outputs are kept); not started: {not_run}"
    if interrupted:  # each child's message says where it was interrupted
        stopped = "; ".join(msg for _, _, msg in failures) or "interrupted (Ctrl-C)"
        raise RunInterrupted(f"{stopped}; {tail}")
    if failures:
        name, kind, message = failures[0]
        more = "".join(f"; also {m}" for _, _, m in failures[1:])
        raise _ERRORS.get(kind, ReproduceError)(f"{message}{more}; {tail}")
    if waiting:  # inputs that no finished notebook wrote: a manifest whose inputs form a loop
        raise ReproduceError(
            f"notebooks {[e.name for e in waiting]} could not start: each reads an output of "
            f"another that has not run; {tail}"
        )
    return sorted(results, key=lambda r: order[r.name])


def reproduce(
    *,
    quick: bool = False,
    only: Iterable[str] | None = None,
    out: str | Path | None = None,
    parameters: Mapping[str, Any] | None = None,
    cell_timeout_s: float | None = None,
    manifest: Sequence[NotebookEntry] | None = None,
    stream: TextIO = sys.stdout,
    jobs: int = DEFAULT_JOBS,
) -> list[RunResult]:
    """Run the selected notebooks; print progress and a summary.

    Parameters
    ----------
    quick : bool
        Apply each entry's ``quick`` overrides (small, fast runs).
    only : iterable of str, optional
        Notebook names to run (default: all, in manifest order).
    out : path, optional
        Output root; default the repository (full run) or ``build/quick/`` (quick run).
    parameters : mapping, optional
        User parameters (``-p``), passed to every selected notebook; each must be one of
        its parameters.
    cell_timeout_s : float, optional
        Per-cell timeout, s (> 0); default each notebook's own (:func:`cell_timeout_for`).
    manifest : sequence of NotebookEntry, optional
        The entries to choose from (default :data:`vsibf.compendium.manifest.MANIFEST`).
    jobs : int
        Notebooks run at once (>= 1, default :data:`DEFAULT_JOBS`).  With 1 they run in
        manifest order in this process; with more, each runs in a child process once the
        notebooks whose outputs it reads are done (:func:`_run_parallel`).  The outputs are
        the same either way.
    """
    jobs = _check_jobs(jobs)
    # Kernels and their pool workers inherit the pins (what the user set is kept).
    platform_pins.pin_environment()
    manifest = MANIFEST if manifest is None else tuple(manifest)
    out_root = Path(out) if out is not None else (QUICK_OUT if quick else REPO_ROOT)
    out_root = out_root.expanduser().absolute()
    entries = select(only, manifest)
    preflight(
        entries,
        out_root,
        quick=quick,
        parameters=parameters,
        cell_timeout_s=cell_timeout_s,
        manifest=manifest,
    )
    parameters = resolve_file_parameters(entries, parameters, quick=quick)
    out_root = out_root.resolve()
    # What the kernels will use (versions, SIMD, BLAS kernel, threads): with every run.
    platform = platform_pins.platform_record()
    mode = "quick" if quick else "full"
    est = "" if quick else f" (about {sum(e.est_minutes for e in entries):.0f} min on 2 cores)"
    print(
        f"vsibf reproduce ({mode}): {len(entries)} notebook(s) into {out_root}{est}",
        file=stream,
        flush=True,
    )
    results: list[RunResult] = []
    t_start = time.monotonic()
    if jobs > 1 and len(entries) > 1:
        # Kernels that start together must not compile numba's cache together (it can end
        # up corrupt: vsibf.compendium.compiled); compile it once here first.
        t_warm = time.monotonic()
        try:
            _compiled.warm_in_subprocess()
        except RuntimeError as exc:
            print(f"warning: {exc}; running the notebooks anyway", file=stream, flush=True)
        else:
            print(
                f"numba kernels compiled or loaded from the cache "
                f"({time.monotonic() - t_warm:.1f} s)",
                file=stream,
                flush=True,
            )
        common = {
            "out_root": out_root,
            "quick": quick,
            "parameters": parameters,
            "cell_timeout_s": cell_timeout_s,
            "manifest": manifest,
            "platform": platform,
        }
        results = _run_parallel(entries, jobs, common, stream, t_start)
        entries = []  # all run
    for i, e in enumerate(entries, 1):
        print(f"[{i}/{len(entries)}] {e.name}: {e.description} ...", file=stream, flush=True)
        done = ", ".join(x.name for x in results) or "none"
        try:
            r = run_notebook(
                e,
                out_root,
                quick=quick,
                parameters=parameters,
                cell_timeout_s=cell_timeout_s,
                manifest=manifest,
                platform=platform,
            )
        except ReproduceError as exc:
            raise type(exc)(
                f"{exc}; notebooks completed before it: {done} (their outputs are kept)"
            ) from None
        except KeyboardInterrupt:
            raise RunInterrupted(
                f"interrupted (Ctrl-C) at notebook {e.name!r}; notebooks completed before it: "
                f"{done} (their outputs are kept)"
            ) from None
        results.append(r)
        print(
            f"      [{i}/{len(entries)}] {e.name}: done in {r.seconds:.1f} s (elapsed "
            f"{time.monotonic() - t_start:.1f} s); wrote {len(r.outputs)} file(s)",
            file=stream,
            flush=True,
        )
    if not quick:
        write_platform_page(out_root)
    print("\nSummary of files written:", file=stream)
    for r in results:
        for p in r.outputs:
            print(
                f"  {_relative_to(p, out_root)}  ({p.stat().st_size} bytes)  [{r.name}]",
                file=stream,
            )
    at_once = f", up to {jobs} at once" if jobs > 1 and len(results) > 1 else ""
    print(
        f"Total: {len(results)} notebook(s) in {time.monotonic() - t_start:.1f} s{at_once}; "
        f"executed notebooks in {out_root / EXECUTED_DIR}",
        file=stream,
        flush=True,
    )
    return results
