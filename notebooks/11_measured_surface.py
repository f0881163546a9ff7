# ---
# jupyter:
#   jupytext:
#     cell_metadata_filter: tags,-all
#     notebook_metadata_filter: kernelspec,-jupytext.text_representation
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The engineer's notebook: plan a measured part on one's machine (figs 15, 15b)
#
# Point it at an interferometer map (Zygo `.dat`/`.datx`, MATLAB `.mat`, netCDF or text,
# read by `vsibf.maps.io.read_surface`: heights in nm, NaN outside the clear aperture, CA)
# and a machine (the diaphragm's range and speed, the beam's `phi0_mm` and peak rate, the
# stage). The part planner (`vsibf.judge.plan_part`) searches the variable-spot cases
# (removal width `W` from the beam's size down, `2n`, crossing, belt or deconvolution
# programming), prunes what cannot win, runs the rest and adds the conventional raster with
# the same beam and the machine's stage. Every residual is on the CA after piston/tilt
# removal; every length of the pipeline derives from the machine, the case and the part
# (issue 18). Outputs: the plan table `measured_surface_plan.csv` (both processes, every
# candidate, the Pareto front), fig. 15b (CA RMS vs process time), and for each part's
# best variable-spot plan the before/after table, fig. 15 (maps) and the diaphragm programs
# (the first part's).
#
# Default parts: the real Zygo map in `../shared/data/zygo_strip.datx` (a 259 x 33 mm
# strip at 1 mm; a relative default resolves against the repository root) and a 50 mm
# round stand-in (a random surface on a disc with an alignment tilt, written as a MATLAB
# file under `build/` and read back like a user's file). Default machine: the NUDT 2025
# device (1-20 mm, full range in 0.45 s) with an 8 mm beam. On one's own file:
# `python -m vsibf reproduce --only 11_measured_surface -p surface_file=part.datx` (a
# relative path is taken from where the command runs; `-p pixel_mm=...` or
# `-p lateral_units=...` when the file carries no lateral calibration: the lateral unit is
# never guessed from the height unit).

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
# The measured map: "" = the stand-in only; else a file read by read_surface with these
# names and units (None: not passed).
surface_file = "../shared/data/zygo_strip.datx"
z_name = None
x_name = None
y_name = None
units = None
lateral_units = None
pixel_mm = None
# The 50 mm round stand-in (False: none).
standin = True
seed = 3
diameter_mm = 50.0
field_mm = 56.0
synthetic_pixel_mm = 1.0
rms_nm = 5.0
corr_length_mm = 12.0
synthetic_piston_nm = 20.0
synthetic_tilt_x1_urad = 0.3
synthetic_tilt_x2_urad = -0.1
# The machine: aperture range (mm), full-range time (s), the beam's phi0 (mm), peak rate
# (nm/s at phi0), the stage's limits (mm/s, mm/s^2).
phi_min_mm = 1.0
phi_max_mm = 20.0
full_range_s = 0.45
# The diaphragm's gear (steps per mm of aperture). GRBL 1.1h steps at most 30 kHz: the
# NUDT device's full range in 0.45 s (63 mm/s) needs at most 473 steps/mm.
diaphragm_steps_per_mm = 400.0
phi0_mm = 8.0
r_etch_nm_s = 1.0
stage_v_max_mm_s = 20.0
stage_a_max_mm_s2 = 2.0
# The planner: longest acceptable process time (min; None: no cap), the 2n searched, and
# the pruning ("best": only what can still be the best runs, under 10 min on 2 cores;
# "pareto": also every plan that may be faster, so the whole front of fig. 15b).
max_process_time_min = None
plan_layers = [2]
prune = "best"
max_iter = 240
workers = 0
# The lab job of the first part's best plan (G-code per line, stage path, manifest) goes to
# build/lab_job/; one line of it is run on this controller ("emulator": the emulated GRBL
# 1.1h, emulator://?seed=1; any emulator:// URL; a serial port such as "/dev/ttyUSB0" for a
# real board, whose settings must already be the job's) and its executed removal set beside
# the planned one.
motor_url = "emulator"
executed_line = None  # 0-based in machining order; None: the line with the most moves
status_poll_s = 0.5

# %%
from pathlib import Path

import pandas as pd
from IPython.display import display

import vsibf
from vsibf.core import Machine, full_range_time_s, limits_full_range_in, write_netcdf, write_table
from vsibf.figures import save_figure
from vsibf.figures.measured import (
    fig15_measured_surface,
    fig15b_plan_pareto,
    fig15c_executed_line,
)
from vsibf.hardware import GrblMotor, busiest_line, lab_job, run_job_line, write_lab_job
from vsibf.judge import plan_part
from vsibf.maps import read_surface, write_mat_surface
from vsibf.pipeline import (
    default_executor,
    measured_maps,
    measured_table,
    moves_table,
    programs_table,
    synthetic_measured_map,
)

