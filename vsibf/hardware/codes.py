"""GRBL 1.1 code tables: error, alarm and setting codes, as documented by the firmware.

Transcribed from gnea/grbl ``doc/csv/error_codes_en_US.csv``,
``doc/csv/alarm_codes_en_US.csv`` and ``doc/csv/setting_codes_en_US.csv`` (GRBL 1.1h).
Each table maps the numeric code to ``(short message, description)``; the driver's
exceptions quote both, so an ``error:22`` reads "Undefined feed rate: Feed rate has not
yet been set or is undefined."
"""

from __future__ import annotations

#: ``error:N`` replies: code -> (message, description).
ERROR_CODES: dict[int, tuple[str, str]] = {
    1: (
        "Expected command letter",
        "G-code words consist of a letter and a value. Letter was not found.",
    ),
    2: (
        "Bad number format",
        "Missing the expected G-code word value or numeric value format is not valid.",
    ),
    3: ("Invalid statement", "Grbl '$' system command was not recognized or supported."),
    4: ("Value < 0", "Negative value received for an expected positive value."),
    5: ("Setting disabled", "Homing cycle failure. Homing is not enabled via settings."),
    6: ("Value < 3 usec", "Minimum step pulse time must be greater than 3usec."),
    7: (
        "EEPROM read fail. Using defaults",
        "An EEPROM read failed. Auto-restoring affected EEPROM to default values.",
    ),
    8: (
        "Not idle",
        "Grbl '$' command cannot be used unless Grbl is IDLE. Ensures smooth operation during a "
        "job.",
    ),
    9: ("G-code lock", "G-code commands are locked out during alarm or jog state."),
    10: ("Homing not enabled", "Soft limits cannot be enabled without homing also enabled."),
    11: (
        "Line overflow",
        "Max characters per line exceeded. Received command line was not executed.",
    ),
    12: (
        "Step rate > 30kHz",
        "Grbl '$' setting value cause the step rate to exceed the maximum supported.",
    ),
    13: ("Check Door", "Safety door detected as opened and door state initiated."),
    14: (
        "Line length exceeded",
        "Build info or startup line exceeded EEPROM line length limit. Line not stored.",
    ),
    15: ("Travel exceeded", "Jog target exceeds machine travel. Jog command has been ignored."),
    16: ("Invalid jog command", "Jog command has no '=' or contains prohibited g-code."),
    17: ("Setting disabled", "Laser mode requires PWM output."),
    20: ("Unsupported command", "Unsupported or invalid g-code command found in block."),
    21: (
        "Modal group violation",
        "More than one g-code command from same modal group found in block.",
    ),
    22: ("Undefined feed rate", "Feed rate has not yet been set or is undefined."),
    23: ("Invalid gcode ID:23", "G-code command in block requires an integer value."),
    24: (
        "Invalid gcode ID:24",
        "More than one g-code command that requires axis words found in block.",
    ),
    25: ("Invalid gcode ID:25", "Repeated g-code word found in block."),
    26: (
        "Invalid gcode ID:26",
        "No axis words found in block for g-code command or current modal state which requires "
        "them.",
    ),
    27: ("Invalid gcode ID:27", "Line number value is invalid."),
    28: ("Invalid gcode ID:28", "G-code command is missing a required value word."),
    29: ("Invalid gcode ID:29", "G59.x work coordinate systems are not supported."),
    30: ("Invalid gcode ID:30", "G53 only allowed with G0 and G1 motion modes."),
    31: (
        "Invalid gcode ID:31",
        "Axis words found in block when no command or current modal state uses them.",
    ),
    32: ("Invalid gcode ID:32", "G2 and G3 arcs require at least one in-plane axis word."),
    33: ("Invalid gcode ID:33", "Motion command target is invalid."),
    34: ("Invalid gcode ID:34", "Arc radius value is invalid."),
    35: ("Invalid gcode ID:35", "G2 and G3 arcs require at least one in-plane offset word."),
    36: ("Invalid gcode ID:36", "Unused value words found in block."),
    37: (
        "Invalid gcode ID:37",
        "G43.1 dynamic tool length offset is not assigned to configured tool length axis.",
    ),
    38: ("Invalid gcode ID:38", "Tool number greater than max supported value."),
}

