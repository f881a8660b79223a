"""``pchps bench loop``: control-loop timing of the daemon against the virtual press, next to cyclictest.

Two processes. The daemon (this process) and the virtual press (a child process) must not share an
interpreter: in one process the press's plant integration and the daemon's cycle take turns on the
GIL, and the figures would measure that, not the loop (in-process at 1 kHz: hundreds of lost cycles and
a p99 lateness near a whole period). python-can's ``virtual`` bus connects buses inside one process
only, this kernel has no SocketCAN, and ``udp_multicast`` would need msgpack plus a network namespace
of its own (it sends on the default route otherwise). So the two processes talk over an AF_UNIX
SOCK_SEQPACKET socketpair carrying one CAN frame per datagram (:class:`SocketPairBus`): a
kernel-mediated, file-descriptor-based transport with SocketCAN's cost profile (one syscall per frame,
a kernel queue that drops when the reader falls behind), and it cannot leave the host. The daemon code
under test is unchanged: ``Daemon(cfg, bus=...)``.

What is measured, after a warm-up (phase lock acquired, fresh frames from every node), while the
daemon runs press cycles back to back with AIRC in slow-down and hold (a fault that cuts a stroke short,
e.g. frames lost in a stall of the machine, is reset, and a return stroke takes the slide back to the
top before the next start; ``stage_share`` says what the run consisted of, sampled every 50 ms):

- ``lateness_us``: wake-up latency, every cycle: wake-up minus the position frame's arrival for a cycle
  the frame started (``loop.trigger: position``, ``frame_triggered_cycles``), wake-up minus the
  deadline otherwise; ``lost_cycles``: whole periods skipped, ``lost_events``: wake-ups that skipped
  any (one 80 ms stall of the machine = 80 lost cycles, 1 event; cyclictest's ``over_period`` and
  ``lost_cycles`` count the same for the OS); ``overruns``: cycles whose compute took longer than the
  period.
- ``compute_us``: the cycle's whole work, wall clock: from the wake-up that started it (frames drained
  while waiting included) to the end of the cycle (drain + decode, control core, encode + send, the
  trailing drain).
- ``latency_us``: the position frame's arrival on the host (its send time in the press process, as
  the socketpair transport stamps it; SocketCAN gives the kernel receive time) to the servo command
  frame handed to the kernel.
- ``compute_p50_by_second``: the compute p50 of each whole second, min / median / max. The work per
  cycle differs between press stages by about 10 us warm (``bench/cycle_parts.py``); a spread much
  wider than that is the machine changing speed under the loop.
- ``sections`` (only with ``--sections``): each part of the cycle timed, and how the slowest 1 % of
  cycles differ from the rest (:mod:`.loop_sections`).
- ``cpu_percent``: CPU of the daemon process (all threads) over the run, in % of one core;
  ``cpu_percent_loop_thread`` the loop thread alone (from /proc).
- ``cyclictest_us``: Debian's cyclictest run *at the same time* (same period, same scheduling
  policy and priority as the loop, ``--default-system`` so it does not tune the machine by itself),
  hence under the same load and the same PM QoS request the daemon holds (``loop.cpu_latency_us``,
  system-wide); ``lateness_p99_ratio`` = the daemon's p99 / cyclictest's.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import os
import select
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from ..canbus.codec import Codec
from ..canbus.socketpair import SocketPairBus
from ..core.model import Stage
from ..runtime.daemon import Daemon
from ..runtime.scheduler import LoopStats, PeriodicThread, Ring
from ..settings import DaemonConfig
from ..virtual_press.emulator import VirtualPress
from ..virtual_press.settings import VirtualPressConfig
from .loop_sections import SectionProbe, p50_by_second

WARMUP_S = 1.0  # after READY: the phase lock needs 200 frames, then settles


# -- the virtual press process -----------------------------------------------------------------------

def _press_main(fd: int, seconds: float, priority: int) -> int:
    """Child process: the virtual press paced in real time on its end of the socketpair."""
    sock = socket.socket(fileno=fd)
    codec = Codec()
    cfg = VirtualPressConfig()
    bus = SocketPairBus(sock, [codec.frame_ids["ServoCommand"], codec.frame_ids["ValveCommand"]])
    press = VirtualPress(cfg, bus, codec)
    loop = PeriodicThread("pchps-virtual-press", cfg.period_s, press.step, fifo_priority=priority)
    gc.collect()
    gc.freeze()
    loop.start()
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end and loop.alive and not bus.peer_closed:
            time.sleep(0.05)
    finally:
        loop.stop()
        bus.shutdown()
    return 0 if loop.error is None else 1


# -- cyclictest ---------------------------------------------------------------------------------------

def find_cyclictest(install: bool = True) -> tuple[str | None, str]:
    """Path of cyclictest, installing Debian's rt-tests if allowed and possible; and what happened."""
    path = shutil.which("cyclictest")
    if path:
        return path, f"found {path}"
    if not install:
        return None, "cyclictest not found (install Debian package rt-tests)"
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        return None, "cyclictest not found and cannot install it here (needs root and apt-get: package rt-tests)"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    r = subprocess.run(["apt-get", "install", "-y", "-qq", "rt-tests"], capture_output=True, text=True, env=env,
                       timeout=300, check=False)
    if r.returncode != 0:
        subprocess.run(["apt-get", "update", "-qq"], capture_output=True, env=env, timeout=300, check=False)
        r = subprocess.run(["apt-get", "install", "-y", "-qq", "rt-tests"], capture_output=True, text=True,
                           env=env, timeout=300, check=False)
    path = shutil.which("cyclictest")
    if path:
        return path, f"installed rt-tests: {path}"
    return None, f"cyclictest absent; apt-get install rt-tests failed: {r.stderr.strip()[-200:]}"


