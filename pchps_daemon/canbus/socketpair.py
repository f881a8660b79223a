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
        self.peer_closed = False
        self.dropped = 0  # frames not sent because the peer's queue was full

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        data = bytes(msg.data)
        try:
            self.sock.send(_FRAME.pack(msg.arbitration_id, len(data), time.time(), data.ljust(8, b"\0")))
        except BlockingIOError:
            self.dropped += 1
            raise can.CanOperationError("socketpair queue full") from None
        except OSError as exc:
            raise can.CanOperationError(f"socketpair send failed: {exc}") from None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        while True:
            try:
                raw = self.sock.recv(64)
            except BlockingIOError:
                if not timeout or not select.select([self.sock], [], [], timeout)[0]:
                    return None, True
                timeout = 0.0
                continue
            except OSError as exc:
                raise can.CanOperationError(f"socketpair receive failed: {exc}") from None
            if not raw:
                self.peer_closed = True
                return None, True
            can_id, dlc, stamp, data = _FRAME.unpack(raw)
            if self._ids is None or can_id in self._ids:
                return can.Message(timestamp=stamp, arbitration_id=can_id, is_extended_id=False, dlc=dlc,
                                   data=data[:dlc], is_rx=True), True

    def shutdown(self) -> None:
        super().shutdown()
        self.sock.close()
