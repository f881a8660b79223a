"""sd_notify without libsystemd, and the service lifecycle around the daemon."""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
from pathlib import Path

import can
import pytest

from pchps_daemon.runtime import notify
from pchps_daemon.runtime.notify import Notifier, ProgressWatch, serve


@pytest.fixture
def listener(tmp_path: Path):
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    yield path, sock
    sock.close()


def _drain(sock: socket.socket) -> list[str]:
    out = []
    sock.setblocking(False)
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except BlockingIOError:
        pass
    sock.settimeout(2.0)
    return out


def test_without_notify_socket_everything_is_a_no_op() -> None:
    n = Notifier(env={})
    assert not n.enabled
    assert not n.ready("x") and not n.watchdog() and not n.status("s") and not n.stopping()
    assert n.sent == 0 and n.dropped == 0 and n.watchdog_s is None


def test_messages_reach_the_socket(listener: tuple[str, socket.socket]) -> None:
    path, sock = listener
    n = Notifier(env={"NOTIFY_SOCKET": path})
    assert n.enabled
    assert n.ready("all nodes\nfresh")
    assert sock.recv(4096) == b"READY=1\nSTATUS=all nodes fresh"  # a newline would start a new assignment
    n.watchdog()
    assert sock.recv(4096) == b"WATCHDOG=1"
    n.stopping("bye")
    assert sock.recv(4096) == b"STOPPING=1\nSTATUS=bye"
    assert n.sent == 3
    n.close()
    assert not n.enabled and not n.watchdog()


def test_abstract_namespace_address() -> None:
    name = f"pchps-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    try:
        with Notifier(env={"NOTIFY_SOCKET": "@" + name}) as n:
            n.status("hello")
        assert sock.recv(4096) == b"STATUS=hello"
    finally:
        sock.close()


def test_bad_address_disables_with_a_reason() -> None:
    n = Notifier(env={"NOTIFY_SOCKET": "vsock:2:1234"})
    assert not n.enabled and "not a unix socket" in n.last_error


def test_nobody_listening_is_counted_not_raised(tmp_path: Path) -> None:
    with Notifier(env={"NOTIFY_SOCKET": str(tmp_path / "absent.sock")}) as n:
        assert not n.ready()
        assert n.dropped == 1 and "absent.sock" in n.last_error


def test_full_queue_never_blocks(listener: tuple[str, socket.socket]) -> None:
    path, _ = listener  # never read: the datagram queue fills after a handful of messages
    with Notifier(env={"NOTIFY_SOCKET": path}) as n:
        t0 = time.monotonic()
        for _ in range(200):
            n.watchdog()
        assert time.monotonic() - t0 < 1.0
        assert n.dropped > 0 and n.sent + n.dropped == 200


