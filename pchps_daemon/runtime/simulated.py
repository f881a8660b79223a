"""Daemon and virtual press in one process, on python-can's in-process ``virtual`` bus.

The two halves share nothing but the bus: each opens its own ``can.Bus`` on the same channel name and
knows the other only through DBC frames. This is what ``make demo``, ``pchps run --simulate`` and the
integration tests use on a machine with no CAN.

Two clocks. ``realtime=True``: each half on its own fixed-period thread against the wall clock, as on a
bench -- but both share one interpreter lock, so a garbage collection or a busy neighbour stalls the
"transducers" too, which no real node does. ``realtime=False`` (the default for figures): one thread runs
press period, then daemon cycle, on a simulated clock, as fast as the machine allows. Frames still cross
the bus with one period of transport delay; the run is deterministic, so a figure reproduces exactly.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import threading
import time
from collections.abc import Callable
from types import TracebackType

import numpy as np

from ..canbus.bus import open_bus
from ..canbus.codec import Codec
from ..core.model import Stage
from ..settings import DaemonConfig
from ..virtual_press.emulator import VirtualPress
from ..virtual_press.settings import VirtualPressConfig
from .daemon import Daemon
from .scheduler import LoopStats, PeriodicThread

_counter = itertools.count()


def virtual_channel() -> str:
    """A channel name no other bench in this process uses."""
    return f"pchps-{os.getpid()}-{next(_counter)}"


def for_virtual_bus(cfg: DaemonConfig, channel: str) -> DaemonConfig:
    return dataclasses.replace(cfg, bus=dataclasses.replace(cfg.bus, interface="virtual", channel=channel))


class SimulatedPress:
    """The virtual press on its own thread and its own virtual bus handle."""

    def __init__(self, cfg: VirtualPressConfig, channel: str, codec: Codec) -> None:
        self.bus = open_bus("virtual", channel)
        self.press = VirtualPress(cfg, self.bus, codec)
        self.loop: PeriodicThread | None = PeriodicThread("pchps-virtual-press", cfg.period_s, self.press.step)

    def start(self) -> None:
        if self.loop is not None:
            self.loop.start()

    def close(self) -> None:
        if self.loop is not None:
            self.loop.stop()
        self.bus.shutdown()


class LockstepThread:
    """Press period then daemon cycle, alternately, on a simulated clock (same face as PeriodicThread)."""

    def __init__(self, period_s: float, press: VirtualPress, daemon_cycle: Callable[[float], None]) -> None:
        self.period_s = period_s
        self.press = press
        self.daemon_cycle = daemon_cycle
        self.stats = LoopStats(period_s)
        self.sched_note = "lockstep (simulated clock)"
        self.error: BaseException | None = None
        self.progress = 0
        self.t = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="pchps-lockstep", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        k = 0
        try:
            while not self._stop.is_set():
                t = k * self.period_s
                self.t = t
                self.press.step(t)
                self.daemon_cycle(t)
                self.stats.add(0, 0)
                self.progress += 1
                k += 1
                if k % 50 == 0:
                    time.sleep(0)  # let request/reply threads in
        except Exception as exc:
            self.error = exc
            raise


class SimulatedBench:
    def __init__(self, daemon_cfg: DaemonConfig | None = None, press_cfg: VirtualPressConfig | None = None,
                 channel: str | None = None, *, realtime: bool = False) -> None:
        self.channel = channel or virtual_channel()
        self.codec = Codec()
        self.press_cfg = press_cfg or VirtualPressConfig()
        self.realtime = realtime
        self.press = SimulatedPress(self.press_cfg, self.channel, self.codec)
        self.daemon = Daemon(for_virtual_bus(daemon_cfg or DaemonConfig(), self.channel), codec=self.codec)
        if not realtime:
            if abs(self.press_cfg.period_s - self.daemon.cfg.loop.period_s) > 1e-12:
                raise ValueError("lockstep needs the press period equal to the loop period, got "
                                 f"{self.press_cfg.period_s:g} s and {self.daemon.cfg.loop.period_s:g} s")
            lock = LockstepThread(self.daemon.cfg.loop.period_s, self.press.press, self.daemon._cycle)
            self.daemon.loop = lock  # type: ignore[assignment]
            self.press.loop = None

    def __enter__(self) -> SimulatedBench:
        self.press.start()
        self.daemon.start()
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        self.daemon.close()
        self.press.close()

    def prepare(self, timeout: float = 5.0) -> None:
        """Wait for fresh frames from every node, then clear the start-up fault (operator reset)."""
        if not self.daemon.wait_ready(timeout):
            raise RuntimeError(f"virtual press did not come up: frame ages {self.daemon.meas.age}")
        ok, msg = self.daemon.request("reset")
        if not ok:
            raise RuntimeError(msg)

    def run_cycle(self, condition: int | None = None, timeout: float = 60.0) -> np.ndarray:
        """One full press cycle; returns its telemetry rows (columns: core.cycle.TELEMETRY_FIELDS)."""
        d = self.daemon
        start_row = d.telemetry.n
        done_before = d.core.seq.cycles_done
        ok, msg = d.request("start", condition)
        if not ok:
            raise RuntimeError(msg)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            time.sleep(0.02)
            if d.core.seq.cycles_done > done_before and d.core.seq.stage is Stage.IDLE:
                break
            if d.core.sup.level is not None:
                break
            if not d.loop.alive:
                raise RuntimeError(f"control loop died: {d.loop.error!r}")
        time.sleep(0.05)
        rows, _ = d.telemetry.since(start_row)
        return rows
