"""The node logic of the emulated press (not physics): what a servo drive and an I/O module do
on their own. Both fail safe without the daemon, as real ones do: a drive whose commands stop ramps
to zero and disables; a valve module whose commands stop de-energises every solenoid."""

from __future__ import annotations

from ..core.model import DriveState
from .settings import DriveNodeParams, ValveNodeParams

FAULT_NONE = 0
FAULT_COMMAND_TIMEOUT = 0x10
FAULT_INJECTED = 0x20


class DriveNode:
    def __init__(self, p: DriveNodeParams) -> None:
        self.p = p
        self.state = DriveState.READY
        self.fault_code = FAULT_NONE
        self.setpoint_rps = 0.0  # what reaches the speed loop (ramped in quick stop)
        self._last_cmd_t: float | None = None
        self._enable_req_t: float | None = None
        self.forced_fault = False  # fault injection: drive fault
        self.ignore_commands = False  # fault injection: drive keeps its last setpoint

    def command(self, t: float, enable: bool, quick_stop: bool, fault_reset: bool, speed_rps: float) -> None:
        """A valid ServoCommand arrived."""
        if self.ignore_commands:
            return
        self._last_cmd_t = t
        if self.state is DriveState.FAULT:
            if fault_reset and not self.forced_fault:
                self.state, self.fault_code = DriveState.READY, FAULT_NONE
            return
        if quick_stop and self.state is DriveState.ENABLED:
            self.state = DriveState.QUICK_STOP
        elif self.state is DriveState.QUICK_STOP:
            if not quick_stop and not enable:
                self.state = DriveState.READY
        elif enable:
            if self.state is not DriveState.ENABLED:
                if self._enable_req_t is None:
                    self._enable_req_t = t
                if t - self._enable_req_t >= self.p.enable_delay_s:
                    self.state = DriveState.ENABLED
                    self.fault_code = FAULT_NONE
                    self._enable_req_t = None
        else:
            self.state, self._enable_req_t = DriveState.READY, None
        if self.state is DriveState.ENABLED:
            self.setpoint_rps = speed_rps

    def update(self, t: float, dt: float) -> tuple[float, bool]:
        """Per period: (speed setpoint to the motor, torque enabled)."""
        if self.forced_fault and self.state is not DriveState.FAULT:
            self.state, self.fault_code = DriveState.FAULT, FAULT_INJECTED
        if self.state is DriveState.ENABLED and not self.ignore_commands and (
                self._last_cmd_t is None or t - self._last_cmd_t > self.p.command_timeout_s):
            self.state = DriveState.QUICK_STOP
            self.fault_code = FAULT_COMMAND_TIMEOUT
        if self.state is DriveState.QUICK_STOP:
            step = self.p.quick_stop_decel_rps2 * dt
            sp = self.setpoint_rps
            self.setpoint_rps = 0.0 if abs(sp) <= step else sp - step * (1 if sp > 0 else -1)
            if self.setpoint_rps == 0.0:
                self.state = DriveState.DISABLED if self.fault_code else DriveState.READY
            return self.setpoint_rps, True
        if self.state is DriveState.ENABLED:
            return self.setpoint_rps, True
        self.setpoint_rps = 0.0
        if self.state is DriveState.DISABLED and self._last_cmd_t is not None \
                and t - self._last_cmd_t <= self.p.command_timeout_s:
            self.state = DriveState.READY  # commands are back: ready to enable again
        return 0.0, False


class ValveNode:
    def __init__(self, p: ValveNodeParams) -> None:
        self.p = p
        self.sol: tuple[bool, bool, bool, bool] = (False, False, False, False)
        self._last_cmd_t: float | None = None
        self.estop_pressed = False  # fault injection / operator: safety chain open

    def command(self, t: float, sol: tuple[bool, bool, bool, bool]) -> None:
        self._last_cmd_t = t
        self.sol = sol

    def update(self, t: float) -> tuple[bool, bool, bool, bool]:
        if self.estop_pressed or self._last_cmd_t is None or t - self._last_cmd_t > self.p.command_timeout_s:
            self.sol = (False, False, False, False)  # the safety chain drops the solenoid supply
        return self.sol
