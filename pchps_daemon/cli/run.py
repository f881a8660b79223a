"""``pchps run``: the daemon in the foreground (what systemd starts), with its control socket.

Start-up order: config (+ the parameter state file over it), bus and loop, then the control socket;
shutdown in reverse: socket closed first (no new requests), then safe frames and the bus.
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from typing import Any

from .. import config as config_mod
from ..settings import DaemonConfig

NAME = "run"
HELP = "run the daemon in the foreground"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="daemon YAML (default: built-in defaults)")
    p.add_argument("--simulate", nargs="?", const="process", choices=("process", "inprocess"),
                   help="run against the virtual press, no CAN needed: 'process' (default) starts it as a child "
                        "process linked by a socketpair CAN bus; 'inprocess' hosts it in this process on "
                        "python-can's virtual bus (one interpreter: on a busy machine both share the GIL)")
    p.add_argument("--plant", help="virtual-press YAML for --simulate")
    p.add_argument("--interface", choices=("socketcan", "virtual"), help="override bus.interface")
    p.add_argument("--channel", help="override bus.channel")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0 = until SIGTERM)")
    p.add_argument("--socket", metavar="PATH", help="control socket (default: socket.path of the config, "
                   "/run/pchps/pchps.sock)")
    p.add_argument("--state", metavar="PATH", help="parameter state file (default: socket.state_file of the "
                   "config); '' = do not keep parameter changes")
    p.add_argument("--no-socket", action="store_true", help="run without the control socket")


def execute(args: argparse.Namespace) -> int:
    import dataclasses

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from ..ipc.params import load_config

    cfg, _, overlay, state_file = load_config(args.config, args.state)
    if args.socket:
        cfg = dataclasses.replace(cfg, socket=dataclasses.replace(cfg.socket, path=args.socket))
    if args.interface or args.channel:
        cfg = dataclasses.replace(cfg, bus=dataclasses.replace(
            cfg.bus, interface=args.interface or cfg.bus.interface, channel=args.channel or cfg.bus.channel))
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if args.simulate == "inprocess":
        from ..runtime.simulated import SimulatedBench
        from ..virtual_press.settings import VirtualPressConfig

        vp = config_mod.load(VirtualPressConfig, args.plant) if args.plant else VirtualPressConfig()
        bench = SimulatedBench(cfg, vp, realtime=True)  # a foreground daemon runs on the wall clock
        bench.__enter__()
        daemon = bench.daemon
        closer = bench.close
    elif args.simulate == "process":
        from ..canbus.codec import Codec
        from ..canbus.link import FEEDBACK_SOURCES
        from ..runtime.daemon import Daemon
        from ..runtime.press_process import PressProcess
        from ..virtual_press.settings import VirtualPressConfig

        if args.plant:
            config_mod.load(VirtualPressConfig, args.plant)  # refuse a bad file here, with its one-line error
        codec = Codec()
        press = PressProcess(args.plant, [codec.frame_ids[n] for n in FEEDBACK_SOURCES],
                             priority=cfg.loop.realtime_priority)
        if not press.wait_started(30.0):
            press.close()
            raise RuntimeError("the virtual press process sent nothing within 30 s")
        sim_cfg = dataclasses.replace(cfg, bus=dataclasses.replace(cfg.bus, interface="virtual",
                                                                   channel="socketpair"))
        daemon = Daemon(sim_cfg, bus=press.bus, codec=codec)
        daemon.start()

        def closer() -> None:
            daemon.close()
            press.close()
    else:
        from ..runtime.daemon import Daemon

        daemon = Daemon(cfg)
        daemon.start()
        closer = daemon.close
    log = logging.getLogger("pchps")
    server = None
    if not args.no_socket:
        try:
            server = _start_socket(daemon, cfg, overlay, state_file)
        except BaseException:
            closer()
            raise
        daemon_close = closer

        def closer() -> None:
            server.close()
            daemon_close()

    log.info("daemon running: %s %s, period %.3f ms", cfg.bus.interface, cfg.bus.channel, cfg.loop.period_s * 1e3)
    from ..runtime.notify import serve

    # systemd Type=notify lifecycle (READY after fresh frames, WATCHDOG from loop progress, STOPPING, then
    # safe frames and bus close); a no-op for systemd when NOTIFY_SOCKET is unset.
    code = serve(daemon, closer, stop, period_s=cfg.loop.period_s, seconds=args.seconds)
    log.info("stopped: %s", daemon.status_line())
    return code


def _start_socket(daemon: Any, cfg: DaemonConfig, overlay: dict[str, Any], state_file: str) -> Any:
    import dataclasses

    from ..ipc.audit import AuditLog
    from ..ipc.params import ParamStore
    from ..ipc.server import ControlServer
    from ..ipc.service import Service

    sc = cfg.socket
    shown = dataclasses.replace(cfg, bus=daemon.cfg.bus)  # param list shows the bus actually opened
    service = Service(daemon, ParamStore(shown, overlay, state_file), AuditLog(sc.audit_file))
    server = ControlServer(service, sc.path, group=sc.group, max_clients=sc.max_clients,
                           max_rate_hz=sc.max_request_rate_hz)
    server.start()
    return server
