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
# # Calibration traverse of the diaphragm motor (optional hardware notebook)
#
# The diaphragm's aperture is the motor position, `phi = k * D` (paper eq. 1), with
# `k = 1/1000` mm/step for Table 1's machine: a GRBL 1.1 controller with `$100=1000`
# steps/mm, `$110=36` mm/min (600 steps/s) and `$120=0.03` mm/s^2 (30 steps/s^2).
# An open-loop stepper only knows the steps it was told to make, so this notebook
# compares them with an independent reference (a dial gauge or an encoder):
#
# * an ISO 230-2 bidirectional test: every target approached `repetitions` times from
#   each direction, with an overrun before each reversal; least-squares gear ratio,
#   offset and backlash; reversal value B, repeatability R, systematic deviation E and
#   accuracy A;
# * a velocity/acceleration check: status polled every 20 ms during a long move at
#   `$110`, a trapezoid fitted and compared with `$110`/`$120`.
#
# `port` selects the controller:
#
# * `"emulator"` (the default, used by `make reproduce` and the tests): the emulated
#   controller and plant of `vsibf.hardware.emulator` on a virtual clock, with the planted
#   gear-ratio error, backlash and gauge noise below, so the outputs are byte-identical on
#   every run;
# * any `emulator://?...` URL: an emulated bench of your own (see
#   `vsibf.hardware.emulator.parse_url`), e.g. `"emulator://?eeprom=blank&seed=7"` for a
#   freshly flashed board running GRBL's defaults (`$100=250` steps/mm);
# * a serial port (`"/dev/ttyUSB0"`, `"COM3"`) or `"socket://host:port"`: the real GRBL 1.1
#   controller; use `reference = "manual"` (type in the dial gauge) or `"grbl"` (a dry run).
#
# If the controller boots with restored default settings (`error:7`: a blank EEPROM or a
# settings-version change), the driver warns with the `$100`, `$110`, `$120` it read back.
# Targets are rounded to motor steps exactly as GRBL rounds them (half a step away from
# zero), so a target half-way between two steps is no error. Readings are appended to
# `build/calibration/` as they are taken; after an interruption, `resume = True` continues
# where it stopped (a reading torn by the interruption is taken again). `status_poll_s` is
# how often (s) the driver asks the controller for its status while it waits for a move.

# %% tags=["parameters"]
port = "emulator"
reference = "emulator"
seed = 7
planted_gear = 1.002
planted_backlash_mm = 0.015
gauge_noise_mm = 0.0005
targets_mm = [3.0, 8.96, 15.12, 21.04, 27.17, 33.0]
# None: TraverseConfig's own default (5 approaches, 1 mm overrun, 1 s dwell, 20 mm moves)
repetitions = None
overrun_mm = None  # mm
dwell_s = None  # s
dynamics_distance_mm = None  # mm
travel_mm = None  # [lo, hi] mm; None: the Table 1 diaphragm's, 0 to phi0 (hw.DEFAULT_TRAVEL_MM)
status_poll_s = 0.25
resume = False
figures_dir = "../figures"
tables_dir = "../paper_tables"

# %%
from pathlib import Path

import vsibf.hardware as hw
from vsibf.core import write_table
from vsibf.figures import save_figure
from vsibf.figures.hardware import calibration_figure
from vsibf.hardware.calibration import TraverseConfig, run_traverse, save_dataset

if port == "emulator":
    url = (
        f"emulator://?gear={planted_gear}&backlash={planted_backlash_mm}&noise={gauge_noise_mm}"
        f"&seed={seed}&homing=1"
    )
else:
    url = port
travel = hw.DEFAULT_TRAVEL_MM if travel_mm is None else tuple(travel_mm)
given = {
    "repetitions": repetitions,
    "overrun_mm": overrun_mm,
    "dwell_s": dwell_s,
    "dynamics_distance_mm": dynamics_distance_mm,
}
config = TraverseConfig(
    targets_mm=tuple(targets_mm),
    travel_mm=travel,
    **{name: value for name, value in given.items() if value is not None},
)
workdir = Path(tables_dir).parent / "build" / "calibration"
url

# %% [markdown]
# ## Run the traverse
# On the emulator this takes a few seconds of computer time for about half an hour of
# machine time; on the real machine it takes the half hour.

# %%
with hw.GrblMotor(url, travel_mm=travel, poll_interval_s=status_poll_s) as motor:
    settings = motor.settings()
    result = run_traverse(motor, config, workdir, reference=reference, resume=resume)
{
    "settings": {n: settings[n] for n in (100, 110, 120, 130)},
    "faults_recovered": result.faults_recovered,
    "repaired": result.repaired,
}

# %% [markdown]
# ## Deviations, backlash and the fitted trapezoid

# %%
fig = calibration_figure(result.dataset)
save_figure(fig, "fig12_calibration", figures_dir)

# %% [markdown]
# ## Calibration table
# `value` is measured, `nominal` what the controller is configured for (Table 1), and
# `planted` what the emulator was given (empty on the real machine). Deviations in um;
# speed and acceleration in steps/s and steps/s^2 as in Table 1.

# %%
written = write_table(
    result.table,
    "calibration_iso230",
    tables_dir,
    caption="Calibration traverse of the diaphragm motor (ISO 230-2)",
)
save_dataset(result.dataset, Path(tables_dir) / "calibration_traverse.nc")
result.table
