"""Does a run agree with the committed tables?  Cell by cell, within measured tolerances.

``python -m vsibf verify [--build DIR]`` (``make verify``) compares every committed
``paper_tables/*.csv`` with the same table of a run: by default the working tree (where
``make reproduce`` writes) against the committed version (``git show HEAD:...``); with
``--build DIR`` the tables under ``DIR/paper_tables/`` (``--out DIR`` of a run) against
the repository's.  It prints the cells outside tolerance and exits 0 (all agree) or 1.

Tolerances
----------
Each column of each table has a kind (:data:`COLUMN_KINDS`, first match wins); each
kind a relative and an absolute band (:data:`TOLERANCES`): a cell agrees when
``|run - committed| <= abs + rel * |committed|``.  Strings, integers and booleans agree
only when equal.  The bands come from the optimiser's measured noise (:data:`TOLERANCES`
says each figure): notebooks 05-08 run on one machine under the kernels other machines
would use (``benchmarks/measure_noise.py`` repeats it and prints the figures).
Inputs (widths, layers, seeds, Table 1) and what no optimiser touches (scan times =
path / eq.-6 speed, programmed maps) do not move at all: their band is 1e-9 relative.
"""

from __future__ import annotations

import fnmatch
import io
import math
import re
import subprocess
from pathlib import Path

import pandas as pd

from ..core.tolerances import TOLERANCES
from .manifest import REPO_ROOT

TABLES_DIR = "paper_tables"


#: ``(table glob, column regex, kind)``; the first match wins; unmatched numeric columns
#: are "residual" (the loosest common kind), unmatched text columns exact.
COLUMN_KINDS: tuple[tuple[str, str, str], ...] = (
    (
        "*",
        r"^(seed|corr_length_mm|layers|width_mm|crossed|case|surface|process|method|"
        r"target|s_curves|source|quantity|symbol|unit|description|section|claim|claim_id|"
        r"paper|paper_value|n|members|surfaces|lines|programming|rotated|line|move|"
        r"direction|stage_v_max_mm_s|stage_a_max_mm_s2|v_limit_mm_s|a_limit_mm_s2|"
        r"aperture_cells|nominal|planted|improved|reference|speed|fine_tune|"
        r"moving_axis|variable_spot|winner|pv_method|evidence|rule)$",
        "exact",
    ),
    (
        "*",
        r"^(scan_time_min|total_time_min|path_length_mm|target_range_s|center_mm|"
        r"start_mm|end_mm)$",
        "exact",
    ),
    ("fig09_programming_rmsd.csv", r".*", "exact"),
    ("table1_parameters.csv", r".*", "exact"),
    ("etch_rate_tuning.csv", r"^rmsd_nm$", "grid"),
    ("*", r"fraction", "fraction"),
    ("*", r"^(iterations|evaluations)$", "trajectory"),
    ("*", r"^rate[12]_nm_s$|_rate_sum_nm_s$", "rate"),
    ("*", r"^(process_time_min|process_time_s|duration_s|time_ratio|time_ratio_p\d+)$", "time"),
    ("fig05_motor_program.csv", r".*", "trajectory"),
    ("measured_surface_moves.csv", r".*", "trajectory"),
    ("measured_surface_programs.csv", r"^(phi1_|moves|v_scan)", "trajectory"),
    ("calibration_iso230.csv", r".*", "exact"),
)


def column_kind(table: str, column: str) -> str:
    """The kind of ``column`` of ``table`` (a file name such as ``table2_three_cases.csv``)."""
    for pattern, rx, kind in COLUMN_KINDS:
        if fnmatch.fnmatch(table, pattern) and re.search(rx, column):
            return kind
    return "residual"


class VerifyError(RuntimeError):
    """A table cannot be compared (missing, unreadable, not in git)."""


