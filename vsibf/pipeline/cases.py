"""The Table 2 cases, defined once (notebooks 07 and 10 and the head-to-head use them).

The paper's three cases use its belt-averaging programming; the improved rows go beyond the
paper (see notebook 07): a bounded deconvolution across ``x2``, optionally with a slower
scan (smaller ``r``), a narrower removal width and fine-tuned etch rates.
"""

from __future__ import annotations

from collections.abc import Sequence

import xarray as xr

from ..core.parameters import PAPER_PART_MM
from ..maps.surface import random_rough_surface
from ..programming.scan import DEFAULT_MARGIN_MM, DEFAULT_REGULARIZATION
from .case import CaseSpec

#: The paper's surface recipe (notebooks 06 and 07 draw it, :func:`paper_surface`; notebook 10
#: draws every member with it).
#: Correlation length and seed are ours (the paper gives neither); see notebook 06.
PAPER_SURFACE = {
    "n_cells": 300,
    "length_mm": PAPER_PART_MM,
    "rms_nm": 12.9,
    "pv_nm": 60.0,
    "corr_length_mm": 50.0,
    "seed": 3,
}


def paper_surface(
    n_cells: int | None = None,
    length_mm: float | None = None,
    rms_nm: float | None = None,
    pv_nm: float | None = None,
    corr_length_mm: float | None = None,
    seed: int | None = None,
) -> xr.DataArray:
    """The paper's test surface (nm over mm, Gaussian statistics, exact RMS and PV).

    :func:`vsibf.maps.surface.random_rough_surface` with :data:`PAPER_SURFACE`; a value
    given replaces the recipe's, ``None`` keeps it (a notebook's ``None`` parameter).
    """
    given = {
        "n_cells": n_cells,
        "length_mm": length_mm,
        "rms_nm": rms_nm,
        "pv_nm": pv_nm,
        "corr_length_mm": corr_length_mm,
        "seed": seed,
    }
    r = {k: PAPER_SURFACE[k] if v is None else v for k, v in given.items()}
    return random_rough_surface(
        r["n_cells"], r["length_mm"], r["rms_nm"], r["corr_length_mm"], r["seed"], pv_nm=r["pv_nm"]
    )


#: Name of the improved row the ensemble judges against the paper's method (notebook 10).
BEST_IMPROVED = "deconvolution 2n=2"


def paper_cases(margin_mm: float = DEFAULT_MARGIN_MM) -> list[CaseSpec]:
    """The paper's cases 1-3 (Table 2): ``2n, W`` = 2, 24 mm crossed; 4, 24 mm; 2, 12 mm."""
    return [
        CaseSpec("case 1", 2, 24.0, crossed=True, margin_mm=margin_mm),
        CaseSpec("case 2", 4, 24.0, margin_mm=margin_mm),
        CaseSpec("case 3", 2, 12.0, margin_mm=margin_mm),
    ]


def improved_cases(
    margin_mm: float = DEFAULT_MARGIN_MM, regularization: float = DEFAULT_REGULARIZATION
) -> list[CaseSpec]:
    """The improved rows of Table 2 (beyond the paper), the headline row first."""
    deconv = {"method": "deconvolution", "regularization": regularization, "margin_mm": margin_mm}
    return [
        CaseSpec(BEST_IMPROVED, 2, 24.0, **deconv),
        CaseSpec("deconvolution 2n=2 r=0.75 fine-tuned", 2, 24.0, r=0.75, fine_tune=True, **deconv),
        CaseSpec("deconvolution 2n=2 W=21.5 fine-tuned", 2, 21.5, fine_tune=True, **deconv),
    ]


#: Short names for notebook parameters (papermill cannot parse a parameter whose value holds
#: an ``=``, as our improved rows' names do).
ALIASES = {"improved": BEST_IMPROVED}


def case_by_name(name: str, specs: list[CaseSpec]) -> CaseSpec:
    """The spec called ``name`` (or its alias, :data:`ALIASES`) among ``specs``.

    Raises ``ValueError`` listing the names.
    """
    name = ALIASES.get(name, name)
    for s in specs:
        if s.name == name:
            return s
    raise ValueError(f"no case named {name!r}; known: {[s.name for s in specs]}")


def cases_named(names: Sequence[str], margin_mm: float = DEFAULT_MARGIN_MM) -> list[CaseSpec]:
    """The specs called ``names`` (or their aliases) among the paper's and the improved
    cases, each with a ``margin_mm`` (mm) margin; ``ValueError`` for an unknown name."""
    known = paper_cases(margin_mm) + improved_cases(margin_mm)
    return [case_by_name(name, known) for name in names]
