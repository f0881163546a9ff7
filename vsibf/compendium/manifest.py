"""The compendium's manifest: every notebook, in run order, with what it reads and writes.

The runner (:mod:`vsibf.compendium.reproduce`, ``python -m vsibf reproduce``) executes the
entries in this order.  An entry is a :class:`NotebookEntry`::

    NotebookEntry(
        name="08_etch_rate_tuning",              # notebooks/<name>.ipynb (+ its .py pair)
        description="Fig. 11: ...",              # shown by --list and in the report
        outputs=("figures/fig11_etch_rate_tuning.png", "paper_tables/etch_rate_optimum.csv"),
        inputs=("paper_tables/maps_case1.nc",),  # files an earlier entry writes
        quick={"n_rates": 21},                   # overrides for --quick (the tests)
        est_minutes=0.1,                         # full-run time on 2 cores
    )

Rules:

- ``outputs`` and ``inputs`` are paths relative to the output root (the repository by
  default, ``--out DIR`` otherwise): ``figures/...``, ``paper_tables/...``.  The runner
  checks that every output was (re)written by the run, and that every input exists and is
  readable (netCDF inputs are opened) before the notebook starts.
- Defaults are NOT listed here: they live once, in the notebook's cell tagged
  ``parameters``, and a full run passes no parameter except ``figures_dir`` and
  ``tables_dir`` (set from ``--out``) and what the user gives with ``-p NAME=VALUE``.
  An edit of the parameters cell is therefore what runs.
- ``quick`` holds only the overrides of the quick run; each name must be a parameter of
  the notebook (the runner and ``tests/test_notebooks.py`` check it).
- Every notebook's parameters cell defines ``figures_dir`` and ``tables_dir``.
- ``ranges`` holds the allowed values of the notebook's numeric parameters
  (:class:`Range`, one per name; a list parameter is checked element by element).  The
  runner checks every value it passes (quick overrides and ``-p``) against them before the
  kernel starts, so ``-p phi1_mm=1e300`` exits at once with a message naming the range;
  ``tests/test_hostile_runner.py`` checks that each name is a parameter of its notebook and
  that the defaults and quick overrides are inside.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.parameters import TABLE1

#: Repository root (the package is installed in editable mode from it).
REPO_ROOT = Path(__file__).resolve().parents[2]
NOTEBOOK_DIR = REPO_ROOT / "notebooks"

#: The calibration round's time (s; :mod:`vsibf.compendium.calibrate`) and its pool's
#: workers where the entries' ``est_minutes`` were measured: a fresh clone at 97f0b1e on
#: this 2-core AMD EPYC host (the README's Times paragraph), the geometric mean of the best
#: rounds ``reproduce --estimate`` timed right before (4.55 s) and right after (5.64 s) its
#: ``make reproduce``.  ``--estimate`` scales the expected times by it.
REFERENCE_ROUND_S = 5.07
REFERENCE_WORKERS = 2


@dataclass(frozen=True)
class Range:
    """Allowed values of one numeric notebook parameter: ``lo <= value <= hi`` (mm, s, ...).

    Attributes
    ----------
    lo, hi : float, optional
        Bounds (None: unbounded on that side).
    lo_open, hi_open : bool
        Exclude the bound itself (``lo_open=True`` with ``lo=0``: strictly positive).
    integer : bool
        The value must be an integer.
    unit : str
        Unit shown in the message (``mm``, ``s``, ``nm/s``, ...).
    why : str
        Where the range comes from, shown in the message.

    ``None`` (a notebook's "use the built-in default") is always allowed; a list is checked
    element by element.
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    unit: str = ""
    why: str = ""

    def describe(self) -> str:
        """The range as text, e.g. ``3 <= value <= 36 mm`` or ``integer >= 1``."""
        what = "integer" if self.integer else "value"
        parts = []
        if self.lo is not None:
            parts.append(f"{self.lo:g} {'<' if self.lo_open else '<='} ")
        parts.append(what)
        if self.hi is not None:
            parts.append(f" {'<' if self.hi_open else '<='} {self.hi:g}")
        text = "".join(parts) + (f" {self.unit}" if self.unit else "")
        return text + (f" ({self.why})" if self.why else "")

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not allowed (None if it is)."""
        if value is None:
            return None
        if isinstance(value, list | tuple):
            for i, v in enumerate(value):
                bad = self.problem(v)
                if bad:
                    return f"element [{i}]: {bad}"
            return None
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"{value!r} is not a number (allowed: {self.describe()})"
        if not math.isfinite(value):
            return f"{value!r} is not finite (allowed: {self.describe()})"
        if self.integer and float(value) != int(value):
            return f"{value!r} is not an integer (allowed: {self.describe()})"
        lo_bad = self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo)
        hi_bad = self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi)
        if lo_bad or hi_bad:
            return f"{value!r} is outside {self.describe()}"
        return None


def _r(lo=None, hi=None, unit="", *, lo_open=False, integer=False, why="") -> Range:
    return Range(lo=lo, hi=hi, lo_open=lo_open, integer=integer, unit=unit, why=why)


_LIM = TABLE1.limits
#: An aperture of the paper's machine (Table 1: phi_min to phi0), mm.
APERTURE_MM = _r(_LIM.phi_min_mm, _LIM.phi_max_mm, "mm", why="the Table 1 machine's aperture range")
#: A length on the part (a positive number of mm up to 10 m).
LENGTH_MM = _r(0, 1e4, "mm", lo_open=True)
#: A margin, pad or other length that may be zero, mm.
MARGIN_MM = _r(0, 1e4, "mm")
#: A height, nm.
HEIGHT_NM = _r(0, 1e5, "nm", lo_open=True)
#: A random seed (numpy's SeedSequence takes 0 to 2**32 - 1 here).
SEED = _r(0, 2**32 - 1, integer=True)
#: An iteration limit.
ITERATIONS = _r(1, 100_000, integer=True)
#: Worker processes (0: serial).
WORKERS = _r(0, 256, integer=True)
#: Cells per side of a square map (8 to 2,000: 4 million cells).
N_CELLS = _r(8, 2000, integer=True)
#: Empirical factor r of eq. 6 (0 < r <= 1).
R_FACTOR = _r(0, 1, lo_open=True)
#: A speed, mm/s.
SPEED_MM_S = _r(0, 1e5, "mm/s", lo_open=True)
#: An acceleration, mm/s^2.
ACCEL_MM_S2 = _r(0, 1e6, "mm/s^2", lo_open=True)
#: A peak etch rate, nm/s.
ETCH_NM_S = _r(0, 1e4, "nm/s", lo_open=True)
#: A map or line sampling step, mm (10 um to 10 mm: keeps grids and figures finite).
STEP_MM = _r(0.01, 10, "mm")
#: A pixel pitch of a measured map, mm (the readers' range, vsibf.maps.io.PIXEL_MM_RANGE).
PIXEL_MM = _r(1e-6, 1e4, "mm")
#: Layers (2n) of a programming.
LAYERS = _r(1, 64, integer=True)

_CASE_MAP = {
    "n_cells": N_CELLS,
    "length_mm": LENGTH_MM,
    "rms_nm": HEIGHT_NM,
    "pv_nm": HEIGHT_NM,
    "corr_length_mm": LENGTH_MM,
    "seed": SEED,
    "margin_mm": MARGIN_MM,
}


class _ReadOnly(Mapping):
    """A read-only mapping that pickles (a ``MappingProxyType`` does not): the runner
    sends entries to the child processes that run notebooks side by side."""

    def __init__(self, items: Mapping) -> None:
        self._items = dict(items)

    def __getitem__(self, key):
        return self._items[key]

    def __iter__(self):
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._items!r})"

    def __reduce__(self):
        return (type(self), (self._items,))


def _ranges(**kw: Range) -> Mapping[str, Range]:
    return _ReadOnly(kw)


@dataclass(frozen=True)
class FileParameter:
    """A notebook parameter that names an input file, checked before any kernel starts.

    A path given with ``-p`` that is relative is taken from the caller's current directory
    (the runner passes it on absolute); the notebook's own default is relative to the
    repository.  An empty string means no file.

    Attributes
    ----------
    suffixes : tuple of str
        File name endings accepted (lower case, with the dot).
    needs : dict
        Per suffix, groups of parameter names; of each group at least one must be set (not
        None), e.g. the height unit and the lateral unit of a format that carries neither.
    """

    suffixes: tuple[str, ...]
    needs: dict = field(default_factory=dict)


#: Formats of :func:`vsibf.maps.io.read_surface`; MATLAB and text carry no units: the heights'
#: unit and the lateral unit (or pixel) must be given, never guessed one from the other.
SURFACE_FILE = FileParameter(
    suffixes=(".dat", ".datx", ".mat", ".nc", ".txt", ".csv", ".asc"),
    needs={
        sfx: (("units",), ("lateral_units", "pixel_mm")) for sfx in (".mat", ".txt", ".csv", ".asc")
    },
)


@dataclass(frozen=True)
class NotebookEntry:
    """One notebook of the compendium (see the module docstring for the rules).

    Attributes
    ----------
    name : str
        Short name used by ``--only`` (the notebook file stem).
    description : str
        What it regenerates (shown by ``--list`` and in the report).
    outputs : tuple of str
        Files it must write, relative to the output root.
    quick : dict
        Parameter overrides for the quick run used by the tests (``--quick``).
    inputs : tuple of str
        Files written by earlier notebooks that this one reads, relative to the output root.
    est_minutes : float
        Full-run time measured on a 2-core AMD EPYC host (pinned kernels), minutes.
    pool : bool
        A full run keeps every core busy with a process pool: when notebooks run side by
        side (``reproduce --jobs``) it runs alone, since a second notebook beside it would
        only share its cores (quick runs are small: they pair like the others).
    optional : bool
        Hardware notebook: runs on the emulator unless its ``port`` is changed.
    ranges : mapping of str to Range
        Allowed values of numeric parameters, checked by the runner before the kernel starts.
    file_parameters : dict
        Parameters that name input files (:class:`FileParameter`), checked up front.
    """

    name: str
    description: str
    outputs: tuple[str, ...]
    quick: dict = field(default_factory=dict)
    inputs: tuple[str, ...] = ()
    est_minutes: float = 0.2
    pool: bool = False
    optional: bool = False
    ranges: Mapping[str, Range] = field(default_factory=dict)

    file_parameters: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for kind, paths in (("outputs", self.outputs), ("inputs", self.inputs)):
            for rel in paths:
                parts = Path(rel).parts
                if Path(rel).is_absolute() or ".." in parts or not parts:
                    raise ValueError(
                        f"notebook {self.name!r}: {kind} entry {rel!r} must be a path inside the "
                        "output root (relative, without '..')"
                    )

    @property
    def path(self) -> Path:
        """The notebook file, ``notebooks/<name>.ipynb``."""
        return NOTEBOOK_DIR / f"{self.name}.ipynb"


MANIFEST: tuple[NotebookEntry, ...] = (
    NotebookEntry(
        name="00_explore",
        description="Teaching: a hand-set aperture profile, its removal, track and motor limits "
        "(sliders in JupyterLab; the static figure here)",
        outputs=("figures/fig00_explore.png",),
        ranges=_ranges(
            n_controls=_r(2, 50, integer=True),
            v_scan_mm_s=SPEED_MM_S,
            phi2_mm=APERTURE_MM,
            r_etch_nm_s=ETCH_NM_S,
            control_phi1_mm=APERTURE_MM,
        ),
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="01_ibf_schematic",
        description="Fig. 1: IBF with the variable diaphragm (schematic)",
        outputs=("figures/fig01_ibf_diaphragm.png",),
        ranges=_ranges(phi1_mm=APERTURE_MM, phi2_mm=APERTURE_MM, phi0_mm=APERTURE_MM),
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="02_removal_function",
        description="Fig. 2: normalized Gaussian removal function, Phi1 = 18 mm, Phi2 = 36 mm",
        outputs=("figures/fig02_removal_function.png",),
        quick={"grid_step_mm": 2.0},
        ranges=_ranges(phi1_mm=APERTURE_MM, phi2_mm=APERTURE_MM, grid_step_mm=STEP_MM),
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="03_table1_parameters",
        description="Table 1: simulation parameters (from the objects the code uses)",
        outputs=(
            "paper_tables/table1_parameters.csv",
            "paper_tables/table1_parameters.md",
            "paper_tables/table1_parameters.tex",
        ),
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="04_spatiotemporal",
        description="Fig. 3: spatio-temporal view of conventional (RL dwell) and variable-spot "
        "1-D IBF, "
        "and their comparison",
        outputs=(
            "figures/fig03_spatiotemporal.png",
            "figures/fig03x_conventional_vs_variable_spot.png",
            "paper_tables/conventional_vs_variable_spot.csv",
            "paper_tables/conventional_vs_variable_spot.md",
            "paper_tables/conventional_vs_variable_spot.tex",
        ),
        quick={
            "pitch_mm": 1.0,
            "rl_iterations": 100,
            "vs_max_iter": 10,
            "sweep_n_accel": 4,
            "sweep_n_periods": 3,
        },
        ranges=_ranges(
            line_length_mm=LENGTH_MM,
            pitch_mm=STEP_MM,
            mean_removal_nm=HEIGHT_NM,
            amplitude_nm=_r(0, 1e5, "nm"),
            period_mm=LENGTH_MM,
            spot_fwhm_mm=LENGTH_MM,
            phi2_mm=APERTURE_MM,
            v_scan_mm_s=SPEED_MM_S,
            rl_iterations=ITERATIONS,
            vs_max_iter=ITERATIONS,
            stage_v_max_mm_s=SPEED_MM_S,
            stage_a_max_mm_s2=ACCEL_MM_S2,
            sweep_a_min_mm_s2=ACCEL_MM_S2,
            sweep_a_max_mm_s2=ACCEL_MM_S2,
            sweep_n_accel=_r(1, 200, integer=True),
            sweep_period_min_mm=LENGTH_MM,
            sweep_period_max_mm=LENGTH_MM,
            sweep_n_periods=_r(1, 200, integer=True),
        ),
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="05_trajectory_optimisation",
        description="Figs. 5, 6 and convergence: 1-D trajectory optimisation (Table 1), "
        "motor program, "
        "quality on several targets",
        outputs=(
            "figures/fig05_trajectory_iteration.png",
            "figures/fig05b_convergence.png",
            "figures/fig06_etching_time_calculation.png",
            "paper_tables/fig05_motor_program.csv",
            "paper_tables/fig05_motor_program.md",
            "paper_tables/fig05_motor_program.tex",
            "paper_tables/line_optimisation_quality.csv",
            "paper_tables/line_optimisation_quality.md",
            "paper_tables/line_optimisation_quality.tex",
            "paper_tables/line_optimisation_quality_gps.csv",
            "paper_tables/line_optimisation_quality_gps.md",
            "paper_tables/line_optimisation_quality_gps.tex",
        ),
        quick={"ds_mm": 2.0, "max_iter": 15},
        ranges=_ranges(
            length_mm=LENGTH_MM,
            ds_mm=STEP_MM,
            phi2_mm=APERTURE_MM,
            r=R_FACTOR,
            max_iter=ITERATIONS,
            shoulder_slope_ratio=_r(0, 100, lo_open=True),
        ),
        est_minutes=0.2,
    ),
    NotebookEntry(
        name="06_scan_path_programming",
        description="Figs 4 and 9: scan path programming (rastering, grouping, superposing) "
        "and its RMSD over W and 2n",
        outputs=(
            "figures/fig04_scan_path_programming.png",
            "figures/fig09_programming_rmsd.png",
            "paper_tables/fig09_programming_rmsd.csv",
            "paper_tables/fig09_programming_rmsd.md",
            "paper_tables/fig09_programming_rmsd.tex",
        ),
        quick={
            "n_cells": 32,
            "length_mm": 96.0,
            "corr_length_mm": 16.0,
            "widths_mm": [12.0, 24.0],
            "layers_list": [2, 4],
        },
        ranges=_ranges(
            **_CASE_MAP,
            fig4_width_mm=APERTURE_MM,
            fig4_layers=LAYERS,
            widths_mm=APERTURE_MM,
            layers_list=LAYERS,
        ),
        est_minutes=0.2,
    ),
    NotebookEntry(
        name="07_figuring_2d",
        description="Table 2 (three cases + improved rows, vs the paper), figs 7, 8, 10: "
        "2-D variable-spot figuring",
        outputs=(
            "paper_tables/table2_three_cases.csv",
            "paper_tables/table2_three_cases.md",
            "paper_tables/table2_three_cases.tex",
            "paper_tables/table2_vs_paper.csv",
            "paper_tables/table2_vs_paper.md",
            "paper_tables/table2_vs_paper.tex",
            "paper_tables/table2_details.csv",
            "paper_tables/table2_details.md",
            "paper_tables/table2_details.tex",
            "paper_tables/maps_case1.nc",
            "paper_tables/maps_case2.nc",
            "paper_tables/maps_case3.nc",
            "figures/fig07_error_maps.png",
            "figures/fig08_error_distribution.png",
            "figures/fig10_centre_margin.png",
        ),
        quick={
            "n_cells": 32,
            "length_mm": 96.0,
            "corr_length_mm": 16.0,
            "margin_mm": 15.0,
            "centre_size_mm": 72.0,
            "max_iter": 4,
        },
        ranges=_ranges(
            **_CASE_MAP,
            centre_size_mm=LENGTH_MM,
            max_iter=ITERATIONS,
            r=R_FACTOR,
            r_etch_nm_s=ETCH_NM_S,
            floor_safety=_r(0, 100, lo_open=True),
            regularization=_r(0, 1e3),
            workers=WORKERS,
        ),
        est_minutes=0.3,
    ),
    NotebookEntry(
        name="08_etch_rate_tuning",
        description="Fig. 11: fine tuning of the two programmings' maximum etch rates "
        "(grid and closed form)",
        outputs=(
            "paper_tables/etch_rate_tuning.csv",
            "paper_tables/etch_rate_tuning.nc",
            "paper_tables/etch_rate_optimum.csv",
            "paper_tables/etch_rate_optimum.md",
            "paper_tables/etch_rate_optimum.tex",
            "figures/fig11_etch_rate_tuning.png",
        ),
        inputs=("paper_tables/maps_case1.nc",),
        quick={"n_rates": 21},
        ranges=_ranges(pad_nm_s=_r(0, 100, "nm/s"), n_rates=_r(2, 10_001, integer=True)),
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="10_robustness",
        description="Table 2 over an ensemble of surfaces and correlation lengths: summary, "
        "consistency with the paper, error budget, process time, figs 13 and 14",
        outputs=(
            "paper_tables/table2_ensemble.csv",
            "paper_tables/table2_ensemble_summary.csv",
            "paper_tables/table2_ensemble_summary.md",
            "paper_tables/paper_consistency.csv",
            "paper_tables/paper_consistency.md",
            "paper_tables/paper_consistency.tex",
            "paper_tables/error_budget.csv",
            "paper_tables/error_budget.md",
            "paper_tables/error_budget.tex",
            "paper_tables/improved_vs_paper_method.csv",
            "paper_tables/improved_vs_paper_method.md",
            "paper_tables/improved_vs_paper_method.tex",
            "paper_tables/case3_margin_time.csv",
            "paper_tables/case3_margin_time.md",
            "paper_tables/case3_margin_time.tex",
            "figures/fig13_robustness.png",
            "figures/fig14_error_budget.png",
        ),
        quick={
            "seeds": [3, 7],
            "corr_lengths_mm": [16.0, 24.0],
            "reference_corr_length_mm": 16.0,
            "n_cells": 32,
            "length_mm": 96.0,
            "margin_mm": 15.0,
            "case3_margins_mm": [10.0, 15.0],
            "centre_size_mm": 72.0,
            "max_iter": 4,
        },
        ranges=_ranges(
            seeds=SEED,
            corr_lengths_mm=LENGTH_MM,
            reference_seed=SEED,
            reference_corr_length_mm=LENGTH_MM,
            n_cells=N_CELLS,
            length_mm=LENGTH_MM,
            margin_mm=MARGIN_MM,
            centre_size_mm=LENGTH_MM,
            max_iter=ITERATIONS,
            workers=WORKERS,
        ),
        est_minutes=8.9,
        pool=True,
    ),
    NotebookEntry(
        name="11_measured_surface",
        description="The engineer's notebook: the part planner on a real map and a round "
        "stand-in (NUDT 2025 device, 8 mm beam): every variable-spot candidate and the "
        "conventional raster (table, Pareto fig. 15b), the best plan's maps (fig. 15), "
        "before/after table, diaphragm programs, the lab job (G-code per line, stage path, "
        "manifest) and one line run on the (emulated) controller with its executed removal "
        "(fig. 15c)",
        outputs=(
            "figures/fig15_measured_surface.png",
            "figures/fig15b_plan_pareto.png",
            "paper_tables/measured_surface.csv",
            "paper_tables/measured_surface.md",
            "paper_tables/measured_surface.tex",
            "paper_tables/measured_surface_plan.csv",
            "paper_tables/measured_surface_plan.md",
            "paper_tables/measured_surface_plan.tex",
            "paper_tables/measured_surface_maps.nc",
            "paper_tables/measured_surface_programs.csv",
            "paper_tables/measured_surface_programs.md",
            "paper_tables/measured_surface_programs.tex",
            "paper_tables/measured_surface_moves.csv",
            "figures/fig15c_executed_line.png",
            "paper_tables/measured_surface_job.csv",
            "paper_tables/measured_surface_job.md",
            "paper_tables/measured_surface_job.tex",
            "paper_tables/measured_surface_executed.csv",
            "paper_tables/measured_surface_executed.md",
            "paper_tables/measured_surface_executed.tex",
        ),
        quick={
            "surface_file": "",
            "diameter_mm": 24.0,
            "field_mm": 28.0,
            "corr_length_mm": 8.0,
            "plan_layers": [2],
            "max_iter": 4,
        },
        ranges=_ranges(
            pixel_mm=PIXEL_MM,
            seed=SEED,
            diameter_mm=LENGTH_MM,
            field_mm=LENGTH_MM,
            synthetic_pixel_mm=STEP_MM,
            rms_nm=HEIGHT_NM,
            corr_length_mm=LENGTH_MM,
            phi_min_mm=_r(0, 1e3, "mm", lo_open=True),
            phi_max_mm=_r(0, 1e3, "mm", lo_open=True),
            full_range_s=_r(0, 1e4, "s", lo_open=True),
            phi0_mm=_r(0, 1e3, "mm", lo_open=True),
            r_etch_nm_s=ETCH_NM_S,
            stage_v_max_mm_s=_r(0, 1e4, "mm/s", lo_open=True),
            stage_a_max_mm_s2=_r(0, 1e5, "mm/s^2", lo_open=True),
            diaphragm_steps_per_mm=_r(0, 1e5, "steps/mm", lo_open=True),
            status_poll_s=_r(0, 1.0, "s", lo_open=True),
            max_process_time_min=_r(0, 1e6, "min", lo_open=True),
            plan_layers=LAYERS,
            max_iter=ITERATIONS,
            workers=WORKERS,
        ),
        est_minutes=0.9,
        pool=True,
        file_parameters={"surface_file": SURFACE_FILE},
    ),
    NotebookEntry(
        name="12_variable_vs_conventional",
        description="2-D head-to-head: variable spot vs conventional dwell-time figuring on the "
        "same maps, across stage dynamics (fig. 16)",
        outputs=(
            "paper_tables/vs_conventional_2d.csv",
            "paper_tables/vs_conventional_2d.md",
            "paper_tables/vs_conventional_2d.tex",
            "paper_tables/vs_conventional_2d_verdicts.csv",
            "paper_tables/vs_conventional_2d_verdicts.md",
            "paper_tables/vs_conventional_2d_verdicts.tex",
            "paper_tables/vs_conventional_2d_medians.csv",
            "paper_tables/vs_conventional_2d_medians.md",
            "paper_tables/vs_conventional_2d_medians.tex",
            "figures/fig16_vs_conventional.png",
        ),
        quick={
            "n_cells": 32,
            "length_mm": 96.0,
            "corr_length_mm": 16.0,
            "margin_mm": 15.0,
            "centre_size_mm": 72.0,
            "max_iter": 4,
            "round_part": False,
            "dwell_floors_s": [0.0],
            "seeds": [3],
            "power_law_seeds": [3],
        },
        ranges=_ranges(
            stages_v_max_mm_s=SPEED_MM_S,
            stages_a_max_mm_s2=ACCEL_MM_S2,
            dwell_floors_s=_r(0, 1e3, "s"),
            seeds=SEED,
            n_cells=N_CELLS,
            length_mm=LENGTH_MM,
            corr_length_mm=LENGTH_MM,
            margin_mm=MARGIN_MM,
            centre_size_mm=LENGTH_MM,
            max_iter=ITERATIONS,
            round_seed=SEED,
            round_width_mm=_r(0, 1e3, "mm", lo_open=True),
            round_phi0_mm=_r(0, 1e3, "mm", lo_open=True),
            workers=WORKERS,
        ),
        est_minutes=1.6,
        pool=True,
    ),
    NotebookEntry(
        name="13_claims_ledger",
        description="Claims ledger: every result and conclusion of the paper's sections 4-6, "
        "ours next to it, with a verdict from the ensemble",
        outputs=(
            "paper_tables/claims.csv",
            "paper_tables/claims.md",
            "paper_tables/claims.tex",
            "paper_tables/claims_by_surface.csv",
        ),
        inputs=(
            "paper_tables/table2_ensemble.csv",
            "paper_tables/case3_margin_time.csv",
            "paper_tables/fig09_programming_rmsd.csv",
            "paper_tables/line_optimisation_quality_gps.csv",
            "paper_tables/conventional_vs_variable_spot.csv",
            "paper_tables/vs_conventional_2d_verdicts.csv",
        ),
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="09_hardware_calibration",
        description="Fig. 12 + table: ISO 230-2 calibration traverse of the diaphragm motor "
        "(GRBL 1.1; emulator unless port is set)",
        outputs=(
            "figures/fig12_calibration.png",
            "paper_tables/calibration_iso230.csv",
            "paper_tables/calibration_iso230.md",
            "paper_tables/calibration_iso230.tex",
            "paper_tables/calibration_traverse.nc",
        ),
        quick={
            "targets_mm": [3.0, 10.5, 18.0, 25.5, 33.0],
            "dwell_s": 0.5,
            "dynamics_distance_mm": 13.0,
        },
        ranges=_ranges(
            seed=SEED,
            planted_gear=_r(0.5, 2.0),
            planted_backlash_mm=_r(0, 1, "mm"),
            gauge_noise_mm=_r(0, 1, "mm"),
            targets_mm=_r(0, 1e3, "mm"),
            repetitions=_r(1, 100, integer=True),
            overrun_mm=_r(0, 100, "mm"),
            dwell_s=_r(0, 3600, "s"),
            dynamics_distance_mm=_r(0, 1e3, "mm", lo_open=True),
            travel_mm=_r(0, 1e3, "mm"),
            status_poll_s=_r(0, 1.0, "s", lo_open=True),
        ),
        est_minutes=0.2,
        optional=True,
    ),
)


def entry(name: str) -> NotebookEntry:
    """The manifest entry called ``name`` (raises ``ValueError`` listing the names)."""
    for e in MANIFEST:
        if e.name == name:
            return e
    raise ValueError(f"no notebook named {name!r}; known: {[e.name for e in MANIFEST]}")
