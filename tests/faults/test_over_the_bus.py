"""The fault-injection table, end to end over the bus (issue 6, "Proof").

Each case switches one named fault in the virtual press (or on the bus) while a real cycle runs on the
daemon, then checks, from the frames on the bus and the press's truth plant:

1. the fault is latched with the expected code and its floor reaction level, within ``detect_s`` of the
   moment the press switched it on, and no fault was raised before it;
2. the safe state (ServoCommand Enable=0 and speed 0, ValveCommand all solenoids off) is on the bus within
   ``safe_s`` of the fault, and nothing but safe commands follows;
3. the DaemonStatus frame says FAULTED with a latched code, the sequencer is idle;
4. the true slide comes to rest within ``stop_m`` of where it was when the fault was found;
5. a reset is refused while the cause persists (where the cause is observable), accepted once the fault
   switch is cleared, and moves nothing; motion comes back only with a new start, and only if the slide is
   where a cycle may start (else the start is refused).

Time bounds are stated per case in seconds of the simulated clock (1 ms control cycle).
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass, field
from typing import Any

import pytest

from pchps_daemon.core.faults import FLOOR, FaultCode, Level
from pchps_daemon.core.model import DaemonState, Stage
from pchps_daemon.settings import DaemonConfig
from pchps_daemon.virtual_press.settings import VirtualPressConfig

from .bus_rig import BusBench, short_stroke_config

CYCLE = 0.001
EPS = 1e-9


@dataclass(frozen=True)
class Case:
    name: str
    fault: str  # virtual-press fault switch
    params: dict[str, Any]
    stage: Stage  # where the cycle is when the fault is switched on
    code: FaultCode
    detect_s: float  # fault on -> latched
    safe_s: float  # fault on -> safe commands on the bus
    stop_m: float | None = 0.004  # slide travel from detection to rest (None: not the daemon's to bound)
    persists: bool = True  # a reset is refused while the fault switch is on
    extra_s: float = 0.25  # time in the stage before the fault
    short: bool = False  # short-stroke cycle (reaches slow-down / hold / fast-up quickly)
    group: str = ""
    also: frozenset[FaultCode] = field(default_factory=frozenset)  # other codes that may latch with it
    workpiece_y_m: float | None = None  # a workpiece in the virtual press, first contact at this position
    cycle: dict[str, Any] = field(default_factory=dict)  # daemon config overrides
    limits: dict[str, Any] = field(default_factory=dict)


def c(name: str, fault: str, params: dict[str, Any], stage: Stage, code: FaultCode, detect_s: float,
      safe_s: float | None = None, **kw: Any) -> Case:
    """``safe_s`` defaults to detection plus the one cycle that sends the safe commands."""
    return Case(name, fault, params, stage, code, detect_s, detect_s + CYCLE if safe_s is None else safe_s, **kw)


FD, SD, HOLD, FU = Stage.FAST_DOWN, Stage.SLOW_DOWN, Stage.HOLD, Stage.FAST_UP
S4 = 4 * CYCLE  # a source lost: > stale_cycles (3) periods without a valid frame
VALVE_PERIOD = 0.010  # ValveStatus cycle time (DBC)
FU_STOP = 0.005  # slide travel after a stop in fast-up (52 mm/s upward): the 4 mm default is for fast-down
RAMP = 0.16  # controlled stop: pump ramp from fast-down speed to zero (20 rev/s at 200 rev/s^2 = 0.1 s) + margin

CASES: list[Case] = [
    # ---- position transducer
    c("position_frames_stop_mid_stroke", "position_dropout", {}, FD, FaultCode.POSITION_LOST, S4,
      group="sensor"),
    c("position_frozen", "position_freeze", {}, FD, FaultCode.POSITION_FROZEN, 0.25 + 3 * CYCLE, persists=False,
      stop_m=None, group="sensor"),  # the slide ran on unseen for the frozen window: bound checked below
    c("position_repeated_spikes", "position_spike", {"magnitude_m": 0.005, "every_s": 0.05}, FD,
      FaultCode.POSITION_SPIKES, 0.05 + 3 * CYCLE, persists=False, group="sensor"),
    c("position_step_5mm", "position_offset", {"offset_m": 0.005}, FD, FaultCode.POSITION_SPIKES, 3 * CYCLE,
      persists=False, group="sensor"),
    c("position_out_of_range_high", "position_out_of_range", {"end": "high"}, FD, FaultCode.POSITION_OUT_OF_RANGE,
      3 * CYCLE, group="sensor", also=frozenset({FaultCode.POSITION_SPIKES})),
    c("position_out_of_range_low", "position_out_of_range", {"end": "low"}, SD, FaultCode.POSITION_OUT_OF_RANGE,
      3 * CYCLE, short=True, group="sensor", also=frozenset({FaultCode.POSITION_SPIKES})),
    c("position_sensor_error", "position_sensor_error", {}, SD, FaultCode.POSITION_SENSOR_ERROR, 2 * CYCLE,
      short=True, group="sensor"),
    # ---- pressure transducers
    c("p1_open_wire", "pressure_open_wire", {"sensor": "p1"}, FD, FaultCode.PRESSURE_SENSOR_ERROR, 2 * CYCLE,
      group="sensor"),
    c("p2_open_wire_in_hold", "pressure_open_wire", {"sensor": "p2"}, HOLD, FaultCode.PRESSURE_SENSOR_ERROR,
      2 * CYCLE, short=True, extra_s=0.1, group="sensor"),
    c("p1_stuck", "pressure_stuck", {"sensor": "p1"}, FD, FaultCode.PRESSURE_STUCK, 1.0 + 3 * CYCLE,
      1.0 + 3 * CYCLE + RAMP, persists=False, extra_s=0.1, group="sensor"),
    c("p1_implausible_vs_torque", "pressure_offset", {"sensor": "p1", "offset_pa": 10e6}, FD,
      FaultCode.PRESSURE_IMPLAUSIBLE, 0.2 + 3 * CYCLE, 0.2 + 3 * CYCLE + RAMP, persists=False, group="sensor"),
    # ---- frames and the bus
    c("position_bad_crc", "frame_bad_crc", {"frame": "PositionFeedback"}, FD, FaultCode.POSITION_LOST, S4,
      group="bus"),
    c("position_counter_repeated", "frame_repeat_counter", {"frame": "PositionFeedback"}, FD,
      FaultCode.POSITION_LOST, S4, group="bus"),
    c("position_frames_late", "frame_delay", {"frame": "PositionFeedback", "delay_s": 0.01}, FD,
      FaultCode.POSITION_LOST, S4, persists=False, group="bus"),
    c("p1_wrong_length", "frame_wrong_length", {"frame": "PressureP1Feedback", "dlc": 4}, SD,
      FaultCode.PRESSURE_P1_LOST, S4, short=True, group="bus"),
    c("p2_frames_stop", "frame_drop", {"frame": "PressureP2Feedback"}, FD, FaultCode.PRESSURE_P2_LOST, S4,
      group="bus"),
    c("drive_heartbeat_lost", "frame_drop", {"frame": "ServoStatus"}, FU, FaultCode.DRIVE_HEARTBEAT_LOST, S4,
      short=True, extra_s=0.1, stop_m=FU_STOP, group="bus"),
    c("valve_status_bad_crc", "frame_bad_crc", {"frame": "ValveStatus"}, HOLD, FaultCode.VALVE_IO_LOST,
      4 * VALVE_PERIOD + 2 * CYCLE, short=True, extra_s=0.1, group="bus"),
    c("every_frame_stops", "frame_drop", {"frame": "all"}, FD, FaultCode.POSITION_LOST, S4, group="bus",
      also=frozenset({FaultCode.PRESSURE_P1_LOST, FaultCode.PRESSURE_P2_LOST, FaultCode.DRIVE_HEARTBEAT_LOST,
                      FaultCode.VALVE_IO_LOST})),
    # ---- servo drive
    c("drive_fault_in_fast_down", "drive_fault", {}, FD, FaultCode.DRIVE_FAULT, 3 * CYCLE, group="drive"),
    c("drive_fault_in_fast_up", "drive_fault", {"code": 3}, FU, FaultCode.DRIVE_FAULT, 3 * CYCLE, short=True,
      extra_s=0.1, stop_m=FU_STOP, group="drive"),
    c("drive_leaves_enabled", "drive_disable", {"state": "ready"}, SD, FaultCode.DRIVE_NOT_ENABLED, 3 * CYCLE,
      persists=False, short=True, group="drive"),
    c("drive_quick_stop_on_its_own", "drive_disable", {"state": "quick_stop"}, FD, FaultCode.DRIVE_NOT_ENABLED,
      3 * CYCLE, persists=False, group="drive"),
    # ---- valves, safety chain, I/O
    c("spool_2dt_stuck_open", "valve_stuck", {"solenoid": 2, "state": "open"}, FD, FaultCode.SPOOL_MISMATCH, 0.1,
      persists=False, group="hydraulics"),
    c("spool_1dt_stuck_closed", "valve_stuck", {"solenoid": 1, "state": "closed"}, SD, FaultCode.SPOOL_MISMATCH,
      0.1 + VALVE_PERIOD, persists=False, short=True, group="hydraulics"),
    c("spool_feedback_wrong", "spool_feedback_wrong", {"solenoid": 1}, SD, FaultCode.SPOOL_MISMATCH,
      VALVE_PERIOD + 2 * CYCLE, persists=False, short=True, group="hydraulics"),
    c("valve_io_error_in_hold", "valve_io_error", {}, HOLD, FaultCode.VALVE_IO_ERROR, VALVE_PERIOD + 2 * CYCLE,
      short=True, extra_s=0.1, group="drive"),
    c("estop_in_fast_down_no_sto", "estop", {"sto": 0}, FD, FaultCode.ESTOP, VALVE_PERIOD + 2 * CYCLE,
      group="drive", also=frozenset({FaultCode.SPOOL_MISMATCH})),
    c("estop_with_sto_in_fast_up", "estop", {"sto": 1}, FU, FaultCode.ESTOP, VALVE_PERIOD + 2 * CYCLE, short=True,
      extra_s=0.1, stop_m=FU_STOP, group="drive",
      also=frozenset({FaultCode.DRIVE_NOT_ENABLED, FaultCode.SPOOL_MISMATCH})),
    # ---- hydraulics and mechanics
    # in hold the position controller fights a leak; within the drift monitor's settle time the following
    # error catches it first (2 mm floor); at rest with the pump off the drift monitor does
    c("balance_valve_leaks_in_hold", "balance_leak", {"coeff_m3_s_pa": 1e-10}, HOLD, FaultCode.FOLLOWING_ERROR,
      0.4, stop_m=None, persists=False, short=True, extra_s=0.1, group="hydraulics",
      also=frozenset({FaultCode.HOLD_DRIFT})),
    c("balance_valve_leaks_at_rest", "balance_leak", {"coeff_m3_s_pa": 1e-10}, Stage.IDLE, FaultCode.HOLD_DRIFT,
      0.15, 0.15 + CYCLE, stop_m=None, persists=False, extra_s=0.6, group="hydraulics"),
    c("overspeed_from_external_force", "extra_force", {"force_n": 2e4}, FD, FaultCode.OVERSPEED, 0.05,
      stop_m=None, persists=False, group="hydraulics"),
    # an unexpected part under the slide (workpiece 1.5 mm below the changeover, 12 mm slow-down): the slide
    # lags its reference, the following error stops it; with a tool's working limit of 8 MPa, that limit first
    c("obstruction_in_slow_down", "none", {}, SD, FaultCode.FOLLOWING_ERROR, 1.5, short=True, extra_s=0.0,
      persists=False, group="hydraulics", workpiece_y_m=0.0715, cycle={"custom_travel_m": 0.012}),
    c("pressure_above_working_limit", "none", {}, SD, FaultCode.PRESSURE_WORK_LIMIT, 1.5, 1.5 + RAMP, short=True,
      extra_s=0.0, persists=False, group="hydraulics", workpiece_y_m=0.0715, cycle={"custom_travel_m": 0.012},
      limits={"pressure_work_limit_pa": 8e6, "pressure_trip_pa": 12e6}),
]


def _cfg(case: Case) -> DaemonConfig:
    cfg = short_stroke_config() if case.short else DaemonConfig()
    return dataclasses.replace(cfg, cycle=dataclasses.replace(cfg.cycle, **case.cycle),
                               limits=dataclasses.replace(cfg.limits, **case.limits))


def _press_cfg(case: Case) -> VirtualPressConfig:
    pc = VirtualPressConfig()
    if case.workpiece_y_m is None:
        return pc
    wp = dataclasses.replace(pc.plant.workpiece, enabled=True, contact_y_m=case.workpiece_y_m)
    return dataclasses.replace(pc, plant=dataclasses.replace(pc.plant, workpiece=wp))


@pytest.mark.parametrize("case", CASES, ids=[k.name for k in CASES])
def test_fault_over_the_bus(case: Case) -> None:
    cfg = _cfg(case)
    with BusBench(cfg, _press_cfg(case)) as bb:
        condition = 0 if case.short else 1
        bb.run_to(case.stage, case.extra_s, condition)
        sup, press = bb.core.sup, bb.press
        t_on = bb.t if case.fault == "none" else bb.inject(case.fault, **case.params)

        # 1. detected, latched, right level, nothing before it
        bb.wait(lambda: case.code in sup.latched, case.detect_s + 0.5, case.code.name)
        f = sup.latched[case.code]
        first = min(ff.t for ff in sup.latched.values())
        assert first >= t_on - EPS, [ff.message for ff in sup.latched.values()]
        assert f.t - t_on <= case.detect_s + EPS, f"{case.code.name} after {(f.t - t_on) * 1e3:.1f} ms"
        assert f.level >= FLOOR[case.code] and f.level > Level.WARNING
        assert set(sup.latched) <= {case.code, *case.also}, [ff.message for ff in sup.latched.values()]
        y_det = press.plant.y

        # 2. safe state on the bus within the bound, and only safe commands after it
        bb.run(max(0.4, case.safe_s - (bb.t - t_on) + 0.3))
        servo, valve = bb.tap.first_safe(first)
        assert servo is not None and valve is not None, bb.tap.unsafe_since(first)[-3:]
        assert servo - t_on <= case.safe_s + EPS and valve - t_on <= case.safe_s + EPS, (servo - t_on, valve - t_on)
        t_safe = max(servo, valve)
        assert not bb.tap.unsafe_since(t_safe)

        # 3. the status frame and the core say FAULTED, the cycle is over
        status = bb.tap.since(t_safe, "DaemonStatus")
        assert status and all(v["State"] == DaemonState.FAULTED and v["ActiveFault"] in {int(k) for k in sup.latched}
                              for _, _, v in status)
        assert bb.core.state is DaemonState.FAULTED and bb.stage is Stage.IDLE

        # 4. the slide is at rest, within the stated distance of where the fault was found
        if case.stop_m is not None:
            assert abs(press.plant.v) < 1e-3, press.plant.v
            assert abs(press.plant.y - y_det) < case.stop_m, f"slide ran {(press.plant.y - y_det) * 1e3:.2f} mm"

        # 5. reset: refused while the cause persists, accepted after; never moves; a new start is needed
        if case.persists:
            ok, msg = bb.request("reset")
            assert not ok and "cause persists" in msg, msg
            assert case.code in sup.latched
        ok, msg = bb.request("start", condition)
        assert not ok and "fault latched" in msg, msg
        press.clear()
        bb.run(0.05)
        t_reset = bb.t
        ok, msg = bb.request("reset")  # one reset is enough, a drive fault included: the core waits for the
        assert ok, msg  # drive to acknowledge the FaultReset edge this request sent
        assert not sup.latched
        bb.run(0.2)
        assert not bb.tap.unsafe_since(t_reset) and bb.stage is Stage.IDLE
        assert bb.core.state is DaemonState.READY and abs(press.plant.v) < 1e-3
        # motion only after a new start, and only where a cycle may start
        y_fast_end = cfg.cycle.slow_down_start_m - cfg.cycle.brake_distance_m
        t_start = bb.t
        ok, msg = bb.request("start", condition)
        if bb.bench.daemon.meas.y > y_fast_end:  # what the core compares
            assert not ok and "return it to the top first" in msg, msg
            bb.run(0.05)
            assert not bb.tap.unsafe_since(t_reset)
        else:
            assert ok, msg
            bb.run(0.03)
            moving = bb.tap.unsafe_since(t_reset)
            assert moving and moving[0][0] >= t_start - EPS, moving[:2]


def test_the_table_covers_every_group() -> None:
    assert {k.group for k in CASES} >= {"sensor", "bus", "drive", "hydraulics"}
    assert len({k.name for k in CASES}) == len(CASES)


def test_position_frozen_reaction_bounds_travel_to_the_window() -> None:
    """The frozen transducer hides the slide for the whole window: bound the run-on by window x speed."""
    case = next(k for k in CASES if k.name == "position_frozen")
    with BusBench(DaemonConfig()) as bb:
        bb.run_to(case.stage, case.extra_s, 1)
        y_on = bb.press.plant.y
        v_on = bb.press.plant.v
        bb.inject(case.fault)
        bb.wait(lambda: case.code in bb.core.sup.latched, case.detect_s + 0.1)
        bb.run(0.3)
        window = bb.bench.daemon.cfg.limits.frozen_window_s
        assert abs(bb.press.plant.y - y_on) < v_on * (window + 4 * CYCLE) + 0.004
        assert abs(bb.press.plant.v) < 1e-3


def test_a_single_position_spike_is_filtered_over_the_bus() -> None:
    """One 5 mm spike in fast-down: filtered and counted, the cycle goes on (no stop, no fault)."""
    with BusBench(DaemonConfig()) as bb:
        bb.run_to(Stage.FAST_DOWN, 0.2, 1)
        t_on = bb.inject("position_spike", magnitude_m=0.005, every_s=0.0)
        bb.run(0.1)
        assert not bb.core.sup.latched
        assert bb.stage is Stage.FAST_DOWN and not any(
            n == "ServoCommand" and v["Enable"] == 0 for _, n, v in bb.tap.since(t_on))


def test_sporadic_bad_crc_is_a_warning_over_the_bus() -> None:
    """Every 20th position frame with a bad CRC: 50 rejected per second > frame_error_limit (10 per 1 s) is a
    warning; the frames in between keep the source fresh, so the cycle goes on."""
    with BusBench(DaemonConfig()) as bb:
        bb.run_to(Stage.FAST_DOWN, 0.1, 1)
        t_on = bb.inject("frame_bad_crc", frame="PositionFeedback", every=20)
        bb.wait(lambda: FaultCode.FRAME_ERRORS in bb.core.sup.latched, 0.5)
        f = bb.core.sup.latched[FaultCode.FRAME_ERRORS]
        assert f.level is Level.WARNING and f.t - t_on <= 11 * 0.02 + EPS
        bb.run(0.05)
        assert set(bb.core.sup.latched) == {FaultCode.FRAME_ERRORS}
        assert bb.stage is Stage.FAST_DOWN and bb.core.state is not DaemonState.FAULTED
        assert bb.bench.daemon.meas.frames_rejected >= 10
        assert any(n == "ServoCommand" and v["Enable"] == 1 for _, n, v in bb.tap.since(bb.t - 0.01))


def test_drive_ignoring_commands_is_found_when_the_command_changes_and_the_valves_stop_the_slide() -> None:
    """A hung drive interface in fast-down keeps 20 rev/s whatever it is told. The daemon cannot see it while
    its own command is constant; once the command departs (braking before the changeover) the speed is off
    the command by more than ``drive_speed_tolerance_rps`` and after ``drive_speed_window_s`` it is a safe
    stop: every solenoid off, so the balance valve holds the slide although the pump still turns (taking
    the torque off is STO's job, not the daemon's)."""
    cfg = short_stroke_config()  # fast-down brakes 0.6 s after the start
    lim = cfg.limits
    with BusBench(cfg) as bb:
        bb.run_to(Stage.FAST_DOWN, 0.25, 0)
        t_on = bb.inject("drive_ignore_commands")
        held_rps = bb.press.drive.setpoint_rps
        bb.wait(lambda: FaultCode.DRIVE_NOT_FOLLOWING in bb.core.sup.latched, 5.0)
        f = bb.core.sup.latched[FaultCode.DRIVE_NOT_FOLLOWING]
        y_det = bb.press.plant.y
        departs = next(t for t, _, v in bb.tap.since(t_on, "ServoCommand")
                       if abs(v["SpeedSetpoint"] / 60.0 - held_rps) > lim.drive_speed_tolerance_rps)
        slew_s = lim.drive_speed_tolerance_rps / cfg.control.slew_rps_per_s
        assert 0.0 <= f.t - departs <= lim.drive_speed_window_s + slew_s + 3 * CYCLE, (f.t - departs)
        bb.run(0.4)
        servo, valve = bb.tap.first_safe(f.t)
        assert servo is not None and valve is not None and max(servo, valve) - f.t <= CYCLE + EPS
        assert not bb.tap.unsafe_since(max(servo, valve))
        assert abs(bb.press.plant.motor_speed_rps - held_rps) < 1.0  # the drive still turns the pump ...
        assert abs(bb.press.plant.v) < 1e-3 and abs(bb.press.plant.y - y_det) < 0.004  # ... the slide is held
        bb.press.clear()
        bb.run(0.2)
        ok, msg = bb.request("reset")
        assert ok, msg


# ---- operator input -------------------------------------------------------------------------------------
def test_start_while_faulted_is_refused_and_sends_no_motion() -> None:
    with BusBench() as bb:
        bb.wait(bb.bench.daemon.sources_fresh, 1.0)
        t0 = bb.t
        ok, msg = bb.request("start", 1)  # the daemon came up with `restarted` latched
        assert not ok and "fault latched (restarted)" in msg, msg
        bb.inject("estop")
        bb.run(0.05)
        ok, msg = bb.request("start", 1)
        assert not ok and "fault latched" in msg
        bb.run(0.05)
        assert not bb.tap.unsafe_since(t0) and bb.stage is Stage.IDLE


def test_start_with_the_slide_below_the_fast_down_end_is_refused_until_a_return_stroke() -> None:
    """A fault in slow-down leaves the slide below the changeover: after the reset a start is refused
    (return it to the top first) and nothing moves. A return stroke is refused while the fault is
    latched; after the reset it takes the slide to the top through decompress and fast-up, counts no
    cycle, and a start is accepted again."""
    cfg = short_stroke_config()
    with BusBench(cfg) as bb:
        bb.run_to(Stage.SLOW_DOWN, 0.1, 0)
        bb.inject("estop")
        bb.wait(lambda: FaultCode.ESTOP in bb.core.sup.latched, 0.05)
        bb.press.clear()
        bb.run(0.05)
        ok, msg = bb.request("return")
        assert not ok and "fault latched" in msg, msg
        ok, msg = bb.request("reset")
        assert ok, msg
        t0 = bb.t
        ok, msg = bb.request("start", 0)
        assert not ok and "return it to the top first" in msg, msg
        bb.run(0.05)
        assert not bb.tap.unsafe_since(t0)
        done = bb.core.seq.cycles_done
        ok, msg = bb.request("return")
        assert ok, msg
        stages = set()
        deadline = bb.t + 20.0
        while bb.stage is not Stage.IDLE and bb.t < deadline:
            stages.add(bb.stage)
            bb.run(0.01)
        assert stages == {Stage.DECOMPRESS, Stage.FAST_UP}, stages
        assert bb.stage is Stage.IDLE and not bb.core.sup.latched
        assert bb.press.plant.y <= bb.bench.daemon.cfg.cycle.top_m + 1e-3 and abs(bb.press.plant.v) < 0.02
        assert bb.core.seq.cycles_done == done  # a return stroke is not a press cycle
        ok, msg = bb.request("return")
        assert not ok and "nothing to return" in msg, msg
        ok, msg = bb.request("start", 0)
        assert ok, msg


@pytest.mark.parametrize("condition", [5, -1, 99])
def test_start_with_a_bad_condition_number_is_refused(condition: int) -> None:
    with BusBench() as bb:
        bb.prepare()
        t0 = bb.t
        ok, msg = bb.request("start", condition)
        assert not ok and str(condition) in msg, msg
        bb.run(0.03)
        assert not bb.tap.unsafe_since(t0) and bb.stage is Stage.IDLE and not bb.core.sup.latched


def test_reset_with_the_cause_present_then_gone_moves_nothing() -> None:
    """Reset during a drive fault at rest: refused; after the fault goes: accepted once, one FaultReset edge
    on the bus, Enable stays 0."""
    with BusBench() as bb:
        bb.prepare()
        bb.inject("drive_fault")
        bb.wait(lambda: FaultCode.DRIVE_FAULT in bb.core.sup.latched, 3 * CYCLE + EPS)
        t0 = bb.t
        ok, msg = bb.request("reset")
        assert not ok and "drive in fault" in msg
        bb.press.clear()
        bb.run(0.02)
        ok, msg = bb.request("reset")
        assert ok, msg
        bb.run(0.05)
        servo = [v for _, _, v in bb.tap.since(t0, "ServoCommand")]
        assert all(v["Enable"] == 0 and v["SpeedSetpoint"] == 0.0 for v in servo)
        bits = [0] + [v["FaultReset"] for v in servo]
        edges = sum(1 for a, b in itertools.pairwise(bits) if b and not a)
        assert edges == 2  # one per reset request, refused or not; the drive acts on the edge
        assert bb.core.state is DaemonState.READY


def test_operator_stop_mid_stroke_is_a_controlled_stop_on_the_bus() -> None:
    with BusBench() as bb:
        bb.run_to(Stage.FAST_DOWN, 0.3, 1)
        t0 = bb.t
        ok, msg = bb.request("stop")
        assert ok, msg
        bb.run(0.4)
        servo, valve = bb.tap.first_safe(t0)
        assert servo is not None and valve is not None
        assert max(servo, valve) - t0 <= RAMP and not bb.tap.unsafe_since(max(servo, valve))
        assert abs(bb.press.plant.v) < 1e-3 and bb.stage is Stage.IDLE

