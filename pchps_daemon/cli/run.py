"""``pchps run``: the daemon in the foreground (what systemd starts)."""

from __future__ import annotations

import argparse
import logging
import signal
import threading

from .. import config as config_mod
from ..settings import DaemonConfig

NAME = "run"
HELP = "run the daemon in the foreground"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="daemon YAML (default: built-in defaults)")
    p.add_argument("--simulate", action="store_true",
                   help="host the virtual press in this process on the in-process virtual CAN bus")
    p.add_argument("--plant", help="virtual-press YAML for --simulate")
    p.add_argument("--interface", choices=("socketcan", "virtual"), help="override bus.interface")
    p.add_argument("--channel", help="override bus.channel")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0 = until SIGTERM)")


def execute(args: argparse.Namespace) -> int:
    import dataclasses

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    cfg = config_mod.load(DaemonConfig, args.config) if args.config else DaemonConfig()
    if args.interface or args.channel:
        cfg = dataclasses.replace(cfg, bus=dataclasses.replace(
            cfg.bus, interface=args.interface or cfg.bus.interface, channel=args.channel or cfg.bus.channel))
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if args.simulate:
        from ..runtime.simulated import SimulatedBench
        from ..virtual_press.settings import VirtualPressConfig

        vp = config_mod.load(VirtualPressConfig, args.plant) if args.plant else VirtualPressConfig()
        bench = SimulatedBench(cfg, vp)
        bench.__enter__()
        daemon = bench.daemon
        closer = bench.close
    else:
        from ..runtime.daemon import Daemon

        daemon = Daemon(cfg)
        daemon.start()
        closer = daemon.close
    log = logging.getLogger("pchps")
    log.info("daemon running: %s %s, period %.3f ms", cfg.bus.interface, cfg.bus.channel, cfg.loop.period_s * 1e3)
    try:
        stop.wait(args.seconds if args.seconds > 0 else None)
    finally:
        closer()
        log.info("stopped: %s", daemon.status()["loop"])
    return 0
