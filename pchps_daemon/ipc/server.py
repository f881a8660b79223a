"""The control socket: a Unix stream socket, one thread per client, JSON lines (ipc.protocol).

Nothing a client sends reaches the control loop except through :class:`ipc.service.Service`, which talks to
the loop only via the core's request deque and read-only snapshots. The server bounds what a client can
cost: at most ``max_clients`` connections (``STOP_RESERVE`` more may only stop and read status; beyond
that they are told so and closed; silent ones close after ``IDLE_TIMEOUT_S``), request lines of at most
``protocol.MAX_REQUEST_BYTES`` (longer ones are skipped unread to their newline and answered with an
error), ``max_request_rate_hz`` requests per second per connection (a faster client simply waits: its
socket buffer fills and its writes block, in its own process), and the connection is closed after
``protocol.MAX_PROTOCOL_ERRORS`` protocol errors in a row; over all connections together at most
``TOTAL_RATE_HZ`` requests and ``1 / ACCEPT_INTERVAL_S`` new connections a second are served. A reply
that the client does not read within ``SEND_TIMEOUT_S`` closes the connection. Peers are identified by
SO_PEERCRED (uid, pid, gid).

Socket file: created with mode 0660 (umask set around bind, so there is no moment it is wider), owned
by the configured group; a stale socket file from a dead daemon is replaced, a live one is refused.
"""

from __future__ import annotations

import contextlib
import errno
import grp
import itertools
import logging
import os
import socket
import struct
import threading
import time
from pathlib import Path

from ..errors import PchpsError
from .audit import Peer
from .protocol import (
    MAX_PROTOCOL_ERRORS,
    MAX_REQUEST_BYTES,
    RequestError,
    parse_request,
    reply_error,
    reply_ok,
)
from .service import Service

log = logging.getLogger("pchps.ipc")

SEND_TIMEOUT_S = 2.0
ACCEPT_INTERVAL_S = 0.01
"""At most 100 new connections a second: a client reconnecting in a loop costs a thread each time."""
TOTAL_RATE_HZ = 400.0
"""Requests per second served over all connections together (each one also has its own limit)."""
STOP_RESERVE = 2
"""Connections beyond ``max_clients`` that are still accepted, for stopping only (:data:`STOP_OPS`): a full
house of clients must not keep an operator from stopping the press."""
STOP_OPS = frozenset({"hello", "status", "stop", "cycle.stop", "jog.stop"})
IDLE_TIMEOUT_S = 300.0
"""A connection that sends nothing for this long is closed (its slot goes back to the pool)."""
RECV_CHUNK = 16384
POLL_S = 0.25  # how often blocked threads look at the stop flag


class SocketError(PchpsError, OSError):
    """The control socket could not be created."""


def peer_credentials(sock: socket.socket) -> tuple[int, int, int]:
    """(pid, uid, gid) of the process at the other end, from the kernel."""
    raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    pid, uid, gid = struct.unpack("3i", raw)
    return pid, uid, gid