#: ``ALARM:N`` messages: code -> (message, description).
ALARM_CODES: dict[int, tuple[str, str]] = {
    1: (
        "Hard limit",
        "Hard limit has been triggered. Machine position is likely lost due to sudden halt. "
        "Re-homing is highly recommended.",
    ),
    2: (
        "Soft limit",
        "Soft limit alarm. G-code motion target exceeds machine travel. Machine position "
        "retained. Alarm may be safely unlocked.",
    ),
    3: (
        "Abort during cycle",
        "Reset while in motion. Machine position is likely lost due to sudden halt. Re-homing is "
        "highly recommended.",
    ),
    4: (
        "Probe fail",
        "Probe fail. Probe is not in the expected initial state before starting probe cycle when "
        "G38.2 and G38.3 is not triggered and G38.4 and G38.5 is triggered.",
    ),
    5: (
        "Probe fail",
        "Probe fail. Probe did not contact the workpiece within the programmed travel for G38.2 "
        "and G38.4.",
    ),
    6: ("Homing fail", "Homing fail. The active homing cycle was reset."),
    7: ("Homing fail", "Homing fail. Safety door was opened during homing cycle."),
    8: (
        "Homing fail",
        "Homing fail. Pull off travel failed to clear limit switch. Try increasing pull-off "
        "setting or check wiring.",
    ),
    9: (
        "Homing fail",
        "Homing fail. Could not find limit switch within search distances. Try increasing max "
        "travel, decreasing pull-off distance, or check wiring.",
    ),
}

#: ``$N`` settings: number -> (name, units, description).
SETTING_CODES: dict[int, tuple[str, str, str]] = {
    0: ("Step pulse time", "microseconds", "Sets time length per step. Minimum 3usec."),
    1: (
        "Step idle delay",
        "milliseconds",
        "Sets a short hold delay when stopping to let dynamics settle before disabling steppers. "
        "Value 255 keeps motors enabled with no delay.",
    ),
    2: ("Step pulse invert", "mask", "Inverts the step signal. Set axis bit to invert (00000ZYX)."),
    3: (
        "Step direction invert",
        "mask",
        "Inverts the direction signal. Set axis bit to invert (00000ZYX).",
    ),
    4: ("Invert step enable pin", "boolean", "Inverts the stepper driver enable pin signal."),
    5: ("Invert limit pins", "boolean", "Inverts the all of the limit input pins."),
    6: ("Invert probe pin", "boolean", "Inverts the probe input pin signal."),
    10: ("Status report options", "mask", "Alters data included in status reports."),
    11: (
        "Junction deviation",
        "millimeters",
        "Sets how fast Grbl travels through consecutive motions. Lower value slows it down.",
    ),
    12: (
        "Arc tolerance",
        "millimeters",
        "Sets the G2 and G3 arc tracing accuracy based on radial error. Beware: A very small "
        "value may effect performance.",
    ),
    13: (
        "Report in inches",
        "boolean",
        "Enables inch units when returning any position and rate value that is not a settings "
        "value.",
    ),
    20: (
        "Soft limits enable",
        "boolean",
        "Enables soft limits checks within machine travel and sets alarm when exceeded. Requires "
        "homing.",
    ),
    21: (
        "Hard limits enable",
        "boolean",
        "Enables hard limits. Immediately halts motion and throws an alarm when switch is "
        "triggered.",
    ),
    22: (
        "Homing cycle enable",
        "boolean",
        "Enables homing cycle. Requires limit switches on all axes.",
    ),
    23: (
        "Homing direction invert",
        "mask",
        "Homing searches for a switch in the positive direction. Set axis bit (00000ZYX) to "
        "search in negative direction.",
    ),
    24: (
        "Homing locate feed rate",
        "mm/min",
        "Feed rate to slowly engage limit switch to determine its location accurately.",
    ),
    25: (
        "Homing search seek rate",
        "mm/min",
        "Seek rate to quickly find the limit switch before the slower locating phase.",
    ),
    26: (
        "Homing switch debounce delay",
        "milliseconds",
        "Sets a short delay between phases of homing cycle to let a switch debounce.",
    ),
    27: (
        "Homing switch pull-off distance",
        "millimeters",
        "Retract distance after triggering switch to disengage it. Homing will fail if switch "
        "isn't cleared.",
    ),
    30: ("Maximum spindle speed", "RPM", "Maximum spindle speed. Sets PWM to 100% duty cycle."),
    31: (
        "Minimum spindle speed",
        "RPM",
        "Minimum spindle speed. Sets PWM to 0.4% or lowest duty cycle.",
    ),
    32: (
        "Laser-mode enable",
        "boolean",
        "Enables laser mode. Consecutive G1/2/3 commands will not halt when spindle speed is "
        "changed.",
    ),
    100: (
        "X-axis travel resolution",
        "step/mm",
        "X-axis travel resolution in steps per millimeter.",
    ),
    101: (
        "Y-axis travel resolution",
        "step/mm",
        "Y-axis travel resolution in steps per millimeter.",
    ),
    102: (
        "Z-axis travel resolution",
        "step/mm",
        "Z-axis travel resolution in steps per millimeter.",
    ),
    110: ("X-axis maximum rate", "mm/min", "X-axis maximum rate. Used as G0 rapid rate."),
    111: ("Y-axis maximum rate", "mm/min", "Y-axis maximum rate. Used as G0 rapid rate."),
    112: ("Z-axis maximum rate", "mm/min", "Z-axis maximum rate. Used as G0 rapid rate."),
    120: (
        "X-axis acceleration",
        "mm/sec^2",
        "X-axis acceleration. Used for motion planning to not exceed motor torque and lose steps.",
    ),
    121: (
        "Y-axis acceleration",
        "mm/sec^2",
        "Y-axis acceleration. Used for motion planning to not exceed motor torque and lose steps.",
    ),
    122: (
        "Z-axis acceleration",
        "mm/sec^2",
        "Z-axis acceleration. Used for motion planning to not exceed motor torque and lose steps.",
    ),
    130: (
        "X-axis maximum travel",
        "millimeters",
        "Maximum X-axis travel distance from homing switch. Determines valid machine space for "
        "soft-limits and homing search distances.",
    ),
    131: (
        "Y-axis maximum travel",
        "millimeters",
        "Maximum Y-axis travel distance from homing switch. Determines valid machine space for "
        "soft-limits and homing search distances.",
    ),
    132: (
        "Z-axis maximum travel",
        "millimeters",
        "Maximum Z-axis travel distance from homing switch. Determines valid machine space for "
        "soft-limits and homing search distances.",
    ),
}

