"""Absolute-deadline loop, its statistics, and the phase lock to the position frame."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pchps_daemon.runtime.scheduler import (
    LoopStats,
    PeriodicThread,
    PhaseLock,
    Ring,
    hold_cpu_wakeup_latency,
    thread_cpu_seconds,
)


@pytest.mark.parametrize("n", [0, 3, 8, 9, 20, 21])
@pytest.mark.parametrize("last", [None, 1, 5, 8, 50])
def test_ring_returns_the_newest_samples_in_order(n: int, last: int | None) -> None:
    r = Ring(8)
    for i in range(n):
        r.add(i * 1000)
    held = list(range(max(0, n - 8), n))
    want = held if last is None else held[-last:] if held else []
    assert list(r.values_us(last)) == [float(v) for v in want]
    if n:
        assert r.summary(50)["max"] == float(n - 1)


def test_loop_stats_counts_and_windows() -> None:
    st = LoopStats(0.001, window=16)
    for i in range(40):
        st.add(i * 1000, 2_000_000 if i == 39 else 50_000)
    s = st.summary()
    assert s["cycles"] == 40 and s["overruns"] == 1 and s["window_cycles"] == 16
    assert s["lateness_us"]["max"] == 39.0  # type: ignore[index]
    assert st.summary(4)["lateness_us"]["p50"] == pytest.approx(37.5)  # type: ignore[index]


def test_missed_periods_are_skipped_on_the_grid_and_counted() -> None:
    st = LoopStats(0.001)
    assert st.skip_missed(1_000_500, 1_000_000) == 1_000_000  # late, but inside its period: nothing lost
    assert st.lost_cycles == 0 and st.lost_events == 0
    # woke 3.4 periods after the deadline: three whole periods skipped, the next deadline still on the grid
    assert st.skip_missed(1_000_000 + 3_400_000, 1_000_000) == 4_000_000
    assert st.lost_cycles == 3 and st.lost_events == 1


def _simulate_lock(n: int, arrival_phase_ns: int, jitter: np.ndarray, drift_ns_per_cycle: float = 0.0,
                   stop_after: int | None = None, margin_ns: int = 30_000, start_ns: int = 0) -> dict:
    """Deadlines driven only by PhaseLock corrections; reference frames every period with jitter."""
    period = 1_000_000
    lock = PhaseLock(period, margin_ns)
    deadline = start_ns + period
    slack, grid = [], []
    latest = 0
    for k in range(n):
        # frames that arrived up to this deadline (sender k' at k'*period + phase + drift + jitter)
        while True:
            j = len(grid)
            if stop_after is not None and j >= stop_after:
                break
            t = j * period + arrival_phase_ns + round(j * drift_ns_per_cycle) + int(jitter[j % len(jitter)])
            if t > deadline:
                break
            latest = t
            grid.append(t)
        if k > 300 and latest:
            slack.append(deadline - latest)
        deadline += lock.update(deadline, latest) + period
    return {"lock": lock, "slack": np.array(slack), "deadline": deadline}


def test_phase_lock_wakes_just_after_the_frame() -> None:
    rng = np.random.default_rng(1)
    jitter = rng.gamma(2.0, 20_000, 5000).astype(np.int64)  # sender lateness: skewed, tens of us
    r = _simulate_lock(20_000, 420_000, jitter)
    lock, slack = r["lock"], r["slack"]
    assert lock.locked
    late = np.mean(slack >= 900_000)  # frame came after the wake-up: the cycle used the previous one
    assert late < 0.02
    # the usual frame-to-wake-up gap is small: jitter spread + margin, not a uniform 0..1 ms
    assert np.percentile(slack[slack < 900_000], 50) < np.percentile(jitter, 99.5) + 40_000


def test_phase_lock_acquires_from_any_starting_phase() -> None:
    jitter = np.zeros(10, dtype=np.int64)
    for phase in (10_000, 480_000, 520_000, 990_000):
        r = _simulate_lock(3000, phase, jitter)
        assert r["lock"].locked
        med = np.median(r["slack"])
        assert 20_000 <= med <= 60_000, (phase, med)  # margin 30 us after the frame


def test_phase_lock_follows_clock_drift() -> None:
    jitter = np.random.default_rng(2).integers(0, 30_000, 1000)
    r = _simulate_lock(40_000, 300_000, jitter, drift_ns_per_cycle=-0.04)  # sender 40 ppm fast
    s = r["slack"][-10_000:]
    assert np.mean(s >= 900_000) < 0.03
    assert np.median(s[s < 900_000]) < 100_000


def test_phase_lock_holds_still_when_frames_stop() -> None:
    jitter = np.zeros(10, dtype=np.int64)
    r = _simulate_lock(2000, 200_000, jitter, stop_after=1000)
    lock = r["lock"]
    shift_at_stop = lock.shift_ns
    deadline = r["deadline"]
    for _ in range(500):
        deadline += lock.update(deadline, lock.last_ref) + 1_000_000
    assert lock.shift_ns == shift_at_stop


def test_periodic_thread_keeps_absolute_deadlines() -> None:
    stamps: list[float] = []
    loop = PeriodicThread("t", 0.002, stamps.append)
    loop.start()
    time.sleep(0.3)
    t_stop = time.monotonic()
    loop.stop()
    st = loop.stats
    assert loop.error is None and not loop.alive
    # every period of the grid is either run or counted as lost: no drift, no silent gaps
    assert round((stamps[-1] - stamps[0]) / 0.002) + 1 == st.cycles + st.lost_cycles
    assert abs(stamps[0] - loop.started_ns / 1e9 - 0.002) < 1e-6  # the grid starts one period after start
    # and it kept up with the wall clock (loose: a loaded CI machine may not schedule the thread for a while)
    assert t_stop - 0.5 < stamps[-1] <= t_stop + 0.003
    assert st.cycles > 50
    d = np.diff(stamps)
    assert np.allclose(d[d < 0.003], 0.002, atol=1e-9)  # now_s passed in is the deadline, exact
    assert loop.progress == st.cycles
    assert loop.native_id is not None


def test_a_raising_body_is_reported_not_hidden() -> None:
    def body(_: float) -> None:
        raise ValueError("bad cycle")

    loop = PeriodicThread("t", 0.001, body)
    excepthook = threading.excepthook
    threading.excepthook = lambda _args: None
    try:
        loop.start()
        time.sleep(0.05)
    finally:
        threading.excepthook = excepthook
    assert not loop.alive and isinstance(loop.error, ValueError)


def test_thread_cpu_seconds() -> None:
    ready = threading.Event()
    tid: list[int] = []

    def busy() -> None:
        tid.append(threading.get_native_id())
        t = time.thread_time()
        while time.thread_time() - t < 0.15:  # CPU time, not wall time: the machine may be busy
            pass
        ready.set()
        time.sleep(0.2)

    th = threading.Thread(target=busy, daemon=True)
    th.start()
    ready.wait(60.0)  # 0.15 s of CPU may take long in wall time on a loaded machine
    cpu = thread_cpu_seconds(tid[0])
    th.join()
    assert cpu is not None and cpu >= 0.05
    assert thread_cpu_seconds(None) is None
    assert thread_cpu_seconds(2**22 + 12345) is None


def test_a_stall_is_skipped_and_counted_not_caught_up() -> None:
    stamps: list[float] = []

    def body(now: float) -> None:
        stamps.append(now)
        if len(stamps) == 20:
            time.sleep(0.0105)  # one long cycle: ~10 deadlines pass

    loop = PeriodicThread("t", 0.001, body)
    loop.start()
    deadline = time.monotonic() + 30.0
    while len(stamps) < 30 and time.monotonic() < deadline:  # wall time is not ours to count on under load
        time.sleep(0.01)
    loop.stop()
    st = loop.stats
    assert len(stamps) >= 30
    assert st.lost_cycles >= 9 and 1 <= st.lost_events < st.lost_cycles
    assert st.overruns >= 1
    # no burst: after the stall the next cycle's deadline is a whole number of periods ahead, on the grid
    gap = stamps[20] - stamps[19]
    assert gap >= 0.0099 and abs(gap / 0.001 - round(gap / 0.001)) < 1e-6


@pytest.mark.parametrize("n", [1, 2, 7, 1000, 3000])
def test_ring_percentiles_match_numpy(n: int) -> None:
    rng = np.random.default_rng(n)
    values = rng.gamma(2.0, 30_000, n).astype(np.int64)
    r = Ring(4096)
    for v in values:
        r.add(int(v))
    got = r.summary(50, 99, 99.9)
    want = np.percentile(values / 1e3, [50, 99, 99.9])
    assert [got["p50"], got["p99"], got["p999"]] == pytest.approx(list(want), abs=0.051)


class _SocketTrigger:
    """A reference-frame source for the frame-triggered loop: datagrams carrying their monotonic send time."""

    def __init__(self) -> None:
        self.rx, self.tx = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.rx.setblocking(False)
        self.newest = 0
        self.pumps = 0

    def fileno(self) -> int:
        return self.rx.fileno()

    def pump(self, slot_s: float) -> int:
        self.pumps += 1
        got = 0
        while True:
            try:
                raw = self.rx.recv(16)
            except BlockingIOError:
                break
            if not raw:
                break
            got = self.newest = int.from_bytes(raw, "little")
        return got

    def pending(self) -> int:
        return 0

    def send(self) -> None:
        self.tx.send(time.monotonic_ns().to_bytes(8, "little"))


def _sender(trig: _SocketTrigger, period_s: float, n: int, phase_s: float) -> threading.Thread:
    def run() -> None:
        t = time.monotonic() + phase_s
        for _ in range(n):
            t += period_s
            time.sleep(max(0.0, t - time.monotonic()))
            trig.send()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def test_frame_triggered_loop_runs_on_the_frame_and_falls_back_to_the_deadline() -> None:
    period = 0.004
    trig = _SocketTrigger()
    calls: list[tuple[float, int, int]] = []  # (slot time, wall time at the call, newest frame then)
    loop = PeriodicThread("t", period, lambda now: calls.append((now, time.monotonic_ns(), trig.newest)),
                          phase_ref=lambda: trig.newest, trigger=trig)
    loop.start()
    try:
        sender = _sender(trig, period, 250, 0.0013)
        sender.join(10.0)
        triggered = loop.stats.frame_triggered
        n_frames = len(calls)
        time.sleep(0.3)  # frames stopped: the deadline alone drives the loop now
        after_stop = loop.stats.frame_triggered
        trig.tx.close()  # peer gone: the socket polls "hung up" for ever; the loop must not spin on it
        cpu0, t0, c0 = loop.cpu_seconds(), time.monotonic(), loop.stats.cycles
        time.sleep(0.4)
        cpu1, t1, c1 = loop.cpu_seconds(), time.monotonic(), loop.stats.cycles
    finally:
        loop.stop()
    assert loop.error is None and "reference frame" in loop.trigger_note
    assert loop.phase is not None and loop.phase.quantile == 0.5
    # most cycles started on their frame (the first ones while the guard grid was still moving into place)
    assert triggered > 0.6 * n_frames, (triggered, n_frames)
    slots = np.array([c[0] for c in calls])
    steps = np.diff(slots) / period
    # one cycle per slot: the grid moves only by the phase lock's corrections (once up to half a period
    # when it acquires, then 1 us steps), never to the frame's arrival time itself
    assert steps.min() >= 0.5 - 1e-6
    assert np.mean(np.abs(steps - np.round(steps)) <= 1.5e-6 / period) > 0.95
    # a frame-started cycle runs right after its frame, not at the grid's convenience
    gaps = np.array([(w - f) / 1e9 for _, w, f in calls[len(calls) // 2:n_frames] if f])
    assert np.median(gaps) < period / 2, np.median(gaps)
    assert after_stop == triggered or after_stop - triggered <= 2
    assert c1 - c0 >= 0.5 * (t1 - t0) / period  # still cycling on the deadline after the peer left
    assert cpu0 is not None and cpu1 is not None and cpu1 - cpu0 < 0.5 * (t1 - t0)  # and not busy-looping
    trig.rx.close()


def test_a_frame_already_drained_starts_the_cycle_without_a_wake_up() -> None:
    """A reference frame the previous cycle's trailing drain took leaves the socket empty: the loop must
    still start the next cycle on it, not sleep to the guard deadline."""
    period = 0.02
    trig = _SocketTrigger()
    held: list[int] = []
    trig.pending = lambda: held[0] if held else 0  # type: ignore[method-assign]
    calls: list[int] = []

    def body(now: float) -> None:
        calls.append(time.monotonic_ns())
        held.clear()
        if len(calls) == 3:  # this cycle "drains" the next slot's frame: it arrives now, after this deadline
            held.append(time.monotonic_ns())

    loop = PeriodicThread("t", period, body, trigger=trig)
    loop.start()
    try:
        deadline = time.monotonic() + 10.0
        while len(calls) < 6 and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        loop.stop()
        trig.tx.close()
        trig.rx.close()
    assert loop.error is None and loop.stats.frame_triggered == 1  # the held frame, no socket event
    gap = (calls[3] - calls[2]) / 1e9
    assert gap < period / 2, gap  # right after the cycle that took it, not a whole period later


def test_a_loop_without_a_descriptor_runs_on_its_timer() -> None:
    class NoFd:
        def fileno(self) -> int:
            return -1

        def pump(self, slot_s: float) -> int:
            raise AssertionError("never drained by the loop itself")

        def pending(self) -> int:
            raise AssertionError("never asked")

    stamps: list[float] = []
    loop = PeriodicThread("t", 0.002, stamps.append, trigger=NoFd())
    loop.start()
    time.sleep(0.1)
    loop.stop()
    assert loop.error is None and len(stamps) > 10 and "no descriptor" in loop.trigger_note
    assert loop.stats.frame_triggered == 0


def test_cpu_wakeup_latency_request_is_written_and_released(tmp_path: Path) -> None:
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    fd, note = hold_cpu_wakeup_latency(0, str(dev))
    assert fd is not None and note == ""
    assert dev.read_bytes() == (0).to_bytes(4, "little")  # the kernel's PM QoS interface: one s32 in us
    os.close(fd)
    fd, note = hold_cpu_wakeup_latency(25, str(dev))
    assert fd is not None and dev.read_bytes()[:4] == (25).to_bytes(4, "little")
    os.close(fd)
    assert hold_cpu_wakeup_latency(-1, str(dev)) == (None, "not requested")
    fd, note = hold_cpu_wakeup_latency(0, str(tmp_path / "missing"))
    assert fd is None and "No such file" in note  # a kernel or container without it: said, not raised


def test_the_daemon_holds_the_request_only_while_it_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pchps_daemon.runtime import daemon as daemon_mod
    from pchps_daemon.runtime.simulated import for_virtual_bus, virtual_channel
    from pchps_daemon.settings import DaemonConfig

    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    held: list[int] = []

    def fake_hold(limit_us: int) -> tuple[int | None, str]:
        fd, note = hold_cpu_wakeup_latency(limit_us, str(dev))
        if fd is not None:
            held.append(fd)
        return fd, note

    monkeypatch.setattr(daemon_mod, "hold_cpu_wakeup_latency", fake_hold)
    d = daemon_mod.Daemon(for_virtual_bus(DaemonConfig(), virtual_channel()))
    d.start()
    try:
        assert held and d.loop_health()["cpu_wakeup_latency"] == "held at 0 us"
        os.fstat(held[0])  # open while the daemon runs
    finally:
        d.close()
    with pytest.raises(OSError):
        os.fstat(held[0])  # closed with the daemon: the request ends


def _affinity_seen(cpu: int) -> tuple[set[int], str]:
    seen: list[set[int]] = []
    loop = PeriodicThread("t", 0.002, lambda _t: seen.append(os.sched_getaffinity(0)) if not seen else None, cpu=cpu)
    loop.start()
    assert loop.cpu_note  # start() returned with the pin applied (or refused), before any cycle ran
    deadline = time.monotonic() + 5.0
    while not seen and time.monotonic() < deadline:
        time.sleep(0.005)
    loop.stop()
    assert loop.error is None and seen
    return seen[0], loop.cpu_note


def test_the_loop_thread_pins_itself_to_its_cpu_and_only_itself() -> None:
    allowed = os.sched_getaffinity(0)
    cpu = max(allowed)
    inside, note = _affinity_seen(cpu)
    assert inside == {cpu} and note == f"pinned to CPU {cpu}"
    assert os.sched_getaffinity(0) == allowed  # the thread that started it keeps its own set
    inside, note = _affinity_seen(-1)
    assert inside == allowed and note == "not pinned"


def test_a_cpu_the_thread_may_not_use_is_reported_and_the_loop_runs_on() -> None:
    allowed = os.sched_getaffinity(0)
    inside, note = _affinity_seen(4095)  # no machine here has it
    assert inside == allowed
    assert note.startswith("not pinned: CPU 4095 refused") and str(sorted(allowed)) in note
