"""The fault-injection table: one case per fault, each through the whole reaction chain.

For every case: inject the fault at a known cycle of a running press cycle (pure core against the truth plant,
see ``rig.py``), then assert

1. detection: the fault's code latches within its stated time bound;
2. reaction: at once the command is the safe state (speed 0, drive disabled, every solenoid off) for a
   safe-stop fault; for a controlled-stop fault the pump never speeds up and the safe state follows within
   the stop ramp;
3. the true slide stops within a stated distance of where it was at detection (where the fault leaves the
   balance valve able to hold it);
4. latching: with the cause removed the fault stays latched and the command stays safe;
5. reset is refused while the cause persists (where the cause is a state that persists);
6. after a reset nothing moves until a new start, and a new start is accepted.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import pytest

from pchps_daemon.core.cycle import Request
from pchps_daemon.core.faults import FLOOR, FaultCode, Level
from pchps_daemon.core.feedback import Measurements
from pchps_daemon.core.model import Stage

from .rig import Rig, ready_rig, rig_in_stage

CYCLE = 0.001


@dataclass(frozen=True)
class Case:
    name: str
    stage: Stage  # where the press is when the fault comes
    inject: Callable[[Rig], None]
    clear: Callable[[Rig], None]
    code: FaultCode
    bound_s: float  # detection time bound
    persists: bool = False  # the cause is a state a reset must see gone
    stop_m: float | None = 0.006  # the true slide stops within this of its position at detection
    extra_s: float = 0.5  # how far into the stage the fault comes


def hook(fn: Callable[[Measurements], None]) -> Callable[[Rig], None]:
    return lambda r: r.hooks.append(lambda _r, m: fn(m))


def unhook(r: Rig) -> None:
    r.hooks.clear()


def drop(src: str) -> Callable[[Rig], None]:
    return lambda r: r.drop.add(src)


def undrop(r: Rig) -> None:
    r.drop.clear()


def setter(obj: Callable[[Rig], object], attr: str, on: object, off: object) -> tuple[Callable[[Rig], None],
                                                                                     Callable[[Rig], None]]:
    return (lambda r: setattr(obj(r), attr, on)), (lambda r: setattr(obj(r), attr, off))


def _nan_controller(r: Rig) -> None:
    assert r.core.active is not None
    r.core.active.step = lambda inp: math.nan  # type: ignore[method-assign]


def _fix_controller(r: Rig) -> None:
    r.core.controllers.clear()
    r.core.active = None


def _set(name: str, value: object) -> Callable[[Measurements], None]:
    return lambda m: setattr(m, name, value)


def _half(name: str) -> Callable[[Measurements], None]:
    return lambda m: setattr(m, name, getattr(m, name) * 0.5)


def _add(name: str, value: float) -> Callable[[Measurements], None]:
    return lambda m: setattr(m, name, getattr(m, name) + value)


_pos_frozen = setter(lambda r: r.pos, "frozen", True, False)
_pos_step = setter(lambda r: r.pos, "offset", 0.005, 0.0)
_p1_stuck = setter(lambda r: r.p1s, "frozen", True, False)
_p1_offset = setter(lambda r: r.p1s, "offset", 10e6, 0.0)
_force = setter(lambda r: r.plant.faults, "extra_force_n", 2e4, 0.0)
_leak_fast = setter(lambda r: r.plant.faults, "balance_leak", 1e-10, 0.0)
_leak_slow = setter(lambda r: r.plant.faults, "balance_leak", 1e-11, 0.0)
_stuck_2dt = setter(lambda r: r.plant.faults, "stuck", (None, True, None, None), (None, None, None, None))
_drive_fault = setter(lambda r: r, "drive_fault", True, False)
_drive_out = setter(lambda r: r, "drive_drops_out", True, False)
_estop = setter(lambda r: r, "estop", True, False)


def _drive_ignores(r: Rig) -> None:
    """The drive stops listening; it shows when the daemon asks for something else (an operator stop)."""
    r.drive_ignores = True
    r.core.submit(Request("stop"))


def _drive_listens(r: Rig) -> None:
    r.drive_ignores = False


_io = setter(lambda r: r, "io_error", True, False)
N = 3 + 2  # stale_cycles + 1 cycles to go stale, + 1 to react

CASES = [
    # frames and sources
    Case("position_frames_stop", Stage.FAST_DOWN, drop("position"), undrop, FaultCode.POSITION_LOST, N * CYCLE, True),
    Case("p1_frames_stop", Stage.SLOW_DOWN, drop("p1"), undrop, FaultCode.PRESSURE_P1_LOST, N * CYCLE, True),
    Case("p2_frames_stop", Stage.HOLD, drop("p2"), undrop, FaultCode.PRESSURE_P2_LOST, N * CYCLE, True),
    Case("drive_heartbeat_lost", Stage.FAST_UP, drop("drive"), undrop, FaultCode.DRIVE_HEARTBEAT_LOST,
         N * CYCLE, True),
    Case("valve_status_lost", Stage.FAST_DOWN, drop("valves"), undrop, FaultCode.VALVE_IO_LOST, N * CYCLE, True),
    Case("bus_off", Stage.FAST_DOWN, hook(_set("bus_error", "bus-off")), unhook, FaultCode.BUS_ERROR, 2 * CYCLE,
         True),
    # position transducer
    Case("position_sensor_error", Stage.SLOW_DOWN, hook(_set("position_error", True)), unhook,
         FaultCode.POSITION_SENSOR_ERROR, 2 * CYCLE, True),
    Case("position_out_of_range", Stage.FAST_DOWN, hook(_set("position_out_of_range", True)), unhook,
         FaultCode.POSITION_OUT_OF_RANGE, 2 * CYCLE, True),
    Case("position_step_5mm", Stage.FAST_DOWN, *_pos_step, FaultCode.POSITION_SPIKES, 3 * CYCLE),
    Case("position_frozen", Stage.FAST_DOWN, *_pos_frozen, FaultCode.POSITION_FROZEN, 0.25 + 3 * CYCLE,
         stop_m=None),  # the slide runs on while the frozen sensor hides it: the stop is from detection on
    # pressure transducers
    Case("p1_open_wire", Stage.SLOW_DOWN, hook(_set("p1", -0.1e6)), unhook, FaultCode.PRESSURE_SENSOR_ERROR,
         2 * CYCLE, True),
    Case("p2_error_flag", Stage.FAST_UP, hook(_set("p2_error", True)), unhook, FaultCode.PRESSURE_SENSOR_ERROR,
         2 * CYCLE, True),
    # controlled stops in fast-down: 4DT closes at once, the balance valve brakes while the pump ramps down
    Case("p1_stuck", Stage.FAST_DOWN, *_p1_stuck, FaultCode.PRESSURE_STUCK, 1.0 + 3 * CYCLE, extra_s=0.3),
    Case("p1_implausible_vs_torque", Stage.FAST_DOWN, *_p1_offset, FaultCode.PRESSURE_IMPLAUSIBLE, 0.2 + 3 * CYCLE),
    # motion
    Case("following_error", Stage.SLOW_DOWN, *_force, FaultCode.FOLLOWING_ERROR, 0.2, stop_m=None),
    Case("overspeed", Stage.FAST_DOWN, *_force, FaultCode.OVERSPEED, 0.05, stop_m=None),
    Case("hold_drift", Stage.HOLD, *_leak_fast, FaultCode.HOLD_DRIFT, 0.2, stop_m=None),
    Case("idle_drift", Stage.IDLE, *_leak_slow, FaultCode.HOLD_DRIFT, 1.5, stop_m=None),
    # hydraulics
    Case("pressure_work_limit", Stage.SLOW_DOWN, hook(_set("p1", 21e6)), unhook, FaultCode.PRESSURE_WORK_LIMIT,
         2 * CYCLE),
    Case("pressure_trip", Stage.FAST_DOWN, hook(_set("p2", 24e6)), unhook, FaultCode.PRESSURE_TRIP, 2 * CYCLE, True),
    Case("decompression_too_slow", Stage.DECOMPRESS, hook(_set("p1", 2e6)), unhook, FaultCode.DECOMPRESSION_FAILED,
         1.0 + 3 * CYCLE, extra_s=0.0),
    Case("fast_up_with_cap_pressure", Stage.FAST_UP, hook(_add("p1", 1.5e6)), unhook,
         FaultCode.DECOMPRESSION_FAILED, 2 * CYCLE),
    # drive and I/O
    Case("drive_fault", Stage.FAST_UP, *_drive_fault, FaultCode.DRIVE_FAULT, 2 * CYCLE, True),
    Case("drive_leaves_enabled", Stage.SLOW_DOWN, *_drive_out, FaultCode.DRIVE_NOT_ENABLED, 2 * CYCLE),
    Case("drive_ignores_commands", Stage.FAST_UP, _drive_ignores, _drive_listens, FaultCode.DRIVE_NOT_FOLLOWING, 0.15,
         stop_m=None),  # the drive keeps pumping: only the safety chain (STO) can stop it
    Case("drive_speed_off_command", Stage.FAST_DOWN, hook(_half("drive_speed_rps")), unhook,
         FaultCode.DRIVE_NOT_FOLLOWING, 0.1 + 2 * CYCLE),
    Case("spool_2dt_stuck_open", Stage.FAST_DOWN, *_stuck_2dt, FaultCode.SPOOL_MISMATCH, 0.1),
    Case("estop", Stage.SLOW_DOWN, *_estop, FaultCode.ESTOP, 1 * CYCLE, True),
    Case("valve_io_error", Stage.HOLD, *_io, FaultCode.VALVE_IO_ERROR, 1 * CYCLE, True),
    # the control core itself
    Case("controller_returns_nan", Stage.SLOW_DOWN, _nan_controller, _fix_controller, FaultCode.INTERNAL_ERROR,
         1 * CYCLE),
]


@pytest.fixture(scope="module")
def base() -> Rig:
    return ready_rig()


@pytest.fixture(scope="module")
def snapshots(base: Rig) -> dict[tuple[Stage, float], Rig]:
    return {}


def _rig_for(case: Case, base: Rig, snaps: dict[tuple[Stage, float], Rig]) -> Rig:
    key = (case.stage, case.extra_s)
    if key not in snaps:
        if case.stage is Stage.IDLE:
            r = base.clone()
            r.run(1.0)
            snaps[key] = r
        else:
            snaps[key] = rig_in_stage(base, case.stage, case.extra_s)
    return snaps[key].clone()


def _others(r: Rig, code: FaultCode) -> list[str]:
    return [f"{f.code.name}: {f.message}" for f in r.core.sup.latched.values() if f.code is not code]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fault(case: Case, base: Rig, snapshots: dict[tuple[Stage, float], Rig]) -> None:
    r = _rig_for(case, base, snapshots)
    assert not r.core.sup.latched
    level = FLOOR[case.code]
    u_before = abs(r.sent.speed_rps)
    case.inject(r)
    # 1. detection within the bound
    took = r.run_until(lambda x: x.latched(case.code), case.bound_s + 1e-9)
    assert took is not None, f"{case.code.name} not latched within {case.bound_s} s; others: {_others(r, case.code)}"
    fault = r.core.sup.latched[case.code]
    assert fault.level >= level and fault.message
    y_detect = r.plant.y
    # 2. the reaction
    if r.core.sup.level is Level.SAFE_STOP:
        assert r.sent.is_safe, r.sent
    else:
        assert level is Level.CONTROLLED_STOP
        stop_s = u_before / 200.0 + 0.05 + 2 * CYCLE
        speeds = [abs(r.sent.speed_rps)]
        safe_after = r.run_until(lambda x: (speeds.append(abs(x.sent.speed_rps)), x.sent.is_safe)[1], stop_s)
        assert safe_after is not None or r.sent.is_safe, f"not safe {stop_s:.3f} s after a controlled stop"
        assert all(b <= a + 1e-9 for a, b in itertools.pairwise(speeds)), "pump sped up in a stop"
    r.run(0.3)
    assert r.sent.is_safe and r.stage is Stage.IDLE
    # 3. the slide stops
    if case.stop_m is not None:
        assert abs(r.plant.y - y_detect) < case.stop_m, f"slide ran {abs(r.plant.y - y_detect) * 1e3:.2f} mm"
        assert abs(r.plant.v) < 1e-3
    # 5. reset refused while the cause persists
    if case.persists:
        ok, msg = r.request("reset")
        assert not ok and "cause persists" in msg, msg
        assert r.latched(case.code) and r.sent.is_safe
    # 4. latched after the cause is gone
    case.clear(r)
    r.run(0.2)
    assert r.latched(case.code) and r.sent.is_safe and r.stage is Stage.IDLE
    # 6. reset (a drive fault may need the reset's FaultReset pulse first), then no motion until a start
    ok, msg = r.request("reset")
    if not ok:
        r.run(0.01)
        ok, msg = r.request("reset")
    assert ok, msg
    assert not r.core.sup.latched
    y0 = r.plant.y
    for _ in range(300):
        r.step()
        assert r.sent.is_safe and r.stage is Stage.IDLE
    assert abs(r.plant.y - y0) < 1e-4
    cy = r.cfg.cycle
    ok, msg = r.request("start", 1)
    if r.m.y > cy.slow_down_start_m - cy.brake_distance_m:  # stopped below fast-down: a cycle may not start
        assert not ok and "jog it up" in msg, msg
        return
    assert ok, msg
    r.run(0.05)
    assert not r.sent.is_safe and r.stage is not Stage.IDLE, [f.message for f in r.core.sup.latched.values()]


def test_every_detection_fault_has_a_case() -> None:
    """The table covers every fault the supervisor can raise from the press (bus-level, operator and config
    faults are in the other files of this folder)."""
    covered = {c.code for c in CASES}
    elsewhere = {FaultCode.NONE, FaultCode.FRAME_ERRORS, FaultCode.BUS_ERROR_PASSIVE, FaultCode.SOFT_LIMIT,
                 FaultCode.STAGE_TIMEOUT, FaultCode.CHANGEOVER_OVERRUN, FaultCode.RESTARTED,
                 FaultCode.LOOP_OVERRUN, FaultCode.OPERATOR_STOP, FaultCode.JOG_LEASE_EXPIRED}
    assert set(FaultCode) - covered - elsewhere == set()
