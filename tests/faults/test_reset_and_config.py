"""Operator input and configuration: restart comes up faulted, reset semantics, monitors that cannot be
switched off, trip below relief."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from pchps_daemon import config as cfgmod
from pchps_daemon.core.cycle import Request
from pchps_daemon.core.faults import FaultCode
from pchps_daemon.core.model import Stage
from pchps_daemon.errors import ConfigError
from pchps_daemon.settings import DaemonConfig, LimitSettings

from .rig import Rig, ready_rig, rig_in_stage


def test_a_started_daemon_comes_up_faulted_and_never_moves_by_itself() -> None:
    rig = Rig()
    for _ in range(200):
        rig.step()
        assert rig.sent.is_safe
    assert rig.latched(FaultCode.RESTARTED)
    ok, msg = rig.request("start", 1)
    assert not ok and "fault latched" in msg
    rig.run(0.1)
    assert rig.sent.is_safe and rig.stage is Stage.IDLE
    ok, msg = rig.request("reset")
    assert ok, msg
    rig.run(0.2)  # a reset alone moves nothing
    assert rig.sent.is_safe and rig.stage is Stage.IDLE
    ok, msg = rig.request("start", 1)
    assert ok, msg
    rig.run(0.02)
    assert not rig.sent.is_safe and rig.stage is Stage.FAST_DOWN


def test_reset_before_every_source_is_fresh_is_refused() -> None:
    rig = Rig()
    rig.drop.add("valves")
    rig.run(0.05)
    ok, msg = rig.request("reset")
    assert not ok and "valves frames missing" in msg
    assert rig.latched(FaultCode.RESTARTED)


def test_start_refused_while_faulted_and_after_reset_needs_a_new_start() -> None:
    rig = rig_in_stage(ready_rig(), Stage.FAST_DOWN, 0.2)
    rig.estop = True
    rig.step()
    assert rig.latched(FaultCode.ESTOP) and rig.sent.is_safe
    for kind in ("start", "reset"):
        ok, msg = rig.request(kind, 1 if kind == "start" else None)
        assert not ok, msg
    rig.estop = False
    rig.run(0.5)  # the slide settles on the balance valve
    ok, msg = rig.request("reset")
    assert ok, msg
    y = rig.plant.y
    rig.run(0.5)
    assert rig.stage is Stage.IDLE and rig.sent.is_safe and abs(rig.plant.y - y) < 1e-4  # the cycle did not resume
    ok, msg = rig.request("start", 1)
    assert ok, msg


def test_one_reset_clears_a_drive_fault_with_one_fault_reset_pulse() -> None:
    rig = rig_in_stage(ready_rig(), Stage.FAST_UP, 0.3)
    rig.drive_fault = True
    rig.run(0.01)
    assert rig.latched(FaultCode.DRIVE_FAULT)
    rig.drive_fault = False  # the cause inside the drive is gone; the drive still reports FAULT until reset
    rig.run(0.05)
    pulses = []
    rig.core.submit(Request("reset"))
    for _ in range(20):
        rig.step()
        pulses.append(rig.sent.fault_reset)
    assert pulses.count(True) == 1 and not rig.sent.enable
    _, ok, msg = rig.replies[-1]
    assert ok, msg  # one request: the core waited for the drive to acknowledge the FaultReset edge
    rig.run(0.1)
    assert rig.sent.is_safe and rig.stage is Stage.IDLE


def test_reset_clears_all_faults_once_and_a_second_reset_is_harmless() -> None:
    rig = ready_rig()
    rig.core.sup.raise_fault(FaultCode.OPERATOR_STOP, "test", rig.t)
    rig.core.sup.raise_fault(FaultCode.HOLD_DRIFT, "test", rig.t)
    ok, msg = rig.request("reset")
    assert ok and msg.startswith("2 fault(s) cleared")
    ok, msg = rig.request("reset")
    assert ok and msg.startswith("0 fault(s) cleared")
    assert rig.sent.is_safe


# -- configuration -----------------------------------------------------------------------------------------
def _write(tmp_path: Path, data: object) -> Path:
    p = tmp_path / "pchps.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


_NOT_A_MONITOR = ("soft_min_m", "soft_max_m", "following_error_per_speed_s")  # positions; 0 = no speed scaling
_WINDOWS = [f.name for f in dataclasses.fields(LimitSettings)
            if (f.metadata.get("unit") in ("s", "cycles", "frames", "spikes", "m", "N m", "m/s", "Pa", "rev/s"))
            and f.name not in _NOT_A_MONITOR and f.name != "pressure_min_valid_pa"]


@pytest.mark.parametrize("name", _WINDOWS)
def test_a_monitor_window_or_limit_of_zero_is_refused(tmp_path: Path, name: str) -> None:
    with pytest.raises(ConfigError) as e:
        cfgmod.load(DaemonConfig, _write(tmp_path, {"limits": {name: 0}}))
    assert f"limits.{name}" in str(e.value)


def test_trip_at_or_above_relief_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as e:
        cfgmod.load(DaemonConfig, _write(tmp_path, {"limits": {"pressure_trip_pa": 25e6, "relief_setting_pa": 25e6}}))
    assert "relief_setting_pa" in str(e.value)
    with pytest.raises(ConfigError):
        cfgmod.load(DaemonConfig, _write(tmp_path, {"limits": {"pressure_work_limit_pa": 23e6}}))


def test_escalating_an_unknown_fault_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as e:
        cfgmod.load(DaemonConfig, _write(tmp_path, {"limits": {"escalate": "hold_drfit"}}))
    assert "hold_drfit" in str(e.value)
    cfg = cfgmod.load(DaemonConfig, _write(tmp_path, {"limits": {"escalate": "hold_drift"}}))
    assert cfg.limits.escalate == "hold_drift"


def test_a_drive_that_stays_faulted_gets_the_reset_refused_after_the_wait() -> None:
    rig = rig_in_stage(ready_rig(), Stage.FAST_UP, 0.3)
    rig.drive_fault = True  # the cause inside the drive persists: FaultReset does not clear it
    rig.run(0.01)
    assert rig.latched(FaultCode.DRIVE_FAULT)
    t0 = rig.t
    ok, msg = rig.request("reset")
    assert not ok and "drive in fault" in msg, msg
    assert rig.t - t0 >= 0.1 - 1e-9  # answered only after the drive had its chance
    assert rig.latched(FaultCode.DRIVE_FAULT) and rig.sent.is_safe
