"""Captions of every figure: what ours shows, and for the paper's figures 1-11 its caption.

The report (:mod:`vsibf.compendium.report`) puts each figure in a ``<figure>`` whose caption
is built from this data: :attr:`FigureCaption.what` (what our figure shows), the paper's
caption and numbers (typed from the paper, Wu, Qiu, Fu, "Variable-spot ion beam figuring";
reference text, never an input of a computation), and our numbers, read at report time
from the run's tables (:attr:`FigureCaption.table`) and claims ledger
(:attr:`FigureCaption.claims`), so the caption always matches the run it sits in.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class FigureCaption:
    """The caption of one figure.

    Attributes
    ----------
    stem : str
        File stem, e.g. ``"fig07_error_maps"``.
    what : str
        What our figure shows (one or two sentences).
    paper_figure : int or None
        The paper's figure number it reproduces (1-11), else None.
    paper_caption : str
        The paper's caption, verbatim but for LaTeX markup ("" if none).
    paper_numbers : str
        The numbers the paper's text gives for this figure ("" if none), with units.
    claims : tuple of str
        Claim ids of ``paper_tables/claims.csv`` whose paper/ours/verdict go beside it.
    table : str or None
        A run table (``paper_tables/NAME.csv``) holding our key numbers for the figure.
    where : dict
        Rows of ``table`` to show: column -> value (all must match; empty: every row).
    columns : tuple of str
        Columns of ``table`` to show (empty: all).
    """

    stem: str
    what: str
    paper_figure: int | None = None
    paper_caption: str = ""
    paper_numbers: str = ""
    claims: tuple[str, ...] = ()
    table: str | None = None
    where: dict[str, str] = field(default_factory=dict)
    columns: tuple[str, ...] = ()


_T2 = ("case", "quantity", "ours", "paper", "ratio")

#: One caption per figure the notebooks save, keyed by file stem.
CAPTIONS: dict[str, FigureCaption] = {
    c.stem: c
    for c in (
        FigureCaption(
            "fig00_explore",
            "The teaching notebook's static view: the variable-spot removal function for a "
            "range of diaphragm widths, the etching-time profile along one line and the "
            "removal it builds up.",
        ),
        FigureCaption(
            "fig01_ibf_diaphragm",
            "Schematic of IBF with the variable diaphragm: two pairs of shutters in front of "
            "the ion source, one pair moving (gap Phi1) while the line is scanned.",
            1,
            "IBF with the variable diaphragm. Note that S11(S21) and S12(S22) is a pair of "
            "shutters, which is driven by a single linear motor.",
        ),
        FigureCaption(
            "fig02_removal_function",
            "Our normalised Gaussian removal function of the rectangular aperture Phi1 x Phi2, "
            "with its FWHMs along x1 and x2.",
            2,
            "Normalized Gaussian removal function. The rectangle with two sides of lengths of "
            "Phi1 and Phi2 on the right indicates the diaphragm aperture, where Phi1 is 18 mm "
            "and Phi2 is 36 mm.",
            "Phi1 = 18 mm, Phi2 = 36 mm (FWHMs of the removal function along x1, x2).",
        ),
        FigureCaption(
            "fig03_spatiotemporal",
            "Spatio-temporal view of one line: target removal (solid) and the removal our "
            "conventional (a) and variable-spot (b) processes compute (dotted).",
            3,
            "Spatio-temporal visualization of (a) the conventional IBF process (b) and the "
            "variable-spot IBF process. The sinusoidal solid curves indicate the target "
            "material removals and the dotted curves are the calculated results.",
        ),
        FigureCaption(
            "fig03x_conventional_vs_variable_spot",
            "Ours only (not in the paper): fig. 3's target figured by conventional dwell-time "
            "IBF within a 20 mm/s, 2 mm/s^2 stage and by variable spot; residual RMS and time.",
            claims=("C33",),
            table="paper_tables/conventional_vs_variable_spot.csv",
            columns=("process", "residual_rms_nm", "process_time_s"),
        ),
        FigureCaption(
            "fig04_scan_path_programming",
            "Scan-path programming of the desired surface: rastering into belts, grouping "
            "into layers and superposing into the programmed surface map.",
            4,
            "Illustration of scan-path programming. There are three processing steps, i.e., "
            "rastering, grouping, and superposing, from the desired surface map to the "
            "programmed surface map.",
        ),
        FigureCaption(
            "fig05_trajectory_iteration",
            "One trajectory optimisation: (a) the target etching-time spline cut into "
            "S-curves at its stationary points, (b) the motor's trapezoidal profile inside "
            "its limits (dotted), (c) the optimised etching time against the target.",
            5,
            "The processing results of an iteration in trajectory optimization, including (a) "
            "the target etching time spline, (b) the motion profile, and (c) the optimized "
            "etching time curve. First, the target spline is divided into 5 S-curves, then "
            "the trapezoidal velocity profile is adjusted within the feasible regions (marked "
            "by the dotted lines), and finally, an optimized etching time curve is obtained "
            "by performing the conversions shown in Figure 6.",
            "5 S-curves; every velocity and acceleration within the feasible region.",
            claims=("C30",),
            table="paper_tables/line_optimisation_quality_gps.csv",
            where={"target": "fig5_demo"},
            columns=("target", "s_curves", "rmsd_s", "rmsd_pct_of_range", "iterations"),
        ),
        FigureCaption(
            "fig05b_convergence",
            "Ours only: the objective (RMSD of the etching time, s) against pattern-search "
            "iterations for the lines of fig. 5.",
        ),
        FigureCaption(
            "fig06_etching_time_calculation",
            "How the etching time is computed: (a) the scan track mapped through the "
            "variable-spot removal functions, (b) the etching-time profiles interpolated on "
            "the grid, integrated into the optimised etching time.",
            6,
            "Calculation of optimized etching times. (a) Mapping the scanning track by "
            "normalized variable-spot removal functions and (b) obtaining etching time "
            "profiles by grid-based interpolation are two basic steps for calculating the "
            "optimized etching times, which are integrals of the etching time profiles.",
        ),
        FigureCaption(
            "fig07_error_maps",
            "Case 1 on the paper's surface recipe (seed 3): (a) desired, (b) programmed "
            "(crossed), (c) predicted surface maps and (d) the error map, nm; panel titles "
            "give RMS and PV.",
            7,
            "(a) The desired surface map, (b) the programmed surface map, (c) the predicted "
            "surface map, and (d) the error map. Note that the programmed surface map is a "
            "crossing result and the error map presents etch-depth differences between the "
            "desired surface map and the predicted surface map.",
            "Desired map: PV 60 nm, RMS 12.9 nm; after one run: PV about 11.5 nm, RMS about "
            "0.9 nm; centre 240 x 240 mm: PV about 4.9 nm, RMS about 0.7 nm.",
            claims=("C01", "C02", "C03", "C04"),
            table="paper_tables/table2_vs_paper.csv",
            where={"case": "case 1"},
            columns=_T2,
        ),
        FigureCaption(
            "fig08_error_distribution",
            "Distribution of the error (desired minus predicted etch depth, nm) of fig. 7, "
            "with our RMS and the paper's drawn as lines.",
            8,
            "Distribution of etch-depth differences of the desired surface map and the "
            "predicted surface map.",
            "PV about 11.5 nm, RMS about 0.9 nm (whole area).",
            claims=("C01", "C02"),
            table="paper_tables/table2_vs_paper.csv",
            where={"case": "case 1"},
            columns=_T2,
        ),
        FigureCaption(
            "fig09_programming_rmsd",
            "RMSD between the desired and the programmed surface map against the removal "
            "function's width W for 2n = 2 ... 8 layers, (a) single and (b) crossed "
            "programming; the paper's three cases marked.",
            9,
            "The variation of RMSD with the width of removal function and the number of "
            "layers. Note that the RMSD crossed refers to the RMSD of the target and the "
            "crossing result of two times of scan-path programming.",
            "RMSD decreases as W narrows and 2n increases.",
            claims=("C27",),
            table="paper_tables/fig09_programming_rmsd.csv",
            where={"width_mm": "24.0000"},
        ),
        FigureCaption(
            "fig10_centre_margin",
            "Case 2's error map split into (a) the centre 240 x 240 mm and (b) the margin, "
            "with our RMS/PV and the paper's in each panel.",
            10,
            "(a) Centering area and (b) margin area of the error map in case #2.",
            "Case 2: centre RMS/PV 0.40/2.78 nm, margin RMS/PV 1.10/9.17 nm; the margin is "
            "rougher than the centre.",
            claims=("C09", "C10", "C11", "C12", "C26"),
            table="paper_tables/table2_vs_paper.csv",
            where={"case": "case 2"},
            columns=_T2,
        ),
        FigureCaption(
            "fig11_etch_rate_tuning",
            "RMSD of the residual (nm) over the two maximum etch rates r1, r2 (nm/s) of the "
            "two programmings; our optimum and the paper's (1.6, 1.3) nm/s and its valley "
            "r1 + r2 = 2.9 nm/s drawn.",
            11,
            "Fine tuning of maximum etch rates. The programming #1 and #2 indicate the first "
            "and the second programmed scan path.",
            "Lowlands along r1 + r2 = 2.9; best point (1.6, 1.3) nm/s with RMSD about 0.9 nm.",
            claims=("C28", "C29"),
            table="paper_tables/etch_rate_optimum.csv",
        ),
        FigureCaption(
            "fig12_calibration",
            "Ours only: calibration of the diaphragm's motor (ISO 230-2 style), commanded "
            "against measured travel (µm) and the fitted gear ratio.",
            table="paper_tables/calibration_iso230.csv",
            columns=("quantity", "value", "unit", "nominal"),
        ),
        FigureCaption(
            "fig13_robustness",
            "Ours only: Table 2's RMS over the ensemble of surfaces (notebook 10's seeds at "
            "each correlation length, one row per surface family: Gaussian-correlated as in "
            "the paper, then power-law) against the paper's values.",
            claims=("C23", "C25"),
        ),
        FigureCaption(
            "fig14_error_budget",
            "Ours only: centre RMS (nm) split into programming and dynamics parts for each "
            "case; the stack total is their root-sum-square budget.",
            table="paper_tables/error_budget.csv",
            where={"surfaces": "seed 3, cl 50 mm"},
        ),
        FigureCaption(
            "fig15_measured_surface",
            "Ours only: the pipeline on measured-style surfaces inside a clear aperture: "
            "measured, initial and residual maps.",
            table="paper_tables/measured_surface.csv",
            columns=("case", "rms_initial_nm", "rms_residual_nm", "pv_residual_nm"),
        ),
        FigureCaption(
            "fig15b_plan_pareto",
            "Ours only: the part planner's candidates on the measured strip, CA RMS after "
            "figuring (nm) against process time (min), variable spot and conventional.",
            table="paper_tables/measured_surface_plan.csv",
            where={"status": "run"},
            columns=(
                "surface",
                "process",
                "width_mm",
                "crossed",
                "method",
                "rms_ca_nm",
                "process_time_min",
                "pareto",
            ),  # fmt: skip
        ),
        FigureCaption(
            "fig15c_executed_line",
            "Ours only: one line of the best plan run by the controller (emulated GRBL 1.1h by "
            "default): planned and executed aperture, and the removal each gives.",
            table="paper_tables/measured_surface_executed.csv",
        ),
        FigureCaption(
            "fig16_vs_conventional",
            "Ours only: variable spot against conventional dwell-time IBF in 2-D on the same "
            "maps, residual RMS (nm) against process time for three stages.",
            claims=("C32",),
            table="paper_tables/vs_conventional_2d_verdicts.csv",
            columns=("surface", "stage_v_max_mm_s", "rms_ratio", "time_ratio", "winner"),
        ),
    )
}


def caption_for(stem: str) -> FigureCaption:
    """The caption of figure ``stem`` (a generic one naming the file if none is recorded)."""
    return CAPTIONS.get(stem, FigureCaption(stem, f"Figure {stem}."))


__all__ = ["CAPTIONS", "FigureCaption", "caption_for"]
