"""The stage sequencer: which valves, which kind of control, when to change stage.

Pure and clocked from outside: ``step(t, y, v, p1)`` decides the stage from measured position,
slide speed, cap pressure and time, and writes what the stage wants into a reused :class:`Setpoint`.
The allowed transitions are the explicit table :data:`TRANSITIONS`; anything else is a bug and raises.

Cycle (paper section 2.1, spec section 5.2):
    IDLE -start-> FAST_DOWN -y near changeover-> TRANSFER -slide settled-> SLOW_DOWN -profile done->
    HOLD -hold time-> DECOMPRESS -p1 low-> FAST_UP -at top-> IDLE
A stop request from any moving stage goes to STOPPING (pump ramps to zero, valves off) then IDLE.

Jog (hold-to-run, spec of issue 7): IDLE -jog-> JOG -released / arrived / lease expired-> STOPPING -> IDLE.
JOG drives the pump open loop at the jog speed converted by the nominal model (down: 1DT, A1/D; up: 2DT,
A2/D; plus the pump's dead zone), ramped at the jog acceleration, and brakes so that it stops at its end
point: the asked distance, or the soft limit minus a margin, whichever is nearer (never slower than the
creep speed before it arrives, so it cannot stall short of it). The lease is the client's: unless renewed within
``jog.lease_s`` the jog stops by itself and :attr:`Sequencer.jog_expired` tells the core to latch the fault.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from ..settings import CycleSettings, DaemonConfig
from .model import STAGE_VALVES, VALVES_OFF, Stage, Valves
from .trajectory import SCurve, SCurveLimits, table1


class Mode(IntEnum):
    SAFE = 0  # drive disabled, valves off
    OPEN_LOOP = 1  # pump speed given by the stage (fast stages: speed feed-forward)
    CLOSED_LOOP = 2  # position control on the reference


@dataclass(slots=True)
class Setpoint:
    mode: Mode = Mode.SAFE
    speed_rps: float = 0.0
    ref: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])  # pos, vel, acc, jerk
    valves: Valves = VALVES_OFF
    target_m: float = 0.0  # end of the slow-down profile (for the final-error figure)


@dataclass(frozen=True, slots=True)
class JogRequest:
    direction: int  # +1 down (pressing direction), -1 up
    speed_m_s: float | None = None  # None: the configured default; capped by the reduced speed
    distance_m: float | None = None  # None: until released or at the soft limit


JOG_DOWN_VALVES = Valves(sol1=True)  # pump -> cap
JOG_UP_VALVES = Valves(sol2=True)  # pump -> rod, cap -> tank through valve 10

# Hot-path constants: in CPython 3.11 reading an enum member through its class (``Stage.IDLE``) costs about
# 70 ns, a module global about 5 ns; ``step`` and ``_fill`` compare up to a dozen of them every cycle.
_IDLE, _FAST_DOWN, _TRANSFER, _SLOW_DOWN = Stage.IDLE, Stage.FAST_DOWN, Stage.TRANSFER, Stage.SLOW_DOWN
_HOLD, _DECOMPRESS, _FAST_UP = Stage.HOLD, Stage.DECOMPRESS, Stage.FAST_UP
_JOG, _STOPPING = Stage.JOG, Stage.STOPPING
_SAFE, _OPEN_LOOP, _CLOSED_LOOP = Mode.SAFE, Mode.OPEN_LOOP, Mode.CLOSED_LOOP


TRANSITIONS: frozenset[tuple[Stage, Stage]] = frozenset({
    (Stage.IDLE, Stage.FAST_DOWN),
    (Stage.FAST_DOWN, Stage.TRANSFER),
    (Stage.TRANSFER, Stage.SLOW_DOWN),
    (Stage.SLOW_DOWN, Stage.HOLD),
    (Stage.HOLD, Stage.DECOMPRESS),
    (Stage.DECOMPRESS, Stage.FAST_UP),
    (Stage.FAST_UP, Stage.IDLE),
    (Stage.STOPPING, Stage.IDLE),
    (Stage.IDLE, Stage.JOG),
    (Stage.IDLE, Stage.DECOMPRESS),  # return stroke: back to the top after a stroke was cut short
    *((s, Stage.STOPPING) for s in Stage if s not in (Stage.IDLE, Stage.STOPPING)),
    *((s, Stage.IDLE) for s in Stage if s is not Stage.IDLE),  # abort to safe state (faults)
})


def profile_for(cycle: CycleSettings, condition: int) -> tuple[SCurveLimits, float]:
    """S-curve limits and travel for a Table 1 condition (1..4) or the custom profile (0)."""
    if condition == 0:
        return SCurveLimits(cycle.custom_jerk, cycle.custom_accel, cycle.custom_speed), cycle.custom_travel_m
    return table1(condition)


class Sequencer:
    def __init__(self, cycle: CycleSettings) -> None:
        self.cfg = cycle
        self.stage = Stage.IDLE
        self.stage_t0 = 0.0
        self.profile: SCurve | None = None
        self.condition = cycle.condition
        self.target_m = cycle.slow_down_start_m
        self.cycles_done = 0
        self.returning = False  # in a return stroke (decompress, fast-up), not a press cycle
        self._stop_speed = 0.0
        self._stop_valves = VALVES_OFF
        # jog state
        self.jog_dir = 0
        self.jog_speed_m_s = 0.0
        self.jog_end_m = 0.0
        self.jog_v = 0.0  # present commanded slide speed magnitude, m/s
        self.jog_lease_until = 0.0
        self.jog_expired = False  # set when a lease ran out; the core latches the fault and clears it
        self.jog_end_reason = ""
        self._jog_accel = 0.0
        self._jog_tol = 0.0
        self._jog_creep = 0.0
        self._jog_dead_zone = 0.0
        self._jog_rps_per_m_s = 0.0

    # -- requests ---------------------------------------------------------------------------------
    def start_cycle(self, t: float, condition: int | None = None) -> str:
        """Begin a press cycle; returns '' when accepted, else why not."""
        if self.stage is not Stage.IDLE:
            return f"a cycle can only start in idle, the press is in {self.stage.name.lower()}"
        cond = self.cfg.condition if condition is None else condition
        if cond not in (0, 1, 2, 3, 4):
            return f"condition {cond} is not allowed; expected 0 (custom) or 1..4 (paper Table 1)"
        self.condition = cond
        _, travel = profile_for(self.cfg, cond)
        self.target_m = self.cfg.slow_down_start_m + travel
        self._enter(Stage.FAST_DOWN, t)
        return ""

    def start_return(self, t: float, y: float) -> str:
        """Return stroke: decompress, then fast-up to the top, as at the end of a cycle.

        After a fault or a stop has cut a stroke short the slide stays where it was, and a cycle may
        only start above the end of fast-down; jogging back at the reduced speed would take a minute.
        The return stroke does what the end of every cycle does (the same stages, valves and speeds) and
        counts no cycle. Returns '' when accepted, else why not."""
        if self.stage is not Stage.IDLE:
            return f"a return stroke can only start in idle, the press is in {self.stage.name.lower()}"
        if y <= self.cfg.top_m:
            return f"nothing to return: the slide is at {y * 1e3:.2f} mm, at the top ({self.cfg.top_m * 1e3:.1f} mm)"
        self.returning = True
        self._enter(Stage.DECOMPRESS, t)
        return ""

    def stop(self, t: float, speed_now: float) -> None:
        """Controlled stop: pump ramps to zero from its present command, then valves off."""
        if self.stage in (Stage.IDLE, Stage.STOPPING):
            return
        self._stop_speed = speed_now
        self._stop_valves = self._jog_valves() if self.stage is Stage.JOG else STAGE_VALVES.get(self.stage,
                                                                                              VALVES_OFF)
        self._enter(Stage.STOPPING, t)

    def abort(self, t: float) -> None:
        """Straight to idle (the supervisor has already forced the safe state)."""
        if self.stage is not Stage.IDLE:
            self._enter(Stage.IDLE, t)
        self.profile = None

    def start_jog(self, t: float, y: float, req: JogRequest, cfg: DaemonConfig) -> tuple[bool, str]:
        """Begin a hold-to-run jog from position ``y``; returns (accepted, what happens or why not)."""
        if self.stage is not Stage.IDLE:
            return False, f"a jog can only start in idle, the press is in {self.stage.name.lower()}"
        if req.direction not in (1, -1):
            return False, f"jog direction {req.direction} is not allowed; expected +1 (down) or -1 (up)"
        jog, lim, model = cfg.jog, cfg.limits, cfg.control.model
        asked = jog.speed_default_m_s if req.speed_m_s is None else req.speed_m_s
        if not (math.isfinite(asked) and asked > 0.0):
            return False, f"jog speed {asked!r} m/s is not allowed; expected above 0"
        speed = min(asked, jog.speed_max_m_s)
        lo, hi = lim.soft_min_m + jog.limit_margin_m, lim.soft_max_m - jog.limit_margin_m
        end = hi if req.direction > 0 else lo
        if req.distance_m is not None:
            if not (math.isfinite(req.distance_m) and req.distance_m > 0.0):
                return False, f"jog distance {req.distance_m!r} m is not allowed; expected above 0"
            end = min(end, y + req.distance_m) if req.direction > 0 else max(end, y - req.distance_m)
        togo = (end - y) * req.direction
        if togo <= jog.arrive_tolerance_m:
            side = "bottom" if req.direction > 0 else "top"
            return False, (f"jog {'down' if req.direction > 0 else 'up'} refused: at the {side} soft limit "
                           f"(y = {y * 1e3:.3f} mm, limit {(hi if req.direction > 0 else lo) * 1e3:.3f} mm "
                           f"with the {jog.limit_margin_m * 1e3:g} mm margin)")
        area = model.area_cap if req.direction > 0 else model.area_rod
        self.jog_dir, self.jog_speed_m_s, self.jog_end_m, self.jog_v = req.direction, speed, end, 0.0
        self.jog_lease_until = t + jog.lease_s
        self.jog_expired = False
        self.jog_end_reason = ""
        self._jog_accel, self._jog_tol, self._jog_creep = jog.accel_m_s2, jog.arrive_tolerance_m, jog.creep_speed_m_s
        self._jog_rps_per_m_s = area / model.pump_displacement
        self._jog_dead_zone = model.pump_dead_zone
        self._enter(Stage.JOG, t)
        capped = f" (capped from {asked * 1e3:g} mm/s: reduced speed)" if asked > speed else ""
        return True, (f"jog {'down' if req.direction > 0 else 'up'} at {speed * 1e3:g} mm/s{capped}, "
                      f"at most to {end * 1e3:.3f} mm")

    def renew_jog(self, t: float, lease_s: float) -> tuple[bool, str]:
        if self.stage is not Stage.JOG:
            why = f" ({self.jog_end_reason})" if self.jog_end_reason else ""
            return False, f"no jog is running{why}; the press is in {self.stage.name.lower()}"
        self.jog_lease_until = t + lease_s
        return True, "lease renewed"

    def end_jog(self, t: float, reason: str) -> None:
        """Released, arrived or expired: ramp the pump down on the jog's valves, then idle."""
        if self.stage is Stage.JOG:
            self.jog_end_reason = reason
            self.stop(t, self._jog_rps())

    def _jog_rps(self) -> float:
        """Pump speed for the jog speed: flow feed-forward plus the pump's dead zone while moving."""
        return self.jog_v * self._jog_rps_per_m_s + (self._jog_dead_zone if self.jog_v > 0.0 else 0.0)

    def _jog_valves(self) -> Valves:
        return JOG_DOWN_VALVES if self.jog_dir > 0 else JOG_UP_VALVES

    def _jog_step(self, t: float, y: float, period_s: float) -> None:
        if t > self.jog_lease_until:
            self.jog_expired = True
            self.end_jog(t, f"lease expired: not renewed for {t - self.jog_lease_until:.3f} s past its end")
            return
        togo = (self.jog_end_m - y) * self.jog_dir
        if togo <= self._jog_tol:
            self.end_jog(t, f"arrived at {y * 1e3:.3f} mm")
            return
        # brake so the ramp-down ends on the end point: v <= sqrt(2 a (togo - tol))
        v_brake = math.sqrt(2.0 * self._jog_accel * max(0.0, togo - self._jog_tol))
        # never slower than the creep speed until arrived: below it the pump's dead zone would stall the slide
        # just short of its end point, and the jog would never end
        target = min(self.jog_speed_m_s, max(v_brake, self._jog_creep))
        dv = self._jog_accel * period_s
        self.jog_v = min(target, self.jog_v + dv) if target >= self.jog_v else max(target, self.jog_v - dv)

    # -- the cycle --------------------------------------------------------------------------------
    def _enter(self, stage: Stage, t: float) -> None:
        if (self.stage, stage) not in TRANSITIONS:
            raise RuntimeError(f"sequencer: transition {self.stage.name} -> {stage.name} is not in the table")
        self.stage = stage
        self.stage_t0 = t
        if stage is _IDLE:
            self.returning = False

    def step(self, t: float, y: float, v: float, p1: float, sp: Setpoint, period_s: float) -> bool:
        """Advance one cycle and fill ``sp``; returns True when the stage changed this cycle."""
        c = self.cfg
        before = st = self.stage
        elapsed = t - self.stage_t0
        if st is _FAST_DOWN and y >= c.slow_down_start_m - c.brake_distance_m:
            self._enter(Stage.TRANSFER, t)
        elif st is _TRANSFER and ((y >= c.slow_down_start_m - c.transfer_tolerance_m
                                   and abs(v) < c.transfer_settled_speed_m_s and elapsed > 0.05)
                                  or y >= c.slow_down_start_m):
            limits, _ = profile_for(c, self.condition)
            self.profile = SCurve.plan(y, self.target_m - y, limits)
            self._enter(Stage.SLOW_DOWN, t)
        elif st is _SLOW_DOWN and self.profile is not None and elapsed >= self.profile.duration:
            self._enter(Stage.HOLD, t)
        elif st is _HOLD and elapsed >= c.hold_time_s:
            self._enter(Stage.DECOMPRESS, t)
        elif st is _DECOMPRESS and p1 < c.decompress_pressure_pa and elapsed > 0.05:
            self._enter(Stage.FAST_UP, t)
        elif st is _FAST_UP and y <= c.top_m:
            if not self.returning:
                self.cycles_done += 1
            self._enter(Stage.IDLE, t)
        elif st is _STOPPING and elapsed >= self._stop_time():
            self._enter(Stage.IDLE, t)
        elif st is _JOG:
            self._jog_step(t, y, period_s)
        self._fill(t, y, sp)
        return self.stage is not before

    def _stop_time(self) -> float:
        return abs(self._stop_speed) / 200.0 + 0.05  # 200 rev/s^2 ramp, then valves drop

    def stage_elapsed(self, t: float) -> float:
        return t - self.stage_t0

    def _fill(self, t: float, y: float, sp: Setpoint) -> None:
        # every cycle: enum members are module globals (see _IDLE), min/max are conditional expressions
        c, st = self.cfg, self.stage
        sp.valves = STAGE_VALVES.get(st, VALVES_OFF)
        sp.target_m = self.target_m
        if st is _IDLE:
            sp.mode, sp.speed_rps = _SAFE, 0.0
        elif st is _FAST_DOWN:
            sp.mode, sp.speed_rps = _OPEN_LOOP, c.fast_down_speed_rps
        elif st is _TRANSFER:
            # creep onto the changeover point: speed proportional to the distance still to go, so the
            # S-curve starts from (near) rest where Table 1 assumes it does
            togo = c.slow_down_start_m - y
            sp.mode = _OPEN_LOOP
            if togo > 0.0:
                creep = c.transfer_gain_rps_m * togo  # min(transfer_speed_rps, creep)
                sp.speed_rps = creep if creep < c.transfer_speed_rps else c.transfer_speed_rps
            else:
                sp.speed_rps = 0.0
        elif st is _SLOW_DOWN or st is _HOLD:
            sp.mode = _CLOSED_LOOP
            assert self.profile is not None
            self.profile.sample_into(t - self.stage_t0 if st is _SLOW_DOWN else self.profile.duration, sp.ref)
        elif st is _DECOMPRESS:
            sp.mode, sp.speed_rps = _OPEN_LOOP, 0.0
        elif st is _FAST_UP:
            # slow down linearly in the last zone before the top so the slide parks without a bang
            frac = (y - c.top_m) / c.fast_up_slow_zone_m  # clipped to [0, 1]: min(1.0, max(0.0, frac))
            frac = frac if frac > 0.0 else 0.0
            frac = frac if frac < 1.0 else 1.0
            sp.mode = _OPEN_LOOP
            sp.speed_rps = c.fast_up_min_speed_rps + frac * (c.fast_up_speed_rps - c.fast_up_min_speed_rps)
        elif st is _JOG:
            sp.mode = _OPEN_LOOP
            sp.valves = self._jog_valves()
            sp.speed_rps = self._jog_rps()
        elif st is _STOPPING:
            elapsed = t - self.stage_t0
            ramp = max(0.0, abs(self._stop_speed) - 200.0 * elapsed)
            sp.mode = _OPEN_LOOP
            sp.speed_rps = ramp if self._stop_speed >= 0 else -ramp
            sp.valves = VALVES_OFF if ramp == 0.0 else self._stop_valves
        else:
            sp.mode, sp.speed_rps = _SAFE, 0.0
