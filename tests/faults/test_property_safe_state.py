"""Property-based (hypothesis, stateful): whatever happens in whatever stage, the daemon's command is safe
after a fault or an e-stop, and motion needs a reset *then* a start, in that order.

The machine starts from a press already in one of the cycle's stages (snapshots of the rig, see rig.py), then
hypothesis interleaves faults, their removal, operator requests (reset, start, return stroke, stop) and
time. Invariants,
checked after every rule:

* a latched safe-stop fault, or an open e-stop chain, means the command is the safe state;
* a latched controlled-stop fault means the pump never speeds up and the cycle is stopping or idle;
* the press moves only after an accepted start or return stroke, and either is accepted only with no fault
  latched, after a reset accepted since the last fault.
"""

from __future__ import annotations

from typing import ClassVar

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from pchps_daemon.core.faults import Level
from pchps_daemon.core.feedback import Measurements
from pchps_daemon.core.model import Stage

from .rig import Rig, ready_rig, rig_in_stage

STAGES = (Stage.IDLE, Stage.FAST_DOWN, Stage.TRANSFER, Stage.SLOW_DOWN, Stage.HOLD, Stage.DECOMPRESS, Stage.FAST_UP)
FAULTS = ("estop", "drive_fault", "position_lost", "valves_lost", "trip", "position_error", "drive_drops_out",
          "p1_open_wire", "work_limit")


def _hook(name: str):  # type: ignore[no-untyped-def]
    def h(_r: Rig, m: Measurements) -> None:
        if name == "trip":
            m.p2 = 24e6
        elif name == "position_error":
            m.position_error = True
        elif name == "p1_open_wire":
            m.p1 = -0.1e6
        elif name == "work_limit":
            m.p1 = 21e6
    return h


class SafeStateMachine(RuleBasedStateMachine):
    snapshots: ClassVar[dict[Stage, Rig]] = {}

    # idle and fast-down twice as often: from there (above the fast-down end) a start is possible at all
    @initialize(stage=st.sampled_from((*STAGES, Stage.IDLE, Stage.FAST_DOWN)))
    def begin(self, stage: Stage) -> None:
        snaps = SafeStateMachine.snapshots
        if not snaps:
            base = ready_rig()
            snaps[Stage.IDLE] = base
            for s in STAGES[1:]:
                snaps[s] = rig_in_stage(base, s, 0.02 if s is Stage.DECOMPRESS else 0.2)
        self.rig = snaps[stage].clone()
        self.moving_allowed = stage is not Stage.IDLE  # the snapshot's cycle was started after a reset
        self.reset_since_fault = True
        self.u_prev = abs(self.rig.sent.speed_rps)

    # -- faults ---------------------------------------------------------------------------------------------
    @rule(name=st.sampled_from(FAULTS))
    def inject(self, name: str) -> None:
        r = self.rig
        if name == "estop":
            r.estop = True
        elif name == "drive_fault":
            r.drive_fault = True
        elif name == "drive_drops_out":
            r.drive_drops_out = True
        elif name == "position_lost":
            r.drop.add("position")
        elif name == "valves_lost":
            r.drop.add("valves")
        else:
            r.hooks.append(_hook(name))
        self._cycle()

    @rule()
    def clear_all(self) -> None:
        r = self.rig
        r.estop = r.drive_fault = r.drive_drops_out = False
        r.drop.clear()
        r.hooks.clear()
        self._cycle()

    # -- operator -------------------------------------------------------------------------------------------
    @rule()
    def reset(self) -> None:
        ok, _ = self.rig.request("reset")
        self._after_cycle()
        if ok:
            self.reset_since_fault = True

    @rule(condition=st.sampled_from((1, 2, 3, 4)))
    def start(self, condition: int) -> None:
        before = self.rig.core.sup.level
        ok, msg = self.rig.request("start", condition)
        if ok:
            assert before is None and self.reset_since_fault, msg
            self.moving_allowed = True
        self._after_cycle()

    @rule()
    def return_stroke(self) -> None:
        before = self.rig.core.sup.level
        ok, msg = self.rig.request("return")
        if ok:
            assert before is None and self.reset_since_fault, msg
            assert self.rig.stage is Stage.IDLE or self.rig.stage is Stage.DECOMPRESS, (self.rig.stage, msg)
            self.moving_allowed = True
        self._after_cycle()

    @rule()
    def stop(self) -> None:
        self.rig.request("stop")
        self._after_cycle()

    @rule(n=st.sampled_from((1, 3, 10, 50, 200)))
    def wait(self, n: int) -> None:
        for _ in range(n):
            self._cycle()

    # -- checks ---------------------------------------------------------------------------------------------
    def _cycle(self) -> None:
        self.rig.step()
        self._after_cycle()

    def _after_cycle(self) -> None:
        r = self.rig
        lvl = r.core.sup.level
        if lvl is not None:
            self.reset_since_fault = False
            self.moving_allowed = False
        if r.stage is Stage.IDLE:
            self.moving_allowed = False
        cmd = r.sent
        if lvl is Level.SAFE_STOP or r.estop:
            assert cmd.is_safe, (r.stage, cmd, [f.message for f in r.core.sup.latched.values()])
        elif lvl is Level.CONTROLLED_STOP:
            assert r.stage in (Stage.STOPPING, Stage.IDLE)
            assert abs(cmd.speed_rps) <= self.u_prev + 1e-9 or cmd.is_safe
        elif not self.moving_allowed:
            assert cmd.is_safe or r.stage is Stage.STOPPING, (r.stage, cmd)
        self.u_prev = abs(cmd.speed_rps)

    @invariant()
    def never_moves_unasked(self) -> None:
        if hasattr(self, "rig") and not self.moving_allowed and self.rig.stage is not Stage.STOPPING:
            assert self.rig.sent.is_safe


SafeStateMachine.TestCase.settings = settings(max_examples=60, stateful_step_count=12, deadline=None,
                                              suppress_health_check=[HealthCheck.too_slow], derandomize=True)
test_safe_state_machine = pytest.mark.filterwarnings("ignore")(SafeStateMachine.TestCase)
