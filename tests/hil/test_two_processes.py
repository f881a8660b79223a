"""The daemon and the virtual press as two processes on a real kernel vcan0, with can-utils on the same bus.

One daemon + press pair is started for the module (start-up takes ~40 s in the VM) and the tests run in
file order against it; the last one kills the daemon with SIGKILL and starts a new one. The test drives
the daemon only through its control socket, as the `pchps` CLI does, and judges the press only from what
is on the bus.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import hil_procs as procs
import numpy as np
import pytest
from hil_procs import SLOW, Observer, Proc

from pchps_daemon import config as config_mod
from pchps_daemon.canbus.codec import Codec
from pchps_daemon.core.model import DriveState
from pchps_daemon.evaluation.cycle_report import format_table, stage_table
from pchps_daemon.ipc.client import Client, ClientError
from pchps_daemon.settings import DaemonConfig
from pchps_daemon.virtual_press.settings import VirtualPressConfig

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "pchps.dbc"
CONDITION = 1

needs_can_utils = pytest.mark.skipif(
    not all(shutil.which(t) for t in ("candump", "cansend", "cangen")),
    reason="can-utils not installed (apt-get install can-utils; tools/run_hil.py installs it)",
)


@dataclasses.dataclass
class Bench:
    tmp: Path
    channel: str
    sock: Path
    press: Proc
    daemon: Proc
    client: Client
    obs: Observer
    artifacts: dict[str, Any] = dataclasses.field(default_factory=dict)

    def procs(self) -> tuple[Proc, ...]:
        return (self.press, self.daemon)

    def status(self) -> dict[str, Any]:
        s: dict[str, Any] = self.client.call("status")
        return s

    def request(self, op: str, args: dict[str, Any] | None = None) -> Any:
        """A request that changes something. In the VM the loop can stall past the daemon's 1 s answer
        window; the request is still applied at the next cycle, so look before asking again."""
        try:
            return self.client.call(op, args)
        except ClientError as exc:
            if "did not answer" not in str(exc):
                raise
            time.sleep(1.0)
            return {"message": f"late: {exc}"}


@pytest.fixture(scope="module")
def bench(vcan_channel: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bench]:
    tmp = tmp_path_factory.mktemp("hil")
    sock = tmp / "pchps.sock"
    procs.write_configs(tmp, vcan_channel, sock)
    # The offline reference first, while this process has the CPU to itself (in the VM the two real-time
    # loops would leave it little).
    offline = offline_table(tmp)
    press = procs.start_press(tmp, vcan_channel)
    daemon = procs.start_daemon(tmp, vcan_channel, sock)
    b: Bench | None = None
    try:
        client = procs.connect(sock, daemon)
        obs = Observer(vcan_channel)
        b = Bench(tmp, vcan_channel, sock, press, daemon, client, obs)
        b.artifacts["offline"] = offline
        procs.wait_ready(client, daemon)
        yield b
    finally:
        if b is not None:
            b.client.close()
            b.obs.close()
            daemon, press = b.daemon, b.press  # the tests may have replaced them
        for p in (daemon, press):
            p.stop()
        if b is not None and b.artifacts.get("show_logs"):
            print(daemon.tail(), press.tail(), sep="\n", file=sys.stderr)


def fetch_rows(client: Client, since: int) -> tuple[np.ndarray, int]:
    r = client.call("record.fetch", {"since": since})
    rows = np.frombuffer(base64.b64decode(r["data"]), dtype="<f8").reshape(r["rows"], len(r["fields"]))
    return rows, int(r["next"])


def reset_until_ready(b: Bench) -> dict[str, Any]:
    def cleared() -> dict[str, Any] | None:
        b.request("reset")
        s = b.status()
        return s if not s["latched_faults"] and s["state"] == "ready" else None

    status: dict[str, Any] = procs.wait_for("a successful reset", cleared, 10 * SLOW, b.procs(), poll=0.5)
    return status


def start_cycle(b: Bench, attempts: int = 3) -> int:
    """Reset, then start a cycle; returns the attempts it took. A fault latched between the reset and the
    start (in the VM: a source stalled by the emulated CPU) refuses the start: reset and try again."""
    for k in range(1, attempts + 1):
        reset_until_ready(b)
        try:
            b.request("cycle.start", {"condition": CONDITION})
        except ClientError as exc:
            if k == attempts or "fault latched" not in str(exc):
                raise
            continue
        return k
    raise AssertionError("unreachable")


def offline_table(tmp: Path) -> tuple[list[dict[str, Any]], float]:
    """The same cycle in lockstep on the in-process virtual bus (deterministic): the offline evaluation.

    Same daemon settings; the press runs at the loop period there (lockstep needs equal periods)."""
    from pchps_daemon.runtime.simulated import SimulatedBench

    cfg = config_mod.load(DaemonConfig, tmp / "pchps.yaml")
    vp = config_mod.load(VirtualPressConfig, tmp / "virtual-press.yaml")
    vp = dataclasses.replace(vp, period_s=cfg.loop.period_s)
    with SimulatedBench(cfg, vp) as sim:
        sim.prepare()
        rows = sim.run_cycle(CONDITION)
        target = sim.daemon.core.seq.target_m
        faults = [f.code.name.lower() for f in sim.daemon.core.sup.latched.values()]
    assert not faults, f"the offline run itself faulted: {faults}"
    return stage_table(rows, cfg, target), target


# Tolerances of the two-process run against the offline run. Natively the two processes keep 1 kHz and
# differ from lockstep by transport delay and scheduling jitter only. In the VM the loop loses cycles to
# the emulated CPU, so only the functional figures are held tight: the stage sequence, the positioning at
# the end of slow-down and hold, and a tracking error of the same order.
POSITION_TOL_MM = 0.05 if not procs.IN_VM else 0.10
TRACKING_FACTOR = 2.0 if not procs.IN_VM else 4.0
# In the VM the loop loses ~15-20 % of its cycles (measured: 813 of 4900); slow-down tracking errors of
# 0.23 and 0.35 mm were measured there against 0.054 mm offline. 1 mm still fails a loop that does not
# track (an open loop or a wrong sign runs off by millimetres within the 20 mm stroke).
TRACKING_FLOOR_MM = 0.05 if not procs.IN_VM else 1.0
DURATION_TOL = 0.10  # relative, plus one status period


@needs_can_utils
def test_whole_cycle_over_vcan_matches_the_offline_run(bench: Bench) -> None:
    b = bench
    trace = b.tmp / "cycle.candump.log"
    with trace.open("w") as out:
        dump = subprocess.Popen(["candump", "-L", b.channel], stdout=out, stderr=subprocess.DEVNULL)
    try:
        _, nxt = fetch_rows(b.client, 2**62)  # from now on
        before = b.status()["cycles_done"]
        attempts = start_cycle(b)
        blocks: list[np.ndarray] = []
        deadline = time.monotonic() + 60 * (3 if procs.IN_VM else 1)
        seen_motion = False
        while True:
            time.sleep(procs.POLL_S)
            rows, nxt = fetch_rows(b.client, nxt)
            blocks.append(rows)
            s = b.status()
            seen_motion = seen_motion or s["stage"] != "idle"
            if s["active_fault"] or (s["cycles_done"] > before and s["stage"] == "idle"):
                break
            assert b.daemon.alive() and b.press.alive(), b.daemon.tail() + b.press.tail()
            assert time.monotonic() < deadline, f"cycle did not finish: {s}"
        time.sleep(0.3)
        rows, nxt = fetch_rows(b.client, nxt)
        blocks.append(rows)
    finally:
        dump.terminate()
        dump.wait(timeout=10)
    assert seen_motion, f"the press never left idle: {s['state']}, faults {s['latched_faults']}"
    assert s["active_fault"] is None and not s["latched_faults"], f"cycle faulted: {s['latched_faults']}"
    b.artifacts["trace"] = trace  # a whole cycle on the bus, for the cantools test
    cfg = config_mod.load(DaemonConfig, b.tmp / "pchps.yaml")
    hil_rows = np.concatenate(blocks)
    off, target = b.artifacts["offline"]
    hil = stage_table(hil_rows, cfg, target)
    loop = s["loop"]
    print(f"\nHIL over {b.channel} (loop {cfg.loop.period_s * 1e3:g} ms, press "
          f"{procs.press_period_s() * 1e3:g} ms{', in the VM' if procs.IN_VM else ''}, started on attempt "
          f"{attempts}); loop: {loop}")
    print(format_table(hil))
    print("offline (lockstep, virtual bus):")
    print(format_table(off))
    b.artifacts["hil_table"] = hil
    assert [r["stage"] for r in hil] == [r["stage"] for r in off]
    status_period = 0.01
    for h, o in zip(hil, off, strict=True):
        st = h["stage"]
        assert abs(h["duration_s"] - o["duration_s"]) <= DURATION_TOL * o["duration_s"] + status_period + \
            cfg.loop.period_s * 2, (st, h, o)
        if st in ("slow_down", "hold"):
            assert abs(h["final_position_error_mm"] - o["final_position_error_mm"]) <= POSITION_TOL_MM, (st, h, o)
            assert h["max_tracking_error_mm"] <= max(TRACKING_FACTOR * o["max_tracking_error_mm"],
                                                     TRACKING_FLOOR_MM), (st, h, o)


@needs_can_utils
def test_candump_trace_of_the_cycle_decodes_with_cantools(bench: Bench) -> None:
    found = bench.artifacts.get("trace")
    of_cycle = found is not None and Path(found).stat().st_size > 0
    trace = Path(str(found)) if of_cycle else bench.tmp / "idle.candump.log"
    if not of_cycle:
        # The cycle test did not leave a trace: take one of the idle bench (every frame is cyclic, so all
        # eight are on the bus anyway); only the position check below needs the cycle.
        with trace.open("w") as out:
            dump = subprocess.Popen(["candump", "-L", bench.channel], stdout=out, stderr=subprocess.DEVNULL)
            time.sleep(2.0 * SLOW)
            dump.terminate()
            dump.wait(timeout=10)
    cantools = procs.console_script("cantools")
    with Path(trace).open("rb") as fh:
        res = subprocess.run([cantools, "decode", "--single-line", str(DBC)], stdin=fh, capture_output=True,
                             timeout=300 * SLOW)
    res_stdout, res_stderr = res.stdout.decode(errors="replace"), res.stderr.decode(errors="replace")
    assert res.returncode == 0, res_stderr
    lines = [ln for ln in res_stdout.splitlines() if ln.strip()]
    raw = [ln for ln in Path(trace).read_text().splitlines() if ln.strip()]
    assert len(lines) == len(raw)
    codec = Codec()
    names = set(codec.frame_ids)
    decoded: dict[str, int] = {}
    for ln in lines:
        hit = next((n for n in names if f" {n}(" in ln), None)
        assert hit is not None, f"cantools could not decode: {ln}"
        decoded[hit] = decoded.get(hit, 0) + 1
    # Every frame of the DBC is on the bus during a cycle, each at about its cycle time.
    assert set(decoded) == names, decoded
    # 1 ms vs 10 ms frames; equal rates when the press runs at 10 ms (the VM), up to a frame at the trace's ends
    assert decoded["PositionFeedback"] >= decoded["ValveStatus"] - 2 and decoded["ValveStatus"] > 0
    # The slide reached the slow-down target: positions in the trace, decoded by cantools, say so.
    pos = [float(ln.split("Position: ")[1].split(" mm")[0]) for ln in lines if " PositionFeedback(" in ln]
    if of_cycle:
        assert max(pos) > DaemonConfig().cycle.slow_down_start_m * 1e3, max(pos)
    print(f"\ncandump -L trace ({'cycle' if of_cycle else 'idle bench'}): {len(raw)} frames; decoded per frame: "
          f"{decoded}; max position {max(pos)} mm")


def _counters(b: Bench) -> tuple[int, dict[str, int]]:
    s = b.status()
    return int(s["frames_rejected"]), dict(s["rejected_by_reason"])


@needs_can_utils
def test_bad_crc_and_wrong_length_from_cansend_are_rejected_and_counted(bench: Bench) -> None:
    b = bench
    codec = Codec()
    fid = codec.frame_ids["PositionFeedback"]
    good = codec.encoder("PositionFeedback").encode(Position=100.0, SensorError=0, OutOfRange=0)
    bad_crc = bytes([good[0] ^ 0x5A]) + good[1:]
    short = good[:3]
    total0, reasons0 = _counters(b)
    sent = 0
    for data in (bad_crc, short, bad_crc, short, bad_crc):
        subprocess.run(["cansend", b.channel, f"{fid:03X}#{data.hex().upper()}"], check=True, timeout=30 * SLOW)
        sent += 1
    b.obs.pump(0.5 * SLOW)

    def counted() -> tuple[int, dict[str, int]] | None:
        total, reasons = _counters(b)
        return (total, reasons) if total - total0 >= sent else None

    total, reasons = procs.wait_for("the daemon to count the bad frames", counted, 5 * SLOW, b.procs())
    by_frame = reasons.get("PositionFeedback", 0) - reasons0.get("PositionFeedback", 0)
    assert by_frame == sent, (reasons0, reasons)
    s = b.status()
    # Rejected, not used: the daemon's position is still the press's, not the forged 100 mm.
    assert abs(s["position_mm"] - 100.0) > 1.0
    assert b.daemon.alive() and b.press.alive()
    print(f"\ncansend: {sent} bad frames -> frames_rejected {total0} -> {total}, by reason {reasons}")


@needs_can_utils
def test_kernel_filters_keep_unknown_ids_out_of_the_daemon(bench: Bench) -> None:
    b = bench
    total0, reasons0 = _counters(b)
    for frame in ("555#0102030405060708", "7FF#00", "1ABCDE0F#CAFE", "300#00", "100#0000000000"):
        # 0x300 is the daemon's own status, 0x100 its own command: not feedback, so not for its socket.
        subprocess.run(["cansend", b.channel, frame], check=True, timeout=30 * SLOW)
    b.obs.pump(1.0 * SLOW)
    total, reasons = _counters(b)
    unknown = {k: v for k, v in reasons.items() if k.startswith(("unknown", "unexpected")) and
               v != reasons0.get(k, 0)}
    assert not unknown, f"frames the kernel filter should have kept out reached the daemon: {unknown}"
    assert total == total0, (reasons0, reasons)


def _tc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["tc", *args], capture_output=True, text=True, timeout=30 * SLOW)


@contextlib.contextmanager
def bus_with_arbitration(channel: str) -> Iterator[None]:
    """Give vcan0 what a real bus has and vcan lacks: a bitrate and priority by ID.

    A token bucket at 1 Mbit/s (a classic 8-byte frame is 16 bytes in the kernel, so about 7800 frames/s,
    close to the ~8000 a 1 Mbit/s bus carries) with a two-band priority queue under it: IDs 0x000-0x0FF
    (above every pchps frame) in the first band, everything else in the second, which is sent only when
    the first is empty. Under a flood of high IDs, the press's and the daemon's frames wait, as they
    would lose arbitration on a real bus."""
    if shutil.which("tc") is None:
        pytest.skip("tc (iproute2) not installed")
    # vcan's transmit queue length is 0, so each priority band would hold one frame and a slow flooder
    # would leave gaps for the low band: give the bands a real queue (what a CAN controller's mailboxes
    # and the driver's queue are on hardware).
    qlen_file = Path(f"/sys/class/net/{channel}/tx_queue_len")
    qlen = qlen_file.read_text().strip()
    subprocess.run(["ip", "link", "set", "dev", channel, "txqueuelen", "1000"], check=False, capture_output=True)
    steps = [
        ("qdisc", "add", "dev", channel, "root", "handle", "1:", "tbf", "rate", FLOOD_RATE, "burst", "2kb",
         "latency", "50ms"),
        ("qdisc", "add", "dev", channel, "parent", "1:1", "handle", "10:", "prio", "bands", "2", "priomap",
         *(["1"] * 16)),
        ("filter", "add", "dev", channel, "parent", "10:", "protocol", "all", "prio", "1", "basic", "match",
         "canid(sff 0x000:0x700)", "flowid", "10:1"),
    ]
    try:
        for st in steps:
            res = _tc(*st)
            if res.returncode != 0:
                msg = f"tc {' '.join(st)}: {res.stderr.strip()}"
                if procs.IN_VM:
                    pytest.fail(msg)  # the VM loads sch_tbf, sch_prio, cls_basic, em_canid: this must work
                pytest.skip(f"cannot shape {channel} here ({msg})")
        yield
    finally:
        _tc("qdisc", "del", "dev", channel, "root")
        subprocess.run(["ip", "link", "set", "dev", channel, "txqueuelen", qlen], check=False, capture_output=True)


# In the VM, cangen (C, but on an emulated CPU shared with two real-time Python loops) cannot outrun a
# 1 Mbit/s bucket; 250 kbit/s is a standard CAN bitrate too, and pchps's own traffic at the VM's rates
# (about 950 frames/s) still fits in it.
FLOOD_RATE = "250kbit" if procs.IN_VM else "1mbit"
SOURCE_LOST = {"position_lost", "pressure_p1_lost", "pressure_p2_lost", "drive_heartbeat_lost", "valve_io_lost"}


@needs_can_utils
def test_cangen_flood_of_high_priority_frames_trips_the_timeouts_in_bounds(bench: Bench) -> None:
    b = bench
    reset_until_ready(b)
    cfg = config_mod.load(DaemonConfig, b.tmp / "pchps.yaml")
    flood_s = 2.0 * (2 if procs.IN_VM else 1)
    with bus_with_arbitration(b.channel):
        b.obs.pump(0)
        b.obs.clear()
        t0 = time.monotonic()
        # -I 001: one fixed high-priority ID; -g 0: no gap; -i: keep going when the queue is full (ENOBUFS).
        gen = ["cangen", b.channel, "-I", "001", "-L", "8", "-D", "i", "-g", "0", "-i"]
        if procs.IN_VM and shutil.which("chrt"):
            gen = ["chrt", "-f", str(procs.VM_RT_PRIORITY - 5), *gen]  # below the loops, above the rest
        res = subprocess.run(["timeout", str(flood_s), *gen], capture_output=True, text=True, timeout=60 * SLOW)
        t1 = time.monotonic()
        b.obs.pump(0.2)
    assert res.returncode in (0, 124), res.stderr  # 124: stopped by timeout, as intended
    assert b.daemon.alive() and b.press.alive(), b.daemon.tail() + b.press.tail()
    s = b.status()
    before = [f for f in s["latched_faults"] if f["t"] < t0]
    assert not before, f"faults latched before the flood began: {before}"
    lost = [f for f in s["latched_faults"] if f["name"] in SOURCE_LOST]
    assert lost, f"a {flood_s:g} s flood tripped no source time-out: {s['latched_faults']}"
    first = min(f["t"] for f in lost)
    # A fast (1 ms) source is lost after stale_cycles of its period, checked once per loop cycle. The flood's
    # first frames must fill the 50 ms queue of the token bucket before the others wait: add that.
    bound = cfg.limits.stale_cycles * 0.001 + cfg.loop.period_s + 0.05 + 0.1 * SLOW
    assert first - t0 <= bound, f"first source time-out {first - t0:.3f} s after the flood began > {bound:.3f} s"
    # After the flood the bus is free again: the press is seen, the faults clear, nothing was left broken.
    procs.wait_ready(b.client, b.daemon)
    reset_until_ready(b)
    print(f"\ncangen flood ({flood_s:g} s, {t1 - t0:.2f} s measured) under {FLOOD_RATE}/s arbitration: "
          f"{sorted({f['name'] for f in lost})}, first after {first - t0:.3f} s (bound {bound:.3f} s)")


def test_sigkill_mid_stroke_nodes_time_out_and_restart_comes_up_faulted(bench: Bench) -> None:
    b = bench
    press_cfg = config_mod.load(VirtualPressConfig, b.tmp / "virtual-press.yaml")
    if b.status()["position_mm"] > 20.0:
        # An earlier test left the slide down (a cycle aborted by a fault): the daemon refuses to start a
        # cycle from there. A new virtual press starts at the top, as a bench operator would do it.
        b.press.stop()
        b.press = procs.start_press(b.tmp, b.channel)
        procs.wait_for("the new press at the top",
                       lambda: 0.0 < b.status()["position_mm"] < 20.0, 30 * SLOW, b.procs())
    start_cycle(b)
    def in_fast_down() -> bool:
        s = b.status()
        assert not s["latched_faults"], f"the cycle faulted: {s['latched_faults']}"
        return bool(s["stage"] == "fast_down")

    procs.wait_for("the slide in fast-down", in_fast_down, 10 * SLOW, b.procs())
    # Mid-stroke: wait until the slide is well on its way down and moving.
    procs.wait_for("the slide 50 mm down", lambda: b.status()["position_mm"] > 50.0, 20 * SLOW, b.procs())
    before = b.status()
    assert before["drive_state"] == "enabled" and not before["latched_faults"], \
        f"not a moving press to kill: drive {before['drive_state']}, faults {before['latched_faults']}"
    b.obs.pump(0)
    b.obs.clear()
    t_kill = time.time()  # wall clock, as the kernel's frame stamps
    b.daemon.kill()
    b.client.close()
    # Nobody commands now. Watch the nodes for long enough to see them give up on their own.
    watch = 2.0 * SLOW
    b.obs.pump(watch)
    servo = b.obs.of("ServoStatus", t_kill)
    valves = b.obs.of("ValveStatus", t_kill)
    position = b.obs.of("PositionFeedback", t_kill)
    cmds = b.obs.of("ServoCommand", t_kill + 0.05)
    assert servo and valves and position, "the press stopped talking"
    assert not cmds, "someone still sends servo commands after the daemon was killed"
    assert b.press.alive()
    # Drive: command timeout -> quick stop -> not enabled, within timeout + ramp + slack.
    drive_bound = press_cfg.drive.command_timeout_s + press_cfg.plant.motor.max_speed_rps / \
        press_cfg.drive.quick_stop_decel_rps2 + 0.1 * SLOW
    off = next((f for f in servo if int(f.values["DriveState"]) not in (DriveState.ENABLED,)), None)
    assert off is not None, "the drive stayed enabled"
    assert off.t - t_kill <= drive_bound, f"drive left ENABLED after {off.t - t_kill:.3f} s > {drive_bound:.3f} s"
    stopped = next((f for f in servo if int(f.values["DriveState"]) not in (DriveState.ENABLED,
                                                                             DriveState.QUICK_STOP)), None)
    assert stopped is not None and stopped.t - t_kill <= drive_bound, "the drive did not come to a stop"
    # Valves: command timeout -> every solenoid off; the spool switches report it after the spool moves.
    valve_bound = press_cfg.valves.command_timeout_s + 10 * press_cfg.plant.valves.tau_off_s + 0.1 * SLOW
    all_off = next((f for f in valves if not any(int(f.values[f"Spool{i}DT"]) for i in range(1, 5))), None)
    assert all_off is not None, "a spool stayed energised"
    assert all_off.t - t_kill <= valve_bound, f"spools off after {all_off.t - t_kill:.3f} s > {valve_bound:.3f} s"
    # The slide is held (balance valve): the last half second of the watch shows no motion to speak of.
    tail = [float(f.values["Position"]) for f in position if f.t >= position[-1].t - 0.5]
    assert max(tail) - min(tail) < 0.5, f"slide still moving after the nodes timed out: {min(tail)}..{max(tail)} mm"
    y_held = tail[-1]
    print(f"\nSIGKILL at {position[0].values['Position']:.1f} mm: drive off after {off.t - t_kill:.3f} s "
          f"(bound {drive_bound:.3f}), stopped {stopped.t - t_kill:.3f} s, spools off {all_off.t - t_kill:.3f} s "
          f"(bound {valve_bound:.3f}); slide held at {y_held:.2f} mm")

    # Restart: the new daemon comes up faulted and moves nothing until a reset.
    b.daemon = procs.start_daemon(b.tmp, b.channel, b.sock, tag="-restarted")
    b.client = procs.connect(b.sock, b.daemon)
    s = procs.wait_ready(b.client, b.daemon)
    assert s["state"] == "faulted"
    assert "restarted" in {f["name"] for f in s["latched_faults"]}
    b.obs.pump(0)
    b.obs.clear()
    t0 = time.time()
    with pytest.raises(ClientError):
        b.client.call("cycle.start", {"condition": CONDITION})  # refused: fault latched
    b.obs.pump(1.0 * SLOW)
    cmds = b.obs.of("ServoCommand", t0)
    vcmd = b.obs.of("ValveCommand", t0)
    assert cmds and vcmd, "the restarted daemon sends no commands"
    assert all(not int(f.values["Enable"]) and float(f.values["SpeedSetpoint"]) == 0.0 for f in cmds)
    assert all(not any(int(f.values[f"Sol{i}DT"]) for i in range(1, 5)) for f in vcmd)
    ys = [float(f.values["Position"]) for f in b.obs.of("PositionFeedback", t0)]
    assert max(ys) - min(ys) < 0.5 and abs(ys[-1] - y_held) < 1.0
    status_frames = b.obs.of("DaemonStatus", t0)
    assert status_frames and all(int(f.values["State"]) == 4 for f in status_frames)  # FAULTED on the bus too
    # Reset clears it and still moves nothing.
    reset_until_ready(b)
    b.obs.pump(0)
    b.obs.clear()
    t1 = time.time()
    b.obs.pump(0.5 * SLOW)
    cmds = b.obs.of("ServoCommand", t1)
    assert cmds and all(float(f.values["SpeedSetpoint"]) == 0.0 for f in cmds)
    assert all(not any(int(f.values[f"Sol{i}DT"]) for i in range(1, 5)) for f in b.obs.of("ValveCommand", t1))
