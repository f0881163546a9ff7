"""The compendium's manifest: every notebook, in run order, with what it reads and writes.

The runner (:mod:`vsibf.compendium.reproduce`, ``python -m vsibf reproduce``) executes the
entries in this order.  An entry is a :class:`NotebookEntry`::

    NotebookEntry(
        name="08_etch_rate_tuning",              # notebooks/<name>.ipynb (+ its .py pair)
        description="Fig. 11: ...",              # shown by --list and in the report
        outputs=("figures/fig11_etch_rate_tuning.png", "paper_tables/etch_rate_optimum.csv"),
        inputs=("paper_tables/maps_case1.nc",),  # files an earlier entry writes
        quick={"n_rates": 21},                   # overrides for --quick (the tests)
        est_minutes=0.2,                         # full-run time on 2 cores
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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

#: Repository root (the package is installed in editable mode from it).
REPO_ROOT = Path(__file__).resolve().parents[2]
NOTEBOOK_DIR = REPO_ROOT / "notebooks"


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
        Typical full-run time on the reference machine (2 cores), minutes.
    optional : bool
        Hardware notebook: runs on the emulator unless its ``port`` is changed.
    """

    name: str
    description: str
    outputs: tuple[str, ...]
    quick: dict = field(default_factory=dict)
    inputs: tuple[str, ...] = ()
    est_minutes: float = 0.2
    optional: bool = False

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
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="01_ibf_schematic",
        description="Fig. 1: IBF with the variable diaphragm (schematic)",
        outputs=("figures/fig01_ibf_diaphragm.png",),
        est_minutes=0.1,
    ),
    NotebookEntry(
        name="02_removal_function",
        description="Fig. 2: normalized Gaussian removal function, Phi1 = 18 mm, Phi2 = 36 mm",
        outputs=("figures/fig02_removal_function.png",),
        quick={"grid_step_mm": 2.0},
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
        est_minutes=0.25,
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
        est_minutes=0.1,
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
        est_minutes=0.2,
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
        est_minutes=7.0,
    ),
    NotebookEntry(
        name="11_measured_surface",
        description="Fig. 15 + tables: a measured (or stand-in) round part figured end to end "
        "on its clear aperture: piston/tilt, machine scaled to the part (NUDT 2025 device, "
        "8 mm beam), CA RMS/PV before and after, process time, diaphragm programs",
        outputs=(
            "figures/fig15_measured_surface.png",
            "paper_tables/measured_surface.csv",
            "paper_tables/measured_surface.md",
            "paper_tables/measured_surface.tex",
            "paper_tables/measured_surface_maps.nc",
            "paper_tables/measured_surface_programs.csv",
            "paper_tables/measured_surface_programs.md",
            "paper_tables/measured_surface_programs.tex",
            "paper_tables/measured_surface_moves.csv",
        ),
        quick={
            "seeds": [3],
            "diameter_mm": 24.0,
            "field_mm": 28.0,
            "synthetic_pixel_mm": 1.0,
            "corr_length_mm": 8.0,
            "max_iter": 4,
        },
        est_minutes=0.1,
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
        est_minutes=0.8,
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
