"""A bus-free fault-injection rig: the pure control core against the truth plant, in lockstep.

Per cycle the press side acts on the core's previous command (one period of transport delay, as on the
bus), the plant advances one period, the transducers are read into a :class:`Measurements`, and the core
computes the next command. The drive and valve module are reduced to what the supervisor can see (enable
handshake, fault state, spool feedback from the plant's spools), so this suite does not depend on the
virtual press's node logic; the end-to-end tests in this folder use the real virtual press over the bus.

Fault injection: plant faults (``rig.plant.faults``), sensor faults (``rig.pos.frozen`` / ``.offset``),
node switches (``rig.drive_fault``, ``rig.drive_drops_out``, ``rig.estop``, ``rig.io_error``), lost
sources (``rig.drop``) and hooks that edit the measurements the core sees (``rig.hooks``).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable

import numpy as np

from pchps_daemon.core.cycle import ControlCore, Request
from pchps_daemon.core.faults import FaultCode
from pchps_daemon.core.feedback import SOURCES, Command, Measurements
from pchps_daemon.core.model import DriveState, Stage
from pchps_daemon.core.plant import Plant, PlantInputs, PlantParams
from pchps_daemon.core.sensors import PositionSensor, PressureSensor, SensorParams
from pchps_daemon.settings import DaemonConfig

Hook = Callable[["Rig", Measurements], None]


class Rig:
    def __init__(self, cfg: DaemonConfig | None = None, y0: float = 0.005, seed: int = 1) -> None:
        self.cfg = cfg or DaemonConfig()
        self.dt = self.cfg.loop.period_s
        self.core = ControlCore(self.cfg)
        self.plant = Plant(PlantParams(), y0=y0, seed=seed)
        rng = np.random.default_rng(seed)
        sp = SensorParams()
        self.pos = PositionSensor.from_params(sp, rng)
        self.p1s = PressureSensor.from_params(sp, rng)
        self.p2s = PressureSensor.from_params(sp, rng)
        self.m = Measurements()
        self.inp = PlantInputs()
        self.sent = Command()  # the command the press acts on (the core's previous one)
        self.t = 0.0
        self.drive_state = DriveState.READY
        self.drive_fault = False  # injected: the drive reports FAULT until reset with the cause gone
        self.drive_drops_out = False  # injected: the drive leaves ENABLED on its own (READY)
        self.drive_ignores = False  # injected: the drive keeps its state and last setpoint, ignores commands
        self._held_speed = 0.0
        self.estop = False  # injected: safety chain open (solenoid supply dropped, STO)
        self.io_error = False
        self.spool_follows_command = False  # injected: spool feedback reports the command, not the spool
        self.drop: set[str] = set()  # sources whose frames stopped
        self.hooks: list[Hook] = []
        self._enable_since: float | None = None
        self.replies: list[tuple[str, bool, str]] = []

    def clone(self) -> Rig:
        return copy.deepcopy(self)

    # -- one cycle ------------------------------------------------------------------------------------
    def _press(self) -> None:
        c, dt = self.sent, self.dt
        if self.drive_ignores:
            pass
        elif self.drive_fault:
            self.drive_state = DriveState.FAULT
        elif self.drive_state is DriveState.FAULT:
            if c.fault_reset:
                self.drive_state = DriveState.READY
        elif self.estop or self.drive_drops_out or not c.enable:
            self.drive_state, self._enable_since = DriveState.READY, None
        elif self.drive_state is not DriveState.ENABLED:
            self._enable_since = self.t if self._enable_since is None else self._enable_since
            if self.t - self._enable_since >= 0.005:
                self.drive_state = DriveState.ENABLED
        on = self.drive_state is DriveState.ENABLED
        if not self.drive_ignores:
            self._held_speed = c.speed_rps if on else 0.0
        self.inp.speed_cmd_rps, self.inp.drive_enabled = self._held_speed, on
        self.inp.sol = (False, False, False, False) if self.estop else c.sol
        self.plant.step(self.inp, dt)
        self.t += dt

    def _measure(self) -> None:
        m, p = self.m, self.plant
        m.y = self.pos.measure(p.y)
        m.p1, m.p2 = self.p1s.measure(p.p1), self.p2s.measure(p.p2)
        m.drive_speed_rps, m.drive_torque_nm = p.motor_speed_rps, p.motor_torque_nm
        m.drive_state = self.drive_state
        m.drive_fault_code = 0x20 if self.drive_state is DriveState.FAULT else 0
        m.spool = self.sent.sol if self.spool_follows_command else (
            p.spool[0] > 0.5, p.spool[1] > 0.5, p.spool[2] > 0.5, p.spool[3] > 0.5)
        m.estop_ok, m.io_error = not self.estop, self.io_error
        m.position_error = m.position_out_of_range = m.p1_error = m.p2_error = m.bus_error_passive = False
        m.bus_error = ""
        for src in SOURCES:
            m.age[src] = m.age[src] + 1 if src in self.drop else 0
        for h in self.hooks:
            h(self, m)

    def step(self) -> Command:
        self._press()
        self._measure()
        cmd = self.core.step(self.t, self.m)
        self.sent = dataclasses.replace(cmd)
        while self.core.replies:
            req, ok, msg = self.core.replies.popleft()
            self.replies.append((req.kind, ok, msg))
        return cmd

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.dt)):
            self.step()

    def run_until(self, cond: Callable[[Rig], bool], timeout_s: float) -> float | None:
        """Step until ``cond`` holds; the time it took, or None on time-out."""
        t0 = self.t
        for _ in range(round(timeout_s / self.dt)):
            self.step()
            if cond(self):
                return self.t - t0
        return None

    # -- operator -------------------------------------------------------------------------------------
    def request(self, kind: str, condition: int | None = None) -> tuple[bool, str]:
        """Submit a request; it is answered in the next cycle (a reset waiting on the drive: a few later)."""
        self.core.submit(Request(kind, condition))
        n = len(self.replies)
        for _ in range(200):
            self.step()
            if len(self.replies) > n:
                break
        assert len(self.replies) == n + 1
        _, ok, msg = self.replies[-1]
        return ok, msg

    @property
    def stage(self) -> Stage:
        return self.core.seq.stage

    def latched(self, code: FaultCode) -> bool:
        return code in self.core.sup.latched


def ready_rig(cfg: DaemonConfig | None = None) -> Rig:
    """Fresh frames from every source, the start-up fault reset: READY, at the top."""
    rig = Rig(cfg)
    rig.run(0.05)
    ok, msg = rig.request("reset")
    assert ok, msg
    return rig


def rig_in_stage(base: Rig, stage: Stage, extra_s: float = 0.0, condition: int = 1) -> Rig:
    """A started copy of ``base`` advanced into ``stage`` (then ``extra_s`` further)."""
    rig = base.clone()
    ok, msg = rig.request("start", condition)
    assert ok, msg
    took = rig.run_until(lambda r: r.stage is stage, 30.0)
    assert took is not None, f"never reached {stage.name}; faults: {[f.message for f in rig.core.sup.latched.values()]}"
    rig.run(extra_s)
    assert rig.stage is stage and not rig.core.sup.latched, [f.message for f in rig.core.sup.latched.values()]
    return rig
