"""The virtual press as a child process, wired to the daemon by a socketpair CAN bus.

Why a process: in one interpreter the press's plant integration and the daemon's control cycle take turns
on the GIL, so on a busy machine both miss deadlines and the daemon (rightly) latches "frames lost". A
child process has its own interpreter and, on a two-core machine, its own core. The daemon is unchanged:
it is handed the parent's end of the socketpair as its bus (``Daemon(cfg, bus=...)``).

``python -m pchps_daemon.runtime.press_process --fd N [--config FILE]`` is the child's entry point; it
runs until the parent's end closes, so a killed daemon never leaves an orphaned press behind.
"""

from __future__ import annotations

import argparse
import gc
import select
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Sequence

from ..canbus.codec import Codec
from ..canbus.socketpair import SocketPairBus


class PressProcess:
    """Start the child; ``bus`` is the daemon's end of the link."""

    def __init__(self, plant_config: str | None = None, receive_ids: Sequence[int] | None = None,
                 priority: int = 0) -> None:
        a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        argv = [sys.executable, "-m", "pchps_daemon.runtime.press_process", "--fd", str(b.fileno()),
                "--priority", str(priority)]
        if plant_config:
            argv += ["--config", plant_config]
        self.child = subprocess.Popen(argv, pass_fds=(b.fileno(),))
        b.close()
        self._sock = a
        self.bus = SocketPairBus(a, receive_ids)

    def wait_started(self, timeout: float = 20.0) -> bool:
        """True once the press has sent its first frame (the child has imported and started)."""
        return bool(select.select([self._sock], [], [], timeout)[0])

    def close(self, timeout: float = 5.0) -> None:
        self.bus.shutdown()  # the child sees its peer gone and stops
        try:
            self.child.wait(timeout)
        except subprocess.TimeoutExpired:
            self.child.kill()
            self.child.wait(timeout)


def _serve(fd: int, config: str | None, priority: int = 0) -> int:
    from .. import config as config_mod
    from ..virtual_press.emulator import VirtualPress
    from ..virtual_press.settings import VirtualPressConfig
    from .scheduler import PeriodicThread

    cfg = config_mod.load(VirtualPressConfig, config) if config else VirtualPressConfig()
    codec = Codec()
    bus = SocketPairBus(socket.socket(fileno=fd),
                        [codec.frame_ids["ServoCommand"], codec.frame_ids["ValveCommand"]])
    press = VirtualPress(cfg, bus, codec)
    # the press's node thread gets the daemon loop's SCHED_FIFO priority when that is allowed: a stalled
    # "transducer" would otherwise trip the daemon's frame timeouts on a machine the daemon itself keeps up on
    loop = PeriodicThread("pchps-virtual-press", cfg.period_s, press.step, fifo_priority=priority)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the daemon, which then closes the link
    gc.collect()
    gc.freeze()
    loop.start()
    try:
        while not stop.wait(0.05) and loop.alive and not bus.peer_closed:
            pass
    finally:
        loop.stop()
        bus.shutdown()
    return 0 if loop.error is None else 1


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="virtual press child process on a socketpair CAN bus")
    p.add_argument("--fd", type=int, required=True, help="inherited socket (one CAN frame per datagram)")
    p.add_argument("--config", help="virtual-press YAML")
    p.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority of the node thread; 0 = normal")
    a = p.parse_args(argv)
    return _serve(a.fd, a.config, a.priority)


if __name__ == "__main__":
    sys.exit(main())