def test_watchdog_interval_only_for_this_process() -> None:
    assert Notifier(env={"WATCHDOG_USEC": "2000000"}).watchdog_s == 2.0
    assert Notifier(env={"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}).watchdog_s == 2.0
    assert Notifier(env={"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}).watchdog_s is None
    assert Notifier(env={"WATCHDOG_USEC": "soon"}).watchdog_s is None
    assert Notifier(env={"WATCHDOG_USEC": "0"}).watchdog_s is None


class FakeLoop:
    def __init__(self) -> None:
        self.progress = 0
        self.error: BaseException | None = None
        self.alive = True


def test_progress_watch_feeds_only_a_loop_that_keeps_up() -> None:
    now = [0.0]
    loop = FakeLoop()
    w = ProgressWatch(loop, 0.001, clock=lambda: now[0])
    now[0] += 0.1
    loop.progress += 100
    assert w.check()
    now[0] += 0.1
    loop.progress += int(100 * notify.MIN_PROGRESS_RATIO) - 1  # crawling: below half the cycles due
    assert not w.check() and "stalled" in w.reason
    now[0] += 0.1  # stalled
    assert not w.check()
    now[0] += 0.1
    loop.progress += 100
    assert w.check()
    loop.alive = False
    loop.error = RuntimeError("boom")
    now[0] += 0.1
    loop.progress += 100
    assert not w.check() and "boom" in w.reason


class FakeDaemon:
    """Loop advanced by a thread at ~1 kHz until ``stall`` is set; sources fresh once ``fresh`` is set."""

    def __init__(self) -> None:
        self.loop = FakeLoop()
        self.fresh = threading.Event()
        self.stall = threading.Event()
        self.events: list[str] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.wait(0.001):
            if not self.stall.is_set():
                self.loop.progress += 1

    def sources_fresh(self) -> bool:
        return self.fresh.is_set()

    def missing_sources(self) -> list[str]:
        return [] if self.fresh.is_set() else ["position", "drive"]

    def status_line(self) -> str:
        return "idle normal fault=none"

    def close(self) -> None:
        self.events.append("close")
        self._stop.set()


def _run_serve(d: FakeDaemon, path: str, stop: threading.Event, env: dict[str, str]) -> tuple[threading.Thread, list]:
    code: list[int] = []
    n = Notifier(env={"NOTIFY_SOCKET": path, **env})
    real_stopping = n.stopping

    def stopping(status: str = "") -> bool:
        d.events.append("stopping")
        return real_stopping(status)

    n.stopping = stopping  # type: ignore[method-assign]
    # daemon thread: a failing assertion must not leave the interpreter waiting for it at exit
    t = threading.Thread(target=lambda: code.append(serve(d, d.close, stop, period_s=0.001, notifier=n,
                                                         status_every_s=0.05)), daemon=True)
    t.start()
    return t, code


def test_serve_lifecycle_ready_watchdog_stopping(listener: tuple[str, socket.socket]) -> None:
    path, sock = listener
    d = FakeDaemon()
    stop = threading.Event()
    t, code = _run_serve(d, path, stop, {"WATCHDOG_USEC": "200000"})
    time.sleep(0.3)
    before = _drain(sock)
    assert before and not any("READY=1" in m for m in before)  # no node frames yet: not ready
    assert any("waiting for position, drive" in m for m in before)
    assert any(m == "WATCHDOG=1" for m in before)  # the loop itself runs, so it feeds
    d.fresh.set()
    time.sleep(0.3)
    after = _drain(sock)
    assert sum("READY=1" in m for m in after) == 1
    assert any(m == "WATCHDOG=1" for m in after)
    d.stall.set()  # the loop stops making progress: the watchdog must go hungry
    time.sleep(0.15)
    _drain(sock)
    time.sleep(0.3)
    stalled = _drain(sock)
    assert stalled and not any(m == "WATCHDOG=1" for m in stalled)
    stop.set()
    t.join(2.0)
    assert code == [0]
    assert d.events == ["stopping", "close"]  # STOPPING=1 goes out before the bus closes
    assert any(m.startswith("STOPPING=1") for m in _drain(sock))


def test_serve_ends_with_error_when_the_loop_dies(listener: tuple[str, socket.socket]) -> None:
    path, sock = listener
    d = FakeDaemon()
    d.fresh.set()
    stop = threading.Event()
    t, code = _run_serve(d, path, stop, {})
    time.sleep(0.2)
    d.loop.alive = False
    d.loop.error = RuntimeError("core exploded")
    t.join(2.0)
    assert not t.is_alive() and code == [1]
    msgs = _drain(sock)
    assert any("core exploded" in m for m in msgs)
    assert d.events == ["stopping", "close"]
    d.close()


def test_serve_with_the_real_daemon_sends_safe_frames_on_stop(listener: tuple[str, socket.socket]) -> None:
    from pchps_daemon.canbus.codec import Codec
    from pchps_daemon.runtime.simulated import SimulatedBench

    path, sock = listener
    bench = SimulatedBench(realtime=True)
    spy = can.Bus(interface="virtual", channel=bench.channel, ignore_config=True)
    codec = Codec()
    stop = threading.Event()
    code: list[int] = []
    bench.__enter__()
    t = threading.Thread(target=lambda: code.append(serve(bench.daemon, bench.close, stop, period_s=0.001,
                                                         notifier=Notifier(env={"NOTIFY_SOCKET": path}))),
                         daemon=True)
    t.start()
    try:
        deadline = time.monotonic() + 5.0
        msgs: list[str] = []
        while time.monotonic() < deadline and not any("READY=1" in m for m in msgs):
            msgs.append(sock.recv(4096).decode())
        assert any("READY=1" in m for m in msgs), msgs
        assert bench.daemon.sources_fresh()
        ok, msg = False, ""
        for _ in range(100):  # the start-up fault clears once the observer has settled; on a busy machine
            bench.daemon.request("reset")  # the in-process press may also miss frames: retry both
            ok, msg = bench.daemon.request("start")
            if ok:
                break
            time.sleep(0.05)
        assert ok, msg
        time.sleep(0.3)  # fast-down: the pump is running when SIGTERM comes
    finally:
        stop.set()
        t.join(5.0)
    assert code == [0]
    servo = []
    while (m := spy.recv(0.0)) is not None:
        if m.arbitration_id == codec.frame_ids["ServoCommand"]:
            servo.append(codec.decode(m.arbitration_id, m.data)[1])
    spy.shutdown()
    assert any(v["Enable"] == 1 and v["SpeedSetpoint"] > 0 for v in servo), "the press never moved"
    assert all(v["Enable"] == 0 and v["SpeedSetpoint"] == 0 for v in servo[-3:])


@pytest.mark.slow
def test_pchps_run_speaks_sd_notify_and_stops_on_sigterm(listener: tuple[str, socket.socket]) -> None:
    import signal
    import subprocess
    import sys

    path, sock = listener
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="1000000")
    p = subprocess.Popen([sys.executable, "-m", "pchps_daemon.cli.main", "run", "--simulate", "--no-socket"],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    msgs: list[str] = []
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and sum(m == "WATCHDOG=1" for m in msgs) < 3:
            with contextlib.suppress(TimeoutError):
                msgs.append(sock.recv(4096).decode())
        p.send_signal(signal.SIGTERM)
        assert p.wait(10.0) == 0
    finally:
        if p.poll() is None:
            p.kill()
    msgs += _drain(sock)
    kinds = [m.split("=")[0] for m in msgs]
    assert "READY" in kinds and kinds.count("WATCHDOG") >= 3
    assert kinds.index("READY") < len(kinds) - 1 and msgs[-1].startswith("STOPPING=1")


def test_a_failing_status_line_does_not_end_the_service(listener: tuple[str, socket.socket]) -> None:
    path, sock = listener
    d = FakeDaemon()
    calls = [0]

    def broken() -> str:
        calls[0] += 1
        if calls[0] == 1:
            raise RuntimeError("status exploded")
        return "idle normal fault=none"

    d.status_line = broken  # type: ignore[method-assign]
    d.fresh.set()
    stop = threading.Event()
    t, code = _run_serve(d, path, stop, {"WATCHDOG_USEC": "200000"})
    time.sleep(0.4)
    stop.set()
    t.join(2.0)
    msgs = _drain(sock)
    assert code == [0] and calls[0] >= 2
    assert sum("READY=1" in m for m in msgs) == 1 and any(m == "WATCHDOG=1" for m in msgs)
