"""The node logic of the emulated press (not physics): what a servo drive and an I/O module do
on their own. Both fail safe without the daemon, as real ones do: a drive whose commands stop ramps
to zero and disables (or faults, if so configured); a valve module whose commands stop de-energises
every solenoid.

Drive state machine (a reduced CiA 402, states as :class:`~pchps_daemon.core.model.DriveState`)::

    READY --Enable (held enable_delay_s)--> ENABLED --QuickStop--> QUICK_STOP --ramp done--> READY
      ^                                        |   \\--command timeout--> QUICK_STOP --> DISABLED (code 5)
      |                                        |                                     or FAULT (code 5)
      +-- Enable=0 -----------------------------+
    any --internal fault / injected fault--> FAULT --FaultReset edge, cause gone--> READY
    any --STO (e-stop chain)--> DISABLED (code 7 sto_active) --STO released, commands present--> READY

In DISABLED, READY and FAULT the power stage is off: the motor coasts (no torque).
"""

from __future__ import annotations

from collections import deque

from ..canbus.frames import DriveFault
from ..core.model import DriveState
from .settings import DriveNodeParams, ValveNodeParams

FAULT_NONE = int(DriveFault.NONE)
FAULT_COMMAND_TIMEOUT = int(DriveFault.COMMAND_TIMEOUT)
FAULT_STO = int(DriveFault.STO_ACTIVE)
FAULT_INJECTED = int(DriveFault.INTERNAL_ERROR)  # default code of an injected fault without its own code


class DriveNode:
    def __init__(self, p: DriveNodeParams) -> None:
        self.p = p
        self.state = DriveState.READY
        self.fault_code = FAULT_NONE
        self.setpoint_rps = 0.0  # what reaches the speed loop (ramped in quick stop)
        self._last_cmd_t: float | None = None
        self._enable_req_t: float | None = None
        self._reset_prev = False
        # fault injection switches (see virtual_press.faults)
        self.forced_fault = False  # drive fault with forced_fault_code
        self.forced_fault_code = FAULT_INJECTED
        self.forced_state: DriveState | None = None  # drive leaves ENABLED for this state and refuses enable
        self.ignore_commands = False  # drive keeps its last state and setpoint
        self.sto = False  # safe torque off input active

    def command(self, t: float, enable: bool, quick_stop: bool, fault_reset: bool, speed_rps: float) -> None:
        """A valid ServoCommand arrived."""
        if self.ignore_commands:
            return
        self._last_cmd_t = t
        reset_edge = fault_reset and not self._reset_prev
        self._reset_prev = fault_reset
        if self.state is DriveState.FAULT:
            if reset_edge and not self.forced_fault:
                self.state, self.fault_code = DriveState.READY, FAULT_NONE
            return
        if self.sto or self.forced_state is not None:
            return  # the power stage cannot be enabled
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
        """Per period: (speed setpoint to the motor's speed loop, power stage on)."""
        if self.forced_fault and self.state is not DriveState.FAULT:
            self.state, self.fault_code = DriveState.FAULT, self.forced_fault_code
        if self.state is DriveState.FAULT:
            self.setpoint_rps = 0.0
            return 0.0, False
        if self.sto:
            self.state, self.fault_code, self.setpoint_rps = DriveState.DISABLED, FAULT_STO, 0.0
            return 0.0, False
        if self.fault_code == FAULT_STO:
            self.fault_code = FAULT_NONE  # STO released; DISABLED -> READY below once commands are present
        fs = self.forced_state
        if fs is not None and self.state in (DriveState.ENABLED, DriveState.QUICK_STOP) and fs is not self.state:
            self.state = fs
        if self.state is DriveState.ENABLED and not self.ignore_commands and (
                self._last_cmd_t is None or t - self._last_cmd_t > self.p.command_timeout_s):
            self.state = DriveState.QUICK_STOP
            self.fault_code = FAULT_COMMAND_TIMEOUT
        if self.state is DriveState.QUICK_STOP:
            step = self.p.quick_stop_decel_rps2 * dt
            sp = self.setpoint_rps
            self.setpoint_rps = 0.0 if abs(sp) <= step else sp - step * (1 if sp > 0 else -1)
            if self.setpoint_rps == 0.0 and fs is not DriveState.QUICK_STOP:
                if self.fault_code == FAULT_COMMAND_TIMEOUT and self.p.timeout_reaction == "fault":
                    self.state = DriveState.FAULT
                    return 0.0, False
                self.state = DriveState.DISABLED if self.fault_code else DriveState.READY
            return self.setpoint_rps, True
        if self.state is DriveState.ENABLED:
            return self.setpoint_rps, True
        self.setpoint_rps = 0.0
        if self.state is DriveState.DISABLED and fs is None and self._last_cmd_t is not None \
                and t - self._last_cmd_t <= self.p.command_timeout_s:
            self.state = DriveState.READY  # commands are back: ready to enable again
        return 0.0, False


class ValveNode:
    """Solenoid outputs with the command timeout, the safety chain, an I/O fault and an armature delay."""

    def __init__(self, p: ValveNodeParams) -> None:
        self.p = p
        self.sol: tuple[bool, bool, bool, bool] = (False, False, False, False)
        self._last_cmd_t: float | None = None
        self.estop_pressed = False  # fault injection / operator: safety chain open
        self.io_error = False  # fault injection: output stage fault, every output off
        self._delayed: deque[tuple[float, tuple[bool, bool, bool, bool]]] = deque()
        self._out: tuple[bool, bool, bool, bool] = (False, False, False, False)

    def command(self, t: float, sol: tuple[bool, bool, bool, bool]) -> None:
        self._last_cmd_t = t
        self.sol = sol

    def update(self, t: float) -> tuple[bool, bool, bool, bool]:
        """Solenoid states reaching the valves (after the switching dead time)."""
        if self.estop_pressed or self.io_error or self._last_cmd_t is None \
                or t - self._last_cmd_t > self.p.command_timeout_s:
            self.sol = (False, False, False, False)  # the safety chain drops the solenoid supply
        delay = self.p.switch_delay_s
        if delay <= 0.0:
            self._out = self.sol
            return self.sol
        q = self._delayed
        if (q[-1][1] if q else self._out) != self.sol:
            q.append((t, self.sol))
        while q and t - q[0][0] >= delay - 1e-12:
            self._out = q.popleft()[1]
        return self._out
