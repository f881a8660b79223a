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
import time
from collections.abc import Callable
from types import TracebackType

import numpy as np

from ..canbus.bus import open_bus
from ..canbus.codec import Codec
from ..core.cycle import Request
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


class Lockstep:
    """Press period then daemon cycle on a simulated clock, stepped by the caller (no thread).

    Has the face of :class:`PeriodicThread` that the daemon's status reads (stats, progress, alive)."""

    def __init__(self, period_s: float, press: VirtualPress, body: Callable[[float], None]) -> None:
        self.period_s = period_s
        self.press = press
        self.body = body  # the daemon's cycle, named as PeriodicThread names it
        self.stats = LoopStats(period_s)
        self.sched_note = "lockstep (simulated clock)"
        self.error: BaseException | None = None
        self.progress = 0
        self.alive = True

    @property
    def t(self) -> float:
        return self.progress * self.period_s

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            t = self.t
            self.press.step(t)
            self.body(t)
            self.stats.add(0, 0)
            self.progress += 1

    def start(self) -> None:
        pass

    def stop(self, timeout: float = 2.0) -> None:
        self.alive = False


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
            self.lockstep: Lockstep | None = Lockstep(self.daemon.cfg.loop.period_s, self.press.press,
                                                      self.daemon._cycle)
            self.daemon.loop = self.lockstep  # type: ignore[assignment]
            self.press.loop = None
        else:
            self.lockstep = None

    def __enter__(self) -> SimulatedBench:
        self.press.start()
        self.daemon.start()
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        self.daemon.close()
        self.press.close()

    def request(self, kind: str, condition: int | None = None) -> tuple[bool, str]:
        """An operator request; in lockstep it is applied at the next simulated cycle."""
        if self.lockstep is None:
            return self.daemon.request(kind, condition)
        core = self.daemon.core
        req = Request(kind, condition)
        core.submit(req)
        for _ in range(round(1.0 / self.lockstep.period_s)):  # a reset may wait for the drive (a few cycles)
            self.lockstep.step()
            for r, ok, msg in list(core.replies):
                if r is req:
                    core.replies.remove((r, ok, msg))
                    return ok, msg
        return False, "the control core did not answer"

    def prepare(self, timeout: float = 5.0) -> None:
        """Wait for fresh frames from every node, then clear the start-up fault (operator reset)."""
        d = self.daemon
        if self.lockstep is not None:
            for _ in range(round(timeout / self.lockstep.period_s)):
                self.lockstep.step()
                if d.sources_fresh():
                    break
            ready = d.sources_fresh()
        else:
            ready = d.wait_ready(timeout)
        if not ready:
            raise RuntimeError(f"virtual press did not come up: frame ages {d.meas.age}")
        ok, msg = self.request("reset")
        if not ok:
            raise RuntimeError(msg)

    def run_cycle(self, condition: int | None = None, timeout: float = 60.0) -> np.ndarray:
        """One full press cycle; returns its telemetry rows (columns: core.cycle.TELEMETRY_FIELDS).

        Ends when the cycle is back in idle, on a fault, or after ``timeout`` seconds (simulated seconds
        in lockstep, wall seconds otherwise)."""
        d = self.daemon
        start_row = d.telemetry.n
        done_before = d.core.seq.cycles_done

        def finished() -> bool:
            seq = d.core.seq
            return (seq.cycles_done > done_before and seq.stage is Stage.IDLE) or d.core.sup.level is not None

        ok, msg = self.request("start", condition)
        if not ok:
            raise RuntimeError(msg)
        if self.lockstep is not None:
            ls = self.lockstep
            for _ in range(round(timeout / ls.period_s)):
                ls.step(10)
                if finished():
                    break
            ls.step(50)
        else:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                time.sleep(0.02)
                if finished():
                    break
                if not d.loop.alive:
                    raise RuntimeError(f"control loop died: {d.loop.error!r}")
            time.sleep(0.05)
        rows, _ = d.telemetry.since(start_row)
        return rows
