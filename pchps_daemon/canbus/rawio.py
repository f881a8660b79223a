"""Frames in and out of the control loop without a ``can.Message`` per frame.

python-can opens, filters and closes the bus; the loop's per-frame reads and writes go through one of
these adapters instead of ``bus.recv``/``bus.send``. Why: at 1 kHz the loop handles ~6 frames per cycle,
and python-can's per-frame path (``BusABC.recv`` with its filter loop and a ``Message`` object, then
``send`` building a frame from one) cost ~2.6 us per received frame warm and several times that with the
caches cold after the loop's sleep -- a third of the cycle's compute budget. A frame here is a plain
tuple ``(can_id, data, stamp)``: the identifier with SocketCAN's flag bits (``CAN_EFF_FLAG``,
``CAN_RTR_FLAG``, ``CAN_ERR_FLAG``) as the kernel gives it, the payload, and the host receive time in
wall-clock seconds (as python-can stamps frames; 0.0 when unknown).

- :class:`SocketcanIO`: the socket python-can's ``socketcan`` bus opened (its filters, error-frame mask
  and ``SO_TIMESTAMPNS`` stay in force), read with ``recvmsg(..., MSG_DONTWAIT)`` and parsed exactly as
  python-can's ``capture_message`` does; written with ``send(..., MSG_DONTWAIT)``.
- :class:`~pchps_daemon.canbus.socketpair.SocketPairBus` (the bench transport) reads and writes its
  datagrams itself (``read_frame``/``write_frame``).
- :class:`MessageIO`: any other python-can bus (``virtual``), through ``recv(0)``/``send`` as before.

Errors surface as ``can.CanOperationError`` as python-can would raise them; tests/canbus prove each
adapter equal to python-can's own path.
"""

from __future__ import annotations

import socket
import struct
from typing import Protocol

import can

CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF

RawFrame = tuple[int, bytes, float]

_CAN_FRAME = struct.Struct("=IB3x8s")  # linux/can.h struct can_frame: id, len, pad/res, data[8]
_CANFD_MTU = 72
_TIMESPEC = struct.Struct("@ll")
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size)


class FrameIO(Protocol):
    def read_frame(self) -> RawFrame | None:
        """The next received frame, or None when none is waiting (never blocks)."""

    def write_frame(self, can_id: int, data: bytes) -> None:
        """Queue one classic frame (never blocks; a full queue raises can.CanOperationError)."""

    def fileno(self) -> int:
        """A descriptor that polls readable when a frame waits; -1 when the bus has none."""


def message_to_raw(msg: can.Message) -> RawFrame:
    """The raw form of a python-can Message (flags in the identifier, as SocketCAN has them)."""
    cid = msg.arbitration_id
    if msg.is_extended_id:
        cid |= CAN_EFF_FLAG
    if msg.is_remote_frame:
        cid |= CAN_RTR_FLAG
    if msg.is_error_frame:
        cid |= CAN_ERR_FLAG
    return cid, bytes(msg.data), msg.timestamp or 0.0


class SocketcanIO:
    """Raw reads and writes on the socket of a python-can ``socketcan`` bus."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._recvmsg = sock.recvmsg
        self._send = sock.send

    def fileno(self) -> int:
        return self.sock.fileno()

    def read_frame(self) -> RawFrame | None:
        try:
            cf, anc, _flags, _addr = self._recvmsg(_CANFD_MTU, _ANC_SIZE, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        except OSError as exc:
            raise can.CanOperationError(f"Error receiving: {exc.strerror}", exc.errno) from None
        if len(cf) < 8:
            raise can.CanOperationError(f"short CAN frame ({len(cf)} bytes) from the socket")
        can_id, length = _CAN_FRAME.unpack_from(cf.ljust(16, b"\0"))[:2]
        stamp = 0.0
        for level, kind, cdata in anc:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                sec, nsec = _TIMESPEC.unpack_from(cdata)
                stamp = sec + nsec * 1e-9
        return can_id, cf[8:8 + length], stamp

    def write_frame(self, can_id: int, data: bytes) -> None:
        try:
            self._send(_CAN_FRAME.pack(can_id, len(data), data), socket.MSG_DONTWAIT)
        except OSError as exc:  # ENOBUFS: the interface's transmit queue is full
            raise can.CanOperationError(f"Failed to transmit: {exc.strerror}", exc.errno) from None


class MessageIO:
    """Any python-can bus, through its own recv/send (one reused Message per identifier)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._tx: dict[int, can.Message] = {}

    def fileno(self) -> int:
        try:
            fd = self.bus.fileno()
        except (NotImplementedError, OSError, AttributeError):
            return -1
        return fd if isinstance(fd, int) else -1

    def read_frame(self) -> RawFrame | None:
        msg = self.bus.recv(timeout=0.0)
        return None if msg is None else message_to_raw(msg)

    def write_frame(self, can_id: int, data: bytes) -> None:
        msg = self._tx.get(can_id)
        if msg is None:
            msg = self._tx[can_id] = can.Message(arbitration_id=can_id & CAN_EFF_MASK,
                                                 is_extended_id=bool(can_id & CAN_EFF_FLAG))
        msg.data = bytearray(data)
        msg.dlc = len(data)
        self.bus.send(msg, timeout=0.0)


def frame_io(bus: can.BusABC) -> FrameIO:
    """The fastest adapter that is exact for this bus."""
    from .socketpair import SocketPairBus

    if isinstance(bus, SocketPairBus):
        return bus
    sock = getattr(bus, "socket", None)
    if type(bus).__name__ == "SocketcanBus" and isinstance(sock, socket.socket):
        return SocketcanIO(sock)
    return MessageIO(bus)
