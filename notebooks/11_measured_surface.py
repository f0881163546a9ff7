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
# # Figuring a measured part: a round mirror, an 8 mm beam, a fast diaphragm (fig. 15)
#
# An interferometer map (Zygo `.dat`/`.datx`, MATLAB `.mat`, netCDF or text, read by
# `vsibf.maps.io.read_surface`: heights in nm, NaN outside the clear aperture) is figured end
# to end: optional piston/tilt removal (a shop aligns tilt away), the desired depth
# (the map less its minimum on the clear aperture, CA), its Gerchberg extension past the
# CA so the beam's tail past the edge is planned, the scan path programming, one 1-D
# diaphragm trajectory per line and the 2-D prediction. Every number is on the CA only:
# RMS (about the mean) and PV of the map as measured, of the map to figure and of the
# predicted residual, over the whole CA, its centre (the CA eroded by `centre_margin_mm`)
# and its margin, with the scan time and the process time (scan plus line changes,
# `vsibf.pipeline.process`).
#
# The machine is a parameter: the aperture range, the time the diaphragm takes over its
# full range (`vsibf.core.machines.limits_full_range_in`: a symmetric trapezoid, a third of
# the move in each phase) and the peak etch rate at the beam's largest aperture
# `phi0_mm`. Default: the NUDT 2025 device (1-20 mm, full range in 0.45 s) with an
# 8 mm beam (`phi0_mm = 8`, `W = 8 mm`) on a 50 mm round mirror.
#
# Without `surface_file` the notebook writes its own stand-in maps (a 5 nm RMS random
# surface with a 12 mm correlation length on the disc, plus an alignment tilt) as
# MATLAB files under `build/` and reads them back through `read_surface`, one per seed
# of `seeds` (the table has one row per map; the figure, maps and programs are the
# first map's). On one's own file: `python -m vsibf reproduce --only 11_measured_surface
# -p surface_file=part.datx` (or `-p surface_file=map.mat -p z_name=Zca -p x_name=Xca
# -p y_name=Yca -p units=m`).

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
# The measured map: None = stand-in maps written to build/ (see below); else a file
# read by vsibf.maps.io.read_surface with these names and units (None: not passed).
surface_file = None
z_name = None
x_name = None
y_name = None
units = None
lateral_units = None
pixel_mm = None
remove_piston_tilt = True
# Stand-in maps (surface_file = None): one per seed, a disc in a square field.
seeds = [3, 5, 7]
diameter_mm = 50.0
field_mm = 56.0
synthetic_pixel_mm = 0.5
rms_nm = 5.0
corr_length_mm = 12.0
synthetic_piston_nm = 20.0
synthetic_tilt_x1_urad = 0.3
synthetic_tilt_x2_urad = -0.1
# The machine: aperture range (mm), full-range time (s), the beam's phi0 (mm), peak rate.
phi_min_mm = 1.0
phi_max_mm = 20.0
full_range_s = 0.45
phi0_mm = 8.0
r_etch_nm_s = 1.0
# The case: W = phi2 (mm), 2n, crossing, scan margin and grid pad past the CA (mm),
# centre of the metrics = CA eroded by centre_margin_mm (None: 0.1 x the CA's extent).
width_mm = 8.0
layers = 2
crossed = True
margin_mm = 8.0
pad_mm = 8.0
centre_margin_mm = None
extension = "gerchberg"
r = 0.9
max_iter = 240
workers = 0

# %%
from pathlib import Path

from IPython.display import display

from vsibf.core import full_range_time_s, limits_full_range_in, write_netcdf, write_table
from vsibf.figures import save_figure
from vsibf.figures.measured import fig15_measured_surface
from vsibf.maps import read_surface, write_mat_surface
from vsibf.pipeline import case as f2
from vsibf.pipeline import (
    measured_maps,
    measured_table,
    moves_table,
    programs_table,
    synthetic_measured_map,
)

limits = limits_full_range_in(full_range_s, phi_min_mm, phi_max_mm)
settings = f2.FiguringSettings(
    limits=limits,
    phi0_mm=phi0_mm,
    r=r,
    max_iter=max_iter,
    r_etch_nm_s=r_etch_nm_s,
    remove_piston_tilt=remove_piston_tilt,
    extension=extension,
    pad_mm=pad_mm,
    centre_margin_mm=centre_margin_mm,
)
build_dir = Path(tables_dir).parent / "build"
if surface_file is None:
    # Stand-in measurements: written as MATLAB files, read back like any user's file.
    files, read_kw = [], []
    for seed in seeds:
        part = synthetic_measured_map(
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
        path = build_dir / f"measured_surface_seed{seed}.mat"
        read_kw.append(write_mat_surface(path, part))
        files.append(path)
    labels = [f"synthetic seed {s}" for s in seeds]
else:
    files = [Path(surface_file)]
    read_kw = [
        {
            k: v
            for k, v in dict(
                z=z_name,
                x=x_name,
                y=y_name,
                units=units,
                lateral_units=lateral_units,
                pixel_mm=pixel_mm,
            ).items()
            if v is not None
        }
    ]
    labels = [Path(surface_file).name]
surfaces = [read_surface(p, **kw) for p, kw in zip(files, read_kw)]
specs = [
    f2.CaseSpec(label, layers, width_mm, crossed=crossed, margin_mm=margin_mm) for label in labels
]
for s, sp in zip(surfaces, specs):
    f2.check_case(s, sp, settings)  # every map checked before any line is optimised
print(
    f"machine: {phi_min_mm:g}-{phi_max_mm:g} mm, full range in "
    f"{full_range_time_s(limits):.3f} s, phi0 = {phi0_mm:g} mm, peak rate {r_etch_nm_s:g} nm/s"
)
executor = f2.default_executor(workers or None)
try:
    results = [
        f2.run_case(s, sp, settings, executor=executor, partial_dir=build_dir)
        for s, sp in zip(surfaces, specs)
    ]
finally:
    executor.shutdown()

# %% [markdown]
# ## Before and after on the clear aperture (RMS/PV in nm, times in min)

# %%
table = measured_table(results, surfaces)
write_table(
    table,
    "measured_surface",
    tables_dir,
    float_decimals=3,
    caption="Measured part: CA RMS/PV (nm) as measured, to figure (after piston/tilt "
    "removal) and predicted residual; piston (nm) and tilt (urad) removed; scan and "
    "process time (min)",
)
display(table)

# %% [markdown]
# ## Fig. 15: initial, predicted removal and residual on the clear aperture (first map)

# %%
first = results[0]
maps = measured_maps(first)
write_netcdf(maps, Path(tables_dir) / "measured_surface_maps.nc")
fig = fig15_measured_surface(
    maps,
    f"{labels[0]}: W = {width_mm:g} mm, 2n = {layers}, "
    f"{'crossed' if crossed else 'one direction'}\n"
    f"machine: phi {phi_min_mm:g}-{phi_max_mm:g} mm, phi0 = {phi0_mm:g} mm",
)
save_figure(fig, "fig15_measured_surface", figures_dir)

# %% [markdown]
# ## The diaphragm programs (first map): one row per line, and every motor move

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
