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

import threading
import time
from pathlib import Path
from types import TracebackType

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

    def wait(self, pred: object, timeout: float = 10.0) -> bool:
        """Poll ``pred()`` until true or ``timeout`` wall seconds pass."""
        assert callable(pred)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            time.sleep(0.01)
        return bool(pred())