class ControlServer:
    def __init__(self, service: Service, path: str, *, group: str = "", max_clients: int = 8,
                 max_rate_hz: float = 50.0) -> None:
        self.service = service
        self.path = path
        self.group = group
        self.max_clients = max_clients
        self.min_interval_s = 1.0 / max_rate_hz
        self._sock: socket.socket | None = None
        self._stop = threading.Event()
        self._accept: threading.Thread | None = None
        self._clients: dict[int, tuple[socket.socket, threading.Thread]] = {}
        self._clients_lock = threading.Lock()
        self._conn_ids = itertools.count(1)
        self._pace_lock = threading.Lock()
        self._next_any = 0.0
        self.stats = {"connections": 0, "refused_connections": 0, "requests": 0, "protocol_errors": 0,
                      "closed_for_errors": 0, "oversized": 0}

    # -- lifecycle ----------------------------------------------------------------------------------
    def start(self) -> None:
        p = Path(self.path)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SocketError(f"control socket {p}: cannot create {p.parent}: {exc.strerror or exc}") from None
        self._remove_stale(p)
        gid = -1
        if self.group:
            try:
                gid = grp.getgrnam(self.group).gr_gid
            except KeyError:
                raise SocketError(f"control socket {p}: group '{self.group}' does not exist "
                                  "(socket.group in the config)") from None
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old_umask = os.umask(0o117)
        try:
            sock.bind(str(p))
        except OSError as exc:
            sock.close()
            raise SocketError(f"control socket {p}: cannot bind: {exc.strerror or exc}") from None
        finally:
            os.umask(old_umask)
        try:
            os.chmod(p, 0o660)
            if gid >= 0:
                os.chown(p, -1, gid)
        except OSError as exc:
            sock.close()
            with contextlib.suppress(OSError):
                p.unlink()
            raise SocketError(f"control socket {p}: cannot set mode/group: {exc.strerror or exc}") from None
        sock.listen(16)
        sock.settimeout(POLL_S)
        self._sock = sock
        self._accept = threading.Thread(target=self._accept_loop, name="pchps-ipc-accept", daemon=True)
        self._accept.start()
        log.info("control socket %s (mode 0660%s)", p, f", group {self.group}" if self.group else "")

    @staticmethod
    def _remove_stale(p: Path) -> None:
        if not p.exists() and not p.is_symlink():
            return
        if not p.is_socket():
            raise SocketError(f"control socket {p}: exists and is not a socket; refusing to replace it")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        probe.settimeout(0.5)
        try:
            probe.connect(str(p))
        except OSError as exc:
            if exc.errno in (errno.ECONNREFUSED, errno.ENOENT):
                p.unlink(missing_ok=True)  # a dead daemon's socket
                return
            raise SocketError(f"control socket {p}: cannot probe: {exc.strerror or exc}") from None
        finally:
            probe.close()
        raise SocketError(f"control socket {p}: another daemon is listening there")

    def close(self) -> None:
        self._stop.set()
        if self._accept is not None:
            self._accept.join(2.0)
        with self._clients_lock:
            clients = list(self._clients.values())
        for conn, _ in clients:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
        for _, th in clients:
            th.join(2.0)
        self.service.close()
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            with contextlib.suppress(OSError):
                os.unlink(self.path)

    def __enter__(self) -> ControlServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def client_count(self) -> int:
        with self._clients_lock:
            return len(self._clients)

    # -- accept ---------------------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            time.sleep(ACCEPT_INTERVAL_S)
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError as exc:
                if self._stop.is_set():
                    return
                log.warning("accept failed: %s", exc)
                time.sleep(0.05)
                continue
            try:
                pid, uid, gid = peer_credentials(conn)
            except OSError as exc:
                log.warning("SO_PEERCRED failed: %s", exc)
                conn.close()
                continue
            peer = Peer(uid, pid, gid, next(self._conn_ids))
            with self._clients_lock:
                n = len(self._clients)
            if n >= self.max_clients + STOP_RESERVE:
                self.stats["refused_connections"] += 1
                with contextlib.suppress(OSError):
                    conn.settimeout(0.2)
                    conn.sendall(reply_error(None, "too_many_clients",
                                             f"{self.max_clients} clients are connected; try again later"))
                conn.close()
                continue
            restricted = n >= self.max_clients
            self.stats["connections"] += 1
            th = threading.Thread(target=self._serve, args=(conn, peer, restricted), name=f"pchps-ipc-{peer.conn}",
                                  daemon=True)
            with self._clients_lock:
                self._clients[peer.conn] = (conn, th)
            th.start()

    # -- one client -----------------------------------------------------------------------------------
    def _serve(self, conn: socket.socket, peer: Peer, restricted: bool = False) -> None:
        conn.settimeout(POLL_S)
        buf = bytearray()
        last_rx = time.monotonic()
        skipping = False  # inside an oversized line: drop bytes up to its newline
        errors = 0
        next_ok = 0.0
        try:
            while not self._stop.is_set():
                nl = buf.find(b"\n")
                if nl < 0:
                    if len(buf) > MAX_REQUEST_BYTES:
                        if not skipping:
                            self.stats["oversized"] += 1
                            errors += 1
                            self._send(conn, reply_error(None, "too_large", f"request line longer than "
                                                         f"{MAX_REQUEST_BYTES} bytes; skipped to its end"))
                        skipping = True
                        buf.clear()
                        if errors >= MAX_PROTOCOL_ERRORS:
                            self._close_for_errors(conn, peer)
                            return
                    try:
                        chunk = conn.recv(RECV_CHUNK)
                    except TimeoutError:
                        if time.monotonic() - last_rx > IDLE_TIMEOUT_S:
                            self._send(conn, reply_error(None, "idle", f"nothing received for {IDLE_TIMEOUT_S:g} s;"
                                                         " closing the connection"))
                            return
                        continue
                    if not chunk:
                        return
                    last_rx = time.monotonic()
                    buf += chunk
                    continue
                line = bytes(buf[:nl])
                del buf[:nl + 1]
                if skipping:  # the rest of an oversized line
                    skipping = False
                    continue
                # pace this client: at most max_rate_hz requests per second
                now = time.monotonic()
                if now < next_ok:
                    time.sleep(next_ok - now)
                next_ok = max(now, next_ok) + self.min_interval_s
                self._pace_all()
                self.stats["requests"] += 1
                reply, ok = self._answer(peer, line, restricted)
                if ok:
                    errors = 0
                else:
                    errors += 1
                    self.stats["protocol_errors"] += 1
                self._send(conn, reply)
                if errors >= MAX_PROTOCOL_ERRORS:
                    self._close_for_errors(conn, peer)
                    return
        except (OSError, ValueError):
            return  # client went away, or would not read its replies
        finally:
            with contextlib.suppress(Exception):
                self.service.disconnected(peer)
            with contextlib.suppress(OSError):
                conn.close()
            with self._clients_lock:
                self._clients.pop(peer.conn, None)

    def _pace_all(self) -> None:
        """Wait for this request's slot in the budget shared by every connection."""
        with self._pace_lock:
            now = time.monotonic()
            slot = max(now, self._next_any)
            self._next_any = slot + 1.0 / TOTAL_RATE_HZ
        if slot > now:
            time.sleep(slot - now)

    def _close_for_errors(self, conn: socket.socket, peer: Peer) -> None:
        self.stats["closed_for_errors"] += 1
        log.warning("closing connection of %s after %d protocol errors in a row", peer, MAX_PROTOCOL_ERRORS)
        with contextlib.suppress(OSError):
            self._send(conn, reply_error(None, "closed", f"{MAX_PROTOCOL_ERRORS} protocol errors in a row; "
                                         "closing the connection"))

    def _answer(self, peer: Peer, line: bytes, restricted: bool = False) -> tuple[bytes, bool]:
        """(reply, protocol ok). Refusals by the daemon are valid exchanges, not protocol errors."""
        try:
            req = parse_request(line)
        except RequestError as exc:
            return reply_error(exc.req_id, exc.code, str(exc)), False
        if restricted and req.op not in STOP_OPS:
            return reply_error(req.id, "too_many_clients", f"{self.max_clients} clients are connected: this "
                               f"connection may only {', '.join(sorted(STOP_OPS))}; try again later"), True
        try:
            return reply_ok(req.id, self.service.handle(peer, req)), True
        except RequestError as exc:
            return reply_error(req.id, exc.code, str(exc)), True
        except PchpsError as exc:
            return reply_error(req.id, "refused", str(exc)), True
        except Exception as exc:  # a bug here must not take the server (or the loop) down
            log.exception("internal error serving %s for %s", req.op, peer)
            return reply_error(req.id, "internal", f"internal error: {exc!r}"), True

    @staticmethod
    def _send(conn: socket.socket, data: bytes) -> None:
        conn.settimeout(SEND_TIMEOUT_S)
        try:
            conn.sendall(data)
        finally:
            conn.settimeout(POLL_S)
