"""One control cycle: (measurements, now) -> command, status and a telemetry row. Pure.

Order inside a cycle: operator requests -> supervisor monitors -> sequencer -> controller ->
safe override. The override is last, so nothing upstream can command against a latched fault.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from ..settings import DaemonConfig
from .control.airc import AIRC_PRESETS
from .control.base import CommandLimits, ControlInput, PositionController
from .control.registry import make_controller
from .estimation import KinematicObserver
from .faults import FaultCode, Level
from .feedback import Command, Measurements
from .model import DaemonState, Stage
from .sequencer import Mode, Sequencer, Setpoint

TELEMETRY_FIELDS = ("t", "stage", "ref_pos", "ref_vel", "y", "error", "v_est", "p1", "p2", "u",
                    "drive_speed", "mode")
"""Fixed columns of every telemetry row (SI units; u and drive_speed in rev/s)."""


@dataclass(frozen=True, slots=True)
class Request:
    kind: str  # "start" | "stop" | "reset"
    condition: int | None = None


class ControlCore:
    def __init__(self, cfg: DaemonConfig) -> None:
        from .supervisor import Supervisor  # local: keeps import order simple for the settings module

        self.cfg = cfg
        self.period_s = cfg.loop.period_s
        ctl = cfg.control
        self.limits = CommandLimits(u_min=ctl.u_min_rps, u_max=ctl.u_max_rps, slew=ctl.slew_rps_per_s)
        self.controllers: dict[str, PositionController] = {}
        self.seq = Sequencer(cfg.cycle)
        self.sup = Supervisor(cfg.limits, self.period_s)
        self.obs = KinematicObserver(20.0, self.period_s)
        self.cmd = Command()
        self.sp = Setpoint()
        self.inp = ControlInput()
        self.active: PositionController | None = None
        self.row = [0.0] * len(TELEMETRY_FIELDS)
        self.requests: deque[Request] = deque(maxlen=64)
        self.replies: deque[tuple[Request, bool, str]] = deque(maxlen=64)
        self.t = 0.0
        self._sol_t = 0.0
        self._enable_t: float | None = None
        self._u = 0.0
        self.sup.raise_fault(FaultCode.RESTARTED, "daemon started: no motion until an operator reset", 0.0)

    # -- controllers ------------------------------------------------------------------------------
    def controller(self, name: str) -> PositionController:
        """One instance per controller name, so adaptation carries over between stages and cycles."""
        c = self.controllers.get(name)
        if c is None:
            ctl = self.cfg.control
            gains: object = {"pid": ctl.pid, "pidff": ctl.pidff, "airc": ctl.airc}[name]
            if name == "airc" and ctl.airc_preset != "custom":
                gains = AIRC_PRESETS[ctl.airc_preset]
            c = make_controller(name, gains, ctl.model, self.limits, self.period_s)
            self.controllers[name] = c
        return c

    @property
    def state(self) -> DaemonState:
        if self.sup.level is not None:
            return DaemonState.FAULTED
        if self.seq.stage is Stage.STOPPING:
            return DaemonState.STOPPING
        if self.seq.stage is not Stage.IDLE:
            return DaemonState.RUNNING
        return DaemonState.READY

    # -- requests (applied at the start of the next cycle, in the loop's own thread) ----------------
    def submit(self, req: Request) -> None:
        self.requests.append(req)

    def _apply_requests(self, t: float, m: Measurements) -> None:
        while self.requests:
            req = self.requests.popleft()
            ok, msg = True, "ok"
            if req.kind == "start":
                if self.sup.level is not None:
                    ok, msg = False, f"start refused: fault latched ({self.sup.active.code.name.lower()})" \
                        if self.sup.active else "start refused"
                else:
                    why = self.seq.start_cycle(t, req.condition)
                    ok, msg = (why == ""), (why or "cycle started")
            elif req.kind == "stop":
                self.seq.stop(t, self._u)
                msg = "stopping"
            elif req.kind == "reset":
                ok, msg = self.sup.reset(m, t)
            else:
                ok, msg = False, f"unknown request {req.kind!r}"
            self.replies.append((req, ok, msg))

    # -- the cycle ----------------------------------------------------------------------------------
    def step(self, t: float, m: Measurements) -> Command:
        self.t = t
        self._apply_requests(t, m)
        v = self.obs.update(m.y)
        seq, sp, cmd = self.seq, self.sp, self.cmd
        moving = seq.stage is not Stage.IDLE
        ref_pos = sp.ref[0] if sp.mode is Mode.CLOSED_LOOP else None
        self.sup.check(t, m, moving=moving, drive_expected=cmd.enable, ref_pos=ref_pos, ref_vel=sp.ref[1],
                       v_est=v, sol_cmd=cmd.sol, sol_cmd_age_s=t - self._sol_t,
                       enable_age_s=0.0 if self._enable_t is None else t - self._enable_t)
        level = self.sup.level
        if level is Level.SAFE_STOP:
            seq.abort(t)
        elif level is Level.CONTROLLED_STOP and seq.stage not in (Stage.IDLE, Stage.STOPPING):
            seq.stop(t, self._u)
        changed = seq.step(t, m.y, v, m.p1, sp, self.period_s)
        u = 0.0
        if sp.mode is Mode.CLOSED_LOOP:
            name = self.cfg.control.slow_down if seq.stage is Stage.SLOW_DOWN else self.cfg.control.hold
            ctl = self.controller(name)
            inp = self.inp
            inp.y, inp.p1, inp.p2 = m.y, m.p1, m.p2
            inp.ref_pos, inp.ref_vel, inp.ref_acc, inp.ref_jerk = sp.ref
            if changed or ctl is not self.active:
                ctl.start(inp, self._u, v0=v)
                self.active = ctl
            u = ctl.step(inp)
        else:
            self.active = None
            if sp.mode is Mode.OPEN_LOOP:
                u = sp.speed_rps
        # safe override last
        safe = level is Level.SAFE_STOP or sp.mode is Mode.SAFE
        sol = (False, False, False, False) if safe else sp.valves.as_tuple()
        if sol != cmd.sol:
            self._sol_t = t
        if safe:
            cmd.set_safe()
        else:
            cmd.enable, cmd.quick_stop, cmd.speed_rps, cmd.sol = True, False, u, sol
        if not cmd.enable:
            self._enable_t = None
        elif self._enable_t is None:
            self._enable_t = t
        self._u = cmd.speed_rps
        r = self.row
        r[0], r[1], r[2], r[3] = t, float(seq.stage), sp.ref[0], sp.ref[1]
        r[4], r[5], r[6], r[7], r[8] = m.y, (m.y - sp.ref[0]) if sp.mode is Mode.CLOSED_LOOP else 0.0, v, m.p1, m.p2
        r[9], r[10], r[11] = cmd.speed_rps, m.drive_speed_rps, float(sp.mode)
        return cmd
