"""The two processes of a HIL run, started from their console scripts, and a bus observer.

``pchps-virtual-press`` and ``pchps run`` each get a small YAML written here (real SocketCAN on vcan0, a
control socket in the test's directory) and a log file. The test talks to the daemon only the way an
operator does: through its control socket (pchps_daemon.ipc.client, the code behind the `pchps` CLI),
and watches the bus with its own SocketCAN socket, decoding with the DBC.

Rate. Natively the loop runs at its production 1 kHz. In the throwaway VM (tools/vm, PCHPS_IN_VM=1)
CPython runs 15-40x slower under software emulation, so both processes run at reduced rates there
(VM_LOOP_PERIOD_S, VM_PRESS_PERIOD_S) and every time-out scales with them; the figures of such a run
are functional, not a timing benchmark. PCHPS_HIL_LOOP_PERIOD_S / PCHPS_HIL_PRESS_PERIOD_S override.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import yaml

from pchps_daemon.canbus.codec import Codec, FrameError
from pchps_daemon.ipc.client import Client, ClientError

IN_VM = os.environ.get("PCHPS_IN_VM") == "1"
# 3.9 ms: the slowest loop the daemon's kinematic observer (20 Hz, core/cycle.py) accepts is just under 4 ms.
VM_LOOP_PERIOD_S = 0.0039
# In the VM (root, a kernel of its own) the virtual press runs SCHED_FIFO, ahead of pytest and candump, so
# its frames keep coming. The daemon does not: its loop thread at FIFO holds the GIL against the daemon's
# own socket thread, and status requests then starve (natively neither runs real-time).
VM_RT_PRIORITY = 50
VM_PRESS_PERIOD_S = 0.01
BIN = Path(sys.executable).parent


def loop_period_s() -> float:
    return float(os.environ.get("PCHPS_HIL_LOOP_PERIOD_S", VM_LOOP_PERIOD_S if IN_VM else 0.001))


def press_period_s() -> float:
    return float(os.environ.get("PCHPS_HIL_PRESS_PERIOD_S", VM_PRESS_PERIOD_S if IN_VM else 0.001))


# Slack for everything that waits on the other process: generous in the VM, where a Python start-up
# alone takes about 10 s and scheduling stalls of 100 ms happen.
SLOW = 8.0 if IN_VM else 1.0


def console_script(name: str) -> str:
    """The venv's console script (the same one `pip install` puts on PATH)."""
    p = BIN / name
    if p.exists():
        return str(p)
    found = shutil.which(name)
    if not found:
        raise RuntimeError(f"console script {name} not found next to {sys.executable} or on PATH")
    return found


def daemon_settings(channel: str, sock: Path) -> dict[str, Any]:
    """Daemon YAML for a HIL run: real SocketCAN, the test's socket, limits scaled to the rate."""
    period = loop_period_s()
    press = press_period_s()
    # A source is "lost" after stale_cycles of its own frame period (1 ms for the fast frames); the press
    # sends them once per press period, and the VM adds scheduling stalls.
    # In the VM the emulated CPU stalls a process for tens of ms under load: allow the most (100 ms).
    stale = 100 if IN_VM else max(3, round(press / 0.001 * 3))
    limits: dict[str, Any] = {"stale_cycles": stale}
    if IN_VM:
        # Windows that a stall of the emulated CPU would otherwise trip (functional run, not timing).
        limits.update({"drive_enable_timeout_s": 2.0, "spool_mismatch_s": 0.5, "following_error_window_s": 0.1,
                       "frozen_window_s": 1.0, "torque_window_s": 1.0,
                       # the velocity estimate from 10 ms position samples that arrive in bursts after a
                       # stall of the emulated CPU peaks at several times the slide's real ~0.1 m/s
                       "overspeed_m_s": 1.0})
    out: dict[str, Any] = {
        "bus": {"interface": "socketcan", "channel": channel, "receive_filters": True},
        "loop": {"period_s": period, "realtime_priority": 0},
        "limits": limits,
        "socket": {"path": str(sock)},
    }
    if period > 0.0016:
        # The AIRC's ESO (default 300 rad/s) needs w_o Ts <= 0.5 (core/control/observer.py): at the VM's
        # slower loop use the fastest bandwidth that allows. The offline reference uses the same setting.
        out["control"] = {"airc": {"w_o": round(0.49 / period, 1)}}
    return out