HIST_MAX_US = 20000


def cyclictest_command(path: str, period_us: int, loops: int, priority: int, cpu: int = -1) -> list[str]:
    cmd = [path, "-t1", f"-i{period_us}", f"-l{loops}", "-q", "-m", f"-h{HIST_MAX_US}", "--default-system"]
    if priority > 0:
        cmd += [f"-p{priority}", "--policy=fifo"]
    if cpu >= 0:
        cmd.append(f"-a{cpu}")  # on the loop's own CPU: the wake-up latency of the same core
    return cmd


def parse_cyclictest(out: str, period_us: int = 1000) -> dict[str, float | None]:
    """Percentiles (us) from cyclictest's histogram output.

    Samples beyond the histogram (``overflows``) count in the total; a percentile that falls among them
    is None (strict JSON has no Infinity), with ``max`` still telling how far out they went.
    ``over_period``: wake-ups later than one period, the ones the daemon would count as lost cycles."""
    counts = np.zeros(HIST_MAX_US + 1, dtype=np.int64)
    overflows = 0
    max_us: float | None = None
    for line in out.splitlines():
        if line.startswith("# Max Latencies:"):
            max_us = float(line.split(":")[1].split()[0])
        elif line.startswith("# Histogram Overflows:"):
            overflows = int(line.split(":")[1].split()[0])
        elif line[:1].isdigit():
            b, c = line.split()[:2]
            counts[int(b)] = int(c)
    total = int(counts.sum()) + overflows
    if total == 0:
        raise ValueError("cyclictest printed no histogram")
    cum = np.cumsum(counts)

    def pct(q: float) -> float | None:
        k = int(np.searchsorted(cum, q / 100 * total))
        return float(k) if k <= HIST_MAX_US else None

    # periods the OS itself lost, counted as the daemon counts its own: floor(lateness / period) per wake-up
    # (samples beyond the histogram at cyclictest's max: an upper bound for them)
    buckets = np.arange(HIST_MAX_US + 1)
    lost = int((counts * (buckets // period_us)).sum()) + overflows * int((max_us or 0) // period_us)
    return {"p50": pct(50), "p99": pct(99), "p999": pct(99.9), "max": max_us, "samples": total,
            "overflows": overflows, "over_period": int(counts[period_us + 1:].sum()) + overflows,
            "lost_cycles": lost}


# -- the benchmark ------------------------------------------------------------------------------------

def _cpu_steal() -> tuple[int, int] | None:
    """(steal, total) jiffies of all CPUs from /proc/stat: time the hypervisor gave to someone else."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (v[7], sum(v[:8])) if len(v) >= 8 else None


def _slice_us(ring: np.ndarray, n0: int, n1: int) -> np.ndarray:
    if n1 - n0 > len(ring):
        raise ValueError("ring too small for the run")
    return ring[np.arange(n0, n1) % len(ring)] / 1e3


def _pcts(a: np.ndarray, *qs: float) -> dict[str, float | None]:
    out: dict[str, float | None] = {f"p{q:g}".replace(".", ""): None for q in qs}
    out["max"] = None
    if len(a):
        out.update({f"p{q:g}".replace(".", ""): round(float(v), 1) for q, v in zip(qs, np.percentile(a, qs),
                                                                                    strict=True)})
        out["max"] = round(float(a.max()), 1)
    return out


@contextlib.contextmanager
def _cpu_set_aside(cpu: int) -> Iterator[None]:
    """As on a machine with the loop's core isolated: everything else (this thread, the threads it starts,
    the press process) runs on the other CPUs, and the loop thread pins itself to its own (loop.cpu)."""
    before = os.sched_getaffinity(0)
    if cpu < 0:
        yield
        return
    others = before - {cpu}
    if cpu not in before or not others:
        raise ValueError(f"--cpu {cpu}: need a CPU of {sorted(before)} and at least one other")
    os.sched_setaffinity(0, others)
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def run_loop_bench(seconds: float, *, priority: int = 0, period_s: float = 0.001,
                   cyclictest: bool = True, trigger: str = "position", cpu_latency_us: int = 0,
                   sections: bool = False, cpu: int = -1) -> dict[str, Any]:
    base = DaemonConfig()
    cfg = dataclasses.replace(base, loop=dataclasses.replace(base.loop, period_s=period_s, realtime_priority=priority,
                                                             trigger=trigger, cpu_latency_us=cpu_latency_us, cpu=cpu))
    with _cpu_set_aside(cpu):
        return _run(cfg, seconds, cyclictest, sections)


def _run(cfg: DaemonConfig, seconds: float, cyclictest: bool, sections: bool) -> dict[str, Any]:
    period_s, priority, cpu = cfg.loop.period_s, cfg.loop.realtime_priority, cfg.loop.cpu
    codec = Codec()
    if abs(VirtualPressConfig().period_s - period_s) > 1e-12:
        raise ValueError(f"the virtual press runs at {VirtualPressConfig().period_s:g} s; bench period {period_s:g}")
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    # headroom: the child outlives the run by the start-up and warm-up, and exits when we close our end
    child = subprocess.Popen([sys.executable, "-m", "pchps_daemon.evaluation.loop_bench", "--press-fd",
                              str(b.fileno()), "--seconds", str(seconds + 30), "--priority", str(priority)],
                             pass_fds=(b.fileno(),))
    b.close()
    from ..canbus.link import FEEDBACK_SOURCES

    bus = SocketPairBus(a, [codec.frame_ids[n] for n in FEEDBACK_SOURCES])
    daemon = Daemon(cfg, bus=bus, codec=codec)
    cycles = round(seconds / period_s)
    window = cycles + round(5 / period_s)
    daemon.loop.stats = LoopStats(period_s, window=window)
    daemon.latency = Ring(window)
    probe = SectionProbe(window) if sections else None
    if probe is not None:
        probe.attach(daemon)
    ct_path, ct_note = find_cyclictest() if cyclictest else (None, "not requested")
    result: dict[str, Any] = {}
    try:
        # start the daemon once the press process runs (its first frame is waiting), so the daemon's first
        # commands do not fill the queue of a process still importing numpy
        if not select.select([a], [], [], 20.0)[0]:
            raise RuntimeError("virtual press process sent nothing within 20 s")
        daemon.start()
        if not daemon.wait_ready(10.0):
            if not daemon.loop.alive:
                raise RuntimeError(f"control loop died during start-up: {daemon.loop.error!r}")
            raise RuntimeError(f"virtual press process did not come up: missing {daemon.missing_sources()}")
        reset_by = time.monotonic() + 10.0
        while True:  # the start-up fault clears once the observer has settled on the first frames
            ok, msg = daemon.request("reset")
            if ok:
                break
            if time.monotonic() > reset_by:
                raise RuntimeError(f"reset refused: {msg}")
            time.sleep(0.1)
        time.sleep(WARMUP_S)
        st, loop = daemon.loop.stats, daemon.loop
        n0, lost0, ev0, over0, lat0 = st.n, st.lost_cycles, st.lost_events, st.overruns, daemon.latency.n
        trig0, drains0 = st.frame_triggered, st.drains
        cpu_t0, cpu_p0, steal0, load0 = loop.cpu_seconds(), os.times(), _cpu_steal(), os.getloadavg()[0]
        t0 = time.monotonic()
        ct_proc = None
        if ct_path:
            ct_proc = subprocess.Popen(cyclictest_command(ct_path, round(period_s * 1e6), cycles, priority, cpu),
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        press_cycles = fault_resets = return_strokes = 0
        faults: dict[str, str] = {}
        stage_samples: dict[str, int] = {}
        top_m = cfg.cycle.top_m
        while time.monotonic() - t0 < seconds:
            time.sleep(0.05)
            stage = daemon.core.seq.stage
            stage_samples[stage.name.lower()] = stage_samples.get(stage.name.lower(), 0) + 1
            if not loop.alive:
                raise RuntimeError(f"control loop died: {loop.error!r}")
            if stage is not Stage.IDLE:
                continue
            if daemon.core.sup.level is None:
                if daemon.meas.y > top_m + 1e-3:  # a fault cut the last stroke short: back to the top first
                    ok, _ = daemon.request("return")
                    return_strokes += int(ok)
                else:
                    ok, _ = daemon.request("start")
                    press_cycles += int(ok)
            else:  # a fault (e.g. frames lost while the machine was busy) ended the cycle: log it, go on
                for f in daemon.core.sup.latched.values():
                    faults.setdefault(f.code.name.lower(), f.message)
                ok, _ = daemon.request("reset")
                fault_resets += int(ok)
        elapsed = time.monotonic() - t0
        n1, lat1 = st.n, daemon.latency.n
        cpu_t1, cpu_p1, steal1, load1 = loop.cpu_seconds(), os.times(), _cpu_steal(), os.getloadavg()[0]
        for f in daemon.core.sup.latched.values():
            faults.setdefault(f.code.name.lower(), f.message)
        late = _slice_us(st.lateness_ns, n0, n1)
        comp = _slice_us(st.compute_ns, n0, n1)
        comp_cpu = _slice_us(st.cpu_ns, n0, n1)
        lat = _slice_us(daemon.latency.buf, lat0, lat1)
        proc_cpu = (cpu_p1.user + cpu_p1.system) - (cpu_p0.user + cpu_p0.system)
        result = {
            "period_us": period_s * 1e6,
            "seconds": round(elapsed, 2),
            "cycles": n1 - n0,
            "lost_cycles": st.lost_cycles - lost0,
            "lost_events": st.lost_events - ev0,  # compare: cyclictest_us.over_period
            "overruns": st.overruns - over0,
            "frame_triggered_cycles": st.frame_triggered - trig0,
            "drains_per_cycle": round((st.drains - drains0) / max(1, n1 - n0), 2),
            "lateness_us": _pcts(late, 50, 99, 99.9),
            "compute_us": _pcts(comp, 50, 99),
            "compute_p50_by_second": p50_by_second(comp, round(1 / period_s)),
            "compute_cpu_us": _pcts(comp_cpu, 50, 99),
            "latency_us": _pcts(lat, 50, 99),
            "latency_samples": len(lat),
            "cpu_percent": round(100 * proc_cpu / elapsed, 2),
            "cpu_percent_loop_thread": (round(100 * (cpu_t1 - cpu_t0) / elapsed, 2)
                                        if cpu_t0 is not None and cpu_t1 is not None else None),
            "scheduling": loop.sched_note or f"SCHED_FIFO {priority}",
            "cpu": loop.cpu_note,
            "trigger": loop.trigger_note,
            "cpu_wakeup_latency": daemon.cpu_latency_note,
            "phase_lock": loop.phase.summary() if loop.phase is not None else None,
            "controller": f"slow_down={cfg.control.slow_down} hold={cfg.control.hold}",
            "press_cycles_started": press_cycles,
            "return_strokes": return_strokes,
            "stage_share": {k: round(v / max(1, sum(stage_samples.values())), 3)
                            for k, v in sorted(stage_samples.items())},
            "fault_resets": fault_resets,
            "faults_seen": faults,
            "frames_rejected": daemon.meas.frames_rejected,
            "transport": "AF_UNIX SOCK_SEQPACKET socketpair, virtual press in a child process",
            "kernel": os.uname().release,
            "cpus": os.cpu_count(),
            "machine_load": {"loadavg_1min_start": round(load0, 2), "loadavg_1min_end": round(load1, 2),
                             "steal_percent": (round(100 * (steal1[0] - steal0[0]) / max(1, steal1[1] - steal0[1]), 2)
                                               if steal0 and steal1 else None)},
        }
        if probe is not None:
            result["sections"] = probe.report(st.compute_ns, n0, n1, round(1 / period_s))
        result["cyclictest_note"] = ct_note
        if ct_proc is not None:
            try:
                out, err = ct_proc.communicate(timeout=30)
                try:
                    ct = parse_cyclictest(out, round(period_s * 1e6))
                except ValueError as exc:
                    raise ValueError(f"{exc}; cyclictest said: {err.strip()[-200:]}") from None
                result["cyclictest_us"] = ct
                result["cyclictest_command"] = " ".join(cyclictest_command(ct_path or "cyclictest",
                                                                           round(period_s * 1e6), cycles, priority,
                                                                           cpu))
                p99 = ct["p99"]
                own = result["lateness_us"]["p99"]
                result["lateness_p99_ratio"] = round(own / p99, 2) if p99 and own is not None else None
            except (subprocess.TimeoutExpired, ValueError) as exc:
                ct_proc.kill()
                result["cyclictest_us"] = None
                result["cyclictest_note"] = f"{ct_note}; run failed: {exc}"
                result["lateness_p99_ratio"] = None
        else:
            result["cyclictest_us"] = None
            result["lateness_p99_ratio"] = None
    finally:
        daemon.close()
        bus.shutdown()
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
    return result


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="loop bench: virtual press child process")
    p.add_argument("--press-fd", type=int, required=True)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--priority", type=int, default=0)
    a = p.parse_args(argv)
    return _press_main(a.press_fd, a.seconds, a.priority)


if __name__ == "__main__":
    sys.exit(main())
