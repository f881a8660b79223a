"""One control cycle: (measurements, now) -> command, status and a telemetry row. Pure.

Order inside a cycle: operator requests -> supervisor monitors -> sequencer -> controller ->
safe override. The override is last, so nothing upstream can command against a latched fault.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ..settings import DaemonConfig
from .control.airc import AIRC_PRESETS
from .control.base import CommandLimits, ControlInput, PositionController
from .control.registry import make_controller
from .estimation import KinematicObserver
from .faults import FaultCode, Level
from .feedback import Command, Measurements
from .model import DaemonState, DriveState, Stage
from .sequencer import Mode, Sequencer, Setpoint

DRIVE_RESET_WAIT_S = 0.1
"""How long a reset whose only cause is the drive's fault latch waits for the drive to acknowledge the
FaultReset edge (its status comes every 1 ms) before it is answered."""

TELEMETRY_FIELDS = ("t", "stage", "ref_pos", "ref_vel", "y", "error", "v_est", "p1", "p2", "u",
                    "drive_speed", "mode", "ctl_saturated", "ctl_u_unsat", "ctl_u_model", "ctl_u_feedback",
                    "ctl_integral", "ctl_v_hat", "ctl_d_hat", "theta1", "theta2", "theta3")
"""Fixed columns of every telemetry row (SI units; u and drive_speed in rev/s). The ``ctl_*`` and theta
columns are the active controller's terms (0 in open loop): raw-command clipped flag, raw command, model /
feed-forward part (AIRC ua, PIDFF u_ff), feedback part (AIRC us, PID p + d), integral state (AIRC I_s in
m/s^2, PID integral in rev/s), observer velocity and disturbance, AIRC estimates theta1..3."""
_CTL_START = TELEMETRY_FIELDS.index("ctl_saturated")
_CTL_ZEROS = (0.0,) * (len(TELEMETRY_FIELDS) - _CTL_START)
"""The ``ctl_*`` and theta columns in open loop (the controller fills them in closed loop, see
:meth:`PositionController.fill_telemetry`)."""

# Hot-path constants: in CPython 3.11 reading an enum member through its class (``Stage.IDLE``) costs about
# 70 ns, a module global about 5 ns; ``step`` compares a dozen of them every cycle.
_IDLE, _SLOW_DOWN, _STOPPING = Stage.IDLE, Stage.SLOW_DOWN, Stage.STOPPING
_SAFE, _OPEN_LOOP, _CLOSED_LOOP = Mode.SAFE, Mode.OPEN_LOOP, Mode.CLOSED_LOOP
_SAFE_STOP, _CONTROLLED_STOP = Level.SAFE_STOP, Level.CONTROLLED_STOP
_SOL_OFF = (False, False, False, False)


@dataclass(frozen=True, slots=True)
class Request:
    kind: str  # "start" | "return" | "stop" | "reset" | "jog" | "jog_renew" | "jog_stop" | "config"
    condition: int | None = None
    data: object = None  # jog: sequencer.JogRequest; config: a validated DaemonConfig


class ControlCore:
    def __init__(self, cfg: DaemonConfig) -> None:
        from .supervisor import CycleContext, Supervisor  # local: keeps import order simple for settings

        self.cfg = cfg
        self.period_s = cfg.loop.period_s
        ctl = cfg.control
        self.limits = CommandLimits(u_min=ctl.u_min_rps, u_max=ctl.u_max_rps, slew=ctl.slew_rps_per_s)
        self.controllers: dict[str, PositionController] = {}
        self.seq = Sequencer(cfg.cycle)
        self.sup = Supervisor(cfg.limits, self.period_s, cfg.cycle, cfg.control.model)
        self.ctx = CycleContext()
        self._fault_reset_pulse = False
        # 20 Hz at 1 kHz; slower loops get the fastest bandwidth the discrete observer is stable with
        self.obs = KinematicObserver(min(20.0, 0.5 / (2.0 * math.pi * self.period_s)), self.period_s)
        self._obs_stale = True  # no position sample yet
        self._pending_reset: tuple[Request, float] | None = None
        self.cmd = Command()
        self.sp = Setpoint()
        self.inp = ControlInput()
        self.active: PositionController | None = None
        self.row = [0.0] * len(TELEMETRY_FIELDS)
        self.requests: deque[Request] = deque(maxlen=64)
        self.pending_cfg: DaemonConfig | None = None  # parameter changes waiting for standstill
        self.replies: deque[tuple[Request, bool, str]] = deque(maxlen=64)
        self.t = 0.0
        self._sol_t = 0.0
        self._enable_t: float | None = None
        self._u = 0.0
        self._valves = sp_valves = self.sp.valves  # the last valve pattern and its solenoid tuple (see step)
        self._valves_sol = sp_valves.as_tuple()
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
                    why = self._start_refused(req.condition, m) or self.seq.start_cycle(t, req.condition)
                    ok, msg = (why == ""), (why or "cycle started")
            elif req.kind == "return":
                if self.sup.level is not None:
                    act = self.sup.active
                    name = act.code.name.lower() if act else "?"
                    ok, msg = False, f"return refused: fault latched ({name}); reset first"
                else:
                    why = self.seq.start_return(t, m.y)
                    ok, msg = (why == ""), (why or "return stroke started")
            elif req.kind == "stop":
                self.seq.stop(t, self._u)
                msg = "stopping"
            elif req.kind == "reset":
                self._fault_reset_pulse = True  # one FaultReset to the drive per request; it never enables
                causes = self.sup.persisting_causes(m)
                if len(causes) == 1 and m.drive_state is DriveState.FAULT and self._pending_reset is None:
                    # the only cause is the drive's own latch, which this request's FaultReset edge clears:
                    # answer once the drive has reported back, so one operator reset is enough
                    self._pending_reset = (req, t)
                    continue
                ok, msg = self._reset(m, t)
            elif req.kind in ("jog", "jog_renew", "jog_stop", "config"):
                ok, msg = self._operator_request(req, t, m)
            else:
                ok, msg = False, f"unknown request {req.kind!r}"
            self.replies.append((req, ok, msg))

    def _reset(self, m: Measurements, t: float) -> tuple[bool, str]:
        ok, msg = self.sup.reset(m, t)
        if ok:  # the spike filter restarts from the present reading: so must the observer, else the
            self._obs_stale = True  # step from the last filtered sample is a phantom overspeed
        return ok, msg

    def _finish_pending_reset(self, t: float, m: Measurements) -> None:
        """A reset waiting for the drive to acknowledge its FaultReset (at most DRIVE_RESET_WAIT_S)."""
        assert self._pending_reset is not None
        req, t0 = self._pending_reset
        if m.drive_state is DriveState.FAULT and t - t0 < DRIVE_RESET_WAIT_S:
            return
        self._pending_reset = None
        ok, msg = self._reset(m, t)
        self.replies.append((req, ok, msg))

    def _start_refused(self, condition: int | None, m: Measurements) -> str:
        """Refused: a cycle ending outside the soft limits, or starting below the fast-down end ('' = fine)."""
        from .sequencer import profile_for

        cy, lim = self.cfg.cycle, self.cfg.limits
        cond = cy.condition if condition is None else condition
        if cond not in (0, 1, 2, 3, 4):
            return ""  # the sequencer explains
        y_fast_end = cy.slow_down_start_m - cy.brake_distance_m
        if m.y > y_fast_end:
            return (f"start refused: the slide is at {m.y * 1e3:.2f} mm, below the end of fast-down "
                    f"({y_fast_end * 1e3:.1f} mm); return it to the top first (pchps cycle return) or jog it up")
        end = cy.slow_down_start_m + profile_for(cy, cond)[1]
        if not lim.soft_min_m <= end <= lim.soft_max_m:
            return (f"start refused: the cycle would end at {end * 1e3:.2f} mm, outside the soft limits "
                    f"[{lim.soft_min_m * 1e3:.1f}, {lim.soft_max_m * 1e3:.1f}] mm")
        return ""

    # -- the cycle ----------------------------------------------------------------------------------
    def step(self, t: float, m: Measurements) -> Command:
        # 1 kHz path: attributes read more than once are held in locals, enum members are module globals
        # (see _IDLE), and the controller writes its terms straight into the row (fill_telemetry)
        self.t = t
        if self.requests:
            self._apply_requests(t, m)
        if self._pending_reset is not None:
            self._finish_pending_reset(t, m)
        seq, sup, sp, cmd = self.seq, self.sup, self.sp, self.cmd
        if self.pending_cfg is not None and seq.stage is _IDLE:
            self.reconfigure(self.pending_cfg)
        sup.filter_position(t, m)  # a spike is replaced by the last good sample before anything uses it
        # the observer follows only real samples: before the first position frame (m.y still its default)
        # or after a loss it would see a jump and report a phantom velocity that blocks reset and start
        y = m.y
        obs = self.obs
        if m.age["position"] <= self.cfg.limits.stale_cycles:
            if self._obs_stale:
                obs.reset(y)
                self._obs_stale = False
            v = obs.update(y)
        else:
            self._obs_stale = True
            v = obs.v
        ref = sp.ref
        closed = sp.mode is _CLOSED_LOOP
        c = self.ctx  # what the press is acting on now: last cycle's command
        c.stage = stage = seq.stage
        c.stage_elapsed_s = t - seq.stage_t0  # seq.stage_elapsed(t), inlined
        c.ref_pos = ref[0] if closed else None
        c.ref_vel, c.v_est, c.u_cmd, c.sol_cmd = ref[1], v, cmd.speed_rps, cmd.sol
        c.sol_cmd_age_s, c.drive_expected = t - self._sol_t, cmd.enable
        enable_t = self._enable_t
        c.enable_age_s = 0.0 if enable_t is None else t - enable_t
        sup.check(t, m, c)
        level = sup.level if sup.latched else None  # the property walks the latched faults: skip it when none
        if level is _SAFE_STOP:
            seq.abort(t)
        elif level is _CONTROLLED_STOP and stage is not _IDLE and stage is not _STOPPING:
            seq.stop(t, 0.0 if sup.pump_zero else self._u)
        changed = seq.step(t, y, v, m.p1, sp, self.period_s)
        if seq.jog_expired:
            seq.jog_expired = False
            sup.raise_fault(FaultCode.JOG_LEASE_EXPIRED, f"jog stopped: {seq.jog_end_reason}", t)
        stage, mode = seq.stage, sp.mode
        u = 0.0
        if mode is _CLOSED_LOOP:
            ctl_cfg = self.cfg.control
            name = ctl_cfg.slow_down if stage is _SLOW_DOWN else ctl_cfg.hold
            ctl = self.controllers.get(name)
            if ctl is None:
                ctl = self.controller(name)
            inp = self.inp
            inp.y, inp.p1, inp.p2 = y, m.p1, m.p2
            inp.ref_pos, inp.ref_vel, inp.ref_acc, inp.ref_jerk = ref
            if changed or ctl is not self.active:
                ctl.start(inp, self._u, v0=v)
                self.active = ctl
            u = ctl.step(inp)
        else:
            self.active = None
            if mode is _OPEN_LOOP:
                u = sp.speed_rps
        if not math.isfinite(u):  # a NaN or inf from a controller must never reach the drive
            sup.raise_fault(FaultCode.INTERNAL_ERROR, f"pump speed command {u!r} in {stage.name.lower()}", t)
            level, u = _SAFE_STOP, 0.0
            seq.abort(t)
            stage = seq.stage
        # safe override last
        safe = level is _SAFE_STOP or mode is _SAFE
        if safe:
            sol = _SOL_OFF
        else:
            valves = sp.valves
            if valves is not self._valves:  # as_tuple() once per valve pattern, not once per cycle
                self._valves, self._valves_sol = valves, valves.as_tuple()
            sol = self._valves_sol
        if stage is _STOPPING and sol[3]:  # a stop closes the gravity bypass at once: the balance
            sol = (sol[0], sol[1], sol[2], False)  # valve brakes the slide while the pump ramps down
        if sol != cmd.sol:
            self._sol_t = t
        if safe:
            cmd.set_safe()
        else:
            cmd.enable, cmd.quick_stop, cmd.speed_rps, cmd.sol = True, False, u, sol
        enable = cmd.enable
        cmd.fault_reset, self._fault_reset_pulse = self._fault_reset_pulse and not enable, False
        if not enable:
            self._enable_t = None
        elif enable_t is None:
            self._enable_t = t
        self._u = u_sent = cmd.speed_rps
        r = self.row
        r[0], r[1], r[2], r[3] = t, float(stage), ref[0], ref[1]
        r[4], r[5], r[6], r[7], r[8] = y, (y - ref[0]) if mode is _CLOSED_LOOP else 0.0, v, m.p1, m.p2
        r[9], r[10], r[11] = u_sent, m.drive_speed_rps, float(mode)
        active = self.active
        if active is not None:
            active.fill_telemetry(r, _CTL_START)
        else:
            r[_CTL_START:] = _CTL_ZEROS
        return cmd

    # -- operator requests: jog and parameter changes (issue 7) ------------------------------------
    def _operator_request(self, req: Request, t: float, m: Measurements) -> tuple[bool, str]:
        from .sequencer import JogRequest

        seq = self.seq
        if req.kind == "jog":
            if self.sup.level is not None:
                act = self.sup.active
                return False, f"jog refused: fault latched ({act.code.name.lower() if act else '?'}); reset first"
            if not isinstance(req.data, JogRequest):
                return False, "jog request without its JogRequest"
            return seq.start_jog(t, m.y, req.data, self.cfg)
        if req.kind == "jog_renew":
            return seq.renew_jog(t, self.cfg.jog.lease_s)
        if req.kind == "jog_stop":
            if seq.stage is not Stage.JOG:
                return True, f"no jog running (press in {seq.stage.name.lower()})"
            seq.end_jog(t, "released by the operator")
            return True, "jog released: stopping"
        if not isinstance(req.data, DaemonConfig):
            return False, "config request without its DaemonConfig"
        if seq.stage is Stage.IDLE:
            self.reconfigure(req.data)
            return True, "applied now (standstill)"
        self.pending_cfg = req.data
        return True, f"applies at standstill: the press is in {seq.stage.name.lower()}"

    def reconfigure(self, cfg: DaemonConfig) -> None:
        """Take new cycle, control, limit and jog settings (only at standstill; bus and loop need a restart)."""
        old, self.cfg, self.pending_cfg = self.cfg, cfg, None
        self.seq.cfg = cfg.cycle
        self.sup.lim, self.sup.cycle, self.sup.model = cfg.limits, cfg.cycle, cfg.control.model
        ctl = cfg.control
        self.limits = CommandLimits(u_min=ctl.u_min_rps, u_max=ctl.u_max_rps, slew=ctl.slew_rps_per_s)
        if ctl != old.control:  # controllers are rebuilt with the new gains (adaptation starts again)
            self.controllers.clear()
            self.active = None
