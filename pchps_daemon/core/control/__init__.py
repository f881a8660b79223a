"""Position controllers (pure): conventional PID, PID with flow feed-forward, and AIRC.

All share :class:`PositionController`: ``start(inp, u_prev)`` for a bumpless entry, ``step(inp) -> u``
(rev/s, saturated and slew-limited), ``telemetry()`` (one dict updated in place). Build one by name with
:func:`make_controller`.
"""

from pchps_daemon.core.control.airc import AIRC, AIRC_PRESETS, AIRCGains, gain_matrix, lambda_min
from pchps_daemon.core.control.base import CommandLimits, ControlInput, NominalModel, PositionController
from pchps_daemon.core.control.observer import ESO
from pchps_daemon.core.control.pid import PID, PIDFF, PIDFFGains, PIDGains
from pchps_daemon.core.control.registry import CONTROLLERS, make_controller

__all__ = [
    "AIRC",
    "AIRC_PRESETS",
    "CONTROLLERS",
    "ESO",
    "PID",
    "PIDFF",
    "AIRCGains",
    "CommandLimits",
    "ControlInput",
    "NominalModel",
    "PIDFFGains",
    "PIDGains",
    "PositionController",
    "gain_matrix",
    "lambda_min",
    "make_controller",
]
