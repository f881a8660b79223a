"""``pchps check config FILE`` / ``pchps check dbc``: offline validation, the daemon's own errors."""

from __future__ import annotations

import argparse

from .. import config as config_mod
from ..settings import DaemonConfig
from ..virtual_press.settings import VirtualPressConfig

NAME = "check"
HELP = "validate a config file or the DBC offline, with the same errors the daemon gives"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=("config", "plant", "dbc"), help="config: daemon YAML; plant: virtual-press "
                   "YAML; dbc: the bus contract")
    p.add_argument("file", nargs="?", help="file to check (dbc: default the packaged dbc/pchps.dbc)")


def execute(args: argparse.Namespace) -> int:
    if args.what == "dbc":
        from ..canbus.codec import Codec

        codec = Codec(args.file) if args.file else Codec()
        print(f"dbc ok: {len(codec.frame_ids)} frames")
        return 0
    if not args.file:
        print(f"pchps check {args.what}: a FILE is required")
        return 2
    cls = DaemonConfig if args.what == "config" else VirtualPressConfig
    config_mod.load(cls, args.file)  # raises ConfigError with file, key, value, allowed
    print(f"{args.file}: ok")
    return 0
