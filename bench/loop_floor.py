"""The jitter floor for a fixed amount of Python work per 1 ms cycle on this machine.

Why: ``pchps bench loop`` reports the daemon's compute p99 at ~2.5x its p50. This runs a constant,
allocation-free pure-Python workload of about the same p50 in the same kind of loop (absolute
clock_nanosleep deadlines, SCHED_FIFO when allowed, the PM QoS request the daemon holds) and prints the
same percentiles: what is left above this floor comes from the daemon's work varying from cycle to
cycle (frames per cycle, status and valve frames, AIRC stages, syscalls waking the other process),
not from the machine alone.

    .venv/bin/python bench/loop_floor.py [--work-us 45] [--seconds 10] [--priority 80]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from pchps_daemon.runtime.scheduler import hold_cpu_wakeup_latency, set_timer_slack, sleep_until, try_sched_fifo


def _work(n: int) -> float:
    s = 0.0
    for i in range(n):
        s += i * 0.5
    return s


def _calibrate(target_us: float) -> int:
    n = 1000
    for _ in range(5):
        t0 = time.perf_counter_ns()
        for _ in range(20):
            _work(n)
        per = (time.perf_counter_ns() - t0) / 20 / 1e3
        n = max(10, round(n * target_us / per))
    return n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work-us", type=float, default=45.0, help="work per cycle, warm (default 45 us)")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--priority", type=int, default=80, help="SCHED_FIFO priority (0: SCHED_OTHER)")
    a = p.parse_args(argv)
    fd, qos = hold_cpu_wakeup_latency(0)
    set_timer_slack(1000)
    sched = try_sched_fifo(a.priority) or f"SCHED_FIFO {a.priority}"
    n = _calibrate(a.work_us)
    cycles = round(a.seconds * 1000)
    out = np.zeros(cycles, dtype=np.int64)
    deadline = time.monotonic_ns() + 1_000_000
    for i in range(cycles):
        sleep_until(deadline)
        t0 = time.perf_counter_ns()
        _work(n)
        out[i] = time.perf_counter_ns() - t0
        deadline += 1_000_000
    us = out[cycles // 10:] / 1e3
    p50, p99, p999 = (round(float(v), 1) for v in np.percentile(us, [50, 99, 99.9]))
    print(json.dumps({"work_us_p50": p50, "work_us_p99": p99, "work_us_p999": p999,
                      "p99_over_p50": round(p99 / p50, 2), "cycles": len(us), "scheduling": sched,
                      "cpu_wakeup_latency": qos or "held at 0 us"}, indent=2))
    if fd is not None:
        import os

        os.close(fd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
