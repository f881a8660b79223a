"""The loader refuses unknown keys, wrong types, out-of-range values and broken files in one line."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from pchps_daemon import config as cfgmod
from pchps_daemon.errors import ConfigError
from pchps_daemon.settings import DaemonConfig

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, data: object, name: str = "pchps.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_shipped_configs_parse_and_match_the_schema_defaults() -> None:
    from pchps_daemon.virtual_press.settings import VirtualPressConfig

    assert cfgmod.load(DaemonConfig, ROOT / "config" / "pchps.yaml") == DaemonConfig()
    assert cfgmod.load(VirtualPressConfig, ROOT / "config" / "virtual-press.yaml") == VirtualPressConfig()


def test_valid_override(tmp_path: Path) -> None:
    cfg = cfgmod.load(DaemonConfig, write(tmp_path, {"loop": {"period_s": 0.0005}, "cycle": {"condition": 3}}))
    assert cfg.loop.period_s == 0.0005 and cfg.cycle.condition == 3
    assert cfg.limits == DaemonConfig().limits


@pytest.mark.parametrize(("data", "needle"), [
    ({"loop": {"periood_s": 0.001}}, "unknown key 'loop.periood_s'; allowed here: "),
    ({"nonsense": 1}, "unknown key 'nonsense'"),
    ({"loop": {"period_s": "fast"}}, "loop.period_s: 'fast' is not allowed; expected a number in [0.0005, 0.01] s"),
    ({"loop": {"period_s": 0.02}}, "loop.period_s: 0.02 is out of range; allowed in [0.0005, 0.01] s"),
    ({"cycle": {"condition": 2.5}}, "cycle.condition: 2.5 is not allowed; expected a whole number"),
    ({"cycle": {"condition": True}}, "cycle.condition: True is not allowed"),
    ({"bus": {"interface": "udp"}}, "bus.interface: 'udp' is not allowed; expected one of socketcan, virtual"),
    ({"bus": {"receive_filters": "yes"}}, "expected true or false"),
    ({"limits": {"following_error_window_s": 0}}, "following_error_window_s: 0 is out of range; allowed in (0"),
    ({"limits": {"stale_cycles": 0}}, "limits.stale_cycles: 0 is out of range"),
    ({"limits": {"pressure_trip_pa": 26e6}}, "must be below relief_setting_pa"),
    ({"loop": [1, 2]}, "loop: expected a mapping, got list"),
    ({"control": {"slow_down": "lqr"}}, "expected one of pid, pidff, airc"),
    ({"loop": {"period_s": float("nan")}}, "expected a finite number"),
])
def test_bad_values_name_file_key_value_and_range(tmp_path: Path, data: object, needle: str) -> None:
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as ei:
        cfgmod.load(DaemonConfig, path)
    msg = str(ei.value)
    assert str(path) in msg
    assert needle in msg
    assert "\n" not in msg


def test_broken_yaml_and_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("loop:\n  period_s: [0.001\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: not valid YAML at line \d+"):
        cfgmod.load(DaemonConfig, p)
    with pytest.raises(ConfigError, match="cannot read"):
        cfgmod.load(DaemonConfig, tmp_path / "missing.yaml")


def test_empty_file_means_defaults(tmp_path: Path) -> None:
    p = tmp_path / "empty.yaml"
    p.write_text("")
    assert cfgmod.load(DaemonConfig, p) == DaemonConfig()


def test_get_replace_and_meta() -> None:
    cfg = DaemonConfig()
    assert cfgmod.get_path(cfg, "cycle.hold_time_s") == 2.0
    new = cfgmod.replace_path(cfg, "cycle.hold_time_s", 3.0)
    assert new.cycle.hold_time_s == 3.0 and cfg.cycle.hold_time_s == 2.0
    tp, meta = cfgmod.field_meta(DaemonConfig, "cycle.hold_time_s")
    assert tp is float and meta["unit"] == "s"
    with pytest.raises(ConfigError, match="unknown parameter"):
        cfgmod.get_path(cfg, "cycle.nope")
    assert dataclasses.asdict(cfgmod.parse(DaemonConfig, cfgmod.to_mapping(cfg))) == dataclasses.asdict(cfg)


def test_write_atomic_replaces_whole_file(tmp_path: Path) -> None:
    p = tmp_path / "x.yaml"
    p.write_text("old")
    cfgmod.write_atomic(p, "new content")
    assert p.read_text() == "new content"
    assert [f.name for f in tmp_path.iterdir()] == ["x.yaml"]


def test_a_loop_period_the_airc_observer_cannot_run_at_is_refused_at_load(tmp_path: Path) -> None:
    path = write(tmp_path, {"loop": {"period_s": 0.004}})
    with pytest.raises(ConfigError) as ei:
        cfgmod.load(DaemonConfig, path)
    msg = str(ei.value)
    assert str(path) in msg and "control.airc.w_o 300 rad/s is too fast for loop.period_s 0.004 s" in msg
    # the same period with a slower observer, or with PID in both closed-loop stages, is fine
    cfgmod.load(DaemonConfig, write(tmp_path, {"loop": {"period_s": 0.004}, "control": {"airc": {"w_o": 120.0}}}))
    cfgmod.load(DaemonConfig, write(tmp_path, {"loop": {"period_s": 0.01},
                                               "control": {"slow_down": "pid", "hold": "pid"}}))


def test_every_allowed_period_builds_a_control_core() -> None:
    import dataclasses

    from pchps_daemon.core.cycle import ControlCore

    for period in (0.0005, 0.001, 0.004, 0.01):
        base = DaemonConfig(control=dataclasses.replace(DaemonConfig().control, slow_down="pid", hold="pid"))
        ControlCore(dataclasses.replace(base, loop=dataclasses.replace(base.loop, period_s=period)))


def test_the_desktop_simulation_config_loads() -> None:
    cfg = cfgmod.load(DaemonConfig, Path(__file__).resolve().parents[1] / "config" / "simulate.yaml")
    assert cfg.limits.stale_cycles == 20 and cfg.loop == DaemonConfig().loop
