"""What the control core sees of the press each cycle, and what it asks of it.

The CAN adapter fills one :class:`Measurements` in place (latest valid frame per source, its age in
cycles, error flags); the core returns one :class:`Command`. Both are reused every cycle, so the hot
path allocates nothing for them. Engineering units of the bus are converted to SI by the adapter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .model import DriveState

SOURCES = ("position", "p1", "p2", "drive", "valves")
"""Every cyclic source the daemon needs fresh before READY and every cycle after."""


@dataclass(slots=True)
class Measurements:
    y: float = 0.0  # m, downward from TDC
    p1: float = 0.0  # Pa, cap (rodless) chamber
    p2: float = 0.0  # Pa, rod chamber
    drive_speed_rps: float = 0.0
    drive_torque_nm: float = 0.0
    drive_state: DriveState = DriveState.DISABLED
    drive_fault_code: int = 0
    spool: tuple[bool, bool, bool, bool] = (False, False, False, False)
    charge_valve_open: bool = False
    estop_ok: bool = False
    io_error: bool = False
    position_error: bool = False  # sensor's own error flag
    position_out_of_range: bool = False
    p1_error: bool = False
    p2_error: bool = False
    # cycles since the last valid frame of each source (0 = arrived this cycle); large = never
    age: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SOURCES, 1_000_000))
    # frames dropped by the adapter (bad CRC, length, counter, range), cumulative
    frames_rejected: int = 0
    bus_error: str = ""  # non-empty while the adapter sees the bus as broken (bus-off, interface down)
    bus_error_passive: bool = False  # the controller reported error-passive (frames still flow)

    def fresh(self, source: str, max_age: int) -> bool:
        return self.age[source] <= max_age


@dataclass(slots=True)
class Command:
    speed_rps: float = 0.0  # pump speed setpoint, rev/s
    enable: bool = False
    quick_stop: bool = False
    fault_reset: bool = False
    sol: tuple[bool, bool, bool, bool] = (False, False, False, False)

    def set_safe(self) -> None:
        """Servo speed zero and disabled, every solenoid off: the balance valve holds the slide."""
        self.speed_rps = 0.0
        self.enable = False
        self.quick_stop = False
        self.sol = (False, False, False, False)

    @property
    def is_safe(self) -> bool:
        return (not self.enable) and self.speed_rps == 0.0 and not any(self.sol)
