"""``pchps record --can``: the raw bus, as a listener on a bus handle of its own.

A tap opens a *second* handle on the daemon's interface and channel (no receive filters), so it sees
every frame on the bus -- the nodes' feedback and the daemon's own commands (SocketCAN loops locally sent
frames back to other sockets; the virtual bus delivers to every other handle) -- without touching the
control loop's handle. A reader thread moves frames into a bounded deque; the client fetches them in
blocks and writes them with python-can's logger (candump ``.log``, ``.asc``, ``.blf``, ...). If the client
falls behind, the oldest frames are dropped and counted, never the loop's.

Cost: one Python thread receiving every frame (a few thousand a second) in the daemon's process, while
a recording runs. It shares the interpreter lock with the loop, so loop timing figures taken during a
CAN recording are not representative; telemetry recording (``pchps record --seconds``) costs nothing.
"""

from __future__ import annotations

import collections
import threading
from typing import Any

import can

from ..canbus.bus import open_bus

MAX_FRAMES = 200_000
MAX_PER_FETCH = 5000


class CanTap:
    def __init__(self, interface: str, channel: str) -> None:
        self.interface, self.channel = interface, channel
        self.bus = open_bus(interface, channel)
        self.frames: collections.deque[tuple[float, int, bool, bytes]] = collections.deque(maxlen=MAX_FRAMES)
        self.received = 0
        self.fetched = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pchps-can-tap", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        bus = self.bus
        while not self._stop.is_set():
            try:
                msg = bus.recv(timeout=0.1)
            except (can.CanError, OSError, ValueError):
                if self._stop.wait(0.1):
                    return
                continue
            if msg is None or msg.is_error_frame:
                continue
            self.frames.append((msg.timestamp, msg.arbitration_id, msg.is_extended_id, bytes(msg.data)))
            self.received += 1

    @property
    def dropped(self) -> int:
        return self.received - self.fetched - len(self.frames)

    def fetch(self) -> dict[str, Any]:
        out = []
        frames = self.frames
        for _ in range(min(MAX_PER_FETCH, len(frames))):
            ts, cid, ext, data = frames.popleft()
            out.append([round(ts, 6), cid, ext, data.hex()])
        self.fetched += len(out)
        return {"frames": out, "received": self.received, "dropped": self.dropped, "channel": self.channel}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.bus.shutdown()
