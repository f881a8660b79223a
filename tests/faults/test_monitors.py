"""Monitors whose cause is easier to state on synthetic measurements than to make the plant produce:
soft limits (direction-aware), changeover overrun, stage time-outs, the spike filter, and the warnings
that must *not* stop the press (error-passive, sporadic frame errors)."""

from __future__ import annotations

import dataclasses
import itertools

import pytest

from pchps_daemon.core.faults import FaultCode, Level
from pchps_daemon.core.feedback import Measurements
from pchps_daemon.core.model import DriveState, Stage
from pchps_daemon.core.supervisor import CycleContext, Supervisor
from pchps_daemon.settings import CycleSettings, DaemonConfig, LimitSettings

from .rig import Rig, ready_rig, rig_in_stage

DOWN = (True, False, False, False)
UP = (False, True, False, False)
FAST_DOWN_VALVES = (True, False, True, True)


def healthy(y: float = 0.1) -> Measurements:
    m = Measurements(y=y, p1=0.3e6, p2=1.2e6, drive_state=DriveState.ENABLED, estop_ok=True)
    for k in m.age:
        m.age[k] = 0
    return m


def sup(**limits: object) -> Supervisor:
    return Supervisor(dataclasses.replace(LimitSettings(), **limits), 0.001)


# -- soft limits -------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("y", "sol", "u", "faults"), [
    (0.321, DOWN, 5.0, True),  # beyond the bottom limit, pumping down: fault
    (0.321, FAST_DOWN_VALVES, 20.0, True),  # 4DT open: gravity down
    (0.321, UP, 5.0, False),  # beyond it but moving back up: allowed
    (0.321, DOWN, 0.0, False),  # 1DT on, pump still: the balance valve holds, no motion out
    (-0.001, UP, 5.0, True),  # above the top limit, moving up
    (-0.001, DOWN, 5.0, False),  # above it, moving back down
    (0.2, DOWN, 5.0, False),  # inside
])
def test_soft_limits_only_stop_motion_further_out(y: float, sol: tuple[bool, bool, bool, bool], u: float,
                                                   faults: bool) -> None:
    s = sup()
    m = healthy(y)
    m.spool = sol
    c = CycleContext(stage=Stage.JOG, u_cmd=u, sol_cmd=sol, drive_expected=True, enable_age_s=1.0)
    s.check(1.0, m, c)
    assert (FaultCode.SOFT_LIMIT in s.latched) is faults, [f.message for f in s.latched.values()]
    if faults:
        assert s.level is Level.SAFE_STOP


def test_clip_position_into_soft_limits() -> None:
    s = sup(soft_min_m=0.001, soft_max_m=0.3)
    assert s.clip_position(0.5) == 0.3 and s.clip_position(-1.0) == 0.001 and s.clip_position(0.2) == 0.2


def test_a_cycle_ending_beyond_the_soft_limit_is_refused() -> None:
    cy = dataclasses.replace(CycleSettings(), condition=0, custom_travel_m=0.04)  # 270 + 40 = 310 mm
    lim = dataclasses.replace(LimitSettings(), soft_max_m=0.30)
    rig = ready_rig(DaemonConfig(cycle=cy, limits=lim))
    ok, msg = rig.request("start")
    assert not ok and "outside the soft limits" in msg, msg
    assert rig.stage is Stage.IDLE and rig.sent.is_safe


# -- stages ------------------------------------------------------------------------------------------------
def test_changeover_passed_in_fast_mode_is_a_safe_stop() -> None:
    cy = CycleSettings()
    s = sup()
    m = healthy(cy.slow_down_start_m + 0.0021)
    c = CycleContext(stage=Stage.TRANSFER, stage_elapsed_s=0.2, u_cmd=1.0, sol_cmd=DOWN, drive_expected=True)
    m.spool = DOWN
    s.check(1.0, m, c)
    assert FaultCode.CHANGEOVER_OVERRUN in s.latched and s.level is Level.SAFE_STOP
    s2 = sup()
    m.y = cy.slow_down_start_m + 0.0019  # within the allowed overrun
    s2.check(1.0, m, c)
    assert FaultCode.CHANGEOVER_OVERRUN not in s2.latched


@pytest.mark.parametrize("stage", [Stage.FAST_DOWN, Stage.TRANSFER, Stage.FAST_UP, Stage.STOPPING])
def test_open_loop_stage_time_out(stage: Stage) -> None:
    cy = CycleSettings()
    for elapsed, expect in ((cy.stage_timeout_s - 0.001, False), (cy.stage_timeout_s + 0.001, True)):
        s = sup()
        s.check(100.0, healthy(), CycleContext(stage=stage, stage_elapsed_s=elapsed))
        assert (FaultCode.STAGE_TIMEOUT in s.latched) is expect


def test_stage_time_out_stops_a_real_cycle() -> None:
    """Fast-down takes ~2.7 s here; with a 1.5 s limit the time-out ends it in a controlled stop."""
    cfg = DaemonConfig(cycle=dataclasses.replace(CycleSettings(), stage_timeout_s=1.5))
    rig = ready_rig(cfg)
    ok, _ = rig.request("start", 1)
    assert ok
    took = rig.run_until(lambda r: r.latched(FaultCode.STAGE_TIMEOUT), 2.0)
    assert took is not None and abs(took - 1.5) < 0.005
    assert rig.run_until(lambda r: r.sent.is_safe, 0.2) is not None


