"""The loop's frame adapters give exactly what python-can's own path gives, without a Message per frame."""

from __future__ import annotations

import errno
import socket
import struct
import time

import can
import pytest

from pchps_daemon.canbus import rawio
from pchps_daemon.canbus.rawio import (
    CAN_EFF_FLAG,
    CAN_ERR_FLAG,
    CAN_RTR_FLAG,
    MessageIO,
    SocketcanIO,
    frame_io,
    message_to_raw,
)
from pchps_daemon.canbus.socketpair import SocketPairBus

_CF = struct.Struct("=IB3x8s")


class _FakeCanSocket:
    """What the kernel hands a raw CAN socket reader: recvmsg tuples; what it takes: 16-byte frames."""

    def __init__(self) -> None:
        self.rx: list[object] = []
        self.tx: list[tuple[bytes, int]] = []

    def recvmsg(self, bufsize: int, ancbufsize: int, flags: int) -> tuple[bytes, list, int, object]:
        assert flags & socket.MSG_DONTWAIT and bufsize >= 72 and ancbufsize >= 16
        if not self.rx:
            raise BlockingIOError(errno.EAGAIN, "no frame")
        item = self.rx.pop(0)
        if isinstance(item, OSError):
            raise item
        return item  # type: ignore[return-value]

    def send(self, data: bytes, flags: int) -> int:
        if flags != socket.MSG_DONTWAIT:
            raise AssertionError("a blocking send in the control loop")
        if len(self.tx) >= 2:
            raise OSError(errno.ENOBUFS, "No buffer space available")
        self.tx.append((data, flags))
        return len(data)

    def fileno(self) -> int:
        return 42


def _stamped(cf: bytes, sec: int, nsec: int) -> tuple[bytes, list, int, object]:
    anc = [(socket.SOL_SOCKET, rawio._SO_TIMESTAMPNS, struct.pack("@ll", sec, nsec))]
    return cf, anc, 0, ("vcan0", 0x0C)


def test_socketcan_reader_parses_like_python_can() -> None:
    s = _FakeCanSocket()
    s.rx = [
        _stamped(_CF.pack(0x181, 3, b"\x01\x02\x03"), 1_700_000_000, 250_000_000),
        _stamped(_CF.pack(0x1ABCDE | CAN_EFF_FLAG, 8, bytes(range(8))), 5, 0),
        _stamped(_CF.pack(0x004 | CAN_ERR_FLAG, 8, b"\x00\x10" + bytes(6)), 6, 1),
        _stamped(_CF.pack(0x123 | CAN_RTR_FLAG, 0, bytes(8)), 7, 0),
        (_CF.pack(0x200, 2, b"\xaa\xbb"), [], 0, None),  # no timestamp: 0.0, not a made-up time
    ]
    io = SocketcanIO(s)  # type: ignore[arg-type]
    assert io.read_frame() == (0x181, b"\x01\x02\x03", pytest.approx(1_700_000_000.25))
    assert io.read_frame() == (0x1ABCDE | CAN_EFF_FLAG, bytes(range(8)), 5.0)
    cid, data, _ = io.read_frame()  # type: ignore[misc]
    assert cid & CAN_ERR_FLAG and data[1] == 0x10
    assert io.read_frame() == (0x123 | CAN_RTR_FLAG, b"", 7.0)
    assert io.read_frame() == (0x200, b"\xaa\xbb", 0.0)
    assert io.read_frame() is None  # empty: None, never a block
    s.rx = [OSError(errno.ENETDOWN, "Network is down")]
    with pytest.raises(can.CanOperationError, match="Network is down"):
        io.read_frame()
    assert io.fileno() == 42


def test_socketcan_writer_sends_struct_can_frame_without_blocking() -> None:
    s = _FakeCanSocket()
    io = SocketcanIO(s)  # type: ignore[arg-type]
    io.write_frame(0x201, b"\x10\x20")
    io.write_frame(0x202, bytes(8))
    assert s.tx[0][0] == _CF.pack(0x201, 2, b"\x10\x20") and len(s.tx[0][0]) == 16
    with pytest.raises(can.CanOperationError, match="No buffer space"):  # full queue: an error, not a wait
        io.write_frame(0x203, b"\x00")


def test_message_io_matches_python_can_on_the_virtual_bus() -> None:
    ch = f"rawio-{time.monotonic_ns()}"
    a = can.Bus(interface="virtual", channel=ch, ignore_config=True, receive_own_messages=False)
    b = can.Bus(interface="virtual", channel=ch, ignore_config=True, receive_own_messages=False)
    try:
        io = frame_io(a)
        assert isinstance(io, MessageIO) and io.fileno() == -1  # no descriptor: the loop runs on its timer
        io.write_frame(0x201, b"\x01\x02")
        io.write_frame(0x1234567 | CAN_EFF_FLAG, b"\x03")
        m1, m2 = b.recv(1.0), b.recv(1.0)
        assert m1 is not None and m1.arbitration_id == 0x201 and bytes(m1.data) == b"\x01\x02"
        assert not m1.is_extended_id
        assert m2 is not None and m2.arbitration_id == 0x1234567 and m2.is_extended_id
        b.send(can.Message(arbitration_id=0x181, is_extended_id=False, data=b"\x05"))
        b.send(can.Message(arbitration_id=0x7, is_extended_id=True, is_remote_frame=True, dlc=0))
        assert io.read_frame() == (0x181, b"\x05", pytest.approx(time.time(), abs=5))
        assert io.read_frame()[0] == 0x7 | CAN_EFF_FLAG | CAN_RTR_FLAG  # type: ignore[index]
        assert io.read_frame() is None
    finally:
        a.shutdown()
        b.shutdown()


