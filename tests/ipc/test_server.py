"""The control socket against a running daemon: identity, errors, ownership, lease, parameters, audit."""

from __future__ import annotations

import json
import os
import socket
import stat
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from pchps_daemon.core.faults import FaultCode
from pchps_daemon.core.model import Stage
from pchps_daemon.ipc.protocol import MAX_PROTOCOL_ERRORS, MAX_REQUEST_BYTES
from pchps_daemon.ipc.server import ControlServer, SocketError
from pchps_daemon.ipc.testing import SocketBench


def test_socket_is_mode_0660_and_peers_are_identified_by_the_kernel(sb: SocketBench, raw: Any) -> None:
    mode = stat.S_IMODE(os.stat(sb.socket_path).st_mode)
    assert mode == 0o660
    r = raw().call("hello")
    assert r["ok"] and r["result"]["peer"] == {"uid": os.getuid(), "pid": os.getpid()}
    assert r["result"]["protocol"] == 1


def test_a_live_socket_is_not_taken_over_and_a_stale_one_is(sb: SocketBench, tmp_path: Path) -> None:
    with pytest.raises(SocketError, match="another daemon is listening"):
        ControlServer(sb.service, sb.socket_path).start()
    stale = tmp_path / "stale.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(stale))
    s.close()  # bound, never listening: what a killed daemon leaves behind
    srv = ControlServer(sb.service, str(stale))
    srv.start()
    try:
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.connect(str(stale))
        c.close()
    finally:
        srv.close()
    assert not stale.exists()
    plain = tmp_path / "file"
    plain.write_text("x")
    with pytest.raises(SocketError, match="not a socket"):
        ControlServer(sb.service, str(plain)).start()


def test_status_has_what_an_operator_needs(sb: SocketBench, raw: Any) -> None:
    r = raw().call("status", rid=77)
    assert r["id"] == 77 and r["ok"]
    s = r["result"]
    for key in ("stage", "state", "position_mm", "p1_mpa", "p2_mpa", "speed_command_rpm", "active_fault",
                "latched_faults", "loop", "owner"):
        assert key in s
    assert abs(s["position_mm"] - sb.daemon.meas.y * 1e3) < 1.0


def test_protocol_errors_get_replies_naming_them_then_the_connection_closes(sb: SocketBench, raw: Any) -> None:
    c = raw()
    c.send(b"{bad\n")
    r = c.reply()
    assert r is not None and r["error"]["code"] == "bad_json"
    c.send(b'{"v": 1, "id": 9, "op": "fly"}\n')
    r = c.reply()
    assert r is not None and r["id"] == 9 and "unknown op 'fly'" in r["error"]["message"]
    assert c.call("status")["ok"]  # a good request in between resets the count
    for _ in range(MAX_PROTOCOL_ERRORS):
        c.send(b"[]\n")
    replies = [c.reply() for _ in range(MAX_PROTOCOL_ERRORS + 1)]
    assert all(r is not None and not r["ok"] for r in replies)
    assert replies[-1] is not None and replies[-1]["error"]["code"] == "closed"
    assert c.reply() is None  # closed


def test_an_oversized_line_is_skipped_and_the_next_request_served(sb: SocketBench, raw: Any) -> None:
    c = raw()
    c.send(b'{"v":1,"id":1,"op":"status","args":{"x":"' + b"a" * (3 * MAX_REQUEST_BYTES) + b'"}}\n')
    r = c.reply()
    assert r is not None and r["error"]["code"] == "too_large"
    assert c.call("status", rid=2)["ok"]


def test_too_many_clients_are_told_so_but_can_still_stop(sb: SocketBench, raw: Any) -> None:
    from pchps_daemon.ipc.server import STOP_RESERVE

    time.sleep(2 * 0.25)  # connections of earlier tests are gone once their threads see the close
    conns = [raw() for _ in range(sb.server.max_clients - sb.server.client_count)]
    for c in conns:
        assert c.call("hello")["ok"]
    reserve = [raw() for _ in range(STOP_RESERVE)]
    for c in reserve:
        r = c.call("param.list")
        assert r["error"]["code"] == "too_many_clients" and "may only" in r["error"]["message"]
        assert c.call("stop")["ok"] and c.call("status")["ok"]  # stopping is never locked out
    extra = raw()
    r = extra.reply()
    assert r is not None and r["error"]["code"] == "too_many_clients"
    assert str(sb.server.max_clients) in r["error"]["message"]
    assert extra.reply() is None
    for c in reserve:
        c.close()
    conns[0].close()
    assert sb.wait(lambda: sb.server.client_count < sb.server.max_clients, 3.0)
    assert raw().call("param.list")["ok"]


