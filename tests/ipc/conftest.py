"""A daemon + virtual press + control socket in a temporary directory (no root, no CAN)."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from typing import Any

import pytest

from pchps_daemon.ipc.testing import SocketBench
from pchps_daemon.settings import DaemonConfig, JogSettings


@pytest.fixture(scope="module")
def sb(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SocketBench]:
    # lease 0.3 s rather than the default 0.15 s: renewals from this (busy) test process must not miss it
    with SocketBench(tmp_path_factory.mktemp("pchps"), DaemonConfig(jog=JogSettings(lease_s=0.3))) as bench:
        yield bench


@pytest.fixture
def idle(sb: SocketBench) -> SocketBench:
    """The module's daemon, reset, idle, with no motion owner."""
    return sb.make_idle()


class Raw:
    """A bare socket speaking the protocol (or not)."""

    def __init__(self, path: str, timeout: float = 5.0) -> None:
        self.s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.s.settimeout(timeout)
        self.s.connect(path)
        self.buf = b""

    def send(self, data: bytes) -> None:
        self.s.sendall(data)

    def reply(self) -> dict[str, Any] | None:
        """Next reply line, or None when the server closed the connection."""
        while b"\n" not in self.buf:
            try:
                chunk = self.s.recv(65536)
            except ConnectionResetError:
                return None
            if not chunk:
                return None
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        obj = json.loads(line)
        assert isinstance(obj, dict)
        return obj

    def call(self, op: str, args: dict[str, Any] | None = None, rid: int = 1) -> dict[str, Any]:
        msg: dict[str, Any] = {"v": 1, "id": rid, "op": op}
        if args is not None:
            msg["args"] = args
        self.send(json.dumps(msg).encode() + b"\n")
        r = self.reply()
        assert r is not None, "connection closed"
        return r

    def close(self) -> None:
        self.s.close()


@pytest.fixture
def raw(sb: SocketBench) -> Iterator[Any]:
    opened: list[Raw] = []

    def make() -> Raw:
        r = Raw(sb.socket_path)
        opened.append(r)
        return r

    yield make
    for r in opened:
        r.close()
