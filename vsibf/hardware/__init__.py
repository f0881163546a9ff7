"""The diaphragm motor: a GRBL 1.1 serial driver, an emulator and a calibration traverse.

``import vsibf.hardware`` registers the ``emulator://`` pyserial URL scheme, so
``GrblMotor("emulator://?seed=1")`` (or ``serial.serial_for_url("emulator://")``) talks
to an emulated GRBL 1.1h controller and plant (:mod:`vsibf.hardware.emulator`), and
``GrblMotor("/dev/ttyUSB0")`` to the real one.  Modules: :mod:`~vsibf.hardware.gcode` (motor
programs -> G-code), :mod:`~vsibf.hardware.driver` (the serial driver),
:mod:`~vsibf.hardware.emulator` (controller and plant), :mod:`~vsibf.hardware.calibration`,
:mod:`~vsibf.hardware.job` (a plan as a lab job: G-code per line, stage path, manifest).
Units: mm on the axis (GRBL), steps via ``$100`` (steps/mm); the aperture is ``phi = k * D``
with ``k = 1/$100`` mm/step.
GRBL's own float32 number handling and step rounding: :mod:`vsibf.hardware.numerics`.
"""

from __future__ import annotations

import serial

if "vsibf.hardware" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("vsibf.hardware")

from .clock import ScaledClock, VirtualClock, WallClock  # noqa: E402
from .codes import ALARM_CODES, ERROR_CODES, SETTING_CODES  # noqa: E402
from .driver import (
    DEFAULT_TRAVEL_MM,
    GrblAlarm,
    GrblDisconnected,
    GrblError,
    GrblErrorReply,
    GrblMotor,
    GrblPositionError,
    GrblProtocolError,
    GrblResetDetected,
    GrblSettingsRestored,
    GrblStatus,
    GrblTimeout,
    parse_status,
)
from .executed import ExecutedLine, executed_etching_time  # noqa: E402
from .gcode import TravelLimitError, program_to_gcode  # noqa: E402
from .job import (  # noqa: E402
    ExecutedJobLine,
    GrblSettings,
    JobLine,
    LabJob,
    busiest_line,
    grbl_settings,
    lab_job,
    run_job_line,
    write_lab_job,
)

__all__ = [
    "DEFAULT_TRAVEL_MM",
    "ALARM_CODES",
    "ERROR_CODES",
    "ExecutedJobLine",
    "ExecutedLine",
    "JobLine",
    "LabJob",
    "SETTING_CODES",
    "GrblAlarm",
    "GrblDisconnected",
    "GrblError",
    "GrblErrorReply",
    "GrblMotor",
    "GrblPositionError",
    "GrblProtocolError",
    "GrblResetDetected",
    "GrblSettingsRestored",
    "GrblSettings",
    "GrblStatus",
    "GrblTimeout",
    "ScaledClock",
    "TravelLimitError",
    "VirtualClock",
    "WallClock",
    "executed_etching_time",
    "busiest_line",
    "grbl_settings",
    "lab_job",
    "run_job_line",
    "write_lab_job",
    "parse_status",
    "program_to_gcode",
]