#: Settings GRBL stores (and prints with ``$$``) as integers; the others print with 3 decimals.
INTEGER_SETTINGS: frozenset[int] = frozenset(
    {0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 30, 31, 32}
)

#: GRBL 1.1h compiled defaults (``defaults.h``, generic machine).
GRBL_DEFAULTS: dict[int, float] = {
    0: 10,
    1: 25,
    2: 0,
    3: 0,
    4: 0,
    5: 0,
    6: 0,
    10: 1,
    11: 0.010,
    12: 0.002,
    13: 0,
    20: 0,
    21: 0,
    22: 0,
    23: 0,
    24: 25.0,
    25: 500.0,
    26: 250,
    27: 1.0,
    30: 1000,
    31: 0,
    32: 0,
    100: 250.0,
    101: 250.0,
    102: 250.0,
    110: 500.0,
    111: 500.0,
    112: 500.0,
    120: 10.0,
    121: 10.0,
    122: 10.0,
    130: 200.0,
    131: 200.0,
    132: 200.0,
}

#: Table 1's diaphragm axis: k = 1/1000 mm/step, v_u = 600 steps/s, a_u = 30 steps/s^2.
TABLE1_SETTINGS: dict[int, float] = {100: 1000.0, 110: 36.0, 120: 0.03}

#: Realtime (single-byte) commands of GRBL 1.1.
RT_STATUS = b"?"
RT_FEED_HOLD = b"!"
RT_CYCLE_START = b"~"
RT_SOFT_RESET = b"\x18"
RT_JOG_CANCEL = b"\x85"


def error_text(code: int) -> str:
    """``"Message: description"`` for ``error:code`` (or a note that the code is unknown)."""
    if code in ERROR_CODES:
        short, desc = ERROR_CODES[code]
        return f"{short}: {desc}"
    return "unknown error code (not in GRBL 1.1's documented table)"


def alarm_text(code: int) -> str:
    """``"Message: description"`` for ``ALARM:code`` (or a note that the code is unknown)."""
    if code in ALARM_CODES:
        short, desc = ALARM_CODES[code]
        return f"{short}: {desc}"
    return "unknown alarm code (not in GRBL 1.1's documented table)"


def format_setting(number: int, value: float) -> str:
    """Value as GRBL 1.1h prints it in ``$$`` (integer, or 3 decimals)."""
    if number in INTEGER_SETTINGS:
        return str(int(value))
    return f"{value:.3f}"
