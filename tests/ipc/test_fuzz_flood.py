"""Random bytes, huge lines, deep JSON, wrong types, and floods: the daemon answers or closes, and its
control loop keeps its cycles."""

from __future__ import annotations

import contextlib
import json
import socket
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pchps_daemon.ipc.protocol import MAX_REQUEST_BYTES
from pchps_daemon.ipc.testing import FLOOD_PAYLOADS, SocketBench, start_flooders
from pchps_daemon.settings import DaemonConfig

# big inputs are drawn as (kind, size) and built in the test, so hypothesis never has to print 30 kB reprs
nasty_lines = st.one_of(
    st.binary(max_size=300),
    st.tuples(st.sampled_from(["huge", "brackets", "objects"]), st.integers(1, 5000)),
    st.builds(lambda op, args: json.dumps({"v": 1, "id": 1, "op": op, "args": args}).encode(),
              st.sampled_from(["status", "jog.start", "param.set", "cycle.start", "record.fetch", "x"]),
              st.dictionaries(st.sampled_from(["direction", "name", "value", "since", "condition", "speed_mm_s"]),
                              st.one_of(st.none(), st.integers(-2**70, 2**70), st.floats(), st.text(max_size=30),
                                        st.lists(st.integers(), max_size=3)), max_size=3)),
)


def _build(item: bytes | tuple[str, int]) -> bytes:
    if isinstance(item, bytes):
        return item
    kind, n = item
    if kind == "huge":
        return b"x" * (MAX_REQUEST_BYTES + n)
    if kind == "brackets":
        return b"[" * n + b"]" * n
    return b'{"a":' * n + b"1" + b"}" * n


def _drain(s: socket.socket) -> int:
    """Read replies until the sentinel's reply or the server closes; returns how many reply lines came back."""
    n, buf = 0, b""
    s.settimeout(10.0)
    while True:
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            obj = json.loads(line)  # every reply is well-formed JSON
            assert obj["v"] == 1 and isinstance(obj["ok"], bool)
            assert obj["ok"] or obj["error"]["message"]
            n += 1
            if obj["id"] == "end":
                return n
        try:
            chunk = s.recv(65536)
        except ConnectionResetError:
            return n
        if not chunk:
            return n
        buf += chunk


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(st.lists(nasty_lines, min_size=1, max_size=8))
def test_fuzz_the_daemon_answers_or_closes_and_keeps_its_loop(sb: SocketBench,
                                                              items: list[bytes | tuple[str, int]]) -> None:
    lines = [_build(i) for i in items]
    before = sb.daemon.loop.progress
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(sb.socket_path)
    try:
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):  # closed for too many errors: allowed
            s.sendall(b"\n".join(lines) + b'\n{"v":1,"id":"end","op":"hello"}\n')
        _drain(s)
    finally:
        s.close()
    if sb.daemon.core.seq.stage.name != "IDLE":  # a fuzzed jog/cycle start may have been accepted
        sb.daemon.request("stop")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as c:
        c.settimeout(5.0)
        c.connect(sb.socket_path)
        c.sendall(b'{"v":1,"id":1,"op":"status"}\n')
        r = json.loads(c.makefile("rb").readline())
    assert r["ok"] and r["result"]["stage"]
    assert sb.wait(lambda: sb.daemon.loop.progress > before + 5, 2.0)  # the loop runs on
    assert sb.daemon.internal_errors == 0


def _window(sb: SocketBench, seconds: float) -> dict[str, float]:
    st0 = sb.daemon.loop.stats
    c0, l0, t0 = st0.cycles, st0.lost_cycles, time.monotonic()
    time.sleep(seconds)
    dt = time.monotonic() - t0
    return {"rate": (st0.cycles - c0) / dt, "lost": (st0.lost_cycles - l0) / dt}


@pytest.mark.slow
def test_flooding_clients_do_not_take_cycles_from_the_loop(tmp_path: Path) -> None:
    """Real-time threads: loop cycles per second with four flooding clients against none (same run)."""
    cfg = DaemonConfig()
    with SocketBench(tmp_path, cfg, realtime=True) as sb:
        time.sleep(0.5)
        quiet = _window(sb, 2.0)
        procs = start_flooders(sb.socket_path, FLOOD_PAYLOADS, 3.0)
        try:
            time.sleep(0.6)
            loud = _window(sb, 2.0)
        finally:
            counts = [p.communicate(timeout=10)[0].strip() for p in procs]
        after = _window(sb, 2.0)
        served = sb.server.stats["requests"]
        print(f"quiet {quiet}, flooded {loud}, after {after}, requests served {served}, reply bytes read {counts}")
        assert served > 100  # the flood really reached the server
        # the machine's own noise moves the quiet windows too: compare with the worse of the two around it
        assert loud["rate"] >= 0.9 * min(quiet["rate"], after["rate"])
        assert sb.daemon.loop.alive and sb.daemon.internal_errors == 0
        assert sb.server.stats["requests"] / 3.0 <= 4 * cfg.socket.max_request_rate_hz + 100  # paced


def test_requests_per_connection_are_paced(sb: SocketBench) -> None:
    """A client sending as fast as it can is served at max_request_rate_hz, not faster."""
    n = 30
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(10.0)
        s.connect(sb.socket_path)
        f = s.makefile("rb")
        t0 = time.monotonic()
        s.sendall(b'{"v":1,"id":1,"op":"hello"}\n' * n)
        replies: list[Any] = [json.loads(f.readline()) for _ in range(n)]
        dt = time.monotonic() - t0
    assert all(r["ok"] for r in replies)
    assert dt >= (n - 1) / sb.cfg.socket.max_request_rate_hz * 0.95
