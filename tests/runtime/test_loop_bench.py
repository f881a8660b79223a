"""The loop benchmark's parts: socketpair transport, cyclictest parsing; the bench itself is slow."""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable

import can
import pytest

from pchps_daemon.evaluation.loop_bench import SocketPairBus, cyclictest_command, parse_cyclictest, run_loop_bench
from pchps_daemon.runtime.simulated import SimulatedBench

CYCLICTEST_OUT = """# /dev/cpu_dma_latency set to 0us
# Histogram
000000 000000
000010 000050
000011 000030
000012 000010
000040 000007
000300 000002
# Total: 000000100
# Min Latencies: 00010
# Avg Latencies: 00012
# Max Latencies: 25000
# Histogram Overflows: 00001
# Histogram Overflow at cycle number:
# Thread 0: 00077
"""


def test_parse_cyclictest_histogram() -> None:
    ct = parse_cyclictest(CYCLICTEST_OUT)
    assert ct["samples"] == 100  # 99 in the histogram + 1 overflow
    assert ct["p50"] == 10 and ct["p99"] == 300 and ct["max"] == 25000
    assert ct["p999"] is None and ct["overflows"] == 1  # beyond the histogram: not silently clipped
    assert ct["over_period"] == 1
    assert ct["lost_cycles"] == 25  # the overflow sample, counted at the 25 ms max: 25 periods
    fast = parse_cyclictest(CYCLICTEST_OUT, period_us=100)
    assert fast["over_period"] == 3
    assert fast["lost_cycles"] == 2 * 3 + 250  # two wake-ups 300 us late at 100 us: 3 periods each


def test_parse_cyclictest_refuses_empty_output() -> None:
    with pytest.raises(ValueError, match="no histogram"):
        parse_cyclictest("cyclictest: unknown option\n")


def test_loop_bench_refuses_a_cpu_it_cannot_set_aside() -> None:
    with pytest.raises(ValueError, match="--cpu 4095: need a CPU of"):
        run_loop_bench(1.0, cyclictest=False, cpu=4095)


def test_cyclictest_command_matches_the_loop_policy() -> None:
    normal = cyclictest_command("/usr/bin/cyclictest", 1000, 5000, 0)
    assert "-i1000" in normal and "-l5000" in normal and not any(a.startswith("-p") for a in normal)
    fifo = cyclictest_command("/usr/bin/cyclictest", 500, 10, 80)
    assert "-p80" in fifo and "--policy=fifo" in fifo and "-i500" in fifo and not any(a.startswith("-a") for a in fifo)
    assert cyclictest_command("/usr/bin/cyclictest", 1000, 10, 80, cpu=1)[-1] == "-a1"  # on the loop's CPU


def test_socketpair_bus_carries_frames_and_send_time() -> None:
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    rx, tx = SocketPairBus(a, [0x180]), SocketPairBus(b)
    try:
        assert rx.recv(0.0) is None
        t0 = time.time()
        tx.send(can.Message(arbitration_id=0x180, is_extended_id=False, data=b"\x01\x02\x03"))
        tx.send(can.Message(arbitration_id=0x181, is_extended_id=False, data=b"\x09"))  # filtered out
        tx.send(can.Message(arbitration_id=0x180, is_extended_id=False, data=bytes(range(8))))
        m = rx.recv(1.0)
        assert m is not None and m.arbitration_id == 0x180 and bytes(m.data) == b"\x01\x02\x03" and m.dlc == 3
        assert t0 <= m.timestamp <= time.time()
        m2 = rx.recv(1.0)
        assert m2 is not None and bytes(m2.data) == bytes(range(8))
        assert rx.recv(0.0) is None
        with pytest.raises(can.CanOperationError):  # a full queue drops, it does not block
            for _ in range(100_000):
                tx.send(can.Message(arbitration_id=0x180, is_extended_id=False, data=b"\0"))
        assert tx.dropped == 1
    finally:
        tx.shutdown()
    while rx.recv(0.0) is not None:
        pass
    assert rx.peer_closed
    rx.shutdown()


def test_daemon_status_carries_loop_health() -> None:
    with SimulatedBench() as bench:
        assert bench.lockstep is not None
        bench.lockstep.step(300)
        loop = bench.daemon.status()["loop"]
    for key in ("lateness_us", "compute_us", "latency_us", "lost_cycles", "overruns", "cycles", "scheduling"):
        assert key in loop
    assert loop["cycles"] == 300
    assert loop["latency_us"]["p50"] >= 0  # position frames were used, each one timed
    assert bench.daemon.latency.n > 250


@pytest.mark.slow
def test_loop_bench_runs_against_a_press_process() -> None:
    r = run_loop_bench(2.0, cyclictest=False)
    assert r["cycles"] + r["lost_cycles"] == pytest.approx(2000, rel=0.1)
    assert r["latency_samples"] > 0.25 * r["cycles"]  # one per cycle that found a new position frame
    assert r["lateness_us"]["p50"] < 1000 and r["compute_us"]["p50"] < 1000
    assert 0 < r["cpu_percent"] < 100
    assert r["phase_lock"]["locked"]
    assert r["cyclictest_us"] is None and r["lateness_p99_ratio"] is None
    assert r["compute_p50_by_second"]["seconds"] >= 1 and "sections" not in r


@pytest.mark.slow
def test_loop_bench_sections_time_the_frame_triggered_cycle() -> None:
    allowed = os.sched_getaffinity(0)
    cpu = max(allowed) if len(allowed) > 1 else -1
    r = run_loop_bench(2.0, cyclictest=False, sections=True, cpu=cpu)
    assert os.sched_getaffinity(0) == allowed  # the bench gives the CPUs back
    assert r["cpu"] == (f"pinned to CPU {cpu}" if cpu >= 0 else "not pinned")
    s = r["sections"]
    assert s["cycles"] == r["cycles"] and s["slow_cycles"] >= 10
    assert s["p50_us"]["pump"] > 0 and s["p50_us"]["core_step"] > 0  # the trigger's drain and the core, timed
    assert r["frame_triggered_cycles"] > 0.9 * r["cycles"]


def test_loop_health_is_strict_json_before_the_first_cycle() -> None:
    import json

    bench = SimulatedBench()
    try:
        health = bench.daemon.status()["loop"]
        json.dumps(health, allow_nan=False)  # the control socket refuses NaN
        assert health["lateness_us"]["p99"] is None and health["latency_us"]["p50"] is None
        assert "late_p99=-" in bench.daemon.status_line()
    finally:
        bench.close()


def test_frames_without_timestamps_give_no_latency_and_do_not_move_the_grid() -> None:
    bench = SimulatedBench(realtime=True)
    bench.press.bus.preserve_timestamps = True  # type: ignore[attr-defined]  # frames keep timestamp 0.0
    with bench:
        d = bench.daemon
        _wait_for(lambda: d.link.received > 1500)  # ~300 position frames (a busy machine may take longer)
        assert d.latency.n == 0 and d.unstamped_frames > 200
        phase = d.loop.phase
        assert phase is not None and phase.shift_ns == 0 and not phase.locked


def test_stamped_frames_lock_the_phase() -> None:
    with SimulatedBench(realtime=True) as bench:
        d = bench.daemon
        _wait_for(lambda: d.latency.n > 300 and d.loop.phase is not None and d.loop.phase.locked)
        assert d.unstamped_frames == 0
        assert d.loop.phase is not None and d.loop.phase.locked


def _wait_for(cond: Callable[[], bool], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.05)
