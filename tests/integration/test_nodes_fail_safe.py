"""The press nodes fail safe on their own when the daemon goes silent mid-stroke, as real ones do."""

from __future__ import annotations

from pchps_daemon.core.model import DriveState, Stage
from pchps_daemon.runtime.simulated import SimulatedBench


def _silence_daemon_in(stage: Stage) -> SimulatedBench:
    bench = SimulatedBench()
    bench.__enter__()
    bench.prepare()
    ok, msg = bench.request("start", 1)
    assert ok, msg
    ls = bench.lockstep
    assert ls is not None
    for _ in range(30000):
        ls.step()
        if bench.daemon.core.seq.stage is stage:
            break
    assert bench.daemon.core.seq.stage is stage
    ls.step(300)  # well inside the stage
    ls.body = lambda t: None  # the daemon stops sending (a crash, a pulled cable)
    return bench


def test_drive_ramps_to_zero_and_disables_and_valves_drop_when_commands_stop() -> None:
    bench = _silence_daemon_in(Stage.FAST_DOWN)
    press, ls = bench.press.press, bench.lockstep
    assert ls is not None
    assert press.drive.state is DriveState.ENABLED
    drive_timeout = press.cfg.drive.command_timeout_s
    valve_timeout = press.cfg.valves.command_timeout_s
    ramp = abs(press.drive.setpoint_rps) / press.cfg.drive.quick_stop_decel_rps2
    ls.step(round((drive_timeout + ramp) / ls.period_s) + 5)
    assert press.drive.state is DriveState.DISABLED
    assert press.drive.setpoint_rps == 0.0
    ls.step(round(valve_timeout / ls.period_s) + 5)
    assert press.valves.sol == (False, False, False, False)
    # with the pump stopped and the solenoids off the balance valve holds the slide
    ls.step(200)
    y0 = press.plant.y
    ls.step(1000)
    assert abs(press.plant.y - y0) < 0.2e-3
    assert abs(press.plant.v) < 1e-3
    bench.close()


def test_silence_in_slow_down_stops_the_slide_too() -> None:
    bench = _silence_daemon_in(Stage.SLOW_DOWN)
    press, ls = bench.press.press, bench.lockstep
    assert ls is not None
    ls.step(500)
    assert press.drive.state in (DriveState.DISABLED, DriveState.READY)
    assert press.valves.sol == (False, False, False, False)
    y0 = press.plant.y
    ls.step(1000)
    assert abs(press.plant.y - y0) < 0.05e-3
    bench.close()
