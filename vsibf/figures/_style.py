"""One style and one save helper for every figure (deterministic output)."""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator
from pathlib import Path

# No backend is forced here: inside Jupyter the inline backend must stay in charge,
# and headless scripts/tests get Agg automatically.
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from ..core.atomic import atomic_path

#: Resolution of saved PNG figures, dots per inch.
FIG_DPI = 150

#: Fonts shipped with matplotlib only, explicit sizes: same pixels on every machine.
STYLE = {
    "font.family": "DejaVu Sans",
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "figure.dpi": 100,
    "savefig.dpi": FIG_DPI,
    "image.cmap": "viridis",
    "axes.grid": False,
    "svg.hashsalt": "vsibf",
    "path.simplify": True,
}

_NAME = re.compile(r"^fig\d{2}[a-z]?_[a-z0-9_]+$")


@contextlib.contextmanager
def style_context() -> Iterator[None]:
    """Context manager applying the compendium's matplotlib style."""
    with plt.rc_context(STYLE):
        yield


def save_figure(fig: Figure, name: str, figures_dir: str | Path, *, close: bool = False) -> Path:
    """Save ``fig`` as ``<figures_dir>/<name>.png`` (byte-stable) and return the path.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (made by a function of :mod:`vsibf.figures`).
    name : str
        ``figNN_<name>`` (e.g. ``"fig02_removal_function"``), lower case.
    figures_dir : path
        Output folder (created if missing).
    close : bool
        Close the figure after saving.  Leave False in notebooks (the inline backend
        displays, then closes, the figure); scripts and tests pass True.
    """
    if not _NAME.match(name):
        raise ValueError(f"name must look like 'figNN_some_name' (lower case), got {name!r}")
    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    # No timestamp is written to PNG by Agg; the 'Software' key holds the matplotlib
    # version, which the constraints file pins.
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=FIG_DPI, metadata={"Software": None})
    if close:
        plt.close(fig)
    return path
