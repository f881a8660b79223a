"""Parameter persistence: the state file over the config, atomic writes, strict loading."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pchps_daemon.errors import ConfigError
from pchps_daemon.ipc.params import ParamStore, load_config
from pchps_daemon.settings import DaemonConfig


def test_state_file_is_applied_over_the_config_file(tmp_path: Path) -> None:
    cfg_file = tmp_path / "pchps.yaml"
    cfg_file.write_text("cycle:\n  hold_time_s: 3.0\n  condition: 2\n")
    state = tmp_path / "params.yaml"
    cfg, _, overlay, path = load_config(str(cfg_file), str(state))
    assert (cfg.cycle.hold_time_s, overlay, path) == (3.0, {}, str(state))
    store = ParamStore(cfg, overlay, path)
    new, old, value = store.prepare("cycle.hold_time_s", 1)
    assert (old, value) == (3.0, 1.0)
    assert store.commit("cycle.hold_time_s", new, value) == str(state)
    cfg2, _, overlay2, _ = load_config(str(cfg_file), str(state))
    assert cfg2.cycle.hold_time_s == 1.0 and cfg2.cycle.condition == 2  # the rest still from the config file
    assert overlay2 == {"cycle": {"hold_time_s": 1.0}}
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_state_file_that_no_longer_fits_stops_the_start_naming_it(tmp_path: Path) -> None:
    state = tmp_path / "params.yaml"
    state.write_text("cycle:\n  hold_time_s: 9000\n")
    with pytest.raises(ConfigError, match=r"params.yaml: cycle.hold_time_s: 9000 is out of range"):
        load_config(None, str(state))
    state.write_text("socket:\n  path: /tmp/x\n")
    with pytest.raises(ConfigError, match="socket group is set in the config file only"):
        load_config(None, str(state))


def test_no_state_file_means_nothing_is_kept(tmp_path: Path) -> None:
    store = ParamStore(DaemonConfig(), {}, "")
    new, _, value = store.prepare("jog.accel_m_s2", 0.02)
    assert store.commit("jog.accel_m_s2", new, value) == ""
    assert store.cfg.jog.accel_m_s2 == 0.02 and list(tmp_path.iterdir()) == []


def test_a_failed_write_changes_nothing(tmp_path: Path) -> None:
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("x")  # the state file's directory is a file: the write fails even for root
    store = ParamStore(DaemonConfig(), {}, str(not_a_dir / "params.yaml"))
    new, _, value = store.prepare("jog.accel_m_s2", 0.02)
    with pytest.raises(ConfigError, match=r"cannot persist .*nothing was changed"):
        store.commit("jog.accel_m_s2", new, value)
    assert store.cfg.jog.accel_m_s2 == DaemonConfig().jog.accel_m_s2 and store.overlay == {}


CHILD = r"""
import os, sys, time
from pchps_daemon.ipc.params import ParamStore, load_config
state = sys.argv[1]
cfg, _, overlay, path = load_config(None, state)
store = ParamStore(cfg, overlay, path)
new, old, value = store.prepare("cycle.hold_time_s", 0.75)
real_replace = os.replace
def stall(src, dst):
    print("written", flush=True)  # temporary file written and fsynced; rename not done yet
    time.sleep(60)
os.replace = stall
store.commit("cycle.hold_time_s", new, value)
"""


def test_killed_between_write_and_rename_leaves_the_old_file_whole(tmp_path: Path) -> None:
    state = tmp_path / "params.yaml"
    cfg, _, overlay, path = load_config(None, str(state))
    store = ParamStore(cfg, overlay, path)
    new, _, value = store.prepare("cycle.hold_time_s", 1.5)
    store.commit("cycle.hold_time_s", new, value)
    before = state.read_bytes()
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(state)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "written"
        temps = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
        assert len(temps) == 1 and "0.75" in temps[0].read_text()  # the new content exists, complete
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.communicate(timeout=10)
    assert state.read_bytes() == before  # the old file, not a torn one
    assert yaml.safe_load(before) == {"cycle": {"hold_time_s": 1.5}}
    cfg2, _, _, _ = load_config(None, str(state))  # and the daemon starts from it
    assert cfg2.cycle.hold_time_s == 1.5
