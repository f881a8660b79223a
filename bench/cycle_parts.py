"""Warm cost of the parts of one daemon cycle, in CPython on this machine (µs, p50).

Why: ``pchps bench loop`` gives the whole cycle's compute; this splits it so a change can be aimed.
Warm means hot caches (each part repeated back to back or in the lockstep simulation); in the real
loop, after ~1 ms of sleep, the same work costs about twice as much.

- ``frame_us``: one feedback frame through ``DaemonLink.poll`` (read from a socketpair, CRC, decode,
  alive counter, into Measurements), averaged over a drain of the 4 fast frames;
- ``send_us``: ``send_command`` (encode servo command + write);
- ``core_step_us``: ``ControlCore.step`` per stage over one press cycle with AIRC (lockstep simulation);
- ``press_step_us``: the virtual press's ``step`` (plant, drive, valves, sensor frames) in the same run, per
  stage: the other process of ``pchps bench loop``, whose load on the machine should not depend on it.

    .venv/bin/python bench/cycle_parts.py
"""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pchps_daemon.canbus.codec import Codec
from pchps_daemon.canbus.link import FEEDBACK_SOURCES, DaemonLink
from pchps_daemon.canbus.socketpair import SocketPairBus
from pchps_daemon.core.feedback import Command, Measurements
from pchps_daemon.core.model import Stage
from pchps_daemon.runtime.simulated import SimulatedBench

N = 20000


def link_parts() -> dict[str, float]:
    codec = Codec()
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    rx, tx = SocketPairBus(a, [codec.frame_ids[n] for n in FEEDBACK_SOURCES]), SocketPairBus(b)
    link = DaemonLink(rx, codec, Measurements())
    fast = {"PositionFeedback": {"Position": 250.0, "SensorError": 0, "OutOfRange": 0},
            "PressureP1Feedback": {"Pressure": 5.0, "SensorError": 0},
            "PressureP2Feedback": {"Pressure": 2.0, "SensorError": 0},
            "ServoStatus": {"ActualSpeed": 600.0, "Torque": 5.0, "DriveState": 2, "FaultCode": 0}}
    enc = {n: codec.encoder(n) for n in fast}
    drain = np.zeros(N, dtype=np.int64)
    for i in range(N):
        for name, values in fast.items():
            tx.write_frame(codec.frame_ids[name], enc[name].encode(**values))
        t0 = time.perf_counter_ns()
        got = link.poll(0.0)
        drain[i] = time.perf_counter_ns() - t0
        if got != len(fast):
            raise RuntimeError(f"drained {got} frames, rejected {link.rejected}")
    cmd = Command(speed_rps=5.0, enable=True)
    send = np.zeros(N, dtype=np.int64)
    for i in range(N):
        t0 = time.perf_counter_ns()
        link.send_command(cmd, 1, 0.0)
        send[i] = time.perf_counter_ns() - t0
        b.recv(64)
    tx.shutdown()
    rx.shutdown()
    return {"frame_us": round(float(np.median(drain)) / 1e3 / len(fast), 2),
            "send_us": round(float(np.median(send)) / 1e3, 2)}


def core_parts() -> tuple[dict[str, float], dict[str, float]]:
    """``core.step`` and the virtual press's ``step`` per stage (the stage the daemon was in)."""
    times: list[tuple[int, int]] = []
    press_times: list[tuple[int, int]] = []
    with SimulatedBench() as bench:
        bench.prepare()
        core = bench.daemon.core
        step = core.step
        assert bench.lockstep is not None
        press = bench.lockstep.press
        press_step = press.step

        def timed(t: float, m: Measurements) -> Command:
            t0 = time.perf_counter_ns()
            out = step(t, m)
            times.append((time.perf_counter_ns() - t0, int(core.seq.stage)))
            return out

        def press_timed(t: float) -> None:
            t0 = time.perf_counter_ns()
            press_step(t)
            press_times.append((time.perf_counter_ns() - t0, int(core.seq.stage)))

        core.step = timed  # type: ignore[method-assign]
        press.step = press_timed  # type: ignore[method-assign]
        bench.run_cycle()
    return _by_stage(times), _by_stage(press_times)


def _by_stage(times: list[tuple[int, int]]) -> dict[str, float]:
    a = np.array(times)
    return {Stage(s).name.lower(): round(float(np.median(a[a[:, 1] == s, 0])) / 1e3, 1)
            for s in np.unique(a[:, 1]) if (a[:, 1] == s).sum() >= 100}


def main() -> int:
    core, press = core_parts()
    print(json.dumps({**link_parts(), "core_step_us": core, "press_step_us": press}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