machine = Machine(
    diaphragm=limits_full_range_in(
        full_range_s, phi_min_mm, phi_max_mm, mm_per_step=1.0 / diaphragm_steps_per_mm
    ),
    phi0_mm=phi0_mm,
    peak_rate_nm_s=r_etch_nm_s,
    stage_v_max_mm_s=stage_v_max_mm_s,
    stage_a_max_mm_s2=stage_a_max_mm_s2,
)
build_dir = Path(tables_dir).parent / "build"
parts = []
path = Path(surface_file) if surface_file else None
if path is not None and not path.is_absolute():
    # The default (the runner passes a user's path absolute): against the repository root.
    path = Path(vsibf.__file__).resolve().parents[1] / path
    if not path.is_file():
        print(f"{surface_file} is not in this checkout (looked at {path}): stand-in only")
        path = None
if path is not None:
    kw = dict(z=z_name, x=x_name, y=y_name, units=units)
    kw.update(lateral_units=lateral_units, pixel_mm=pixel_mm)
    parts.append((path.name, read_surface(path, **{k: v for k, v in kw.items() if v is not None})))
if standin:
    z = synthetic_measured_map(
        seed,
        diameter_mm=diameter_mm,
        field_mm=field_mm,
        pixel_mm=synthetic_pixel_mm,
        rms_nm=rms_nm,
        corr_length_mm=corr_length_mm,
        piston_nm=synthetic_piston_nm,
        tilt_x1_urad=synthetic_tilt_x1_urad,
        tilt_x2_urad=synthetic_tilt_x2_urad,
    )
    mat = build_dir / f"measured_surface_seed{seed}.mat"
    parts.append(
        (f"stand-in {diameter_mm:g} mm disc", read_surface(mat, **write_mat_surface(mat, z)))
    )
if not parts:
    raise ValueError("nothing to plan: give surface_file or set standin = True")
print(
    f"machine: {phi_min_mm:g}-{phi_max_mm:g} mm, full range in "
    f"{full_range_time_s(machine.diaphragm):.3f} s, phi0 = {phi0_mm:g} mm, peak rate "
    f"{r_etch_nm_s:g} nm/s, stage {stage_v_max_mm_s:g} mm/s, {stage_a_max_mm_s2:g} mm/s^2"
)
executor = default_executor(workers or None)
try:
    plans = [
        plan_part(
            z,
            machine,
            max_process_time_min=max_process_time_min,
            executor=executor,
            layers=plan_layers,
            max_iter=max_iter,
            prune=prune,
            log=print,
        )
        for _, z in parts
    ]
finally:
    executor.shutdown()

# %% [markdown]
# ## The plan: every candidate of both processes (CA RMS/PV, centre RMS in nm, time in min)

# %%
rows = []
for (label, _), plan in zip(parts, plans):
    t = plan.table.copy()
    t.insert(0, "surface", label)
    t.insert(1, "initial_rms_ca_nm", plan.initial["rms_ca_nm"])
    t.insert(2, "initial_rms_centre_nm", plan.initial["rms_centre_nm"])
    rows.append(t)
plan_table = pd.concat(rows, ignore_index=True)
write_table(
    plan_table,
    "measured_surface_plan",
    tables_dir,
    float_decimals=3,
    caption="Part planner: every candidate of both processes on each part (CA RMS/PV and "
    "centre RMS after figuring, nm; process time, min; pruned rows have no residual)",
)
display(plan_table)
for (label, _), plan in zip(parts, plans):
    b = plan.best.metrics() if plan.best is not None else None
    if b is not None:
        print(
            f"{label}: best variable spot {plan.best.spec.name}: CA RMS "
            f"{b['rms_whole_nm'] / plan.initial['rms_ca_nm']:.3f} x initial, centre "
            f"{b['rms_centre_nm'] / plan.initial['rms_centre_nm']:.3f} x initial"
        )
fig = fig15b_plan_pareto(plans[0].table, plans[0].initial, parts[0][0])
save_figure(fig, "fig15b_plan_pareto", figures_dir)

# %% [markdown]
# ## Each part's best variable-spot plan, before and after (RMS/PV in nm, times in min)

