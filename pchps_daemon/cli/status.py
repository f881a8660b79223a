"""``pchps status``: stage, state, position, pressures, speed command, faults, loop health."""

from __future__ import annotations

import argparse

from .common import add_socket, connect, emit, format_status

NAME = "status"
HELP = "show the daemon's stage, state, position, pressures, command, faults and loop health"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_socket(p)


def execute(args: argparse.Namespace) -> int:
    with connect(args) as c:
        s = c.call("status")
    emit(args, s, format_status(s))
    return 0
