"""The virtual press's configuration schema (config/virtual-press.yaml): plant physics and its nodes."""

from __future__ import annotations

from dataclasses import dataclass

from ..core.params import nested, param
from ..core.plant import PlantParams
from ..core.sensors import SensorParams


@dataclass(frozen=True)
class VpBusSettings:
    interface: str = param("socketcan", "-", doc="python-can interface", choices=("socketcan", "virtual"))
    channel: str = param("vcan0", "-", doc="CAN channel")


@dataclass(frozen=True)
class DriveNodeParams:
    """The servo drive's own logic (not physics): enable handshake, quick stop, command timeout."""

    command_timeout_s: float = param(0.02, "s", 0.002, 1.0, lo_open=True,
                                     doc="no valid ServoCommand for longer: ramp to zero and disable")
    quick_stop_decel_rps2: float = param(300.0, "rev/s^2", 1.0, 1e4, doc="ramp used by quick stop / timeout")
    enable_delay_s: float = param(0.005, "s", 0.0, 0.5, doc="READY -> ENABLED takes this long")
    timeout_reaction: str = param("disable", "-", choices=("disable", "fault"),
                                  doc="after the command-timeout quick stop: disable (READY again once commands "
                                      "return) or fault (FAULT, code 5, until a FaultReset edge)")


@dataclass(frozen=True)
class ValveNodeParams:
    command_timeout_s: float = param(0.05, "s", 0.005, 1.0, lo_open=True,
                                     doc="no valid ValveCommand for longer: every solenoid off")
    switch_delay_s: float = param(0.0, "s", 0.0, 0.2,
                                  doc="solenoid armature dead time before the spool starts to move (the spool "
                                      "travel itself is plant.valves.tau_on_s / tau_off_s)")


@dataclass(frozen=True)
class VirtualPressConfig:
    bus: VpBusSettings = nested(VpBusSettings)
    period_s: float = param(0.001, "s", 0.0002, 0.01, doc="node period: plant step and 1 ms frames")
    initial_position_m: float = param(0.005, "m", 0.0, 1.0, doc="slide position at start")
    seed: int = param(1, "-", 0, 2**31 - 1, doc="seed of sensor noise and random disturbances")
    plant: PlantParams = nested(PlantParams)
    sensors: SensorParams = nested(SensorParams)
    drive: DriveNodeParams = nested(DriveNodeParams)
    valves: ValveNodeParams = nested(ValveNodeParams)
    faults: tuple[str, ...] = param((), "-", doc="scripted fault injections, each 'NAME [key=value ...]' with "
                                               "at_s / at_y_m / duration_s triggers (virtual_press/faults.py)")

    def __post_init__(self) -> None:
        from .faults import FaultInjection

        for text in self.faults:
            FaultInjection.parse(text)  # FaultError (a ValueError) names the fault and what is allowed
