"""Every ``pchps`` command through main(argv), against a daemon running with the virtual press."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
import yaml

if TYPE_CHECKING:  # for annotations only: a runtime import of "conftest" would pick whichever test
    from conftest import Cli  # directory's conftest was imported first

from pchps_daemon.cli.main import COMMANDS, main
from pchps_daemon.cli.record import read_rows
from pchps_daemon.core.cycle import TELEMETRY_FIELDS
from pchps_daemon.core.faults import FaultCode
from pchps_daemon.core.model import Stage
from pchps_daemon.ipc.testing import SocketBench

CLIENT_COMMANDS = ("status", "watch", "jog", "cycle", "stop", "reset", "param", "record")


@pytest.mark.parametrize("name", [m.NAME for m in COMMANDS])
def test_every_command_has_help(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as ei:
        main([name, "--help"])
    assert ei.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: pchps " + name)
    if name in (*CLIENT_COMMANDS, "run"):
        assert "--socket PATH" in out


def test_no_daemon_is_a_clear_error_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["status", "--socket", str(tmp_path / "none.sock")])
    err = capsys.readouterr().err
    assert rc == 2 and "no daemon socket at" in err and "--socket PATH" in err


def test_status_text_and_json(cli: Cli) -> None:
    rc, out, _ = cli("status")
    assert rc == 0
    for word in ("stage", "position", "pressure", "fault", "loop"):
        assert word in out
    s = cli.json("status")
    assert s["stage"] == "idle" and s["state"] == "ready" and s["latched_faults"] == []
    assert s["loop"]["cycles"] > 0


def test_watch_updates(cli: Cli) -> None:
    rc, out, _ = cli("watch", "--count", "3", "--interval", "0.05")
    assert rc == 0 and out.count("stage ") == 3
    rc, out, _ = cli("watch", "--count", "2", "--interval", "0.05", "--json")
    assert rc == 0 and len(out.strip().splitlines()) == 2


def test_jog_down_and_up_by_distance(cli: Cli) -> None:
    y0 = cli.sb.daemon.meas.y
    r = cli.json("jog", "down", "--distance", "3", "--speed", "6")
    assert r["ended"].endswith(f"arrived at {r['end_mm'] - 0.0:.3f} mm") or "arrived" in r["ended"]
    assert r["travel_mm"] == pytest.approx(3.0, abs=0.3)
    assert cli.sb.daemon.meas.y == pytest.approx(y0 + 0.003, abs=3e-4)
    r = cli.json("jog", "up", "--distance", "2")
    assert r["travel_mm"] == pytest.approx(-2.0, abs=0.3) and not r["faults"]
    rc, _, err = cli("jog", "up", "--speed", "-1")
    assert rc == 2 and "expected above 0" in err


def test_cycle_start_stop_and_stop(cli: Cli) -> None:
    rc, out, _ = cli("cycle", "start", "--condition", "1")
    assert rc == 0 and "cycle started" in out
    assert cli.sb.wait(lambda: cli.sb.daemon.core.seq.stage is Stage.FAST_DOWN, 5)
    rc, out, err = cli("jog", "up")
    assert rc == 2 and "busy, owned by uid" in err
    rc, out, _ = cli("cycle", "stop")
    assert rc == 0 and "stopping" in out
    assert cli.sb.wait(lambda: cli.sb.daemon.core.seq.stage is Stage.IDLE, 5)
    rc, out, _ = cli("stop")
    assert rc == 0 and "nothing to stop" in out
    cli.json("jog", "up", "--distance", "50")  # back towards the top for the next tests


def test_cycle_return_brings_a_stopped_slide_back_to_the_top(cli: Cli) -> None:
    d = cli.sb.daemon
    rc, out, _ = cli("cycle", "start", "--condition", "1")
    assert rc == 0, out
    assert cli.sb.wait(lambda: d.core.seq.stage is Stage.FAST_DOWN and d.meas.y > d.cfg.cycle.top_m + 0.01, 10)
    assert cli("cycle", "stop")[0] == 0
    assert cli.sb.wait(lambda: d.core.seq.stage is Stage.IDLE, 5)
    done = d.core.seq.cycles_done
    rc, out, err = cli("cycle", "return", "--wait", "--timeout", "30")
    assert rc == 0 and "slide at" in out, (out, err)
    assert d.meas.y <= d.cfg.cycle.top_m + 5e-4 and d.core.seq.cycles_done == done
    rc, _, err = cli("cycle", "return")
    assert rc == 2 and "nothing to return" in err


def test_reset_refused_while_the_cause_persists_then_clears(cli: Cli) -> None:
    d = cli.sb.daemon
    d.core.sup.raise_fault(FaultCode.OPERATOR_STOP, "test", d.core.t)
    rc, _, err = cli("cycle", "start")
    assert rc == 2 and "fault latched" in err
    rc, out, _ = cli("reset")
    assert rc == 0 and "operator_stop" in out
    press = cli.sb.bench.press.press
    press.valves.estop_pressed = True  # the safety chain opens on the virtual press
    try:
        assert cli.sb.wait(lambda: FaultCode.ESTOP in d.core.sup.latched, 5)
        rc, _, err = cli("reset")
        assert rc == 2 and "reset refused, cause persists: e-stop / safety chain open" in err
        assert FaultCode.ESTOP in d.core.sup.latched
    finally:
        press.valves.estop_pressed = False
    assert cli.sb.wait(lambda: d.meas.estop_ok, 5)
    rc, out, _ = cli("reset")
    assert rc == 0 and "estop" in out


def test_param_list_get_set(cli: Cli) -> None:
    rows = cli.json("param", "list")
    names = {r["name"] for r in rows}
    assert {"cycle.hold_time_s", "jog.speed_max_m_s", "limits.soft_max_m", "control.airc.k1"} <= names
    assert all(r["unit"] and r["range"] for r in rows)
    rc, out, _ = cli("param", "list", "jog.")
    assert rc == 0 and "jog.speed_max_m_s" in out and "cycle." not in out
    rc, out, _ = cli("param", "get", "jog.speed_max_m_s")
    assert rc == 0 and "(0, 0.05]" in out and "m/s" in out
    rc, _, err = cli("param", "set", "jog.speed_max_m_s", "0.5")
    assert rc == 2 and "out of range; allowed in (0, 0.05] m/s" in err
    rc, out, _ = cli("param", "set", "jog.speed_max_m_s", "4e-3")
    assert rc == 0 and "0.01 -> 0.004: applied now (standstill); kept in" in out
    assert yaml.safe_load(Path(cli.sb.state_file).read_text())["jog"]["speed_max_m_s"] == 0.004
    r = cli.json("jog", "down", "--distance", "1", "--speed", "9")
    assert r["travel_mm"] == pytest.approx(1.0, abs=0.3)
    rc, out, _ = cli("param", "set", "control.hold", "pid")
    assert rc == 0 and "airc -> pid" in out
    rc, _, err = cli("param", "set", "control.hold", "fuzzy")
    assert rc == 2 and "expected one of pid, pidff, airc" in err
    cli("param", "set", "control.hold", "airc")
    cli("param", "set", "jog.speed_max_m_s", "0.01")


def test_record_seconds_csv_and_npz_then_plot(cli: Cli, tmp_path: Path) -> None:
    csv = tmp_path / "run.csv"
    rc, out, _ = cli("record", "--seconds", "0.5", "-o", str(csv))
    assert rc == 0 and "500 rows" in out
    fields, rows = read_rows(csv)
    assert fields == list(TELEMETRY_FIELDS) and rows.shape == (500, len(TELEMETRY_FIELDS))
    assert np.allclose(np.diff(rows[:, 0]), cli.sb.daemon.cfg.loop.period_s)  # full rate, no gaps
    npz = tmp_path / "run.npz"
    r = cli.json("record", "--seconds", "0.2", "-o", str(npz))
    assert r["rows"] == 200 and r["lost_rows"] == 0
    f2, rows2 = read_rows(npz)
    assert f2 == fields and rows2.shape == (200, len(fields))
    png = tmp_path / "run.png"
    rc, out, _ = cli("plot", str(csv), "-o", str(png), socket=False)
    assert rc == 0 and png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n3,4\n")
    rc, _, err = cli("plot", str(bad), socket=False)
    assert rc == 2 and "not a pchps recording" in err
    rc, _, err = cli("record", "--seconds", "1", "-o", str(tmp_path / "x.txt"))
    assert rc == 2 and ".csv or .npz" in err


def _spawn_jog(sb: SocketBench, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "pchps_daemon.cli.main", "jog", "down", "--speed", "4",
                             "--socket", sb.socket_path, *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_jogging(sb: SocketBench, proc: subprocess.Popen[str]) -> None:
    ok = sb.wait(lambda: sb.daemon.core.seq.stage is Stage.JOG or proc.poll() is not None, 30)
    assert ok and proc.poll() is None, proc.communicate()
    time.sleep(0.3)  # jogging for a while, lease renewed every 50 ms
    assert sb.daemon.core.seq.stage is Stage.JOG, sb.daemon.core.seq.jog_end_reason


def test_killing_the_jog_client_stops_the_slide(idle: SocketBench) -> None:
    d = idle.daemon
    proc = _spawn_jog(idle)
    _wait_jogging(idle, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=5)
    t_kill = time.monotonic()
    assert idle.wait(lambda: d.core.seq.stage is not Stage.JOG, 2.0)
    assert time.monotonic() - t_kill < 1.0
    assert idle.wait(lambda: d.core.seq.stage is Stage.IDLE, 2.0)
    y = d.meas.y
    time.sleep(0.3)
    assert abs(d.meas.y - y) < 2e-4


def test_a_frozen_jog_client_stops_the_slide_when_its_lease_expires(idle: SocketBench) -> None:
    d = idle.daemon
    proc = _spawn_jog(idle)
    _wait_jogging(idle, proc)
    os.kill(proc.pid, signal.SIGSTOP)  # connection open, no renewals
    try:
        assert idle.wait(lambda: d.core.seq.stage is not Stage.JOG, 5.0)
        assert d.core.seq.jog_end_reason.startswith("lease expired")
        assert FaultCode.JOG_LEASE_EXPIRED in d.core.sup.latched
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=5)
    assert idle.wait(lambda: d.core.seq.stage is Stage.IDLE, 2.0)


def test_ctrl_c_releases_the_jog(idle: SocketBench) -> None:
    d = idle.daemon
    proc = _spawn_jog(idle, "--json")
    _wait_jogging(idle, proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert '"released": true' in out
    assert d.core.seq.stage is Stage.IDLE and not d.core.sup.latched


def test_record_can_writes_a_candump_log_that_python_can_and_the_dbc_read(cli: Cli, tmp_path: Path) -> None:
    import can

    from pchps_daemon.canbus.codec import Codec

    log = tmp_path / "trace.log"
    r = cli.json("record", "--can", str(log), "--seconds", "0.5")
    assert r["frames"] > 500 and r["dropped"] == 0
    first = log.read_text().splitlines()[0]
    assert first.startswith("(") and " pchps-" in first and "#" in first  # candump: (ts) channel id#data
    codec = Codec()
    names = set()
    for msg in can.LogReader(str(log)):
        name, _ = codec.decode(msg.arbitration_id, bytes(msg.data))
        names.add(name)
    assert {"PositionFeedback", "ServoCommand", "ValveCommand", "ServoStatus"} <= names  # both directions
    assert cli.sb.service.tap is None  # the tap is closed again
    rc, _, err = cli("record", "--can", str(tmp_path / "t.txt"), "--seconds", "1")
    assert rc == 2 and "candump" in err


@pytest.mark.slow
def test_record_a_whole_cycle_and_plot_it(cli: Cli, tmp_path: Path) -> None:
    """A full press cycle started and recorded by the CLI (about 15 s of simulated time, paced to wall time)."""
    from pchps_daemon.evaluation.cycle_report import COL

    cli.json("jog", "up", "--distance", "300")  # park at the top first (a no-op if it is there)
    csv = tmp_path / "cycle.csv"
    r = cli.json("record", "--cycle", "--start", "--condition", "1", "-o", str(csv))
    assert r["ended"] == "cycle done" and r["lost_rows"] == 0
    _fields, rows = read_rows(csv)
    stages = rows[:, COL["stage"]].astype(int)
    order = [int(s) for i, s in enumerate(stages) if i == 0 or s != stages[i - 1]]
    assert [s for s in order if s != Stage.IDLE] == [Stage.FAST_DOWN, Stage.TRANSFER, Stage.SLOW_DOWN, Stage.HOLD,
                                                     Stage.DECOMPRESS, Stage.FAST_UP]
    assert not cli.sb.daemon.core.sup.latched
    rc, out, _ = cli("plot", str(csv), socket=False)
    assert rc == 0 and (tmp_path / "cycle.png").exists()
    rc, out, _ = cli("cycle", "start", "--wait", "--condition", "1")
    assert rc == 0 and "cycle done" in out


def test_status_view_shows_loop_health() -> None:
    from pchps_daemon.cli.common import format_status

    loop = {"cycles": 1000, "lost_cycles": 2, "overruns": 0, "frame_triggered": 990,
            "lateness_us": {"p50": 7.0, "p99": 26.0}, "compute_us": {"p50": 46.0, "p99": 124.6},
            "latency_us": {"p99": 132.3}, "cpu_percent": 7.6, "scheduling": "SCHED_FIFO 80",
            "cpu_wakeup_latency": "/dev/cpu_dma_latency: Permission denied"}
    text = format_status({"stage": "idle", "state": "ready", "loop": loop})
    assert "1000 cycles, lost 2" in text and "lateness p50 7.0 us p99 26.0 us" in text
    assert "compute p99 124.6 us" in text and "frame->command p99 132.3 us" in text
    assert "99 % started by the frame" in text
    assert "cpu wake-up latency /dev/cpu_dma_latency: Permission denied" in text  # said when not held
    loop["cpu_wakeup_latency"] = "held at 0 us"
    assert "wake-up latency" not in format_status({"loop": loop})  # the normal case adds no noise
    for note, shown in (("not pinned", False), ("pinned to CPU 3", True),
                        ("not pinned: CPU 9 refused ([Errno 22] Invalid argument); this thread may run on CPUs [0, 1]",
                         True)):
        loop["cpu"] = note
        assert (note in format_status({"loop": loop})) is shown, note


def test_bench_loop_refuses_a_cpu_outside_the_allowed_set(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bench", "loop", "--seconds", "1", "--cpu", "4095"])
    err = capsys.readouterr().err
    assert rc == 2 and "--cpu 4095 is not allowed; expected -1 or one of" in err