# -- the spike filter --------------------------------------------------------------------------------------
def test_one_spike_is_filtered_and_counted_not_a_fault() -> None:
    base = ready_rig()
    rig = rig_in_stage(base, Stage.FAST_DOWN, 0.5)
    k = [0]

    def spike(_r: Rig, m: Measurements) -> None:
        k[0] += 1
        if k[0] == 5:
            m.y += 0.01

    rig.hooks.append(spike)
    seen: list[float] = []
    for _ in range(20):
        rig.step()
        seen.append(rig.core.row[4])  # the position the core used
    assert rig.core.sup.spikes_filtered == 1
    assert not rig.core.sup.latched and rig.stage is Stage.FAST_DOWN
    assert max(abs(b - a) for a, b in itertools.pairwise(seen)) < 0.001  # the 10 mm never got through


def test_spikes_repeated_within_the_window_are_a_fault() -> None:
    s = sup(position_spike_limit=3, position_spike_window_s=0.5)
    m = healthy(0.1)
    c = CycleContext()
    t = 0.0
    for k in range(400):
        t = k * 0.001
        m.y = 0.1 + (0.01 if k in (100, 200, 300) else 0.0)
        s.filter_position(t, m)
        s.check(t, m, c)
        if k < 300:
            assert FaultCode.POSITION_SPIKES not in s.latched
    assert FaultCode.POSITION_SPIKES in s.latched and s.spikes_filtered == 3
    s2 = sup(position_spike_limit=3, position_spike_window_s=0.15)  # same spikes, further apart than the window
    for k in range(400):
        m.y = 0.1 + (0.01 if k in (100, 200, 300) else 0.0)
        s2.filter_position(k * 0.001, m)
    assert FaultCode.POSITION_SPIKES not in s2.latched and s2.spikes_filtered == 3


# -- warnings: logged, latched until reset, motion goes on -------------------------------------------------
@pytest.fixture(scope="module")
def slowdown() -> Rig:
    return rig_in_stage(ready_rig(), Stage.SLOW_DOWN, 1.0)


def _warn(rig: Rig, code: FaultCode) -> None:
    took = rig.run_until(lambda r: r.latched(code), 0.02)
    assert took is not None
    assert rig.core.sup.latched[code].level is Level.WARNING and rig.core.sup.level is None
    rig.run(0.2)
    assert rig.stage is Stage.SLOW_DOWN and not rig.sent.is_safe
    rig.hooks.clear()
    ok, _ = rig.request("reset")
    assert ok and not rig.core.sup.latched


def test_error_passive_is_a_warning(slowdown: Rig) -> None:
    rig = slowdown.clone()
    rig.hooks.append(lambda _r, m: setattr(m, "bus_error_passive", True))
    _warn(rig, FaultCode.BUS_ERROR_PASSIVE)


def test_frame_errors_above_the_rate_are_a_warning(slowdown: Rig) -> None:
    rig = slowdown.clone()
    lim = rig.cfg.limits
    rig.hooks.append(lambda _r, m: setattr(m, "frames_rejected", m.frames_rejected + 1))
    _warn(rig, FaultCode.FRAME_ERRORS)
    assert rig.core.sup.history[-1].message.startswith(f"{lim.frame_error_limit + 1} frames rejected")


def test_sporadic_frame_errors_below_the_rate_are_only_counted(slowdown: Rig) -> None:
    rig = slowdown.clone()
    k = [0]

    def sometimes(_r: Rig, m: Measurements) -> None:
        k[0] += 1
        if k[0] % 200 == 0:  # 5 per second, limit 10 per second
            m.frames_rejected += 1

    rig.hooks.append(sometimes)
    rig.run(1.5)
    assert not rig.core.sup.latched and rig.m.frames_rejected >= 7


def test_escalated_fault_becomes_a_safe_stop() -> None:
    s = sup(escalate="hold_drift, pressure_stuck")
    f = s.raise_fault(FaultCode.HOLD_DRIFT, "x", 0.0)
    assert f is not None and f.level is Level.SAFE_STOP
    g = s.raise_fault(FaultCode.STAGE_TIMEOUT, "x", 0.0, level=Level.WARNING)  # never below the floor
    assert g is not None and g.level is Level.CONTROLLED_STOP


def test_a_stop_in_fast_down_closes_the_gravity_bypass_at_once() -> None:
    """Controlled stop (operator stop here): 4DT drops in the same cycle, so the balance valve brakes the
    slide while the pump ramps down; it stops about as short as a safe stop (~3 mm from 95 mm/s)."""
    rig = rig_in_stage(ready_rig(), Stage.FAST_DOWN, 0.8)
    assert rig.sent.sol[3] and rig.plant.v > 0.09
    y = rig.plant.y
    ok, _ = rig.request("stop")
    assert ok and rig.stage is Stage.STOPPING and not rig.sent.sol[3] and rig.sent.speed_rps > 0.0
    assert rig.run_until(lambda r: r.stage is Stage.IDLE, 0.5) is not None
    rig.run(0.3)
    assert rig.sent.is_safe and abs(rig.plant.y - y) < 0.005 and abs(rig.plant.v) < 1e-3
