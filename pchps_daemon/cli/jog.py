"""``pchps jog up|down [--speed MM_S] [--distance MM]``: hold-to-run.

The jog runs while this command runs: it renews the daemon's short lease every ``--renew`` seconds
(default 50 ms; the daemon's ``jog.lease_s``, default 150 ms, is how long the slide goes on without it).
Ctrl-C releases the jog (the slide ramps to a stop); if this process is killed or its connection is
lost, the daemon stops the slide on the closed connection, or at the latest when the lease runs out.
The speed is capped by the daemon's reduced jog speed; the jog stops at its distance or inside the soft
limits, whichever is nearer.
"""

from __future__ import annotations

import argparse
import sys
import time

from ..ipc.client import ClientError
from .common import add_socket, connect, emit

NAME = "jog"
HELP = "hold-to-run jog up or down while this command runs (Ctrl-C releases)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("direction", choices=("up", "down"))
    p.add_argument("--speed", type=float, metavar="MM_S", help="slide speed in mm/s (capped by jog.speed_max_m_s)")
    p.add_argument("--distance", type=float, metavar="MM", help="stop after this travel in mm (default: until "
                   "released or at the soft limit)")
    p.add_argument("--renew", type=float, default=0.05, help="lease renewal period in s (default 0.05)")
    add_socket(p)


def execute(args: argparse.Namespace) -> int:
    if not 0.005 <= args.renew <= 0.2:
        print(f"pchps jog: --renew {args.renew:g} is not allowed; expected 0.005..0.2 s", file=sys.stderr)
        return 2
    for flag, v in (("--speed", args.speed), ("--distance", args.distance)):
        if v is not None and not v > 0:
            print(f"pchps jog: {flag} {v:g} is not allowed; expected above 0", file=sys.stderr)
            return 2
    jargs: dict[str, object] = {"direction": args.direction}
    if args.speed is not None:
        jargs["speed_mm_s"] = args.speed
    if args.distance is not None:
        jargs["distance_mm"] = args.distance
    tty = sys.stdout.isatty() and not args.json
    with connect(args, timeout=2.0) as c:
        start = c.call("status")
        r = c.call("jog.start", jargs)
        renew = min(args.renew, r["lease_s"] / 3.0)  # three renewals per lease, whatever the daemon's lease
        if not args.json:
            print(r["message"] + " -- Ctrl-C to release", flush=True)
        released = False
        end_reason = ""
        nxt = time.monotonic()
        try:
            while True:
                nxt += renew
                delay = nxt - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                try:
                    rr = c.call("jog.renew")
                except ClientError as exc:
                    if exc.code != "refused":
                        raise
                    end_reason = str(exc)
                    break
                if tty:
                    sys.stdout.write(f"\r  y = {rr['y_mm']:9.3f} mm ")
                    sys.stdout.flush()
        except KeyboardInterrupt:
            released = True
            c.call("jog.stop")
            end_reason = "released (Ctrl-C)"
        if tty:
            sys.stdout.write("\n")
        s = c.call("status")
        deadline = time.monotonic() + 2.0
        while s["stage"] != "idle" and time.monotonic() < deadline:
            time.sleep(0.02)
            s = c.call("status")
    faults = s["latched_faults"]
    out = {"start_mm": start["position_mm"], "end_mm": s["position_mm"],
           "travel_mm": round(s["position_mm"] - start["position_mm"], 4), "ended": end_reason,
           "released": released, "faults": faults, "stage": s["stage"]}
    text = (f"jog {args.direction} ended: {end_reason}; slide at {s['position_mm']:.3f} mm "
            f"(moved {out['travel_mm']:+.3f} mm)")
    if faults:
        text += "; faults: " + "; ".join(f"{f['name']}: {f['message']}" for f in faults)
    emit(args, out, text)
    return 1 if faults else 0
