"""Client side of the control socket (what every ``pchps`` command except ``run`` uses)."""

from __future__ import annotations

import contextlib
import itertools
import json
import socket
from types import TracebackType
from typing import Any

from ..errors import PchpsError
from .protocol import PROTOCOL_VERSION, make_request

MAX_REPLY_BYTES = 16 * 1024 * 1024


class ClientError(PchpsError):
    """The daemon refused a request (``code`` says why) or could not be reached."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class Client:
    def __init__(self, path: str, timeout: float = 5.0) -> None:
        self.path = path
        self.timeout = timeout
        self._ids = itertools.count(1)
        self._buf = bytearray()
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout)
        try:
            self.sock.connect(path)
        except FileNotFoundError:
            self.sock.close()
            raise ClientError("no_daemon", f"no daemon socket at {path} (is 'pchps run' running? "
                              "--socket PATH chooses another)") from None
        except PermissionError:
            self.sock.close()
            raise ClientError("no_daemon", f"no permission to use {path} (the socket is mode 0660: join its "
                              "group)") from None
        except OSError as exc:
            self.sock.close()
            raise ClientError("no_daemon", f"cannot connect to {path}: {exc.strerror or exc}") from None

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def call(self, op: str, args: dict[str, Any] | None = None) -> Any:
        """Send one request and wait for its reply; returns the result or raises ClientError."""
        rid = next(self._ids)
        try:
            self.sock.sendall(make_request(rid, op, args))
            while True:
                reply = self._read_reply()
                got = reply.get("id")
                # a reply to an earlier request this client gave up on (timeout, Ctrl-C) is dropped
                if not (isinstance(got, int) and not isinstance(got, bool) and got < rid):
                    break
        except TimeoutError:
            raise ClientError("timeout", f"the daemon did not answer '{op}' within {self.timeout:g} s") from None
        except OSError as exc:
            raise ClientError("disconnected", f"connection to the daemon lost: {exc.strerror or exc}") from None
        if reply.get("id") != rid and reply.get("id") is not None:
            raise ClientError("protocol", f"reply for request {reply.get('id')!r}, expected {rid}")
        if reply.get("v") != PROTOCOL_VERSION:
            raise ClientError("protocol", f"daemon speaks protocol v{reply.get('v')}, this client v{PROTOCOL_VERSION}")
        if not reply.get("ok"):
            err = reply.get("error") or {}
            raise ClientError(str(err.get("code", "error")), str(err.get("message", "request failed")))
        return reply.get("result")

    def _read_reply(self) -> dict[str, Any]:
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                line = bytes(self._buf[:nl])
                del self._buf[:nl + 1]
                obj = json.loads(line)
                if not isinstance(obj, dict):
                    raise ClientError("protocol", "reply is not a JSON object")
                return obj
            if len(self._buf) > MAX_REPLY_BYTES:
                raise ClientError("protocol", f"reply longer than {MAX_REPLY_BYTES} bytes")
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ClientError("disconnected", "the daemon closed the connection")
            self._buf += chunk
