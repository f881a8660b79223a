"""``pchps-virtual-press``: the emulated press as its own process, paced in real time."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
import threading
from collections.abc import Sequence

from .. import config as config_mod
from ..canbus.bus import open_bus
from ..canbus.codec import Codec
from ..errors import PchpsError
from ..runtime.scheduler import PeriodicThread
from .emulator import VirtualPress
from .settings import VirtualPressConfig


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pchps-virtual-press",
                                description="Emulated pump-controlled press (servo drive, transducers, valves, "
                                            "hydraulics) on a CAN bus.")
    p.add_argument("--config", help="virtual-press YAML (default: built-in defaults)")
    p.add_argument("--interface", choices=("socketcan", "virtual"), help="override bus.interface")
    p.add_argument("--channel", help="override bus.channel")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0 = until SIGTERM)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    log = logging.getLogger("pchps.virtual_press")
    try:
        cfg = config_mod.load(VirtualPressConfig, args.config) if args.config else VirtualPressConfig()
        if args.interface or args.channel:
            cfg = dataclasses.replace(cfg, bus=dataclasses.replace(
                cfg.bus, interface=args.interface or cfg.bus.interface, channel=args.channel or cfg.bus.channel))
        codec = Codec()
        ids = [codec.frame_ids["ServoCommand"], codec.frame_ids["ValveCommand"]]
        bus = open_bus(cfg.bus.interface, cfg.bus.channel, receive_ids=ids)
    except PchpsError as exc:
        print(f"pchps-virtual-press: {exc}", file=sys.stderr)
        return 2
    press = VirtualPress(cfg, bus, codec)
    loop = PeriodicThread("pchps-virtual-press", cfg.period_s, press.step)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    loop.start()
    log.info("virtual press on %s %s, period %.3f ms", cfg.bus.interface, cfg.bus.channel, cfg.period_s * 1e3)
    try:
        while not stop.wait(0.2):
            if not loop.alive:
                log.error("virtual press loop died: %r", loop.error)
                return 1
            if args.seconds and press.cycle * cfg.period_s >= args.seconds:
                break
    finally:
        loop.stop()
        bus.shutdown()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
