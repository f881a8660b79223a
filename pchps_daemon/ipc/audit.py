"""Audit log: who asked for what change, the old and new value, and the result.

Each change produces two JSON lines: ``phase: request`` written *before* the change is handed to the
control loop (so a change that crashes anything is still on record), then ``phase: result``. Lines go to
the ``pchps.audit`` logger (the journal under systemd) and, when configured, are appended to a file and
fsynced. Jog lease renewals are not changes and are not logged; a jog's start and end are.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from dataclasses import dataclass
from typing import Any

log = logging.getLogger("pchps.audit")


@dataclass(frozen=True, slots=True)
class Peer:
    """A connected client, identified by the kernel (SO_PEERCRED), not by anything it says."""

    uid: int
    pid: int
    gid: int
    conn: int  # connection number in this daemon's life

    def __str__(self) -> str:
        return f"uid {self.uid} pid {self.pid}"


class AuditLog:
    def __init__(self, path: str = "") -> None:
        self.path = path
        self._lock = threading.Lock()
        self.entries = 0
        self.write_errors = 0

    def record(self, phase: str, peer: Peer, op: str, *, what: str = "", old: Any = None, new: Any = None,
               result: str = "") -> None:
        entry = {"ts": round(time.time(), 3), "phase": phase, "uid": peer.uid, "pid": peer.pid, "conn": peer.conn,
                 "op": op, "what": what, "old": old, "new": new, "result": result}
        line = json.dumps(entry, default=str, separators=(",", ":"))
        log.info("%s", line)
        if not self.path:
            self.entries += 1
            return
        with self._lock:
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o640)
                try:
                    os.write(fd, line.encode() + b"\n")
                    os.fsync(fd)
                finally:
                    os.close(fd)
                self.entries += 1
            except OSError as exc:  # the audit trail failing must not stop a stop request
                self.write_errors += 1
                log.error("audit file %s: %s", self.path, exc)