def press_settings(channel: str) -> dict[str, Any]:
    out: dict[str, Any] = {"bus": {"interface": "socketcan", "channel": channel}, "period_s": press_period_s()}
    if IN_VM:
        # The nodes' own command time-outs must outlast the VM's scheduling stalls, or they trip on their own.
        out["drive"] = {"command_timeout_s": 0.1}
        out["valves"] = {"command_timeout_s": 0.15}
        # The plant's CPU time is its fixed substeps: the coarsest allowed (1 ms, still 9 per period of the
        # fastest oil-column mode) keeps the emulated press real-time. A press that falls behind the wall
        # clock runs its physics in slow motion, which the daemon would rightly call a fault.
        out["plant"] = {"integration": {"substep_s": 0.001}}
    return out


def write_yaml(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@dataclass
class Proc:
    """A console-script process with its output in a log file (shown when a test fails)."""

    name: str
    argv: list[str]
    log: Path
    popen: subprocess.Popen[bytes] | None = None

    def start(self) -> Proc:
        fh = self.log.open("ab")
        self.popen = subprocess.Popen(self.argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True)
        fh.close()
        return self

    @property
    def pid(self) -> int:
        assert self.popen is not None
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def kill(self, sig: int = signal.SIGKILL) -> int:
        assert self.popen is not None
        self.popen.send_signal(sig)
        return self.popen.wait(timeout=30 * SLOW)

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM, then SIGKILL; returns the exit status."""
        if self.popen is None:
            return None
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout=timeout * SLOW)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        return self.popen.returncode

    def tail(self, n: int = 30) -> str:
        try:
            lines = self.log.read_text(errors="replace").splitlines()
        except FileNotFoundError:
            return f"({self.name}: no log)"
        return f"--- {self.name} ({self.log}) ---\n" + "\n".join(lines[-n:])


def write_configs(tmp: Path, channel: str, sock: Path) -> tuple[Path, Path]:
    """(daemon YAML, press YAML) for this run."""
    return (write_yaml(tmp / "pchps.yaml", daemon_settings(channel, sock)),
            write_yaml(tmp / "virtual-press.yaml", press_settings(channel)))


def start_press(tmp: Path, channel: str) -> Proc:
    yml = tmp / "virtual-press.yaml"
    if not yml.exists():
        write_yaml(yml, press_settings(channel))
    argv = [console_script("pchps-virtual-press"), "--config", str(yml)]
    if IN_VM and shutil.which("chrt"):
        argv = ["chrt", "-f", str(VM_RT_PRIORITY - 1), *argv]
    return Proc("pchps-virtual-press", argv, tmp / "virtual-press.log").start()


def start_daemon(tmp: Path, channel: str, sock: Path, tag: str = "") -> Proc:
    yml = tmp / "pchps.yaml"
    if not yml.exists():
        write_yaml(yml, daemon_settings(channel, sock))
    return Proc(f"pchps run{tag}", [console_script("pchps"), "run", "--config", str(yml),
                                     "--interface", "socketcan", "--channel", channel, "--state", ""],
                tmp / f"daemon{tag}.log").start()


# Every status request costs the daemon's process about 1 ms of CPU natively (30 ms in the VM): poll gently.
POLL_S = 0.5 if IN_VM else 0.05


def wait_for(what: str, cond: Callable[[], Any], timeout: float, procs: tuple[Proc, ...] = (),
             poll: float = POLL_S) -> Any:
    """Poll cond() until truthy; fail naming `what` (and the processes' logs) on timeout or a death."""
    deadline = time.monotonic() + timeout
    while True:
        got = cond()
        if got:
            return got
        for p in procs:
            if not p.alive():
                raise AssertionError(f"{p.name} exited ({p.popen.returncode if p.popen else '?'}) while "
                                     f"waiting for {what}\n{p.tail()}")
        if time.monotonic() > deadline:
            logs = "\n".join(p.tail() for p in procs)
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}\n{logs}")
        time.sleep(poll)


def connect(sock: Path, daemon: Proc, timeout: float | None = None) -> Client:
    """A control-socket client, once the daemon has created its socket (start-up takes ~10 s in the VM)."""
    t = timeout if timeout is not None else 20.0 * SLOW

    def try_connect() -> Client | None:
        if not sock.exists():
            return None
        try:
            return Client(str(sock), timeout=5.0 * SLOW)
        except ClientError:
            return None

    client: Client = wait_for(f"the control socket {sock}", try_connect, t, (daemon,), poll=0.2)
    return client


def wait_ready(client: Client, daemon: Proc, timeout: float | None = None) -> dict[str, Any]:
    """Status once every node's frames are fresh (the daemon's READY condition)."""
    def ready() -> dict[str, Any] | None:
        s: dict[str, Any] = client.call("status")
        # Until the press's frames arrive, the daemon's position reads 0 (the press starts at 5 mm).
        return s if s["position_mm"] > 0.0 else None

    status: dict[str, Any] = wait_for("fresh frames from every node", ready, timeout or 10.0 * SLOW, (daemon,))
    return status


# -- bus observer ---------------------------------------------------------------------------------------


@dataclass
class Frame:
    t: float  # the kernel's receive timestamp (wall clock, s: compare with time.time())
    name: str
    values: dict[str, float | int]


@dataclass
class Observer:
    """Our own SocketCAN socket on the bus: every frame decoded with the DBC, kept with its arrival time."""

    channel: str
    codec: Codec = field(default_factory=Codec)
    frames: list[Frame] = field(default_factory=list)
    undecodable: int = 0

    def __post_init__(self) -> None:
        self.bus = can.Bus(interface="socketcan", channel=self.channel, ignore_config=True,
                           receive_own_messages=False)
        self._names = {i: n for n, i in self.codec.frame_ids.items()}
        # A CAN skb costs ~1 kB of receive buffer, so the default (~200 kB) holds a fraction of a second
        # of the bus: ask for 8 MB (SO_RCVBUFFORCE as root, else up to the system's rmem_max).
        sock = getattr(self.bus, "socket", None)
        if sock is not None:
            for opt in (getattr(socket, "SO_RCVBUFFORCE", 33), socket.SO_RCVBUF):
                try:
                    sock.setsockopt(socket.SOL_SOCKET, opt, 8 << 20)
                    break
                except OSError:
                    continue

    def close(self) -> None:
        self.bus.shutdown()

    def pump(self, seconds: float = 0.0) -> None:
        """Read everything pending, then keep reading for `seconds`."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            msg = self.bus.recv(timeout=max(0.0, min(left, 0.05)))
            if msg is None:
                if left <= 0:
                    return
                continue
            name = self._names.get(msg.arbitration_id)
            if name is None or msg.is_extended_id:
                continue
            try:
                _, vals = self.codec.decode(msg.arbitration_id, bytes(msg.data))
            except FrameError:
                self.undecodable += 1
                continue
            # The kernel stamps each frame as it arrives; our read can come much later when this process
            # waits behind the real-time loops, so judge timing by the stamp.
            self.frames.append(Frame(msg.timestamp, name, vals))

    def clear(self) -> None:
        self.frames.clear()

    def last(self, name: str) -> Frame | None:
        for f in reversed(self.frames):
            if f.name == name:
                return f
        return None

    def of(self, name: str, since: float = 0.0) -> list[Frame]:
        return [f for f in self.frames if f.name == name and f.t >= since]


@contextlib.contextmanager
def observer(channel: str) -> Iterator[Observer]:
    obs = Observer(channel)
    try:
        yield obs
    finally:
        obs.close()
