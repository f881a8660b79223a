"""Names and IDs of the pchps frames, and the drive's fault codes, as constants.

``dbc/pchps.dbc`` is the definition; these constants only spare callers string typos and are
checked against the DBC by ``tests/canbus``. Signal names stay inside :mod:`.codec` and the
adapters that build the value mappings.
"""

from __future__ import annotations

from enum import IntEnum

SERVO_COMMAND = "ServoCommand"
VALVE_COMMAND = "ValveCommand"
POSITION_FEEDBACK = "PositionFeedback"
PRESSURE_P1_FEEDBACK = "PressureP1Feedback"
PRESSURE_P2_FEEDBACK = "PressureP2Feedback"
SERVO_STATUS = "ServoStatus"
VALVE_STATUS = "ValveStatus"
DAEMON_STATUS = "DaemonStatus"

FRAME_IDS: dict[str, int] = {
    SERVO_COMMAND: 0x100,
    VALVE_COMMAND: 0x110,
    POSITION_FEEDBACK: 0x180,
    PRESSURE_P1_FEEDBACK: 0x182,
    PRESSURE_P2_FEEDBACK: 0x183,
    SERVO_STATUS: 0x190,
    VALVE_STATUS: 0x1A0,
    DAEMON_STATUS: 0x300,
}
"""Arbitration IDs (11 bit); lower = higher priority, commands first."""

DAEMON_TX = (SERVO_COMMAND, VALVE_COMMAND, DAEMON_STATUS)
"""Frames the daemon sends; the virtual press sends all the others."""

PLANT_TX = (POSITION_FEEDBACK, PRESSURE_P1_FEEDBACK, PRESSURE_P2_FEEDBACK, SERVO_STATUS, VALVE_STATUS)
"""Frames sent by the drive, transducers and valve I/O (or the virtual press in their place)."""


class DriveFault(IntEnum):
    """ServoStatus.FaultCode value table; other non-zero codes are vendor-specific faults."""

    NONE = 0
    OVERCURRENT = 1
    OVERVOLTAGE = 2
    UNDERVOLTAGE = 3
    OVERTEMPERATURE = 4
    COMMAND_TIMEOUT = 5
    FOLLOWING_ERROR = 6
    STO_ACTIVE = 7
    ENCODER_FAULT = 8
    INTERNAL_ERROR = 9
