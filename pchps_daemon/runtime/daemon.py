"""Wiring the daemon: bus -> link -> control core -> link, on a fixed-period thread.

The control loop runs in its own thread on absolute deadlines (runtime.scheduler explains why);
everything else -- operator requests, status, systemd notification -- talks to it through the core's
request deque and read-only snapshots, so nothing outside can block a cycle. Start-up order: bus,
link, loop; shutdown in reverse, with the safe-state frames sent before the bus closes.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import can
import numpy as np

from ..canbus.bus import open_bus
from ..canbus.codec import Codec
from ..canbus.link import DaemonLink
from ..core.cycle import TELEMETRY_FIELDS, ControlCore, Request
from ..core.faults import FaultCode
from ..core.feedback import SOURCES, Command, Measurements
from ..settings import DaemonConfig
from .scheduler import PeriodicThread

log = logging.getLogger("pchps.daemon")


class Telemetry:
    """Fixed ring of telemetry rows, written by the loop, read by recorders (copy on read)."""

    def __init__(self, seconds: float, period_s: float) -> None:
        self.rows = max(1000, int(seconds / period_s))
        self.buf = np.zeros((self.rows, len(TELEMETRY_FIELDS)), dtype=np.float64)
        self.n = 0  # rows written in total

    def write(self, row: list[float]) -> None:
        self.buf[self.n % self.rows] = row
        self.n += 1

    def since(self, start: int) -> tuple[np.ndarray, int]:
        """Rows written from index ``start`` on (as many as the ring still holds) and the new index."""
        end = self.n
        start = max(start, end - self.rows)
        idx = np.arange(start, end) % self.rows
        return self.buf[idx].copy(), end


class Daemon:
    def __init__(self, cfg: DaemonConfig, bus: can.BusABC | None = None, codec: Codec | None = None,
                 telemetry_seconds: float = 120.0) -> None:
        self.cfg = cfg
        self.codec = codec or Codec()
        self.meas = Measurements()
        self._own_bus = bus is None
        if bus is None:
            from ..canbus.link import FEEDBACK_SOURCES

            ids = [self.codec.frame_ids[n] for n in FEEDBACK_SOURCES] if cfg.bus.receive_filters else None
            bus = open_bus(cfg.bus.interface, cfg.bus.channel, receive_ids=ids)
        self.bus = bus
        self.link = DaemonLink(bus, self.codec, self.meas)
        period = cfg.loop.period_s
        self.link.valve_period = max(1, round(self.codec.cycle_ms["ValveCommand"] / 1e3 / period))
        self.link.status_period = max(1, round(self.codec.cycle_ms["DaemonStatus"] / 1e3 / period))
        self.core = ControlCore(cfg)
        self.telemetry = Telemetry(telemetry_seconds, period)
        self.loop = PeriodicThread("pchps-loop", period, self._cycle, timer_slack_ns=cfg.loop.timer_slack_ns,
                                   fifo_priority=cfg.loop.realtime_priority)
        self.cycle_index = 0
        self.internal_errors = 0
        self.last_internal_error = ""
        self._lock = threading.Lock()  # guards request/reply matching between client threads
        self._safe = Command()
        self.latency_ns: list[int] = []  # position frame in -> command out, newest 10000
        self._closed = False

    # -- the cycle (loop thread) --------------------------------------------------------------------
    def _cycle(self, now: float) -> None:
        link, core = self.link, self.core
        link.tick(now)
        link.poll(now)
        try:
            cmd = core.step(now, self.meas)
        except Exception as exc:  # a bug in the core must not leave the press moving
            self.internal_errors += 1
            self.last_internal_error = repr(exc)
            core.sup.raise_fault(FaultCode.INTERNAL_ERROR, f"control core raised {exc!r}", now)
            core.seq.abort(now)
            cmd = self._safe
            cmd.set_safe()
        link.send_command(cmd, self.cycle_index, now)
        rx = link.position_rx_ns
        if rx:
            lat = time.monotonic_ns() - rx
            if lat < 50_000_000:
                self.latency_ns.append(lat)
                if len(self.latency_ns) > 20000:
                    del self.latency_ns[:10000]
            link.position_rx_ns = 0
        if self.cycle_index % link.status_period == 0:
            act = core.sup.active
            link.send_status(int(core.seq.stage), int(core.state), int(act.code) if act else 0,
                             len(core.sup.latched), self.loop.stats.overruns, now)
        self.telemetry.write(core.row)
        self.cycle_index += 1

    # -- lifecycle ----------------------------------------------------------------------------------
    def start(self) -> None:
        self.loop.start()

    def close(self) -> None:
        """Stop the loop, send the safe state a few times, close the bus (reverse of start)."""
        if self._closed:
            return
        self._closed = True
        self.loop.stop()
        safe = Command()
        now = time.monotonic()
        for k in range(3):
            self.link.send_command(safe, k * self.link.valve_period, now)
        if self._own_bus:
            self.bus.shutdown()

    # -- requests from other threads ----------------------------------------------------------------
    def request(self, kind: str, condition: int | None = None, timeout: float = 1.0) -> tuple[bool, str]:
        """Hand a request to the loop and wait for its answer (applied at the next cycle start)."""
        req = Request(kind, condition)
        with self._lock:
            self.core.submit(req)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                for r, ok, msg in list(self.core.replies):
                    if r is req:
                        self.core.replies.remove((r, ok, msg))
                        return ok, msg
                time.sleep(0.001)
        return False, "the control loop did not answer in time"

    def sources_fresh(self) -> bool:
        return all(self.meas.fresh(s, self.cfg.limits.stale_cycles) for s in SOURCES)

    def wait_ready(self, timeout: float = 5.0) -> bool:
        """READY means: bus up and a fresh valid frame from every node."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.sources_fresh():
                return True
            time.sleep(0.01)
        return False

    def status(self) -> dict[str, Any]:
        core, m = self.core, self.meas
        act = core.sup.active
        return {
            "stage": core.seq.stage.name.lower(),
            "state": core.state.name.lower(),
            "position_mm": round(m.y * 1e3, 4),
            "p1_mpa": round(m.p1 / 1e6, 4),
            "p2_mpa": round(m.p2 / 1e6, 4),
            "speed_command_rpm": round(core.cmd.speed_rps * 60.0, 2),
            "drive_state": m.drive_state.name.lower(),
            "active_fault": act.as_dict() if act else None,
            "latched_faults": [f.as_dict() for f in core.sup.latched.values()],
            "cycles_done": core.seq.cycles_done,
            "frames_rejected": m.frames_rejected,
            "rejected_by_reason": dict(self.link.rejected),
            "loop": self.loop.stats.summary(),
            "internal_errors": self.internal_errors,
        }