# %%
best = [(label, z, plan.best) for (label, z), plan in zip(parts, plans) if plan.best is not None]
table = measured_table(
    [b for _, _, b in best],
    [z for _, z, _ in best],
    step_speed_mm_s=stage_v_max_mm_s,
    step_accel_mm_s2=stage_a_max_mm_s2,
)
table["case"] = [f"{label}: {b.spec.name}" for label, _, b in best]
write_table(
    table,
    "measured_surface",
    tables_dir,
    float_decimals=3,
    caption="Measured parts, best variable-spot plan: CA RMS/PV (nm) as measured, to figure "
    "(after piston/tilt removal) and predicted residual; piston (nm) and tilt (urad) "
    "removed; scan and process time (min)",
)
display(table)

# %% [markdown]
# ## Fig. 15: initial, predicted removal and residual on the clear aperture (first part)

# %%
label, _, first = best[0]
maps = measured_maps(first)
write_netcdf(maps, Path(tables_dir) / "measured_surface_maps.nc")
fig = fig15_measured_surface(
    maps,
    f"{label}: {first.spec.name}\n"
    f"machine: phi {phi_min_mm:g}-{phi_max_mm:g} mm, phi0 = {phi0_mm:g} mm",
)
save_figure(fig, "fig15_measured_surface", figures_dir)

# %% [markdown]
# ## The diaphragm programs of the first part's best plan: one row per line, every move

# %%
programs = programs_table(first)
write_table(
    programs,
    "measured_surface_programs",
    tables_dir,
    float_decimals=4,
    caption="Diaphragm programs per line (mm, mm/s, s; moves = trapezoids of the motor program)",
)
write_table(moves_table(first), "measured_surface_moves", tables_dir, formats=("csv",))
display(programs.head())

# %% [markdown]
# ## The lab job of the first part's best plan: G-code per line, stage path, manifest
#
# Every line's diaphragm program as GRBL 1.1h G-code (`$1/$100/$110/$120` from the machine,
# checked before anything is written; moves slower than the firmware's 30.52 steps/s run as
# bursts and dwells), the stage's scan and line changes on the same clock, and the manifest
# (`vsibf.hardware.job`). Files: `build/lab_job/<part>/line_NNNN.nc`, `lines.csv`,
# `manifest.json`; the manifest as a table: `measured_surface_job.csv`.

# %%
executor = default_executor(workers or None)  # the lines' G-code compiled side by side
try:
    job = lab_job(
        first,
        step_speed_mm_s=stage_v_max_mm_s,
        step_accel_mm_s2=stage_a_max_mm_s2,
        machine_name=f"{phi_min_mm:g}-{phi_max_mm:g} mm in {full_range_s:g} s, phi0 {phi0_mm:g} mm",
        executor=executor,
    )
finally:
    executor.shutdown()
slug = "".join(ch if ch.isalnum() else "_" for ch in label).strip("_")
manifest = write_lab_job(job, build_dir / "lab_job" / slug)
n_gcode = sum(len(ln.gcode) for ln in job.lines)
setup = ", ".join(job.settings.lines())
print(f"{len(job.lines)} lines, {n_gcode} G-code lines, process {job.process_s / 60:.1f} min")
print(f"GRBL settings {setup}; manifest {manifest}")
write_table(
    job.table(),
    "measured_surface_job",
    tables_dir,
    float_decimals=4,
    caption="Lab job of the best plan: per line in machining order its G-code file, stage "
    "start/end (mm, workpiece frame), scan speed (mm/s) and time (s), start/end aperture "
    "(mm), motor moves, G-code lines, program duration (s) and the line change before it (s)",
)

# %% [markdown]
# ## Close the loop: one line as the controller executed it
#
# The line runs on `motor_url` from its start aperture; the driver's status log gives the
# executed aperture, and the paper's eq. 4 gives the etching time (and removal) of the
# executed and of the planned aperture on the same beam path
# (`vsibf.hardware.run_job_line`).

# %%
k = busiest_line(job) if executed_line is None else int(executed_line)
url = "emulator://?seed=1" if motor_url == "emulator" else motor_url
emulated = url.startswith("emulator://")
with GrblMotor(url, poll_interval_s=0.25) as motor:
    executed = run_job_line(job, first, k, motor, configure=emulated, poll_interval_s=status_poll_s)
row = {"surface": label, "controller": "emulated GRBL 1.1h" if emulated else url,
       **executed.summary(), "program_s": job.lines[k].program_s}  # fmt: skip
write_table(
    pd.DataFrame([row]),
    "measured_surface_executed",
    tables_dir,
    float_decimals=4,
    caption="One line of the best plan as executed: aperture deviation from the plan (mm, "
    "RMS and max over the status log), last step against the plan's end (s), and the "
    "removal the executed aperture gives against the planned (nm)",
)
display(pd.DataFrame([row]))
fig = fig15c_executed_line(executed, f"{label}: line {k + 1} of {len(job.lines)}")
save_figure(fig, "fig15c_executed_line", figures_dir)
