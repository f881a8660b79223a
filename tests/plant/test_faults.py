"""Fault injection of the virtual press: every switch does what its doc says, on the frames the daemon sees."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from pchps_daemon import config as config_mod
from pchps_daemon.canbus.frames import DriveFault
from pchps_daemon.core.model import DriveState
from pchps_daemon.errors import ConfigError
from pchps_daemon.virtual_press.faults import FAULTS, FaultError, FaultInjection, describe_faults
from pchps_daemon.virtual_press.settings import VirtualPressConfig

Make = Callable[..., Any]


# ----------------------------------------------------------------------------------- the descriptions
def test_every_fault_is_documented_with_units_and_ranges() -> None:
    rows = describe_faults()
    assert {r["name"] for r in rows} == set(FAULTS)
    for r in rows:
        assert len(r["doc"]) > 20, r["name"]
        for p in r["params"]:
            assert p["doc"], (r["name"], p["name"])
            assert p["choices"] or p["lo"] is not None, (r["name"], p["name"])


def test_text_form_round_trips_and_fills_defaults() -> None:
    inj = FaultInjection.parse("valve_stuck solenoid=4 state=closed at_s=1.5 duration_s=0.25")
    assert inj.get("solenoid") == 4.0 and inj.get("state") == "closed"
    assert (inj.at_s, inj.at_y_m, inj.duration_s) == (1.5, None, 0.25)
    assert FaultInjection.parse(str(inj)) == inj
    assert FaultInjection.parse("position_spike").get("magnitude_m") == FAULTS["position_spike"].param(
        "magnitude_m").default


@pytest.mark.parametrize(("text", "says"), [
    ("no_such_fault", "unknown fault"),
    ("valve_stuck solenoid=5", "out of range"),
    ("valve_stuck colour=red", "unknown parameter"),
    ("valve_stuck state=ajar", "expected one of open, closed"),
    ("frame_drop frame=Nope", "expected one of"),
    ("estop at_s=soon", "at_s must be a number"),
    ("estop duration_s=-1", "duration_s"),
    ("estop sto", "not key=value"),
])
def test_bad_injections_are_refused_with_a_clear_message(text: str, says: str) -> None:
    with pytest.raises(FaultError, match=says):
        FaultInjection.parse(text)


def test_yaml_script_is_validated_by_the_config_loader(tmp_path: Path) -> None:
    good = tmp_path / "vp.yaml"
    good.write_text('faults: ["drive_fault code=4 at_s=0.5", "balance_leak at_y_m=0.3"]\n')
    cfg = config_mod.load(VirtualPressConfig, good)
    assert len(cfg.faults) == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text('faults: ["valve_stuck solenoid=9"]\n')
    with pytest.raises(ConfigError, match=r"bad.yaml.*valve_stuck.*out of range"):
        config_mod.load(VirtualPressConfig, bad)


# ------------------------------------------------------------------------------------ the transducers
def test_position_freeze_holds_the_reading_while_the_slide_moves(make_rig: Make) -> None:
    rig = make_rig()
    rig.run(0.1)
    rig.press.inject("position_freeze")
    rig.press.inject("valve_stuck", solenoid=4, state="open")  # the slide falls through the 4DT throttle
    rig.run(0.5)
    pos = [v["Position"] for v in rig.values("PositionFeedback")[-300:]]
    assert rig.press.plant.y - rig.press.cfg.initial_position_m > 5e-3
    assert max(pos) == min(pos)
    rig.press.clear("position_freeze")
    rig.run(0.01)
    assert abs(rig.last["PositionFeedback"]["Position"] / 1e3 - rig.press.plant.y) < 5e-6


def test_position_dropout_spike_offset_out_of_range_and_error_flag(make_rig: Make) -> None:
    rig = make_rig()
    rig.run(0.05)
    y = rig.press.plant.y
    n0 = len(rig.values("PositionFeedback"))
    rig.press.inject("position_dropout", duration_s=0.1)
    rig.run(0.1)
    assert len(rig.values("PositionFeedback")) == n0
    rig.run(0.01)
    assert len(rig.values("PositionFeedback")) == n0 + 10
    rig.press.inject("position_spike", magnitude_m=2e-3)
    rig.run(0.02)
    jumps = [v["Position"] / 1e3 - y for v in rig.values("PositionFeedback")[-20:]]
    assert sum(1 for j in jumps if abs(j - 2e-3) < 1e-5) == 1  # exactly one sample
    rig.press.inject("pressure_offset", sensor="p1", offset_pa=1.0)  # another fault must not re-fire it
    rig.run(0.02)
    jumps = [v["Position"] / 1e3 - y for v in rig.values("PositionFeedback")[-20:]]
    assert max(abs(j) for j in jumps) < 1e-5
    rig.press.clear("pressure_offset")
    rig.press.inject("position_offset", offset_m=-0.5e-3)
    rig.run(0.01)
    assert abs(rig.last["PositionFeedback"]["Position"] / 1e3 - (y - 0.5e-3)) < 3e-6
    rig.press.inject("position_out_of_range", end="high")
    rig.press.inject("position_sensor_error")
    rig.run(0.01)
    v = rig.last["PositionFeedback"]
    assert v["OutOfRange"] == 1 and v["Position"] == 1010.0 and v["SensorError"] == 1
    rig.press.clear()
    rig.run(0.01)
    v = rig.last["PositionFeedback"]
    assert v["OutOfRange"] == 0 and v["SensorError"] == 0


def test_pressure_open_wire_stuck_and_offset(make_rig: Make) -> None:
    rig = make_rig()
    rig.run(0.05)
    p2 = rig.press.plant.p2
    rig.press.inject("pressure_open_wire", sensor="p1")
    rig.press.inject("pressure_stuck", sensor="p2", value_pa=3e6)
    rig.run(0.01)
    assert rig.last["PressureP1Feedback"]["SensorError"] == 1
    assert rig.last["PressureP1Feedback"]["Pressure"] == -0.1
    assert rig.last["PressureP2Feedback"]["Pressure"] == 3.0
    assert rig.last["PressureP2Feedback"]["SensorError"] == 0
    rig.press.clear("pressure_stuck", sensor="p2")
    rig.press.inject("pressure_offset", sensor="p2", offset_pa=0.2e6)
    rig.run(0.05)
    vals = [v["Pressure"] * 1e6 for v in rig.values("PressureP2Feedback")[-40:]]
    assert abs(sum(vals) / len(vals) - (p2 + 0.2e6)) < 5e3
    assert rig.press.active_faults == ("pressure_offset", "pressure_open_wire")


# ------------------------------------------------------------------------------------------ the drive
def _enable(rig: Any) -> None:
    rig.enable = True
    rig.run(0.05)
    assert rig.press.drive.state is DriveState.ENABLED


def test_drive_fault_latches_until_cleared_and_reset(make_rig: Make) -> None:
    rig = make_rig()
    _enable(rig)
    rig.speed_rps = 5.0
    rig.run(0.1)
    rig.press.inject("drive_fault", code=int(DriveFault.OVERTEMPERATURE))
    rig.run(0.01)
    st = rig.last["ServoStatus"]
    assert st["DriveState"] == DriveState.FAULT and st["FaultCode"] == DriveFault.OVERTEMPERATURE
    assert not rig.press.inputs.drive_enabled  # torque off: the motor coasts
    rig.fault_reset = True  # a reset while the cause persists does nothing
    rig.run(0.01)
    assert rig.press.drive.state is DriveState.FAULT
    rig.fault_reset = False
    rig.press.clear("drive_fault")
    rig.run(0.01)
    assert rig.press.drive.state is DriveState.FAULT  # latched
    rig.fault_reset = True  # the edge resets
    rig.run(0.01)
    rig.fault_reset = False
    rig.run(0.05)
    assert rig.press.drive.state is DriveState.ENABLED and rig.last["ServoStatus"]["FaultCode"] == 0


def test_drive_disable_and_ignore_commands(make_rig: Make) -> None:
    rig = make_rig()
    _enable(rig)
    rig.press.inject("drive_disable", state="ready", duration_s=0.1)
    rig.run(0.05)
    assert rig.last["ServoStatus"]["DriveState"] == DriveState.READY  # though Enable is still sent
    rig.run(0.1)
    assert rig.press.drive.state is DriveState.ENABLED  # enables again once the injection ends
    rig.speed_rps = 3.0
    rig.run(0.05)
    rig.press.inject("drive_ignore_commands")
    rig.speed_rps = 0.0
    rig.enable = False
    rig.run(0.2)  # far beyond the command timeout
    assert rig.press.drive.state is DriveState.ENABLED and rig.press.drive.setpoint_rps == pytest.approx(3.0)


def test_command_timeout_fault_reaction(make_rig: Make) -> None:
    cfg = VirtualPressConfig()
    cfg = dataclasses.replace(cfg, drive=dataclasses.replace(cfg.drive, timeout_reaction="fault"))
    rig = make_rig(cfg)
    _enable(rig)
    rig.speed_rps = 5.0
    rig.run(0.05)
    rig.send_commands = False
    rig.run(0.2)
    assert rig.press.drive.state is DriveState.FAULT and rig.press.drive.fault_code == DriveFault.COMMAND_TIMEOUT


# ------------------------------------------------------------------------------------ valves, e-stop
def test_stuck_valve_and_wrong_spool_feedback(make_rig: Make) -> None:
    rig = make_rig()
    rig.sol = (True, False, False, False)
    rig.press.inject("valve_stuck", solenoid=1, state="closed")
    rig.press.inject("spool_feedback_wrong", solenoid=3)
    rig.run(0.3)
    assert rig.press.plant.spool[0] == 0.0  # commanded, but stuck closed
    vs = rig.last["ValveStatus"]
    assert vs["Spool1DT"] == 0 and vs["Spool3DT"] == 1  # 3DT is off but its switch says on
    rig.press.clear()
    rig.run(0.3)
    assert rig.press.plant.spool[0] > 0.99 and rig.last["ValveStatus"]["Spool3DT"] == 0


def test_estop_opens_the_chain_drops_solenoids_and_removes_torque(make_rig: Make) -> None:
    rig = make_rig()
    _enable(rig)
    rig.sol = (True, False, False, False)
    rig.run(0.1)
    rig.press.inject("estop")
    rig.run(0.02)
    vs, st = rig.last["ValveStatus"], rig.last["ServoStatus"]
    assert vs["EStopOk"] == 0 and rig.press.inputs.sol == (False, False, False, False)
    assert st["DriveState"] == DriveState.DISABLED and st["FaultCode"] == DriveFault.STO_ACTIVE
    rig.press.clear("estop")
    rig.run(0.05)
    assert rig.last["ValveStatus"]["EStopOk"] == 1 and rig.press.drive.state is DriveState.ENABLED


def test_io_error_forces_outputs_off(make_rig: Make) -> None:
    rig = make_rig()
    rig.sol = (True, False, True, False)
    rig.press.inject("valve_io_error")
    rig.run(0.02)
    assert rig.last["ValveStatus"]["IoError"] == 1 and rig.press.inputs.sol == (False, False, False, False)


# ------------------------------------------------------------------------------- hydraulics, triggers
def test_balance_leak_makes_the_slide_drift_in_hold(make_rig: Make) -> None:
    rig = make_rig(initial_position_m=0.25)
    rig.run(0.3)
    y0 = rig.press.plant.y
    rig.run(1.0)
    still = rig.press.plant.y - y0
    rig.press.inject("balance_leak", coeff_m3_s_pa=2e-11)
    rig.run(1.0)
    drift = rig.press.plant.y - y0 - still
    # leak flow ~ coeff * p2 at the weight pressure, drawn from the rod chamber: v ~ coeff * p2 / A2
    plant = rig.press.plant
    c = plant._c
    v_expect = 2e-11 * plant.p2 / c.a2
    print(f"hold drift {still * 1e6:.3f} um/s, with leak {drift * 1e6:.1f} um/s, expected {v_expect * 1e6:.1f}")
    assert abs(still) < 1e-6
    assert drift == pytest.approx(v_expect * 1.0, rel=0.3)


def test_leakage_growth_and_scheduled_triggers(make_rig: Make) -> None:
    rig = make_rig()
    rig.press.inject("leakage", scale=2.0, growth_per_s=10.0, at_s=0.1, duration_s=0.5)
    rig.press.inject("extra_force", force_n=1e3, at_y_m=0.0052)
    rig.run(0.09)
    assert rig.press.plant.faults.leakage_scale == 1.0 and not rig.press.active_faults
    rig.run(0.31)
    assert rig.press.plant.faults.leakage_scale == pytest.approx(2.0 + 10.0 * 0.3, abs=0.02)
    rig.run(0.3)
    assert rig.press.plant.faults.leakage_scale == 1.0
    assert [(e, t.split()[0]) for _, e, t in rig.press.fault_log] == [("on", "leakage"), ("off", "leakage")]
    assert [i.name for i in rig.press.armed_injections] == ["extra_force"]  # slide never got to 5.2 mm
    rig.press.inject("valve_stuck", solenoid=4, state="open")
    rig.run(0.3)
    assert "extra_force" in rig.press.active_faults and rig.press.plant.faults.extra_force_n == 1e3


# -------------------------------------------------------------------------------------------- frames
def test_frame_faults_on_the_transmit_side(make_rig: Make) -> None:
    rig = make_rig()
    rig.run(0.02)
    rig.press.inject("frame_bad_crc", frame="PressureP1Feedback", every=2)
    rig.press.inject("frame_repeat_counter", frame="PressureP2Feedback")
    rig.press.inject("frame_wrong_length", frame="ServoStatus", dlc=3)
    rig.press.inject("frame_drop", frame="ValveStatus", probability=1.0)
    n_vs = len(rig.values("ValveStatus"))
    rig.bad.clear()
    rig.run(0.1)
    kinds = {(n, k) for _, n, k in rig.bad}
    assert ("PressureP1Feedback", "crc") in kinds and ("ServoStatus", "length") in kinds
    assert sum(1 for _, n, _k in rig.bad if n == "PressureP1Feedback") == 50  # every second of 100
    counters = [v["Counter"] for v in rig.values("PressureP2Feedback")[-50:]]
    assert len(set(counters)) == 1
    assert len(rig.values("ValveStatus")) == n_vs
    rig.press.clear()
    rig.press.inject("frame_delay", frame="PositionFeedback", delay_s=0.02)
    t0 = rig.press.time_s
    rig.run(0.05)
    arrivals = [t for t, n, _ in rig.frames if n == "PositionFeedback" and t >= t0]
    assert arrivals[0] == pytest.approx(t0 + 0.02)  # nothing for 20 ms, then one per period, 20 ms old
    assert len(arrivals) == 30
