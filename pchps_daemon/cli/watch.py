"""``pchps watch``: ``pchps status``, live, redrawn in place about ten times a second until Ctrl-C."""

from __future__ import annotations

import argparse
import json
import sys
import time

from .common import add_socket, connect, format_status

NAME = "watch"
HELP = "show the status live, redrawn about 10 times a second, until Ctrl-C"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_socket(p)
    p.add_argument("--interval", type=float, default=0.1, help="seconds between updates (default 0.1)")
    p.add_argument("--count", type=int, default=0, help="stop after this many updates (0 = until Ctrl-C)")


def execute(args: argparse.Namespace) -> int:
    if not 0.02 <= args.interval <= 60:
        print(f"pchps watch: --interval {args.interval:g} is not allowed; expected 0.02..60 s", file=sys.stderr)
        return 2
    tty = sys.stdout.isatty() and not args.json
    n = 0
    try:
        with connect(args) as c:
            nxt = time.monotonic()
            while args.count <= 0 or n < args.count:
                s = c.call("status")
                n += 1
                if args.json:
                    print(json.dumps(s, separators=(",", ":")))  # one object per line
                elif tty:
                    sys.stdout.write("\x1b[H\x1b[J" + format_status(s) + "\n(Ctrl-C to quit)\n")
                else:
                    print(format_status(s) + "\n")
                sys.stdout.flush()
                nxt += args.interval
                delay = nxt - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    nxt = time.monotonic()
    except KeyboardInterrupt:
        pass
    return 0