def jog_args(direction: str = "down", **kw: Any) -> dict[str, Any]:
    return {"direction": direction, **kw}


def test_second_client_gets_busy_owned_by_uid_pid(idle: SocketBench, raw: Any) -> None:
    a, b = raw(), raw()
    r = a.call("jog.start", jog_args(speed_mm_s=2.0, distance_mm=3.0))
    assert r["ok"], r
    try:
        rb = b.call("jog.start", jog_args("up"))
        assert not rb["ok"] and rb["error"]["code"] == "busy"
        assert f"busy, owned by uid {os.getuid()}/pid {os.getpid()}" in rb["error"]["message"]
        rc = b.call("cycle.start")
        assert rc["error"]["code"] == "busy"
        assert not b.call("jog.renew")["ok"]  # only the owner renews
        assert a.call("jog.renew")["ok"]
    finally:
        assert b.call("stop")["ok"]  # anyone may stop
    assert idle.wait(lambda: idle.daemon.core.seq.stage is Stage.IDLE)
    assert b.call("jog.start", jog_args("up", distance_mm=0.5))["ok"]  # free again once idle
    b.call("jog.stop")


def test_jog_stops_by_itself_when_the_lease_is_not_renewed(idle: SocketBench, raw: Any) -> None:
    d = idle.daemon
    c = raw()
    y0 = d.meas.y
    r = c.call("jog.start", jog_args(speed_mm_s=5.0))
    assert r["ok"] and r["result"]["lease_s"] == idle.cfg.jog.lease_s
    # no renewal: the core stops the slide once the lease has run out (in its own clock)
    assert idle.wait(lambda: d.core.seq.stage is not Stage.JOG, 10.0)
    assert d.core.seq.jog_end_reason.startswith("lease expired")
    assert FaultCode.JOG_LEASE_EXPIRED in d.core.sup.latched
    assert idle.wait(lambda: d.core.seq.stage is Stage.IDLE, 5.0)
    y_stop = d.meas.y
    time.sleep(0.3)
    assert abs(d.meas.y - y_stop) < 2e-4  # and it stays stopped
    # it moved a little, then stopped: at most the lease at 5 mm/s, plus the ramp down
    assert 0 < y_stop - y0 < 0.005 * idle.cfg.jog.lease_s + 0.001
    assert not c.call("jog.renew")["ok"]


def test_a_closed_connection_stops_the_jog_at_once(idle: SocketBench, raw: Any) -> None:
    d = idle.daemon
    c = raw()
    assert c.call("jog.start", jog_args(speed_mm_s=5.0))["ok"]
    for _ in range(4):
        time.sleep(0.04)
        assert c.call("jog.renew")["ok"]
    c.close()
    assert idle.wait(lambda: d.core.seq.stage is not Stage.JOG, 5.0)
    assert d.core.seq.jog_end_reason == "released by the operator"
    assert FaultCode.JOG_LEASE_EXPIRED not in d.core.sup.latched


def test_jog_speed_is_capped_and_soft_limits_hold(idle: SocketBench, raw: Any) -> None:
    c = raw()
    r = c.call("jog.start", jog_args("up", speed_mm_s=500.0))
    assert r["ok"] and "capped from 500 mm/s" in r["result"]["message"]
    end_mm = idle.cfg.limits.soft_min_m * 1e3 + idle.cfg.jog.limit_margin_m * 1e3
    assert f"at most to {end_mm:.3f} mm" in r["result"]["message"]
    speeds = []
    while True:
        time.sleep(0.03)
        rr = c.call("jog.renew")
        speeds.append(idle.daemon.core.seq.jog_v)
        if not rr["ok"]:
            break
    assert max(speeds) <= idle.cfg.jog.speed_max_m_s + 1e-12
    assert "arrived" in rr["error"]["message"]
    assert idle.wait(lambda: idle.daemon.core.seq.stage is Stage.IDLE)
    y = idle.daemon.meas.y
    assert idle.cfg.limits.soft_min_m <= y <= end_mm / 1e3 + 5e-4
    r2 = c.call("jog.start", jog_args("up"))
    assert not r2["ok"] and "soft limit" in r2["error"]["message"]
    assert not idle.daemon.core.sup.latched


def test_reset_is_refused_while_the_cause_persists(idle: SocketBench, raw: Any) -> None:
    d = idle.daemon
    d.core.sup.raise_fault(FaultCode.OPERATOR_STOP, "test", d.core.t)
    c = raw()
    assert c.call("cycle.start")["error"]["code"] == "refused"
    r = c.call("reset")
    assert r["ok"] and r["result"]["cleared"] == ["operator_stop"]


