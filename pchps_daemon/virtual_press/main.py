"""``pchps-virtual-press``: the emulated press as its own process, paced in real time (or unpaced).

    pchps-virtual-press --config config/virtual-press.yaml --interface socketcan --channel vcan0
    pchps-virtual-press --fault "position_freeze at_s=5 duration_s=0.5" --fault "estop at_s=8"
    pchps-virtual-press --control-socket /run/pchps/vp.sock          # switch faults at runtime:
    pchps-virtual-press --send /run/pchps/vp.sock "inject valve_stuck solenoid=4 state=open"
    pchps-virtual-press --send /run/pchps/vp.sock "clear valve_stuck"    # or "clear", "list"
    pchps-virtual-press --list-faults                                # every fault switch, its parameters

The control socket is an AF_UNIX datagram socket: one command per datagram (``inject TEXT``, ``clear
[NAME [key=value ...]]``, ``list``), one reply per command (``ok ...`` or ``error: ...``) to the sender's
address. Commands are validated on the socket thread and applied by the press thread at its next period.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import json
import logging
import os
import signal
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from typing import Any

from .. import config as config_mod
from ..canbus.bus import open_bus
from ..canbus.codec import Codec
from ..core.params import describe
from ..errors import PchpsError
from ..runtime.scheduler import PeriodicThread
from .emulator import VirtualPress
from .faults import FaultError, FaultInjection, describe_faults, faults_markdown
from .settings import VirtualPressConfig

log = logging.getLogger("pchps.virtual_press")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pchps-virtual-press",
                                description="Emulated pump-controlled press (servo drive, transducers, valves, "
                                            "hydraulics) on a CAN bus.")
    p.add_argument("--config", help="virtual-press YAML (default: built-in defaults)")
    p.add_argument("--interface", choices=("socketcan", "virtual"), help="override bus.interface")
    p.add_argument("--channel", help="override bus.channel")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0 = until SIGTERM)")
    p.add_argument("--unpaced", action="store_true",
                   help="run periods back to back as fast as possible (offline evaluation; needs --seconds)")
    p.add_argument("--fault", action="append", default=[], metavar="TEXT",
                   help="inject a fault, 'NAME [key=value ...]' with optional at_s/at_y_m/duration_s "
                        "(repeatable; added to the config's faults)")
    p.add_argument("--control-socket", metavar="PATH", help="AF_UNIX datagram socket for runtime fault commands")
    p.add_argument("--send", nargs=2, metavar=("PATH", "COMMAND"),
                   help="client: send one command to a running press's control socket, print the reply")
    p.add_argument("--list-faults", action="store_true", help="print every fault switch (JSON) and exit")
    p.add_argument("--list-params", action="store_true",
                   help="print every virtual-press parameter (unit, default, range, source, doc) and exit")
    p.add_argument("--markdown", action="store_true", help="with --list-faults/--list-params: a Markdown table")
    return p


class ControlServer:
    """Runtime fault commands over an AF_UNIX datagram socket (validated here, applied on the press thread)."""

    def __init__(self, path: str, press: VirtualPress) -> None:
        self.path = path
        self.press = press
        self.pending: collections.deque[tuple[str, Any]] = collections.deque()
        self.status: dict[str, list[str]] = {"active": [], "armed": []}
        self._n_log = 0
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.2)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pchps-vp-control", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)

    def handle(self, text: str) -> str:
        """Validate one command; queue it for the press thread. Returns the reply."""
        verb, _, rest = text.strip().partition(" ")
        try:
            if verb == "inject":
                inj = FaultInjection.parse(rest)
                self.pending.append(("inject", inj))
                return f"ok {inj}"
            if verb == "clear":
                words = rest.split()
                name = words[0] if words else None
                target: dict[str, str] = {}
                for kv in words[1:]:
                    key, sep, val = kv.partition("=")
                    if not sep:
                        return f"error: {kv!r} is not key=value"
                    target[key] = val
                self.pending.append(("clear", (name, target)))
                return "ok clear " + (rest or "all")
            if verb == "list":
                return "ok " + json.dumps(self.status)
        except (FaultError, ValueError) as exc:
            return f"error: {exc}"
        return f"error: unknown command {verb!r}; expected inject TEXT, clear [NAME [key=value ...]], list"

    def apply_pending(self) -> None:
        """On the press thread, before its period."""
        changed = False
        while self.pending:
            kind, arg = self.pending.popleft()
            changed = True
            if kind == "inject":
                self.press.schedule(arg)
            else:
                name, target = arg
                self.press.clear(name, **target)
        if changed:
            self._refresh()

    def after_step(self) -> None:
        """On the press thread, after its period: publish what is active when that changed."""
        if len(self.press.fault_log) != self._n_log:
            self._refresh()

    def _refresh(self) -> None:
        self._n_log = len(self.press.fault_log)
        self.status = {"active": [str(i) for i in self.press.active_injections],
                       "armed": [str(i) for i in self.press.armed_injections]}

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            reply = self.handle(data.decode("utf-8", "replace"))
            log.info("control: %s -> %s", data.decode("utf-8", "replace").strip(), reply)
            if addr:
                with contextlib.suppress(OSError):
                    self.sock.sendto(reply.encode(), addr)


def send_command(path: str, command: str, timeout: float = 2.0) -> str:
    """Client side of :class:`ControlServer`: one command, one reply."""
    with tempfile.TemporaryDirectory() as d:
        me = os.path.join(d, "client.sock")
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
            s.bind(me)
            s.settimeout(timeout)
            s.sendto(command.encode(), path)
            return s.recv(65536).decode()


def params_markdown(rows: list[dict[str, Any]]) -> str:
    """Parameter rows (core.params.describe) as a Markdown table."""
    out = ["| parameter | default | unit | range | source | meaning |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["choices"]:
            rng = " / ".join(str(c) for c in r["choices"])
        elif r["lo"] is None and r["hi"] is None:
            rng = "-"
        else:
            lo = "-inf" if r["lo"] is None else f"{r['lo']:g}"
            hi = "inf" if r["hi"] is None else f"{r['hi']:g}"
            rng = ("(" if r["lo_open"] else "[") + f"{lo}, {hi}]"
        d = r["default"]
        dv = f"{d:.6g}" if isinstance(d, float) else ("`[]`" if d == () else str(d))
        out.append(f"| `{r['name']}` | {dv} | {r['unit']} | {rng} | {r['source']} | {r['doc']} |")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.list_faults:
        print(faults_markdown() if args.markdown else json.dumps(describe_faults(), indent=2))
        return 0
    if args.list_params:
        rows = describe(VirtualPressConfig)
        print(params_markdown(rows) if args.markdown else json.dumps(rows, indent=2, default=str))
        return 0
    if args.send:
        try:
            reply = send_command(args.send[0], args.send[1])
        except OSError as exc:
            print(f"pchps-virtual-press: cannot reach {args.send[0]}: {exc}", file=sys.stderr)
            return 2
        print(reply)
        return 0 if reply.startswith("ok") else 1
    if args.unpaced and not args.seconds:
        print("pchps-virtual-press: --unpaced needs --seconds", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        cfg = config_mod.load(VirtualPressConfig, args.config) if args.config else VirtualPressConfig()
        if args.interface or args.channel:
            cfg = dataclasses.replace(cfg, bus=dataclasses.replace(
                cfg.bus, interface=args.interface or cfg.bus.interface, channel=args.channel or cfg.bus.channel))
        if args.fault:
            cfg = dataclasses.replace(cfg, faults=(*cfg.faults, *args.fault))  # validated by __post_init__
        codec = Codec()
        ids = [codec.frame_ids["ServoCommand"], codec.frame_ids["ValveCommand"]]
        bus = open_bus(cfg.bus.interface, cfg.bus.channel, receive_ids=ids)
    except (PchpsError, ValueError) as exc:
        print(f"pchps-virtual-press: {exc}", file=sys.stderr)
        return 2
    press = VirtualPress(cfg, bus, codec)
    server: ControlServer | None = None
    if args.control_socket:
        try:
            server = ControlServer(args.control_socket, press)
        except OSError as exc:
            print(f"pchps-virtual-press: control socket {args.control_socket}: {exc}", file=sys.stderr)
            bus.shutdown()
            return 2
        server.start()

    def body(t: float) -> None:
        if server is not None:
            server.apply_pending()
        press.step(t)
        if server is not None:
            server.after_step()

    for inj in press.armed_injections:
        log.info("fault armed: %s", inj)
    if args.unpaced:
        try:
            n = round(args.seconds / cfg.period_s)
            w0 = time.perf_counter()
            for k in range(n):
                body(k * cfg.period_s)
            wall = time.perf_counter() - w0
            log.info("unpaced: %.3f s simulated in %.3f s wall (real-time factor %.1f)", n * cfg.period_s, wall,
                     n * cfg.period_s / wall)
        finally:
            if server is not None:
                server.close()
            bus.shutdown()
        return 0
    loop = PeriodicThread("pchps-virtual-press", cfg.period_s, body)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    loop.start()
    log.info("virtual press on %s %s, period %.3f ms", cfg.bus.interface, cfg.bus.channel, cfg.period_s * 1e3)
    n_log = 0
    try:
        while not stop.wait(0.2):
            if not loop.alive:
                log.error("virtual press loop died: %r", loop.error)
                return 1
            for t_f, what, text in press.fault_log[n_log:]:
                log.info("fault %s at %.3f s: %s", what, t_f, text)
            n_log = len(press.fault_log)
            if args.seconds and press.cycle * cfg.period_s >= args.seconds:
                break
    finally:
        loop.stop()
        if server is not None:
            server.close()
        bus.shutdown()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
