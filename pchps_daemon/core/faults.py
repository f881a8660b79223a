"""Faults are data: a code, a reaction level, a message naming source and values, a time stamp.

The codes go on the DaemonStatus frame (ActiveFault) and into the log. Levels are ordered: a
configured level may raise a fault's reaction, never lower it below the fault's safe floor.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Level(IntEnum):
    WARNING = 1  # logged and shown, no motion change
    CONTROLLED_STOP = 2  # pump ramps to zero, then valves off; latched
    SAFE_STOP = 3  # at once: drive disabled, speed zero, every solenoid off; latched


class FaultCode(IntEnum):
    """Stable numbers: never renumber, only add."""

    NONE = 0
    # frames and sources (100..)
    POSITION_LOST = 101
    PRESSURE_P1_LOST = 102
    PRESSURE_P2_LOST = 103
    DRIVE_HEARTBEAT_LOST = 104
    VALVE_IO_LOST = 105
    FRAME_ERRORS = 110
    # sensors (200..)
    POSITION_SENSOR_ERROR = 201
    POSITION_OUT_OF_RANGE = 202
    POSITION_SPIKES = 203
    POSITION_FROZEN = 204
    PRESSURE_SENSOR_ERROR = 205
    PRESSURE_IMPLAUSIBLE = 206
    PRESSURE_STUCK = 207
    # motion (300..)
    FOLLOWING_ERROR = 301
    SOFT_LIMIT = 302
    OVERSPEED = 303
    HOLD_DRIFT = 304
    STAGE_TIMEOUT = 305
    CHANGEOVER_OVERRUN = 306
    # hydraulics (400..)
    PRESSURE_WORK_LIMIT = 401
    PRESSURE_TRIP = 402
    DECOMPRESSION_FAILED = 403
    # drive and I/O (500..)
    DRIVE_FAULT = 501
    DRIVE_NOT_ENABLED = 502
    SPOOL_MISMATCH = 503
    ESTOP = 504
    VALVE_IO_ERROR = 505
    DRIVE_NOT_FOLLOWING = 506
    # bus and process (600..)
    BUS_ERROR = 601
    RESTARTED = 602
    LOOP_OVERRUN = 603
    INTERNAL_ERROR = 604
    BUS_ERROR_PASSIVE = 605
    # operator (700..)
    OPERATOR_STOP = 701
    JOG_LEASE_EXPIRED = 702


FLOOR: dict[FaultCode, Level] = {
    FaultCode.POSITION_LOST: Level.SAFE_STOP,
    FaultCode.PRESSURE_P1_LOST: Level.SAFE_STOP,
    FaultCode.PRESSURE_P2_LOST: Level.SAFE_STOP,
    FaultCode.DRIVE_HEARTBEAT_LOST: Level.SAFE_STOP,
    FaultCode.VALVE_IO_LOST: Level.SAFE_STOP,
    FaultCode.FRAME_ERRORS: Level.WARNING,
    FaultCode.POSITION_SENSOR_ERROR: Level.SAFE_STOP,
    FaultCode.POSITION_OUT_OF_RANGE: Level.SAFE_STOP,
    FaultCode.POSITION_SPIKES: Level.SAFE_STOP,
    FaultCode.POSITION_FROZEN: Level.SAFE_STOP,
    FaultCode.PRESSURE_SENSOR_ERROR: Level.SAFE_STOP,
    FaultCode.PRESSURE_IMPLAUSIBLE: Level.CONTROLLED_STOP,
    FaultCode.PRESSURE_STUCK: Level.CONTROLLED_STOP,
    FaultCode.FOLLOWING_ERROR: Level.SAFE_STOP,
    FaultCode.SOFT_LIMIT: Level.SAFE_STOP,
    FaultCode.OVERSPEED: Level.SAFE_STOP,
    FaultCode.HOLD_DRIFT: Level.CONTROLLED_STOP,
    FaultCode.STAGE_TIMEOUT: Level.CONTROLLED_STOP,
    FaultCode.CHANGEOVER_OVERRUN: Level.SAFE_STOP,
    FaultCode.PRESSURE_WORK_LIMIT: Level.CONTROLLED_STOP,
    FaultCode.PRESSURE_TRIP: Level.SAFE_STOP,
    FaultCode.DECOMPRESSION_FAILED: Level.CONTROLLED_STOP,
    FaultCode.DRIVE_FAULT: Level.SAFE_STOP,
    FaultCode.DRIVE_NOT_ENABLED: Level.SAFE_STOP,
    FaultCode.SPOOL_MISMATCH: Level.SAFE_STOP,
    FaultCode.ESTOP: Level.SAFE_STOP,
    FaultCode.VALVE_IO_ERROR: Level.SAFE_STOP,
    FaultCode.DRIVE_NOT_FOLLOWING: Level.SAFE_STOP,
    FaultCode.BUS_ERROR: Level.SAFE_STOP,
    FaultCode.RESTARTED: Level.SAFE_STOP,
    FaultCode.LOOP_OVERRUN: Level.WARNING,
    FaultCode.INTERNAL_ERROR: Level.SAFE_STOP,
    FaultCode.BUS_ERROR_PASSIVE: Level.WARNING,
    FaultCode.OPERATOR_STOP: Level.CONTROLLED_STOP,
    FaultCode.JOG_LEASE_EXPIRED: Level.CONTROLLED_STOP,
}


@dataclass(frozen=True, slots=True)
class Fault:
    code: FaultCode
    level: Level
    message: str
    t: float  # monotonic seconds of the cycle that found it

    def as_dict(self) -> dict[str, object]:
        return {"code": int(self.code), "name": self.code.name.lower(), "level": self.level.name.lower(),
                "message": self.message, "t": round(self.t, 6)}
