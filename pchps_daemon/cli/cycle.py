"""``pchps cycle start [--condition N] [--wait]`` / ``pchps cycle return [--wait]`` / ``pchps cycle stop``."""

from __future__ import annotations

import argparse
import time

from .common import add_socket, connect, emit

NAME = "cycle"
HELP = ("start a press cycle (this client owns motion until it ends), return the slide to the top after a "
        "stroke was cut short, or stop")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=("start", "return", "stop"))
    p.add_argument("--condition", type=int, choices=(0, 1, 2, 3, 4), default=None,
                   help="start: paper Table 1 condition for slow-down, 0 = custom (default: the config's)")
    p.add_argument("--wait", action="store_true",
                   help="start, return: wait until the motion is over; exit 1 on a fault or an early stop")
    p.add_argument("--timeout", type=float, default=120.0, help="--wait: give up after this many seconds")
    add_socket(p)


def execute(args: argparse.Namespace) -> int:
    with connect(args) as c:
        if args.action == "stop":
            r = c.call("cycle.stop")
            emit(args, r, r["message"])
            return 0
        returning = args.action == "return"
        before = c.call("status")["cycles_done"]
        if returning:
            r = c.call("cycle.return")
        else:
            r = c.call("cycle.start", {"condition": args.condition} if args.condition is not None else None)
        if not args.wait:
            emit(args, r, r["message"])
            return 0
        deadline = time.monotonic() + args.timeout
        while True:
            time.sleep(0.1)
            s = c.call("status")
            if s["latched_faults"]:
                f = s["active_fault"] or s["latched_faults"][0]
                emit(args, {"message": "cycle ended on a fault", "status": s},
                     f"cycle ended on a fault: {f['name']}: {f['message']}")
                return 1
            if returning and s["stage"] == "idle":
                done = s["position_mm"] <= s["top_mm"] + 0.5
                emit(args, {"message": "returned" if done else "return stopped", "status": s},
                     f"slide at {s['position_mm']:.3f} mm" + ("" if done else ": the return stopped short"))
                return 0 if done else 1
            if s["cycles_done"] > before and s["stage"] == "idle":
                emit(args, {"message": "cycle done", "status": s},
                     f"cycle done: {s['cycles_done']} cycles, slide at {s['position_mm']:.3f} mm")
                return 0
            if s["stage"] == "idle":
                emit(args, {"message": "cycle stopped", "status": s}, "cycle stopped before its end")
                return 1
            if time.monotonic() > deadline:
                emit(args, {"message": "timeout", "status": s}, f"still in {s['stage']} after {args.timeout:g} s")
                return 1