def test_message_to_raw_sets_the_socketcan_flag_bits() -> None:
    err = can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=False, data=bytes(8), timestamp=3.0)
    assert message_to_raw(err) == (0x40 | CAN_ERR_FLAG, bytes(8), 3.0)


def test_socketpair_raw_path_equals_its_message_path() -> None:
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    rx, tx = SocketPairBus(a, [0x180]), SocketPairBus(b)
    try:
        assert frame_io(rx) is rx and rx.read_frame() is None
        tx.write_frame(0x180, b"\x01\x02\x03")
        tx.write_frame(0x181, b"\x09")  # filtered out, as SocketCAN's kernel filter would
        tx.send(can.Message(arbitration_id=0x180, is_extended_id=False, data=bytes(range(8))))
        cid, data, stamp = rx.read_frame()  # type: ignore[misc]
        assert (cid, data) == (0x180, b"\x01\x02\x03") and abs(stamp - time.time()) < 5
        m = rx.recv(0.0)
        assert m is not None and bytes(m.data) == bytes(range(8)) and m.dlc == 8
        assert rx.read_frame() is None
    finally:
        tx.shutdown()
    assert rx.read_frame() is None and rx.peer_closed
    rx.shutdown()


def test_link_drains_only_when_a_frame_waits_and_stops_at_the_position_frame() -> None:
    from pchps_daemon.canbus.codec import Codec
    from pchps_daemon.canbus.link import FEEDBACK_SOURCES, DaemonLink
    from pchps_daemon.core.feedback import Measurements

    codec = Codec()
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    rx, tx = SocketPairBus(a, [codec.frame_ids[n] for n in FEEDBACK_SOURCES]), SocketPairBus(b)
    link = DaemonLink(rx, codec, Measurements())
    reads = 0
    real_read = rx.read_frame

    def counting_read() -> rawio.RawFrame | None:
        nonlocal reads
        reads += 1
        return real_read()

    link.io = type("Counting", (), {"read_frame": staticmethod(counting_read), "fileno": rx.fileno,
                                    "write_frame": rx.write_frame})()
    try:
        assert link.poll_if_waiting(0.0) == 0 and reads == 0  # nothing waits: not even one failed read
        pos, p1 = codec.encoder("PositionFeedback"), codec.encoder("PressureP1Feedback")
        tx.write_frame(codec.frame_ids["PressureP1Feedback"], p1.encode(Pressure=5.0, SensorError=0))
        tx.write_frame(codec.frame_ids["PositionFeedback"], pos.encode(Position=250.0, SensorError=0, OutOfRange=0))
        tx.write_frame(codec.frame_ids["PressureP1Feedback"], p1.encode(Pressure=6.0, SensorError=0))
        assert link.poll(0.0, until_position=True) == 2 and link.m.y == pytest.approx(0.25)
        assert link.position_rx_ns and link.position_arrival_ns  # stamped: latency and phase reference
        assert link.m.p1 == pytest.approx(5e6)  # the frame behind the position frame still waits ...
        assert link.poll_if_waiting(0.0) == 1 and link.m.p1 == pytest.approx(6e6)  # ... for the next drain
    finally:
        tx.shutdown()
        rx.shutdown()


def test_a_drain_takes_what_was_waiting_and_stops_at_a_frame_that_came_during_it() -> None:
    """A drain never races a sender frame by frame: a frame stamped after the drain began ends it."""
    from pchps_daemon.canbus.codec import Codec
    from pchps_daemon.canbus.link import DaemonLink
    from pchps_daemon.core.feedback import Measurements

    codec = Codec()
    p1 = codec.encoder("PressureP1Feedback")
    fid = codec.frame_ids["PressureP1Feedback"]
    now = time.time()
    queue = [(fid, p1.encode(Pressure=1.0, SensorError=0), now - 0.5),  # waiting before the drain
             (fid, p1.encode(Pressure=2.0, SensorError=0), 0.0),  # no stamp: counts as waiting
             (fid, p1.encode(Pressure=3.0, SensorError=0), now + 0.2),  # came during the drain: taken, ends it
             (fid, p1.encode(Pressure=4.0, SensorError=0), now + 0.3),  # left for the next drain
             (fid, p1.encode(Pressure=5.0, SensorError=0), now + 5000.0)]  # another clock: counts as waiting

    class Scripted:
        def read_frame(self) -> rawio.RawFrame | None:
            return queue.pop(0) if queue else None

        def write_frame(self, can_id: int, data: bytes) -> None:
            raise AssertionError("not sending")

        def fileno(self) -> int:
            return -1

    link = DaemonLink(can.Bus(interface="virtual", channel=f"drain-{time.monotonic_ns()}", ignore_config=True),
                      codec, Measurements())
    link.io = Scripted()
    try:
        assert link.poll(0.0) == 3 and link.m.p1 == pytest.approx(3e6)
        assert len(queue) == 2
        time.sleep(0.35)  # the next drain begins after the 4th frame's stamp: it is waiting now
        assert link.poll(0.0) == 2 and link.m.p1 == pytest.approx(5e6) and not queue
    finally:
        link.bus.shutdown()
