"""``pchps reset``: clear latched faults; refused while a cause persists; never moves anything."""

from __future__ import annotations

import argparse

from .common import add_socket, connect, emit

NAME = "reset"
HELP = "clear latched faults (refused while a cause persists; never moves anything)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_socket(p)


def execute(args: argparse.Namespace) -> int:
    with connect(args) as c:
        r = c.call("reset")
    cleared = ", ".join(r.get("cleared") or []) or "none latched"
    emit(args, r, f"{r['message']} ({cleared})")
    return 0
