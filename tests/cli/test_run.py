"""``pchps run --simulate`` as its own process: the socket comes up, answers, persists, and goes away."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pchps_daemon.cli.main import main


def pchps(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pchps_daemon.cli.main", *argv], capture_output=True, text=True,
                          timeout=60)


def test_run_simulate_serves_the_socket_until_sigterm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sock, state = tmp_path / "pchps.sock", tmp_path / "params.yaml"
    proc = subprocess.Popen([sys.executable, "-m", "pchps_daemon.cli.main", "run", "--simulate", "--socket",
                             str(sock), "--state", str(state), "--seconds", "60"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not sock.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert sock.exists(), proc.communicate(timeout=5)
        assert stat.S_IMODE(os.stat(sock).st_mode) == 0o660
        assert main(["status", "--json", "--socket", str(sock)]) == 0
        s = json.loads(capsys.readouterr().out)
        assert s["stage"] == "idle" and s["loop"]["cycles"] > 0
        assert main(["param", "set", "cycle.hold_time_s", "1.5", "--socket", str(sock)]) == 0
        assert "kept in" in capsys.readouterr().out
        assert yaml.safe_load(state.read_text()) == {"cycle": {"hold_time_s": 1.5}}
        assert main(["param", "get", "bus.interface", "--socket", str(sock), "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["value"] == "virtual"  # what it really opened
    finally:
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert not sock.exists()  # removed on the way out
    assert "control socket" in err and "stopped" in err
    # a second start reads the kept parameter back
    proc = subprocess.Popen([sys.executable, "-m", "pchps_daemon.cli.main", "run", "--simulate", "--socket",
                             str(sock), "--state", str(state), "--seconds", "60"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not sock.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert main(["param", "get", "cycle.hold_time_s", "--json", "--socket", str(sock)]) == 0
        assert json.loads(capsys.readouterr().out)["value"] == 1.5
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=20)


def test_run_refuses_a_bad_state_file(tmp_path: Path) -> None:
    state = tmp_path / "params.yaml"
    state.write_text("jog:\n  speed_max_m_s: 5\n")
    r = pchps("run", "--simulate", "--socket", str(tmp_path / "s.sock"), "--state", str(state), "--seconds", "1")
    assert r.returncode == 2
    assert "params.yaml: jog.speed_max_m_s: 5 is out of range; allowed in (0, 0.05] m/s" in r.stderr