def test_param_set_validates_persists_audits_and_applies_at_standstill(idle: SocketBench, raw: Any) -> None:
    c = raw()
    bad = c.call("param.set", {"name": "cycle.hold_time_s", "value": 9000})
    assert bad["error"]["code"] == "out_of_range" and "[0, 600] s" in bad["error"]["message"]
    assert c.call("param.set", {"name": "cycle.hold_tim", "value": 1})["error"]["code"] == "unknown_param"
    assert c.call("param.set", {"name": "cycle.hold_time_s", "value": "long"})["error"]["code"] == "bad_value"
    cross = c.call("param.set", {"name": "limits.soft_max_m", "value": 0.1})
    assert "soft_max_m" in cross["error"]["message"]
    old = idle.daemon.core.cfg.cycle.hold_time_s
    r = c.call("param.set", {"name": "cycle.hold_time_s", "value": 1.25})
    assert r["ok"], r
    assert r["result"]["old"] == old and r["result"]["new"] == 1.25
    assert r["result"]["applies"] == "applied now (standstill)"
    assert idle.daemon.core.cfg.cycle.hold_time_s == 1.25 and idle.daemon.core.seq.cfg.hold_time_s == 1.25
    assert yaml.safe_load(Path(idle.state_file).read_text()) == {"cycle": {"hold_time_s": 1.25}}
    assert c.call("param.get", {"name": "cycle.hold_time_s"})["result"]["value"] == 1.25
    lines = [json.loads(ln) for ln in Path(idle.audit_file).read_text().splitlines()]
    mine = [e for e in lines if e["op"] == "param.set" and e["new"] == 1.25]
    assert [e["phase"] for e in mine] == ["request", "result"]  # logged before it took effect
    assert mine[0]["uid"] == os.getuid() and mine[0]["pid"] == os.getpid() and mine[0]["old"] == old
    restart = c.call("param.set", {"name": "loop.period_s", "value": 0.0005})
    assert restart["ok"] and restart["result"]["applies"] == "applies at the next daemon start"
    assert idle.daemon.core.period_s == 0.001
    assert c.call("param.set", {"name": "socket.path", "value": "/tmp/x"})["error"]["code"] == "refused"
    c.call("param.set", {"name": "loop.period_s", "value": 0.001})


def test_param_change_while_moving_waits_for_standstill(idle: SocketBench, raw: Any) -> None:
    c = raw()
    assert c.call("jog.start", jog_args(speed_mm_s=2.0, distance_mm=1.0))["ok"]
    r = c.call("param.set", {"name": "jog.accel_m_s2", "value": 0.04})
    assert r["ok"] and r["result"]["applies"].startswith("applies at standstill")
    assert idle.daemon.core.cfg.jog.accel_m_s2 != 0.04
    c.call("jog.stop")
    assert idle.wait(lambda: idle.daemon.core.cfg.jog.accel_m_s2 == 0.04)
    assert idle.daemon.core.seq.stage is Stage.IDLE


def test_record_fetch_returns_full_rate_rows(sb: SocketBench, raw: Any) -> None:
    import base64

    import numpy as np

    c = raw()
    first = c.call("record.fetch")["result"]
    assert first["rows"] == 0
    time.sleep(0.3)
    r = c.call("record.fetch", {"since": first["next"]})["result"]
    rows = np.frombuffer(base64.b64decode(r["data"]), dtype="<f8").reshape(r["rows"], len(r["fields"]))
    assert r["rows"] > 50 and r["start"] == first["next"] and r["lost"] == 0
    dt = np.diff(rows[:, r["fields"].index("t")])
    assert np.allclose(dt, sb.daemon.cfg.loop.period_s)  # every cycle, none skipped


def test_socket_group_is_set_and_an_unknown_group_refused(sb: SocketBench, tmp_path: Path) -> None:
    import grp

    mine = grp.getgrgid(os.getgid()).gr_name
    path = tmp_path / "g.sock"
    srv = ControlServer(sb.service, str(path), group=mine)
    srv.start()
    try:
        st = os.stat(path)
        assert st.st_gid == os.getgid() and stat.S_IMODE(st.st_mode) == 0o660
    finally:
        srv.close()
    with pytest.raises(SocketError, match="group 'no-such-group-pchps' does not exist"):
        ControlServer(sb.service, str(tmp_path / "h.sock"), group="no-such-group-pchps").start()
