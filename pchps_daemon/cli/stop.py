"""``pchps stop``: controlled stop now (pump ramps to zero, valves off). Anyone may stop."""

from __future__ import annotations

import argparse

from .common import add_socket, connect, emit

NAME = "stop"
HELP = "controlled stop now: pump ramps to zero, then every valve off (any client may stop)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_socket(p)


def execute(args: argparse.Namespace) -> int:
    with connect(args) as c:
        r = c.call("stop")
    emit(args, r, r["message"])
    return 0
