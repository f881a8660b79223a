"""Fixed-period execution on absolute deadlines, with the figures to prove it.

Mechanism, and why (figures from the 2-core development VM, see ``pchps bench loop``):

- A dedicated thread sleeping with ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)``, not asyncio:
  asyncio's epoll timers round up to whole milliseconds, so a 1 kHz ``call_at`` loop wakes ~0.6 ms late
  at p50; the absolute-deadline sleep wakes within the OS's own latency (the same as cyclictest's, which
  uses the same call), and absolute deadlines never drift. The sleep goes through ctypes so the GIL is
  released while waiting. Everything else talks to the loop through queues and snapshots (daemon.py).
- Timer slack 1 us (prctl PR_SET_TIMERSLACK; the default 50 us lets the kernel defer the wake-up).
- SCHED_FIFO for this thread only, when configured and allowed: under load it is what keeps lateness at
  the OS's level (without it a busy neighbour costs whole cycles).
- A missed deadline is never caught up in a burst (that would send stale commands): whole periods that
  passed are skipped and counted as *lost*; a cycle whose compute exceeds the period is an *overrun*.
- Optional phase lock to a reference frame (PhaseLock): the deadline grid moves, by small counted steps,
  to just after the position frame's arrival, so the frame-in -> command-out latency is lateness +
  compute + a margin instead of up to a whole period.
- Frame-triggered cycles (``trigger``; the daemon's default where the bus has a descriptor): the thread
  waits in ``poll()`` on the bus socket *and* a timerfd armed at the absolute deadline. A valid position
  frame arriving after the previous deadline starts the cycle at once; the deadline is only the guard
  for a late or missing frame, phase-locked half a period after the frame's median arrival (so a frame
  may come half a period early or late and still start its own cycle). Why: the transducers send on
  their own clock with their own jitter (the virtual press: its wake-up jitter, p99 ~150 us here), and a
  timer-driven cycle must wait for the frame's worst case; started by the frame, frame-in -> command-out
  is the OS's wake-up latency + compute. The controller still sees a uniform clock: each cycle runs with
  its slot's nominal time (the deadline), one cycle per slot.
- No allocation in the bookkeeping: fixed numpy rings. Per cycle: lateness, wall-clock compute, and the
  thread's CPU time for the cycle (tells slow code from a busy or stolen CPU).
- ``gc.freeze()`` after start-up and the GIL switch interval are process-wide and set by the daemon
  (daemon.py) rather than here.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import math
import os
import select
import threading
import time
from collections.abc import Callable
from typing import Protocol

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


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


_TFD_NONBLOCK = 0o4000
_TFD_CLOEXEC = 0o2000000


class DeadlineTimer:
    """A timerfd on CLOCK_MONOTONIC armed at absolute deadlines: pollable together with the bus socket.

    Python 3.11 has no os.timerfd_create (3.13 has), hence ctypes. Re-arming discards an expiry not yet
    read, so an early frame-triggered cycle never leaves a stale wake-up behind."""

    def __init__(self) -> None:
        if _LIBC is None:
            raise OSError("libc not found")
        fd = _LIBC.timerfd_create(_CLOCK_MONOTONIC, _TFD_NONBLOCK | _TFD_CLOEXEC)
        if fd < 0:
            raise OSError(ctypes.get_errno(), "timerfd_create failed")
        self.fd: int = fd
        self._spec = _Itimerspec()
        self._settime = _LIBC.timerfd_settime
        self._ref = ctypes.byref(self._spec)

    def arm(self, deadline_ns: int) -> None:
        v = self._spec.it_value
        v.tv_sec, v.tv_nsec = divmod(max(deadline_ns, 1), 1_000_000_000)  # 0 would disarm
        if self._settime(self.fd, _TIMER_ABSTIME, self._ref, None) != 0:
            raise OSError(ctypes.get_errno(), "timerfd_settime failed")

    def clear(self) -> None:
        with contextlib.suppress(BlockingIOError):
            os.read(self.fd, 8)

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


_POLL_BROKEN = select.POLLHUP | select.POLLERR | select.POLLNVAL


class FrameTrigger(Protocol):
    """What a frame-triggered loop waits on (see PeriodicThread)."""

    def fileno(self) -> int:
        """The bus descriptor (-1: none; the loop then runs on its timer alone)."""

    def pump(self, slot_s: float) -> int:
        """Drain waiting frames into the cycle of the slot ``slot_s``: the arrival time (monotonic ns) of a
        new valid reference frame among them, else 0."""

    def pending(self) -> int:
        """Arrival time of a reference frame already drained (by the last cycle) and not yet used, else 0.
        No I/O: the socket is empty then, so no poll() would report it."""


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


def hold_cpu_wakeup_latency(limit_us: int, device: str = CPU_LATENCY_DEVICE) -> tuple[int | None, str]:
    """Ask the kernel's PM QoS to keep every CPU's wake-up latency under ``limit_us`` while the fd stays open.

    Why: an idle CPU drops into deep sleep states (on a VM: the vCPU halts and the host runs something else)
    and waking from them, with caches gone cold, is most of a 1 kHz loop's lateness and much of its compute
    (``pchps bench loop``: lateness p50 45 -> 8 us here). cyclictest holds the same request unless told
    not to; tuned's latency-performance profile and RT tuning guides do the same. The cost is power: with
    0 the CPUs poll instead of sleeping. The request ends when the returned descriptor is closed.
    Returns (fd, "") or (None, why not)."""
    if limit_us < 0:
        return None, "not requested"
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return None, f"{device}: {exc.strerror}"
    try:
        os.write(fd, int(limit_us).to_bytes(4, "little", signed=True))
    except OSError as exc:
        os.close(fd)
        return None, f"{device}: write refused: {exc.strerror}"
    return fd, ""


def try_sched_fifo(priority: int) -> str:
    """Ask for SCHED_FIFO for the calling thread; returns '' or why it was not granted."""
    if priority <= 0:
        return "not requested"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return ""
    except (PermissionError, OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} refused: {exc}"


def pin_to_cpu(cpu: int) -> str:
    """Pin the calling thread to one CPU; returns '' or why not (the thread then runs where it was allowed).

    Why: on a machine with a core set aside for the loop (``isolcpus=``, ``nohz_full=``, IRQ affinity
    away from it), nothing else is scheduled there, so neither other tasks nor their cache traffic
    come between the loop and its deadline."""
    if cpu < 0:
        return "not pinned"
    try:
        os.sched_setaffinity(0, {cpu})
    except (OSError, ValueError) as exc:
        allowed = sorted(os.sched_getaffinity(0))
        return f"not pinned: CPU {cpu} refused ({exc}); this thread may run on CPUs {allowed}"
    return ""


def prefaulted(shape: int | tuple[int, ...], dtype: type = np.int64) -> np.ndarray:
    """A zeroed array whose pages are all mapped now, not on first write inside a cycle.

    ``np.zeros`` of a large array gets lazily mapped zero pages from the kernel: the first write to each
    page faults, and on a busy machine one such fault in the loop measured up to 6 ms. Writing every
    element once at construction takes that cost at start-up."""
    a: np.ndarray = np.empty(shape, dtype=dtype)
    a.fill(1)
    a.fill(0)
    return a


def _pct(a: np.ndarray, *qs: float) -> list[float | None]:
    """Percentiles rounded to 0.1; None (not NaN: status goes out as strict JSON) without samples."""
    if not len(a):
        return [None] * len(qs)
    # One sort for all quantiles (linear interpolation, as np.percentile's default): ~4x cheaper than
    # np.percentile over a 2048-sample window, and the GIL is held all the while, so that counts.
    srt = np.sort(a)
    top = len(srt) - 1
    out: list[float | None] = []
    for q in qs:
        pos = q / 100 * top
        lo = int(pos)
        hi = min(lo + 1, top)
        out.append(round(float(srt[lo] + (srt[hi] - srt[lo]) * (pos - lo)), 1))
    return out


def _newest(buf: np.ndarray, n: int, last: int | None) -> np.ndarray:
    """The newest ``last`` samples of a ring written ``n`` times (all it holds when None), in ns.

    Percentiles hold the GIL: over the full 65536-sample ring they take ~1.2 ms, which would delay the
    loop; status views therefore ask for a recent window (4096 samples: ~70 us)."""
    k = min(n, len(buf)) if last is None else min(n, len(buf), last)
    if n <= len(buf):
        return buf[n - k:n]
    end = n % len(buf)
    return buf[end - k:end] if k <= end else np.concatenate((buf[end - k:], buf[:end]))


class Ring:
    """Fixed ring of int64 samples in ns (no allocation per sample); summaries in us."""

    def __init__(self, window: int = 65536) -> None:
        self.buf = prefaulted(window)
        self.n = 0
        self.max_ns = 0

    def add(self, value_ns: int) -> None:
        self.buf[self.n % len(self.buf)] = value_ns
        self.n += 1
        if value_ns > self.max_ns:
            self.max_ns = value_ns

    def values_us(self, last: int | None = None) -> np.ndarray:
        return _newest(self.buf, self.n, last) / 1e3

    def summary(self, *qs: float, last: int | None = None) -> dict[str, float | None]:
        """Percentiles in us over the newest ``last`` samples (all the ring holds when None)."""
        out = dict(zip([f"p{q:g}".replace(".", "") for q in qs], _pct(self.values_us(last), *qs), strict=True))
        out["max"] = round(self.max_ns / 1e3, 1) if self.n else None  # over the whole run
        return out


def thread_cpu_seconds(native_id: int | None) -> float | None:
    """User + system CPU time of one thread of this process (from /proc; 10 ms resolution), or None."""
    if native_id is None:
        return None
    try:
        with open(f"/proc/self/task/{native_id}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
    except OSError:
        return None
    # fields[0] is field 3 (state); utime and stime are fields 14 and 15
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class LoopStats:
    """Lateness and compute time of the recent cycles, in a fixed ring (no per-cycle allocation)."""

    def __init__(self, period_s: float, window: int = 65536) -> None:
        self.period_ns = round(period_s * 1e9)
        self.lateness_ns = prefaulted(window)
        self.compute_ns = prefaulted(window)
        self.cpu_ns = prefaulted(window)  # thread CPU time of the cycle (no preemption, no steal)
        self.n = 0
        self.cycles = 0
        self.lost_cycles = 0
        self.lost_events = 0  # wake-ups that skipped at least one period (one stall = one event)
        self.overruns = 0  # compute time longer than the period
        self.frame_triggered = 0  # cycles started by the reference frame (the rest by the deadline)
        self.drains = 0  # drains of the bus while waiting (frame-triggered loop): wake-ups spent on frames
        self.max_lateness_ns = 0
        self.max_compute_ns = 0

    def add(self, lateness_ns: int, compute_ns: int, cpu_ns: int = 0) -> None:
        i = self.n % len(self.lateness_ns)
        self.lateness_ns[i] = lateness_ns
        self.compute_ns[i] = compute_ns
        self.cpu_ns[i] = cpu_ns
        self.n += 1
        self.cycles += 1
        if compute_ns > self.period_ns:
            self.overruns += 1
        if lateness_ns > self.max_lateness_ns:
            self.max_lateness_ns = lateness_ns
        if compute_ns > self.max_compute_ns:
            self.max_compute_ns = compute_ns

    def skip_missed(self, woke_ns: int, deadline_ns: int) -> int:
        """The deadline to run now: whole periods that passed before the wake-up are skipped and counted
        (never caught up in a burst, which would send stale commands)."""
        missed = (woke_ns - deadline_ns) // self.period_ns
        if missed > 0:
            self.lost_cycles += int(missed)
            self.lost_events += 1
            deadline_ns += missed * self.period_ns
        return deadline_ns

    def summary(self, last: int | None = None) -> dict[str, object]:
        """Counters over the whole run; percentiles over the newest ``last`` cycles (None: the ring)."""
        late = _newest(self.lateness_ns, self.n, last) / 1e3
        comp = _newest(self.compute_ns, self.n, last) / 1e3
        l50, l99, l999 = _pct(late, 50, 99, 99.9)
        c50, c99 = _pct(comp, 50, 99)
        u50, u99 = _pct(_newest(self.cpu_ns, self.n, last) / 1e3, 50, 99)
        return {
            "period_us": self.period_ns / 1e3,
            "cycles": self.cycles,
            "lost_cycles": self.lost_cycles,
            "lost_events": self.lost_events,
            "overruns": self.overruns,
            "frame_triggered": self.frame_triggered,
            "drains_while_waiting": self.drains,
            "lateness_us": {"p50": l50, "p99": l99, "p999": l999, "max": round(self.max_lateness_ns / 1e3, 1)},
            "compute_us": {"p50": c50, "p99": c99, "max": round(self.max_compute_ns / 1e3, 1)},
            "compute_cpu_us": {"p50": u50, "p99": u99},
            "window_cycles": len(late),
        }


class PhaseLock:
    """Keeps the loop's deadlines just after the arrival of a reference frame (the position frame).

    Why: the transducer sends on its own clock. A loop on an unrelated phase finds the newest position
    frame anywhere from 0 to one period old, so the frame-in -> command-out latency is uniform over a
    whole period (p99 ~1 ms at 1 kHz). Placing the deadline just after the frame's usual arrival time
    makes that latency wake-up lateness + compute + a small margin, without giving up absolute deadlines:
    the grid only moves by small, counted corrections, never by reading the clock at wake-up.

    Acquire: collect the arrival phase of the first frames against the deadline grid, then move the grid
    once (by at most half a period) to put the deadline ``margin`` after their 99.5th percentile.
    Track: a stochastic quantile tracker. Each cycle whose frame arrived less than ``margin`` before the
    deadline (or not at all) moves the grid ``step_late_ns`` later; every other cycle moves it
    ``step_late_ns * (1 - q) / q`` earlier. At equilibrium a share ``1 - q`` of the frames come late,
    and the earlier steps (0.05 us per cycle at the defaults = 50 ppm) follow the drift between the two
    clocks. When the frames stop (dead node, start-up), the grid holds still.
    """

    QUANTILE = 0.995
    ACQUIRE_FRAMES = 200
    STEP_LATE_NS = 10_000

    def __init__(self, period_ns: int, margin_ns: int, quantile: float = QUANTILE,
                 step_late_ns: int = STEP_LATE_NS) -> None:
        self.period_ns = period_ns
        self.margin_ns = margin_ns
        self.quantile = quantile
        self.step_late_ns = step_late_ns
        self.step_early_ns = max(1, round(step_late_ns * (1 - quantile) / quantile))
        self.locked = False
        self.last_ref = 0
        self.idle_cycles = 0
        self.late_frames = 0  # cycles that ran without a new reference frame while locked
        self.shift_ns = 0  # total correction applied to the grid
        self._acq = np.zeros(self.ACQUIRE_FRAMES, dtype=np.int64)
        self._n_acq = 0

    def update(self, deadline_ns: int, ref_ns: int) -> int:
        """After a cycle with this deadline: the correction (ns) to add to all later deadlines."""
        new = ref_ns != 0 and ref_ns != self.last_ref
        self.last_ref = ref_ns
        p = self.period_ns
        if not new:
            self.idle_cycles += 1
            if not self.locked or self.idle_cycles > 3:  # stream stopped (or not yet there): hold still
                return 0
            self.late_frames += 1
            return self._apply(self.step_late_ns)
        self.idle_cycles = 0
        if not self.locked:
            self._acq[self._n_acq] = (ref_ns - deadline_ns) % p  # arrival phase on the grid, [0, p)
            self._n_acq += 1
            if self._n_acq < self.ACQUIRE_FRAMES:
                return 0
            self.locked = True
            ph = self._acq.astype(np.float64) * (2 * math.pi / p)
            centre = math.atan2(float(np.sin(ph).mean()), float(np.cos(ph).mean())) * p / (2 * math.pi)
            unwrapped = (self._acq - centre + p / 2) % p - p / 2 + centre  # around the circular mean
            shift = round(float(np.percentile(unwrapped, self.quantile * 100))) + self.margin_ns
            return self._apply((shift + p // 2) % p - p // 2)  # at most half a period either way
        slack = deadline_ns - ref_ns
        return self._apply(self.step_late_ns if slack < self.margin_ns else -self.step_early_ns)

    def _apply(self, corr: int) -> int:
        self.shift_ns += corr
        return corr

    def summary(self) -> dict[str, object]:
        return {"locked": self.locked, "late_frames": self.late_frames, "quantile": self.quantile,
                "shift_us": round(self.shift_ns / 1e3, 1), "margin_us": self.margin_ns / 1e3}


class PeriodicThread:
    """Runs ``body(now_s)`` every period on absolute deadlines in a dedicated thread.

    ``phase_ref``, if given, returns the monotonic arrival time (ns) of the newest reference frame; the
    grid is then phase-locked to it (see PhaseLock). ``trigger``, if given and it has a descriptor, lets
    the reference frame start the cycle before the deadline (module docstring); ``now_s`` is always the
    slot's deadline. Lateness is wake-up minus the frame's arrival for a frame-started cycle, minus the
    deadline otherwise: in both cases the OS's wake-up latency. Compute is the cycle's whole work,
    including frames drained while waiting. The thread's CPU time is readable from any thread through
    ``cpu_seconds()`` (from /proc, no cost in the loop).
    """

    def __init__(self, name: str, period_s: float, body: Callable[[float], None], *,
                 timer_slack_ns: int = 1000, fifo_priority: int = 0,
                 phase_ref: Callable[[], int] | None = None, phase_margin_s: float = 30e-6,
                 trigger: FrameTrigger | None = None, cpu: int = -1) -> None:
        self.name = name
        self.cpu = cpu
        self.cpu_note = ""
        self.period_ns = round(period_s * 1e9)
        self.body = body
        self.stats = LoopStats(period_s)
        self.timer_slack_ns = timer_slack_ns
        self.fifo_priority = fifo_priority
        self.sched_note = ""
        self.phase_ref = phase_ref
        self.trigger = trigger
        self.phase: PhaseLock | None = None
        if phase_ref is not None and trigger is not None and trigger.fileno() >= 0:
            # frame-triggered: the deadline is only the guard, half a period after the frame's median arrival,
            # so a frame may come up to half a period early or late and still start its own cycle
            self.phase = PhaseLock(self.period_ns, self.period_ns // 2, quantile=0.5, step_late_ns=1000)
        elif phase_ref is not None:
            self.phase = PhaseLock(self.period_ns, round(phase_margin_s * 1e9))
        self.trigger_note = "deadline" if trigger is None else ""
        self._stop = threading.Event()
        self._set_up = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.progress = 0  # incremented every cycle: the watchdog feeds on this, not on a timer
        self.native_id: int | None = None
        self.started_ns = 0

    def start(self) -> None:
        """Start the thread; returns once it has applied its scheduling, pinning and trigger (their notes
        are then final), or after a second at most."""
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        self._set_up.wait(1.0)

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def cpu_seconds(self) -> float | None:
        return thread_cpu_seconds(self.native_id)

    def _run(self) -> None:
        self.native_id = threading.get_native_id()
        # Timer slack: the kernel may defer a sleeping thread's wake-up by its slack (50 us by default) to
        # batch timers; 1 us makes the wake-up as early as the hrtimer allows. SCHED_FIFO only when
        # configured and allowed (root, CAP_SYS_NICE or LimitRTPRIO=): then no normal task preempts the
        # loop; refused, the loop runs under SCHED_OTHER and sched_note says why.
        set_timer_slack(self.timer_slack_ns)
        self.sched_note = try_sched_fifo(self.fifo_priority)
        self.cpu_note = pin_to_cpu(self.cpu) or f"pinned to CPU {self.cpu}"
        timer = None
        fd = self.trigger.fileno() if self.trigger is not None else -1
        if fd >= 0:
            try:
                timer = DeadlineTimer()
                self.trigger_note = "reference frame, deadline as guard"
            except OSError as exc:
                self.trigger_note = f"deadline (no timerfd: {exc})"
        elif self.trigger is not None:
            self.trigger_note = "deadline (the bus has no descriptor to wait on)"
        self._set_up.set()
        try:
            if timer is not None:
                try:
                    self._run_triggered(timer, fd)
                finally:
                    timer.close()
            else:
                self._run_timed()
        except Exception as exc:  # the loop must not die silently: the owner sees .error and goes safe
            self.error = exc
            raise

    def _run_timed(self) -> None:
        period = self.period_ns
        ts = _Timespec()
        mono = time.monotonic_ns
        cpu = time.thread_time_ns  # 0.24 us: compute as CPU time too, to tell slow code from a busy machine
        self.started_ns = mono()
        deadline = self.started_ns + period
        stats = self.stats
        phase, ref = self.phase, self.phase_ref
        while not self._stop.is_set():
            sleep_until(deadline, ts)
            woke = mono()
            c0 = cpu()
            if woke - deadline > period:
                deadline = stats.skip_missed(woke, deadline)
            late = woke - deadline
            self.body(deadline / 1e9)
            stats.add(late, mono() - woke, cpu() - c0)
            self.progress += 1
            if phase is not None and ref is not None:
                deadline += phase.update(deadline, ref())
            deadline += period

    def _run_triggered(self, timer: DeadlineTimer, bus_fd: int) -> None:
        assert self.trigger is not None
        pump, pending = self.trigger.pump, self.trigger.pending
        period = self.period_ns
        mono = time.monotonic_ns
        cpu = time.thread_time_ns
        poller = select.poll()
        poller.register(timer.fd, select.POLLIN)
        wait = poller.poll
        guard_ms = max(1, 2 * period // 1_000_000)  # a safety net only: the timerfd wakes the poll
        self.started_ns = mono()
        deadline = self.started_ns + period
        stats = self.stats
        phase, ref = self.phase, self.phase_ref
        timer_event = (timer.fd, select.POLLIN)  # what poll() reports when the deadline passed
        while not self._stop.is_set():
            window_open = deadline - period  # a frame from before this belongs to the previous slot
            timer.arm(deadline)
            watching = True
            poller.register(bus_fd, select.POLLIN)
            busy = busy_cpu = 0
            frame_at = 0
            slot_s = deadline / 1e9
            early = pending()
            if early > window_open:  # the last cycle's trailing drain already took this slot's frame
                frame_at, woke = early, mono()
                c0 = cpu()
            while not frame_at:
                events = wait(guard_ms)
                woke = mono()
                if woke >= deadline or timer_event in events:
                    break
                if not events:
                    continue
                if events[0][1] & _POLL_BROKEN:  # peer gone, socket error: wait for the timer alone
                    poller.unregister(bus_fd)
                    watching = False
                c0 = cpu()
                got = pump(slot_s)
                stats.drains += 1
                if got > window_open:
                    frame_at = got
                    break
                busy += mono() - woke
                busy_cpu += cpu() - c0
            if watching:
                poller.unregister(bus_fd)
            if frame_at:  # compute counts from this wake-up, the triggering drain included
                late = max(0, woke - frame_at)
                stats.frame_triggered += 1
            else:
                timer.clear()
                if woke - deadline > period:
                    deadline = stats.skip_missed(woke, deadline)
                    slot_s = deadline / 1e9
                late = woke - deadline
                c0 = cpu()
            self.body(slot_s)
            end = mono()
            stats.add(late, end - woke + busy, cpu() - c0 + busy_cpu)
            self.progress += 1
            if phase is not None and ref is not None:
                deadline += phase.update(deadline, ref())
            deadline += period
