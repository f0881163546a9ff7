"""Run the compendium's notebooks through papermill (``python -m vsibf reproduce``).

For each manifest entry: check its parameters against the notebook's parameters cell
(papermill itself only warns on an unknown name), check that the files it reads
exist, execute it with papermill's Python API (kernel ``python3``, explicit cwd,
per-cell timeout), strip timing metadata from the executed copy kept under
``<out>/build/notebooks/``, and check that every declared output was written by this
run.  On failure it names the notebook, the failing cell and the saved notebook,
and lists what was kept.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from .manifest import MANIFEST, NOTEBOOK_DIR, REPO_ROOT, NotebookEntry, entry

#: Parameters every notebook takes; set by the runner.
RUNNER_PARAMETERS = ("figures_dir", "tables_dir")


class ReproduceError(RuntimeError):
    """A notebook failed, or did not write what the manifest promises."""


@dataclass
class RunResult:
    name: str
    seconds: float
    outputs: list[Path]
    executed_notebook: Path


def notebook_parameters(path: Path) -> dict:
    """Names (and defaults) of the notebook's ``parameters`` cell, via papermill."""
    import papermill

    return {k: v for k, v in papermill.inspect_notebook(str(path)).items()}


def validate(e: NotebookEntry, params: dict) -> None:
    """Raise ``ReproduceError`` if ``params`` names a parameter the notebook lacks."""
    if not e.path.exists():
        raise ReproduceError(f"notebook {e.name!r}: file {e.path} does not exist")
    known = notebook_parameters(e.path)
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ReproduceError(
            f"notebook {e.name!r}: unknown parameter(s) {unknown}; its parameters cell defines "
            f"{sorted(known)}"
        )
    missing = [p for p in RUNNER_PARAMETERS if p not in known]
    if missing:
        raise ReproduceError(f"notebook {e.name!r}: parameters cell must define {missing}")


def _strip_timing(path: Path) -> None:
    """Remove papermill/nbclient timing so executed notebooks are stable."""
    import nbformat

    nb = nbformat.read(path, as_version=4)
    pm = nb.metadata.get("papermill", {})
    for k in ("start_time", "end_time", "duration"):
        pm.pop(k, None)
    for cell in nb.cells:
        meta = cell.get("metadata", {})
        meta.pop("execution", None)
        cpm = meta.get("papermill", {})
        for k in ("start_time", "end_time", "duration"):
            cpm.pop(k, None)
    nbformat.write(nb, path)


def run_notebook(
    e: NotebookEntry,
    out_root: Path,
    *,
    quick: bool = False,
    cell_timeout_s: int = 1800,
    stream: TextIO = sys.stdout,
) -> RunResult:
    """Execute one manifest entry into ``out_root``; see the module docstring."""
    import papermill
    from papermill.exceptions import PapermillExecutionError

    params = e.parameters(quick)
    validate(e, params)
    missing_inputs = [p for p in e.inputs if not (out_root / p).exists()]
    if missing_inputs:
        producers = [x.name for x in MANIFEST if set(x.outputs) & set(missing_inputs)]
        raise ReproduceError(
            f"notebook {e.name!r} reads {missing_inputs}, which do not exist under {out_root}; "
            f"run {producers} first (python -m vsibf reproduce --only {' --only '.join(producers)})"
        )
    params["figures_dir"] = str((out_root / "figures").resolve())
    params["tables_dir"] = str((out_root / "paper_tables").resolve())
    build = out_root / "build" / "notebooks"
    build.mkdir(parents=True, exist_ok=True)
    executed = build / f"{e.name}{'.quick' if quick else ''}.ipynb"
    t0 = time.time()
    try:
        papermill.execute_notebook(
            str(e.path),
            str(executed),
            parameters=params,
            kernel_name="python3",
            cwd=str(NOTEBOOK_DIR),
            progress_bar=False,
            log_output=False,
            start_timeout=180,
            execution_timeout=cell_timeout_s,
            record_timing=False,
        )
    except PapermillExecutionError as exc:
        kept = [
            p for p in e.outputs if (out_root / p).exists() and (out_root / p).stat().st_mtime >= t0
        ]
        raise ReproduceError(
            f"notebook {e.name!r} failed in cell {exc.cell_index} (execution count "
            f"{exc.exec_count}): "
            f"{exc.ename}: {exc.evalue}\n  partially executed notebook saved at {executed}\n"
            f"  outputs written before the failure: {kept or 'none'}"
        ) from exc
    seconds = time.time() - t0
    _strip_timing(executed)
    outputs = [out_root / p for p in e.outputs]
    stale = [str(p) for p in outputs if not p.exists() or p.stat().st_mtime < t0 - 1]
    if stale:
        raise ReproduceError(
            f"notebook {e.name!r} ran but did not write {stale}; executed notebook at {executed}"
        )
    return RunResult(e.name, seconds, outputs, executed)


def select(only: Iterable[str] | None) -> list[NotebookEntry]:
    """Manifest entries in order, restricted to ``only`` names (validated)."""
    if not only:
        return list(MANIFEST)
    wanted = [entry(n).name for n in only]
    return [e for e in MANIFEST if e.name in wanted]


def reproduce(
    *,
    quick: bool = False,
    only: Iterable[str] | None = None,
    out: str | Path | None = None,
    cell_timeout_s: int = 1800,
    stream: TextIO = sys.stdout,
) -> list[RunResult]:
    """Run the selected notebooks in manifest order and print progress and a summary."""
    out_root = Path(out) if out is not None else REPO_ROOT
    out_root.mkdir(parents=True, exist_ok=True)
    entries = select(only)
    # Validate every parameter set before the first (possibly long) run.
    for e in entries:
        validate(e, e.parameters(quick))
    total_est = sum(e.est_minutes for e in entries)
    mode = "quick" if quick else "full"
    print(
        f"vsibf reproduce ({mode}): {len(entries)} notebook(s) into {out_root.resolve()}"
        f" (about {total_est:.0f} min on 2 cores)"
        if not quick
        else f"vsibf reproduce ({mode}): {len(entries)} notebook(s) into {out_root.resolve()}",
        file=stream,
        flush=True,
    )
    results: list[RunResult] = []
    t_start = time.time()
    for i, e in enumerate(entries, 1):
        print(f"[{i}/{len(entries)}] {e.name}: {e.description} ...", file=stream, flush=True)
        try:
            r = run_notebook(e, out_root, quick=quick, cell_timeout_s=cell_timeout_s, stream=stream)
        except ReproduceError as exc:
            done = ", ".join(x.name for x in results) or "none"
            print(
                f"FAILED {exc}\n  notebooks completed before it: {done}; their outputs are kept.",
                file=stream,
                flush=True,
            )
            raise
        results.append(r)
        print(
            f"      done in {r.seconds:.1f} s (elapsed {time.time() - t_start:.1f} s); "
            f"wrote {len(r.outputs)} file(s)",
            file=stream,
            flush=True,
        )
    print("\nSummary of files written:", file=stream)
    for r in results:
        for p in r.outputs:
            try:
                shown = p.resolve().relative_to(out_root.resolve())
            except ValueError:
                shown = p
            print(f"  {shown}  ({p.stat().st_size} bytes)  [{r.name}]", file=stream)
    print(
        f"Total: {len(results)} notebook(s) in {time.time() - t_start:.1f} s; "
        f"executed notebooks in {out_root / 'build' / 'notebooks'}",
        file=stream,
        flush=True,
    )
    return results
