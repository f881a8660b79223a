"""Wiring the daemon: bus -> link -> control core -> link, on a fixed-period thread.

The control loop runs in its own thread on absolute deadlines (runtime.scheduler explains why);
everything else -- operator requests, status, systemd notification -- talks to it through the core's
request deque and read-only snapshots, so nothing outside can block a cycle. Start-up order: bus,
link, loop; shutdown in reverse, with the safe-state frames sent before the bus closes.
"""

from __future__ import annotations

import gc
import logging
import os
import queue
import sys
import threading
import time
from typing import Any

import can
import numpy as np

from ..canbus.bus import open_bus
from ..canbus.codec import Codec
from ..canbus.link import DaemonLink
from ..core.cycle import TELEMETRY_FIELDS, ControlCore, Request
from ..core.faults import Fault, FaultCode, Level
from ..core.feedback import SOURCES, Command, Measurements
from ..settings import DaemonConfig
from .scheduler import PeriodicThread, Ring, hold_cpu_wakeup_latency, prefaulted

log = logging.getLogger("pchps.daemon")


class Telemetry:
    """Fixed ring of telemetry rows, written by the loop, read by recorders (copy on read)."""

    def __init__(self, seconds: float, period_s: float) -> None:
        self.rows = max(1000, int(seconds / period_s))
        self.buf = prefaulted((self.rows, len(TELEMETRY_FIELDS)), np.float64)  # no page faults in the loop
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
        # Phase-lock to the position frame only when one arrives per cycle (see scheduler.PhaseLock).
        align = cfg.loop.align_to_position and abs(self.codec.cycle_ms["PositionFeedback"] / 1e3 - period) < 1e-9
        self.loop = PeriodicThread("pchps-loop", period, self._cycle, timer_slack_ns=cfg.loop.timer_slack_ns,
                                   fifo_priority=cfg.loop.realtime_priority, cpu=cfg.loop.cpu,
                                   phase_ref=self._position_arrival if align else None,
                                   phase_margin_s=cfg.loop.align_margin_s,
                                   trigger=self if align and cfg.loop.trigger == "position" else None)
        self.cycle_index = 0
        self._period_s = period
        self._trailing_drain = self.loop.trigger is not None
        self.internal_errors = 0
        self.last_internal_error = ""
        self._lock = threading.Lock()  # guards request/reply matching between client threads
        self._safe = Command()
        self.latency = Ring()  # position frame in (host receive time) -> servo command sent, ns
        self._pos_arrival_ns = 0  # monotonic receive time of the newest position frame (0: none usable)
        self.unstamped_frames = 0  # position frames without a usable bus timestamp
        self._frozen = False
        self._switch_prev = 0.0
        self._cpu_latency_fd: int | None = None
        self.cpu_latency_note = "not started"
        self._closed = False
        self._log_q: queue.SimpleQueue[Fault | None] = queue.SimpleQueue()
        self._log_thread = threading.Thread(target=self._log_faults, name="pchps-fault-log", daemon=True)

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
        if core.sup.has_new:  # faults go to the log after the safe command is on the bus (rare: once per fault)
            for f in core.sup.take_new():
                # Not logged here: a log write can block (stderr pipe to a slow journald) and would stall
                # the loop. SimpleQueue.put never blocks; the log thread formats and writes.
                self._log_q.put(f)
        if link.position_rx_ns:  # a new position frame was used in this cycle
            rx = link.position_arrival_ns
            if rx:
                self.latency.add(time.monotonic_ns() - rx)
            else:
                # No usable arrival time: no latency figure rather than a wrong one, and no phase reference
                # (locking onto our own poll time would push the grid later every cycle).
                self.unstamped_frames += 1
            self._pos_arrival_ns = rx
            link.position_rx_ns = 0
        # half a status period after the cyclic valve frame (index 0): no cycle carries both extra frames
        if self.cycle_index % link.status_period == link.status_period // 2:
            act = core.sup.active
            link.send_status(int(core.seq.stage), int(core.state), int(act.code) if act else 0,
                             len(core.sup.latched), self.loop.stats.overruns, now)
        self.telemetry.write(core.row)
        self.cycle_index += 1
        # Trailing drain, for the next cycle: frames sent in the same burst as the position frame (the
        # pressures, the drive) arrive while this cycle computes. Taken now, with the caches warm, they
        # cost a fraction of what a wake-up of their own would; stamped with the next slot's time, they
        # count as that cycle's frames (age 0), as they would had they been drained then.
        if self._trailing_drain:
            link.poll_if_waiting(now + self._period_s)

    # -- lifecycle ----------------------------------------------------------------------------------
    def _log_faults(self) -> None:
        while (f := self._log_q.get()) is not None:
            log.log(logging.WARNING if f.level > Level.WARNING else logging.INFO, "fault %d %s (%s) at %.3f s: %s",
                    int(f.code), f.code.name.lower(), f.level.name.lower(), f.t, f.message)

    def _position_arrival(self) -> int:
        return self._pos_arrival_ns

    # -- frame trigger (scheduler.FrameTrigger): the loop thread drains frames while it waits ---------
    def fileno(self) -> int:
        return self.link.fileno()

    def pump(self, slot_s: float) -> int:
        link = self.link
        link.poll(slot_s, until_position=True)  # what follows the position frame: the cycle's own drain
        return self.pending()

    def pending(self) -> int:
        link = self.link
        if link.position_rx_ns:  # a valid position frame waits for this cycle
            return link.position_arrival_ns or link.position_rx_ns
        return 0

    def start(self) -> None:
        # Everything built so far (codec tables, numpy, cantools, config) lives for the whole run:
        # collect once, then freeze it into the permanent generation so no later collection scans it.
        # A full collection of the start-up heap takes 5-11 ms (notes); after freeze the cycle's own
        # garbage (a few dicts and floats per frame) is all a collection ever sees, well under 100 us.
        if not self._frozen:
            gc.collect()
            gc.freeze()
            self._frozen = True
        # The loop thread waking up must take the GIL from whichever thread holds it (control socket,
        # status, recorder). CPython asks the holder to let go only after the switch interval, 5 ms by
        # default: five lost cycles. A tenth of the period bounds that wait; it costs nothing while no
        # other thread wants the GIL. (C calls that hold the GIL, e.g. numpy over big arrays, are not
        # interrupted at all: status views therefore compute over short windows.)
        self._switch_prev = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch_prev, self.cfg.loop.period_s / 10))
        self._cpu_latency_fd, note = hold_cpu_wakeup_latency(self.cfg.loop.cpu_latency_us)
        self.cpu_latency_note = note or f"held at {self.cfg.loop.cpu_latency_us} us"
        if note and self.cfg.loop.cpu_latency_us >= 0:
            log.warning("CPU wake-up latency limit not held (%s): expect later wake-ups", note)
        self._log_thread.start()
        self.loop.start()  # returns with the thread's scheduling and pinning applied
        if self.cfg.loop.realtime_priority > 0 and self.loop.sched_note:
            log.warning("loop thread: %s: expect later wake-ups", self.loop.sched_note)
        if self.cfg.loop.cpu >= 0 and self.loop.cpu_note.startswith("not pinned"):
            log.warning("loop thread %s", self.loop.cpu_note)

    def close(self) -> None:
        """Stop the loop, send the safe state a few times, close the bus (reverse of start)."""
        if self._closed:
            return
        self._closed = True
        self.loop.stop()
        if self._log_thread.is_alive():
            for f in self.core.sup.take_new():  # raised in the last cycles, not yet handed over
                self._log_q.put(f)
            self._log_q.put(None)
            self._log_thread.join(1.0)
        safe = Command()
        now = time.monotonic()
        for k in range(3):
            self.link.send_command(safe, k * self.link.valve_period, now)
        if self._own_bus:
            self.bus.shutdown()
        if self._switch_prev:
            sys.setswitchinterval(self._switch_prev)
        if self._cpu_latency_fd is not None:
            os.close(self._cpu_latency_fd)  # ends the PM QoS request
            self._cpu_latency_fd = None
        if self._frozen:
            gc.unfreeze()  # let a test suite or an embedding process reclaim what this daemon held
            self._frozen = False

    # -- requests from other threads ----------------------------------------------------------------
    def request(self, kind: str, condition: int | None = None, timeout: float = 1.0,
                data: object = None) -> tuple[bool, str]:
        """Hand a request to the loop and wait for its answer (applied at the next cycle start).

        A request the loop has not taken within ``timeout`` is withdrawn, so "not applied" is true: a late
        start or jog never moves the press after its client gave up. One the loop took in the meantime is
        answered within its cycle (a reset waiting for the drive: within DRIVE_RESET_WAIT_S)."""
        req = Request(kind, condition, data)
        core = self.core
        with self._lock:
            core.submit(req)
            answer = self._await_reply(req, timeout)
            if answer is not None:
                return answer
            try:
                core.requests.remove(req)  # atomic under the GIL, like the loop's popleft
            except ValueError:
                answer = self._await_reply(req, max(0.25, 20 * self.cfg.loop.period_s))
                return answer or (False, "the control loop took the request but gave no answer")
            return False, (f"not applied: the control loop did not take the request within {timeout:g} s "
                           "(loop stalled or stopped)")

    def _await_reply(self, req: Request, timeout: float) -> tuple[bool, str] | None:
        replies = self.core.replies
        deadline = time.monotonic() + timeout
        while True:
            for r, ok, msg in list(replies):
                if r is req:
                    replies.remove((r, ok, msg))
                    return ok, msg
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.001)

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

    def missing_sources(self) -> list[str]:
        return [s for s in SOURCES if not self.meas.fresh(s, self.cfg.limits.stale_cycles)]

    def loop_health(self, last: int | None = 2048) -> dict[str, Any]:
        """Timing of the control loop: lateness, compute, latency, lost cycles, CPU, scheduling.

        Percentiles over the newest ``last`` cycles (default ~2 s: ~0.15 ms of GIL for all of them;
        None: the whole 65536-cycle ring, ~5 ms of GIL, only for reports after the run)."""
        loop = self.loop
        h: dict[str, Any] = dict(loop.stats.summary(last))
        h["latency_us"] = self.latency.summary(50, 99, 99.9, last=last)
        h["latency_unstamped_frames"] = self.unstamped_frames
        cpu = getattr(loop, "cpu_seconds", lambda: None)()
        started = getattr(loop, "started_ns", 0)
        if cpu is not None and started:
            h["cpu_percent"] = round(100.0 * cpu / max(1e-9, (time.monotonic_ns() - started) / 1e9), 2)
        h["scheduling"] = loop.sched_note or f"SCHED_FIFO {self.cfg.loop.realtime_priority}"
        h["cpu"] = getattr(loop, "cpu_note", "") or "not started"
        h["trigger"] = getattr(loop, "trigger_note", "deadline")
        h["cpu_wakeup_latency"] = self.cpu_latency_note
        phase = getattr(loop, "phase", None)
        h["phase_lock"] = phase.summary() if phase is not None else None
        return h

    def status_line(self) -> str:
        """One line for systemd's STATUS= and log lines: stage, state, fault, loop health."""
        core = self.core
        act = core.sup.active
        st = self.loop.stats
        p99 = st.summary(1000)["lateness_us"]["p99"]  # type: ignore[index]
        late = "-" if p99 is None else f"{p99:.0f}us"
        fault = act.code.name.lower() if act else "none"
        return (f"{core.seq.stage.name.lower()} {core.state.name.lower()} fault={fault} "
                f"late_p99={late} overruns={st.overruns} lost={st.lost_cycles}")

    def status(self) -> dict[str, Any]:
        core, m = self.core, self.meas
        act = core.sup.active
        return {
            "stage": core.seq.stage.name.lower(),
            "state": core.state.name.lower(),
            "position_mm": round(m.y * 1e3, 4),
            "top_mm": round(self.cfg.cycle.top_m * 1e3, 4),  # where a cycle or a return stroke parks
            "p1_mpa": round(m.p1 / 1e6, 4),
            "p2_mpa": round(m.p2 / 1e6, 4),
            "speed_command_rpm": round(core.cmd.speed_rps * 60.0, 2),
            "drive_state": m.drive_state.name.lower(),
            "active_fault": act.as_dict() if act else None,
            "latched_faults": [f.as_dict() for f in core.sup.latched.values()],
            "cycles_done": core.seq.cycles_done,
            "frames_rejected": m.frames_rejected,
            "rejected_by_reason": dict(self.link.rejected),
            "loop": self.loop_health(),
            "internal_errors": self.internal_errors,
        }
