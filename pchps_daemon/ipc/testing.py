"""A daemon with its control socket in a directory of your choice, for tests and for trying things.

:class:`SocketBench` = :class:`runtime.simulated.SimulatedBench` (daemon + virtual press on the in-process
virtual bus) + :class:`ipc.server.ControlServer` on ``<dir>/pchps.sock``, parameters persisted to
``<dir>/params.yaml``, audit to ``<dir>/audit.jsonl``. No root needed.

Clock: ``realtime=True`` runs both halves on their own 1 kHz wall-clock threads (what ``pchps run
--simulate`` does; timing figures mean something). ``realtime=False`` steps the deterministic lockstep
from a pacing thread that never lets simulated time run ahead of wall time: on a loaded machine the
simulation falls behind, and every time-out inside the core (the jog lease) only gets more lenient in
wall time -- so a test cannot fail because the machine is busy, only because the code is wrong.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from ..core.model import Stage
from ..runtime.simulated import SimulatedBench
from ..settings import DaemonConfig
from ..virtual_press.settings import VirtualPressConfig
from .audit import AuditLog
from .params import ParamStore
from .server import ControlServer
from .service import Service


class _Pacer:
    def __init__(self, bench: SimulatedBench) -> None:
        assert bench.lockstep is not None
        self.ls = bench.lockstep
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pchps-pacer", daemon=True)
        self.error: BaseException | None = None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def _run(self) -> None:
        ls = self.ls
        t0 = time.monotonic() - ls.progress * ls.period_s
        try:
            while not self._stop.is_set():
                due = int((time.monotonic() - t0) / ls.period_s) - ls.progress
                if due > 20:  # behind: drop the backlog, so simulated time never runs faster than wall time
                    t0 += (due - 20) * ls.period_s
                    due = 20
                if due > 0:
                    ls.step(min(due, 20))
                else:
                    time.sleep(0.0005)
        except Exception as exc:
            self.error = exc
            raise


class SocketBench:
    def __init__(self, directory: str | Path, cfg: DaemonConfig | None = None,
                 press_cfg: VirtualPressConfig | None = None, *, realtime: bool = False,
                 persist: bool = True) -> None:
        d = Path(directory)
        self.dir = d
        self.socket_path = str(d / "pchps.sock")
        self.state_file = str(d / "params.yaml") if persist else ""
        self.audit_file = str(d / "audit.jsonl")
        self.cfg = cfg or DaemonConfig()
        self.bench = SimulatedBench(self.cfg, press_cfg, realtime=realtime)
        self.daemon = self.bench.daemon
        self.service = Service(self.daemon, ParamStore(self.cfg, {}, self.state_file), AuditLog(self.audit_file))
        sc = self.cfg.socket
        self.server = ControlServer(self.service, self.socket_path, max_clients=sc.max_clients,
                                    max_rate_hz=sc.max_request_rate_hz)
        self._pacer = None if realtime else _Pacer(self.bench)

    def __enter__(self) -> SocketBench:
        self.bench.__enter__()
        if self._pacer is not None:
            self._pacer.start()
        if not self.daemon.wait_ready(10.0):
            self.close()
            raise RuntimeError(f"virtual press did not come up: frame ages {self.daemon.meas.age}")
        self.server.start()
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        self.server.close()
        if self._pacer is not None:
            self._pacer.stop()
        self.bench.close()

    def reset(self) -> tuple[bool, str]:
        return self.daemon.request("reset")

    def make_idle(self) -> SocketBench:
        """Stop whatever runs, wait for idle, clear faults, drop the motion owner (one test's leftovers)."""
        self.daemon.request("stop")
        if not self.wait(lambda: self.daemon.core.seq.stage is Stage.IDLE):
            raise RuntimeError(f"daemon did not come to idle: {self.daemon.core.seq.stage.name}")
        ok, msg = self.reset()
        if not ok:
            raise RuntimeError(f"reset refused: {msg}")
        self.service.owner = None
        return self

    def wait(self, pred: object, timeout: float = 10.0) -> bool:
        """Poll ``pred()`` until true or ``timeout`` wall seconds pass."""
        assert callable(pred)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            time.sleep(0.01)
        return bool(pred())


FLOODER = r"""
import socket, sys, time
path, payload = sys.argv[1], bytes.fromhex(sys.argv[2])
end = time.monotonic() + float(sys.argv[3])
n = 0
while time.monotonic() < end:
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(1.0)
            s.connect(path)
            while time.monotonic() < end:
                s.sendall(payload)
                n += len(s.recv(65536))
    except OSError:
        time.sleep(0.01)
print(n)
"""
"""A flooding client: sends ``payload`` as fast as the server answers for N seconds, prints bytes received."""


FLOOD_PAYLOADS = (b'{"v":1,"id":1,"op":"status"}\n' * 20, b"garbage\n" * 4 + b'{"v":1,"id":2,"op":"hello"}\n',
                  b"[" * 4000 + b"\n", b'{"v":1,"id":3,"op":"param.list"}\n')
"""Status spam, garbage then a valid request, a deeply nested line, the most expensive read."""


def start_flooders(path: str, payloads: Sequence[bytes], seconds: float) -> list[subprocess.Popen[str]]:
    """One flooding client process per payload (other processes, as in real life, so only the server's own
    work shares the daemon's GIL); each prints the bytes it got back when it ends."""
    return [subprocess.Popen([sys.executable, "-c", FLOODER, path, p.hex(), str(seconds)], stdout=subprocess.PIPE,
                             text=True) for p in payloads]
