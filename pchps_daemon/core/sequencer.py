"""The stage sequencer: which valves, which kind of control, when to change stage.

Pure and clocked from outside: ``step(t, y, v, p1)`` decides the stage from measured position,
slide speed, cap pressure and time, and writes what the stage wants into a reused :class:`Setpoint`.
The allowed transitions are the explicit table :data:`TRANSITIONS`; anything else is a bug and raises.

Cycle (paper section 2.1, spec section 5.2):
    IDLE -start-> FAST_DOWN -y near changeover-> TRANSFER -slide settled-> SLOW_DOWN -profile done->
    HOLD -hold time-> DECOMPRESS -p1 low-> FAST_UP -at top-> IDLE
A stop request from any moving stage goes to STOPPING (pump ramps to zero, valves off) then IDLE.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

from ..settings import CycleSettings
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


TRANSITIONS: frozenset[tuple[Stage, Stage]] = frozenset({
    (Stage.IDLE, Stage.FAST_DOWN),
    (Stage.FAST_DOWN, Stage.TRANSFER),
    (Stage.TRANSFER, Stage.SLOW_DOWN),
    (Stage.SLOW_DOWN, Stage.HOLD),
    (Stage.HOLD, Stage.DECOMPRESS),
    (Stage.DECOMPRESS, Stage.FAST_UP),
    (Stage.FAST_UP, Stage.IDLE),
    (Stage.STOPPING, Stage.IDLE),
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
        self._stop_speed = 0.0
        self._stop_valves = VALVES_OFF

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

    def stop(self, t: float, speed_now: float) -> None:
        """Controlled stop: pump ramps to zero from its present command, then valves off."""
        if self.stage in (Stage.IDLE, Stage.STOPPING):
            return
        self._stop_speed = speed_now
        self._stop_valves = STAGE_VALVES.get(self.stage, VALVES_OFF)
        self._enter(Stage.STOPPING, t)

    def abort(self, t: float) -> None:
        """Straight to idle (the supervisor has already forced the safe state)."""
        if self.stage is not Stage.IDLE:
            self._enter(Stage.IDLE, t)
        self.profile = None

    # -- the cycle --------------------------------------------------------------------------------
    def _enter(self, stage: Stage, t: float) -> None:
        if (self.stage, stage) not in TRANSITIONS:
            raise RuntimeError(f"sequencer: transition {self.stage.name} -> {stage.name} is not in the table")
        self.stage = stage
        self.stage_t0 = t

    def step(self, t: float, y: float, v: float, p1: float, sp: Setpoint, period_s: float) -> bool:
        """Advance one cycle and fill ``sp``; returns True when the stage changed this cycle."""
        c = self.cfg
        before = self.stage
        st = self.stage
        elapsed = t - self.stage_t0
        if st is Stage.FAST_DOWN and y >= c.slow_down_start_m - c.brake_distance_m:
            self._enter(Stage.TRANSFER, t)
        elif st is Stage.TRANSFER and ((y >= c.slow_down_start_m - c.transfer_tolerance_m
                                       and abs(v) < c.transfer_settled_speed_m_s and elapsed > 0.05)
                                       or y >= c.slow_down_start_m):
            limits, _ = profile_for(c, self.condition)
            self.profile = SCurve.plan(y, self.target_m - y, limits)
            self._enter(Stage.SLOW_DOWN, t)
        elif st is Stage.SLOW_DOWN and self.profile is not None and elapsed >= self.profile.duration:
            self._enter(Stage.HOLD, t)
        elif st is Stage.HOLD and elapsed >= c.hold_time_s:
            self._enter(Stage.DECOMPRESS, t)
        elif st is Stage.DECOMPRESS and p1 < c.decompress_pressure_pa and elapsed > 0.05:
            self._enter(Stage.FAST_UP, t)
        elif st is Stage.FAST_UP and y <= c.top_m:
            self.cycles_done += 1
            self._enter(Stage.IDLE, t)
        elif st is Stage.STOPPING and elapsed >= self._stop_time():
            self._enter(Stage.IDLE, t)
        self._fill(t, y, sp)
        return self.stage is not before

    def _stop_time(self) -> float:
        return abs(self._stop_speed) / 200.0 + 0.05  # 200 rev/s^2 ramp, then valves drop

    def stage_elapsed(self, t: float) -> float:
        return t - self.stage_t0

    def _fill(self, t: float, y: float, sp: Setpoint) -> None:
        c, st = self.cfg, self.stage
        sp.valves = STAGE_VALVES.get(st, VALVES_OFF)
        sp.target_m = self.target_m
        if st is Stage.IDLE:
            sp.mode, sp.speed_rps = Mode.SAFE, 0.0
        elif st is Stage.FAST_DOWN:
            sp.mode, sp.speed_rps = Mode.OPEN_LOOP, c.fast_down_speed_rps
        elif st is Stage.TRANSFER:
            # creep onto the changeover point: speed proportional to the distance still to go, so the
            # S-curve starts from (near) rest where Table 1 assumes it does
            togo = c.slow_down_start_m - y
            sp.mode = Mode.OPEN_LOOP
            sp.speed_rps = min(c.transfer_speed_rps, c.transfer_gain_rps_m * togo) if togo > 0.0 else 0.0
        elif st in (Stage.SLOW_DOWN, Stage.HOLD):
            sp.mode = Mode.CLOSED_LOOP
            assert self.profile is not None
            self.profile.sample_into(t - self.stage_t0 if st is Stage.SLOW_DOWN else self.profile.duration,
                                     sp.ref)
        elif st is Stage.DECOMPRESS:
            sp.mode, sp.speed_rps = Mode.OPEN_LOOP, 0.0
        elif st is Stage.FAST_UP:
            # slow down linearly in the last zone before the top so the slide parks without a bang
            frac = min(1.0, max(0.0, (y - c.top_m) / c.fast_up_slow_zone_m))
            sp.mode = Mode.OPEN_LOOP
            sp.speed_rps = c.fast_up_min_speed_rps + frac * (c.fast_up_speed_rps - c.fast_up_min_speed_rps)
        elif st is Stage.STOPPING:
            elapsed = t - self.stage_t0
            ramp = max(0.0, abs(self._stop_speed) - 200.0 * elapsed)
            sp.mode = Mode.OPEN_LOOP
            sp.speed_rps = ramp if self._stop_speed >= 0 else -ramp
            sp.valves = VALVES_OFF if ramp == 0.0 else self._stop_valves
        else:
            sp.mode, sp.speed_rps = Mode.SAFE, 0.0
