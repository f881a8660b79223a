"""systemd ``Type=notify`` without libsystemd: READY, WATCHDOG, STATUS, STOPPING on ``$NOTIFY_SOCKET``.

The protocol is one ``KEY=value`` datagram per notification on an AF_UNIX socket (``@name`` = abstract
namespace). The socket is non-blocking: the kernel queue of a datagram socket holds only a handful of
messages, and a notification must never stall the daemon (the ``sdnotify`` package blocks). A message
that cannot be sent is counted and dropped; systemd's own timeouts then judge the service. Without
``$NOTIFY_SOCKET`` (not started by systemd, or ``Type=simple``) every call is a cheap no-op.

``serve()`` is the service lifecycle ``pchps run`` uses:

- READY=1 only once the loop runs and a fresh, valid frame from every node has arrived (bus up and
  every node talking); until then STATUS= names the nodes still missing.
- WATCHDOG=1 comes from the control loop's own progress counter, read by this supervisory thread: it is
  sent only while the loop thread is alive, has not raised, and has completed at least half the cycles
  the elapsed time calls for. A stalled or crawling loop stops feeding it, so systemd's ``WatchdogSec=``
  kills and restarts the service (the drive's command timeout has already stopped the pump by then).
- STATUS= once a second: stage, state, active fault, loop lateness p99, overruns, lost cycles.
- On SIGTERM (``stop`` set by the signal handler): STOPPING=1 first, then ``close()`` sends the safe-state
  frames and only then closes the bus.
"""

from __future__ import annotations

import errno
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

log = logging.getLogger("pchps.notify")

# The loop must have done at least this share of the cycles the elapsed time calls for to feed the
# watchdog. 0.5: a loop losing every other cycle is broken, while start-up or a slow status() call in
# this thread does not starve a healthy loop.
MIN_PROGRESS_RATIO = 0.5


class Notifier:
    """sd_notify(3) on a non-blocking datagram socket; a no-op when ``NOTIFY_SOCKET`` is unset."""

    def __init__(self, address: str | None = None, env: dict[str, str] | None = None) -> None:
        env = dict(os.environ) if env is None else env
        self.address = address if address is not None else env.get("NOTIFY_SOCKET", "")
        self.sent = 0
        self.dropped = 0
        self.last_error = ""
        self.watchdog_s = _watchdog_interval(env)
        self._sock: socket.socket | None = None
        if self.address:
            if not (self.address.startswith("/") or self.address.startswith("@")):
                # systemd also allows vsock addresses; this daemon does not run in a VM guest of systemd
                self.last_error = f"NOTIFY_SOCKET {self.address!r} is not a unix socket path or @abstract name"
                log.warning("%s; notifications disabled", self.last_error)
                self.address = ""
            else:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
        self._target = "\0" + self.address[1:] if self.address.startswith("@") else self.address

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, *lines: str) -> bool:
        """Send one datagram with the given ``KEY=value`` lines; False if disabled or not delivered."""
        if self._sock is None:
            return False
        data = "\n".join(line.replace("\n", " ") for line in lines).encode()  # one line per KEY=value
        try:
            self._sock.sendto(data, self._target)
            self.sent += 1
            return True
        except OSError as exc:  # EAGAIN (queue full), ECONNREFUSED (systemd gone), ENOENT, ...
            self.dropped += 1
            if exc.errno != errno.EAGAIN:
                self.last_error = f"{self.address}: {exc}"
            return False

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str = "") -> bool:
        return self.notify("STOPPING=1", *([f"STATUS={status}"] if status else []))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _watchdog_interval(env: dict[str, str]) -> float | None:
    """``WATCHDOG_USEC`` in seconds, if it is meant for this process (``WATCHDOG_PID``)."""
    usec = env.get("WATCHDOG_USEC", "")
    pid = env.get("WATCHDOG_PID", "")
    if not usec:
        return None
    if pid and pid != str(os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        log.warning("WATCHDOG_USEC=%r is not an integer; watchdog not fed", usec)
        return None
    return value / 1e6 if value > 0 else None


class _Loop(Protocol):
    progress: int
    error: BaseException | None

    @property
    def alive(self) -> bool: ...


class Service(Protocol):
    """What ``serve()`` needs from the daemon (runtime.daemon.Daemon provides it)."""

    @property
    def loop(self) -> Any: ...

    def sources_fresh(self) -> bool: ...
    def missing_sources(self) -> list[str]: ...
    def status_line(self) -> str: ...


class ProgressWatch:
    """Decides from the loop's progress counter whether the loop is healthy enough to feed the watchdog."""

    def __init__(self, loop: _Loop, period_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.loop = loop
        self.period_s = period_s
        self.clock = clock
        self.last_progress = loop.progress
        self.last_t = clock()
        self.reason = ""

    def check(self) -> bool:
        now, progress = self.clock(), self.loop.progress
        done, elapsed = progress - self.last_progress, now - self.last_t
        self.last_progress, self.last_t = progress, now
        if not self.loop.alive or self.loop.error is not None:
            self.reason = f"control loop stopped: {self.loop.error!r}"
            return False
        expected = elapsed / self.period_s
        if done <= 0 or done < MIN_PROGRESS_RATIO * expected:
            self.reason = f"control loop stalled: {done} cycles in {elapsed * 1e3:.0f} ms"
            return False
        self.reason = ""
        return True


def serve(daemon: Service, close: Callable[[], None], stop: threading.Event, *, period_s: float,
          notifier: Notifier | None = None, seconds: float = 0.0, status_every_s: float = 1.0) -> int:
    """Run an already started daemon as a service until ``stop`` is set (or ``seconds`` pass).

    Returns the process exit code: 0 after a requested stop, 1 when the control loop died (systemd
    restarts the service). ``close`` always runs: safe-state frames, then the bus closes.
    """
    nt = notifier or Notifier()
    t0 = time.monotonic()
    end = t0 + seconds if seconds > 0 else None
    tick = 0.1 if nt.watchdog_s is None else max(0.01, min(0.1, nt.watchdog_s / 4))
    watch = ProgressWatch(daemon.loop, period_s)
    ready = False
    was_healthy = True
    code = 0
    last_status = -1e9
    try:
        nt.status("starting: waiting for frames from every node")
        while not stop.wait(tick):
            now = time.monotonic()
            healthy = watch.check()
            if not healthy and not daemon.loop.alive:
                log.error("%s; stopping the service", watch.reason)
                nt.status(f"failed: {watch.reason}")
                code = 1
                break
            if healthy and nt.watchdog_s is not None:
                nt.watchdog()
            if healthy != was_healthy:  # log transitions, not every tick
                if healthy:
                    log.info("control loop keeps its period again")
                else:
                    log.warning("watchdog not fed: %s", watch.reason)
                was_healthy = healthy
            try:  # status text is informative only: a failure here must not end the service
                if not ready and daemon.sources_fresh():
                    text = f"ready: {daemon.status_line()}"
                    ready = True
                    nt.ready(text)
                    log.info("ready after %.2f s: fresh frames from every node", now - t0)
                if now - last_status >= status_every_s:
                    last_status = now
                    if ready:
                        nt.status(daemon.status_line())
                    else:
                        nt.status("starting: waiting for " + ", ".join(daemon.missing_sources()))
            except Exception as exc:
                log.warning("status for systemd failed: %r", exc)
            if end is not None and now >= end:
                break
    finally:
        nt.stopping("stopping: safe state, then closing the bus")
        close()
        nt.close()
    return code
