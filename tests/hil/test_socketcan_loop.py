"""The loop's SocketCAN fast path on a real kernel: raw frame I/O and cycles started by the position frame.

canbus/rawio.py reads python-can's own socket with recvmsg and writes struct can_frame directly; these
tests hold it to python-can on vcan0 (ids, flags, data, kernel timestamps, kernel receive filters), and
run the daemon's frame-triggered loop (poll on the CAN socket and a timerfd) against position frames
from another process. Timing bounds are loose: in the VM Python runs several times slower.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest

from pchps_daemon.canbus.bus import open_bus
from pchps_daemon.canbus.codec import Codec
from pchps_daemon.canbus.link import FEEDBACK_SOURCES
from pchps_daemon.canbus.rawio import CAN_EFF_FLAG, SocketcanIO, frame_io
from pchps_daemon.runtime.daemon import Daemon
from pchps_daemon.settings import DaemonConfig

pytestmark = pytest.mark.hil


def test_raw_socketcan_io_matches_python_can(vcan_channel: str) -> None:
    codec = Codec()
    ids = [codec.frame_ids[n] for n in FEEDBACK_SOURCES]
    ours = open_bus("socketcan", vcan_channel, receive_ids=ids)
    peer = can.Bus(interface="socketcan", channel=vcan_channel, ignore_config=True, receive_own_messages=False)
    try:
        io = frame_io(ours)
        assert isinstance(io, SocketcanIO) and io.fileno() == ours.fileno()
        while io.read_frame() is not None:
            pass
        # ours -> python-can
        io.write_frame(0x201, b"\x01\x02\x03")
        io.write_frame(0x1ABCDE | CAN_EFF_FLAG, b"\xca\xfe")
        m1, m2 = peer.recv(3.0), peer.recv(3.0)
        assert m1 is not None and (m1.arbitration_id, bytes(m1.data), m1.is_extended_id) == (0x201, b"\x01\x02\x03",
                                                                                              False)
        assert m2 is not None and (m2.arbitration_id, bytes(m2.data), m2.is_extended_id) == (0x1ABCDE, b"\xca\xfe",
                                                                                              True)
        # python-can -> ours, through the kernel filter: only the feedback ids come through
        t0 = time.time()
        peer.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x09"))  # filtered out
        peer.send(can.Message(arbitration_id=ids[0], is_extended_id=False, data=bytes(range(6))))
        deadline = time.monotonic() + 3.0
        frame = None
        while frame is None and time.monotonic() < deadline:
            frame = io.read_frame()
            time.sleep(0.001)
        assert frame is not None
        cid, data, stamp = frame
        assert (cid, data) == (ids[0], bytes(range(6)))
        assert t0 - 1.0 <= stamp <= time.time() + 0.1  # the kernel's receive time (wall clock)
        assert io.read_frame() is None
    finally:
        ours.shutdown()
        peer.shutdown()


SENDER = textwrap.dedent('''
    import sys, time
    import can
    from pchps_daemon.canbus.codec import Codec
    from pchps_daemon.runtime.scheduler import sleep_until
    codec = Codec()
    enc = codec.encoder("PositionFeedback")
    bus = can.Bus(interface="socketcan", channel=sys.argv[1], ignore_config=True)
    fid = codec.frame_ids["PositionFeedback"]
    period = int(float(sys.argv[2]) * 1e9)
    t = time.monotonic_ns()
    end = t + int(float(sys.argv[3]) * 1e9)
    while t < end:
        t += period
        sleep_until(t)
        bus.send(can.Message(arbitration_id=fid, is_extended_id=False,
                             data=enc.encode(Position=250.0, SensorError=0, OutOfRange=0)))
    bus.shutdown()
''')


def test_position_frames_start_the_daemons_cycles_over_socketcan(vcan_channel: str, tmp_path: Path) -> None:
    # The VM cannot keep 1 ms: loop and position frame at 3 ms, declared so in a copy of the DBC (the loop
    # is frame-triggered only when the position frame's cycle time is the loop period).
    period = 0.003
    dbc = (Path(__file__).resolve().parents[2] / "dbc" / "pchps.dbc").read_text()
    line = 'BA_ "GenMsgCycleTime" BO_ 384 1;'
    assert line in dbc
    (tmp_path / "slow.dbc").write_text(dbc.replace(line, f'BA_ "GenMsgCycleTime" BO_ 384 {round(period * 1e3)};'))
    codec = Codec(tmp_path / "slow.dbc")
    assert codec.cycle_ms["PositionFeedback"] == round(period * 1e3)
    base = DaemonConfig()
    cfg = dataclasses.replace(base, bus=dataclasses.replace(base.bus, interface="socketcan", channel=vcan_channel),
                              loop=dataclasses.replace(base.loop, period_s=period, trigger="position"),
                              control=dataclasses.replace(base.control, airc=dataclasses.replace(
                                  base.control.airc, w_o=round(0.49 / period, 1))))
    d = Daemon(cfg, codec=codec)
    sender = subprocess.Popen([sys.executable, "-c", SENDER, vcan_channel, str(period), "8"])
    try:
        d.start()
        deadline = time.monotonic() + 30.0
        while d.link.received < 300 and time.monotonic() < deadline:  # the sender's interpreter starts slowly
            time.sleep(0.05)
        assert d.link.received >= 300, "position frames did not arrive"
        st = d.loop.stats
        c0, t0, lat0 = st.cycles, st.frame_triggered, d.latency.n
        time.sleep(1.5)
        cycles, triggered, stamped = st.cycles - c0, st.frame_triggered - t0, d.latency.n - lat0
    finally:
        sender.wait(30)
        d.close()
    assert d.loop.error is None and d.internal_errors == 0
    assert "reference frame" in d.loop.trigger_note
    assert cycles > 0.5 * 1.5 / period  # the loop kept cycling (the VM is slow, a stall may cost some)
    assert triggered > 0.5 * cycles, (triggered, cycles)  # most cycles started on their position frame
    assert stamped > 0.5 * cycles  # every used frame carried the kernel's receive stamp
    lat = d.latency.summary(50, last=stamped)
    print(f"\nframe-triggered over {vcan_channel}: {triggered}/{cycles} cycles started by the frame, "
          f"latency p50 {lat['p50']} us")
    assert lat["p50"] is not None and lat["p50"] < period * 1e6, lat  # frame in -> command out within a period
