"""Figure functions of the compendium: each paper figure is made by a function here.

Every function returns a ``matplotlib.figure.Figure``; notebooks save it with
:func:`vsibf.figures.save_figure` (one helper, one style, byte-stable PNG).
"""

from ._style import FIG_DPI, save_figure, style_context
from .captions import CAPTIONS, FigureCaption, caption_for

__all__ = ["CAPTIONS", "FIG_DPI", "FigureCaption", "caption_for", "save_figure", "style_context"]
