"""pchps-virtual-press as a process: faults from the command line, at runtime over its control socket."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from pchps_daemon.canbus.bus import open_bus
from pchps_daemon.runtime.simulated import virtual_channel
from pchps_daemon.virtual_press import main as vp_main
from pchps_daemon.virtual_press.emulator import VirtualPress
from pchps_daemon.virtual_press.settings import VirtualPressConfig


def test_list_faults_prints_every_switch(capsys: pytest.CaptureFixture[str]) -> None:
    assert vp_main.main(["--list-faults"]) == 0
    names = {f["name"] for f in json.loads(capsys.readouterr().out)}
    assert {"position_freeze", "estop", "frame_bad_crc", "balance_leak"} <= names


def test_bad_fault_on_the_command_line_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert vp_main.main(["--interface", "virtual", "--fault", "valve_stuck solenoid=7"]) == 2
    err = capsys.readouterr().err
    assert "valve_stuck" in err and "solenoid" in err and "out of range" in err


def test_unpaced_run_with_a_scripted_fault() -> None:
    assert vp_main.main(["--interface", "virtual", "--channel", virtual_channel(), "--unpaced", "--seconds", "0.2",
                         "--fault", "drive_fault code=3 at_s=0.1"]) == 0


def test_control_socket_injects_lists_and_clears(tmp_path: Path) -> None:
    bus = open_bus("virtual", virtual_channel())
    press = VirtualPress(VirtualPressConfig(), bus)
    path = str(tmp_path / "vp.sock")
    server = vp_main.ControlServer(path, press)
    server.start()
    try:
        def run(cmd: str) -> str:
            reply: list[str] = []

            th = threading.Thread(target=lambda: reply.append(vp_main.send_command(path, cmd)))
            th.start()
            for _ in range(200):  # the press thread keeps stepping meanwhile
                server.apply_pending()
                press.step(press.time_s)
                server.after_step()
                if not th.is_alive():
                    break
                time.sleep(0.001)
            th.join(2.0)
            return reply[0]

        assert run("inject valve_stuck solenoid=4 state=open").startswith("ok valve_stuck")
        assert run("inject valve_stuck solenoid=9").startswith("error: fault valve_stuck: solenoid=")
        assert run("frobnicate").startswith("error: unknown command")
        for _ in range(3):
            server.apply_pending()
            press.step(press.time_s)
            server.after_step()
        assert press.active_faults == ("valve_stuck",) and press.plant.faults.stuck[3] is True
        status: Any = json.loads(run("list")[3:])
        assert status["active"] == ["valve_stuck solenoid=4 state=open"]
        assert run("clear valve_stuck solenoid=4") == "ok clear valve_stuck solenoid=4"
        server.apply_pending()
        assert press.active_faults == () and press.plant.faults.stuck[3] is None
    finally:
        server.close()
        bus.shutdown()


def test_markdown_tables_for_the_readme(capsys: pytest.CaptureFixture[str]) -> None:
    from pchps_daemon.virtual_press.faults import FAULTS

    assert vp_main.main(["--list-faults", "--markdown"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| `")]
    assert len(rows) == len(FAULTS) and all(ln.count("|") == 4 for ln in rows)
    assert vp_main.main(["--list-params", "--markdown"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| `")]
    names = {ln.split("`")[1] for ln in rows}
    assert {"plant.cylinder.bore_m", "plant.valves.balance_crack_pa", "sensors.position_resolution_m",
            "drive.timeout_reaction", "faults"} <= names
    assert all(ln.count("|") == 7 for ln in rows), [ln for ln in rows if ln.count("|") != 7]
