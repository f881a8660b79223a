"""A CAN bus between two processes of one host: one frame per datagram on an AF_UNIX SOCK_SEQPACKET socket.

For kernels without SocketCAN (this development machine; containers). It behaves like SocketCAN where it
matters for the daemon: a file descriptor, one syscall per frame, a kernel queue that drops when the reader
falls behind, receive filters applied before python-can sees a frame, and a timestamp taken when the
frame was sent. It cannot leave the host. python-can's ``virtual`` interface, by contrast, only connects
buses inside one interpreter, where a plant and a control loop would take turns on the GIL.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from collections.abc import Sequence

import can

_FRAME = struct.Struct("<IB3xd8s")  # arbitration id, dlc, pad, wall-clock send time, data


class SocketPairBus(can.BusABC):
    """One CAN frame per datagram on an AF_UNIX SOCK_SEQPACKET socket (bench transport, host-local)."""

    def __init__(self, sock: socket.socket, receive_ids: Sequence[int] | None = None) -> None:
        super().__init__(channel="socketpair")
        # receive filter as a set lookup here, reported as already filtered: SocketCAN filters in the kernel
        self._ids = None if receive_ids is None else frozenset(receive_ids)
        self.sock = sock
        sock.setblocking(False)
        self._send, self._recv = sock.send, sock.recv
        self.peer_closed = False
        self.dropped = 0  # frames not sent because the peer's queue was full

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.write_frame(msg.arbitration_id, bytes(msg.data))

    def write_frame(self, can_id: int, data: bytes) -> None:
        """One frame, stamped with the wall-clock send time (raw path of :mod:`.rawio`)."""
        try:
            self._send(_FRAME.pack(can_id, len(data), time.time(), data))
        except BlockingIOError:
            self.dropped += 1
            raise can.CanOperationError("socketpair queue full") from None
        except OSError as exc:
            raise can.CanOperationError(f"socketpair send failed: {exc}") from None

    def read_frame(self) -> tuple[int, bytes, float] | None:
        """The next frame that passes the receive filter as ``(can_id, data, stamp)``; None when none waits."""
        ids, recv = self._ids, self._recv
        while True:
            try:
                raw = recv(64)
            except BlockingIOError:
                return None
            except OSError as exc:
                raise can.CanOperationError(f"socketpair receive failed: {exc}") from None
            if not raw:
                self.peer_closed = True
                return None
            can_id, dlc, stamp, data = _FRAME.unpack(raw)
            if ids is None or can_id in ids:
                return can_id, data[:dlc], stamp

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        while True:
            frame = self.read_frame()
            if frame is not None:
                can_id, data, stamp = frame
                return can.Message(timestamp=stamp, arbitration_id=can_id, is_extended_id=False, dlc=len(data),
                                   data=data, is_rx=True), True
            if self.peer_closed or not timeout or not select.select([self.sock], [], [], timeout)[0]:
                return None, True
            timeout = 0.0

    def shutdown(self) -> None:
        super().shutdown()
        self.sock.close()
