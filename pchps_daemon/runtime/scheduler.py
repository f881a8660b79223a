"""Fixed-period execution on absolute deadlines, with the figures to prove it.

Why a thread with ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` and not asyncio: asyncio's
epoll timers round up to whole milliseconds, so a 1 kHz ``call_at`` loop wakes ~0.6 ms late at p50;
an absolute-deadline sleep in its own thread wakes within the OS's own latency (~50-90 us), and
absolute deadlines never drift. The sleep goes through ctypes so the GIL is released while waiting.
The thread lowers its timer slack (prctl PR_SET_TIMERSLACK) and may ask for SCHED_FIFO where the
service is allowed it. A cycle whose deadline has already passed by more than one period is *lost*:
the schedule skips ahead rather than bursting to catch up (a burst would send stale commands).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import threading
import time
from collections.abc import Callable

import numpy as np

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_PR_SET_TIMERSLACK = 29


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name or "libc.so.6", use_errno=True)
    except OSError:
        return None


_LIBC = _load_libc()


def sleep_until(deadline_ns: int, ts: _Timespec | None = None) -> None:
    """Sleep until an absolute CLOCK_MONOTONIC time in ns (time.monotonic_ns() base)."""
    if _LIBC is not None:
        ts = ts or _Timespec()
        ts.tv_sec, ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        while _LIBC.clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == 4:
            pass  # EINTR: sleep again to the same absolute deadline
        return
    delay = (deadline_ns - time.monotonic_ns()) / 1e9
    if delay > 0:
        time.sleep(delay)


def set_timer_slack(ns: int) -> bool:
    if _LIBC is None:
        return False
    return _LIBC.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0


def try_sched_fifo(priority: int) -> str:
    """Ask for SCHED_FIFO for the calling thread; returns '' or why it was not granted."""
    if priority <= 0:
        return "not requested"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return ""
    except (PermissionError, OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} refused: {exc}"


class LoopStats:
    """Lateness and compute time of the recent cycles, in a fixed ring (no per-cycle allocation)."""

    def __init__(self, period_s: float, window: int = 65536) -> None:
        self.period_ns = round(period_s * 1e9)
        self.lateness_ns = np.zeros(window, dtype=np.int64)
        self.compute_ns = np.zeros(window, dtype=np.int64)
        self.n = 0
        self.cycles = 0
        self.lost_cycles = 0
        self.overruns = 0  # compute time longer than the period
        self.max_lateness_ns = 0

    def add(self, lateness_ns: int, compute_ns: int) -> None:
        i = self.n % len(self.lateness_ns)
        self.lateness_ns[i] = lateness_ns
        self.compute_ns[i] = compute_ns
        self.n += 1
        self.cycles += 1
        if compute_ns > self.period_ns:
            self.overruns += 1
        if lateness_ns > self.max_lateness_ns:
            self.max_lateness_ns = lateness_ns

    def summary(self) -> dict[str, object]:
        k = min(self.n, len(self.lateness_ns))
        late = self.lateness_ns[:k] / 1e3
        comp = self.compute_ns[:k] / 1e3

        def pct(a: np.ndarray, q: float) -> float:
            return round(float(np.percentile(a, q)), 1) if len(a) else math.nan

        return {
            "period_us": self.period_ns / 1e3,
            "cycles": self.cycles,
            "lost_cycles": self.lost_cycles,
            "overruns": self.overruns,
            "lateness_us": {"p50": pct(late, 50), "p99": pct(late, 99), "p999": pct(late, 99.9),
                            "max": round(self.max_lateness_ns / 1e3, 1)},
            "compute_us": {"p50": pct(comp, 50), "p99": pct(comp, 99)},
        }


class PeriodicThread:
    """Runs ``body(now_s)`` every period on absolute deadlines in a dedicated thread."""

    def __init__(self, name: str, period_s: float, body: Callable[[float], None], *,
                 timer_slack_ns: int = 1000, fifo_priority: int = 0) -> None:
        self.name = name
        self.period_ns = round(period_s * 1e9)
        self.body = body
        self.stats = LoopStats(period_s)
        self.timer_slack_ns = timer_slack_ns
        self.fifo_priority = fifo_priority
        self.sched_note = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.progress = 0  # incremented every cycle: the watchdog feeds on this, not on a timer

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        set_timer_slack(self.timer_slack_ns)
        self.sched_note = try_sched_fifo(self.fifo_priority)
        period = self.period_ns
        ts = _Timespec()
        mono = time.monotonic_ns
        deadline = mono() + period
        stats = self.stats
        try:
            while not self._stop.is_set():
                sleep_until(deadline, ts)
                woke = mono()
                late = woke - deadline
                if late > period:  # missed whole cycles: skip them, count them
                    missed = late // period
                    stats.lost_cycles += int(missed)
                    deadline += missed * period
                    late = woke - deadline
                self.body(deadline / 1e9)
                stats.add(late, mono() - woke)
                self.progress += 1
                deadline += period
        except Exception as exc:  # the loop must not die silently: the owner sees .error and goes safe
            self.error = exc
            raise
