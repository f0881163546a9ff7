"""Writing tables: CSV (the data), Markdown (README/reviewers) and LaTeX (the paper).

All three are written from one ``pandas.DataFrame`` with explicit float formatting,
so a regeneration gives byte-identical files (no timestamps, no host names).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .atomic import atomic_path, write_text
from .validation import check_int


def _fmt(decimals: int):
    return lambda x: f"{x:.{decimals}f}"


def write_table(
    df: pd.DataFrame,
    name: str,
    tables_dir: str | Path,
    *,
    float_decimals: int = 4,
    caption: str | None = None,
    formats: tuple[str, ...] = ("csv", "md", "tex"),
) -> list[Path]:
    """Write ``df`` as ``<tables_dir>/<name>.csv``, ``.md`` and ``.tex``.

    Parameters
    ----------
    df : pandas.DataFrame
        The table; its index is not written.
    name : str
        File stem, e.g. ``"table1_parameters"``.
    tables_dir : path
        Output folder (created if missing).
    float_decimals : int
        Decimals of every float column in all three formats.
    caption : str, optional
        LaTeX caption (and a Markdown heading line).
    formats : tuple of str
        Subset of ``("csv", "md", "tex")``.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"name must be a plain file stem, got {name!r}")
    float_decimals = check_int("float_decimals", float_decimals, lo=0, hi=12)
    bad = set(formats) - {"csv", "md", "tex"}
    if bad:
        raise ValueError(f"formats must be a subset of ('csv', 'md', 'tex'), got {formats!r}")
    out_dir = Path(tables_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmt = _fmt(float_decimals)
    text = df.copy()
    for col in text.columns:
        if pd.api.types.is_float_dtype(text[col]):
            text[col] = [("" if pd.isna(v) else fmt(v)) for v in text[col]]
    written = []
    if "csv" in formats:
        p = out_dir / f"{name}.csv"
        with atomic_path(p) as tmp:
            text.to_csv(tmp, index=False, lineterminator="\n")
        written.append(p)
    if "md" in formats:
        p = out_dir / f"{name}.md"
        body = text.to_markdown(index=False, disable_numparse=True)
        write_text(p, (f"**{caption}**\n\n" if caption else "") + body + "\n")
        written.append(p)
    if "tex" in formats:
        p = out_dir / f"{name}.tex"
        write_text(p, text.to_latex(index=False, caption=caption, label=f"tab:{name}", escape=True))
        written.append(p)
    return written