def committed_tables(root: Path = REPO_ROOT) -> dict[str, str]:
    """``{file name: CSV text}`` of the committed ``paper_tables/*.csv`` (git HEAD)."""
    try:
        names = subprocess.run(
            ["git", "ls-files", "--", f"{TABLES_DIR}/*.csv"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
        return {
            Path(n).name: subprocess.run(
                ["git", "show", f"HEAD:{n}"], cwd=root, capture_output=True, text=True, check=True
            ).stdout
            for n in names
        }
    except (OSError, subprocess.CalledProcessError) as exc:
        raise VerifyError(
            f"{root} is not a git checkout with committed tables ({exc}); "
            "compare a run's folder with --build DIR instead"
        ) from None


def _read(text: str, name: str) -> pd.DataFrame:
    try:
        return pd.read_csv(io.StringIO(text), keep_default_na=False, na_values=[""])
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise VerifyError(f"cannot read {name}: {exc}") from None


def round_like(df: pd.DataFrame, committed_csv: str | Path) -> pd.DataFrame:
    """``df`` with each float column rounded to the decimals its committed CSV shows.

    The tables are written with fixed decimals (:func:`vsibf.core.tables.write_table`), so a
    freshly computed value is compared with the committed one as it would be written.
    """
    text = pd.read_csv(committed_csv, dtype=str, keep_default_na=False)
    out = df.copy()
    for col in out.columns:
        if col in text.columns and pd.api.types.is_float_dtype(out[col]):
            decimals = max((len(v.split(".")[1]) for v in text[col] if "." in v), default=0)
            out[col] = out[col].round(decimals)
    return out


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _cell(table: str, row, column: str, committed, run, kind: str, allowed: str) -> dict:
    return {
        "table": table,
        "row": row,
        "column": column,
        "committed": committed,
        "run": run,
        "kind": kind,
        "allowed": allowed,
    }


def compare_table(name: str, committed: pd.DataFrame, run: pd.DataFrame) -> list[dict]:
    """Rows ``{table, row, column, committed, run, kind, allowed}`` of the cells outside."""
    if list(committed.columns) != list(run.columns) or len(committed) != len(run):
        shape = "{} rows x {}"
        return [
            _cell(
                name,
                "-",
                "(shape)",
                shape.format(len(committed), list(committed.columns)),
                shape.format(len(run), list(run.columns)),
                "exact",
                "same columns and rows",
            )
        ]
    out: list[dict] = []
    for col in committed.columns:
        kind = column_kind(name, col)
        tol = TOLERANCES[kind]
        for i, (a, b) in enumerate(zip(committed[col].tolist(), run[col].tolist())):
            if _is_number(a) and _is_number(b):
                if (math.isnan(a) and math.isnan(b)) or a == b:  # equal, or the same infinity
                    continue
                allowed = tol.abs + tol.rel * abs(a)
                isint = float(a).is_integer() and float(b).is_integer() and kind == "exact"
                if (isint and a != b) or not abs(b - a) <= allowed:
                    out.append(_cell(name, i, col, a, b, kind, f"+-{allowed:.3g}"))
            elif str(a) != str(b):
                out.append(_cell(name, i, col, a, b, "exact", "equal"))
    return out


def verify(build: str | Path | None = None, root: Path = REPO_ROOT) -> pd.DataFrame:
    """Every cell outside tolerance, over every committed table (empty: all agree).

    Parameters
    ----------
    build : path, optional
        A run's output root (its ``paper_tables/``), compared with the repository's
        tables; default: the working tree compared with git HEAD.
    """
    if build is None:
        committed = committed_tables(root)
        run_dir = root / TABLES_DIR
    else:
        run_dir = Path(build).expanduser().resolve() / TABLES_DIR
        if not run_dir.is_dir():
            raise VerifyError(f"--build {build}: no {TABLES_DIR}/ folder in it")
        committed = {p.name: p.read_text() for p in sorted((root / TABLES_DIR).glob("*.csv"))}
    if not committed:
        raise VerifyError(f"no committed tables found under {root / TABLES_DIR}")
    rows: list[dict] = []
    for name, text in sorted(committed.items()):
        path = run_dir / name
        if path.is_symlink() or not path.is_file():
            rows.append(_cell(name, "-", "(file)", "present", "missing", "exact", "present"))
            continue
        rows += compare_table(name, _read(text, name), _read(path.read_text(), str(path)))
    columns = ["table", "row", "column", "committed", "run", "kind", "allowed"]
    return pd.DataFrame(rows, columns=columns)


def main(build: str | None = None) -> int:
    """Print the cells outside tolerance; 0 when every committed table agrees, else 1."""
    try:
        bad = verify(build)
    except VerifyError as exc:
        print(f"verify: {exc}")
        return 2
    n = len(committed_tables()) if build is None else None
    if bad.empty:
        what = f"{n} committed tables" if n else "every committed table"
        print(f"verify: {what} agree within tolerance")
        return 0
    print(f"verify: {len(bad)} cell(s) outside tolerance in {bad['table'].nunique()} table(s)")
    print(bad.to_string(index=False))
    print("\nTolerances (abs + rel * |committed|):")
    for kind, t in TOLERANCES.items():
        print(f"  {kind}: rel {t.rel:g}, abs {t.abs:g} ({t.why})")
    return 1
