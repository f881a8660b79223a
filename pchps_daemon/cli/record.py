"""``pchps record --seconds N -o run.csv`` / ``--cycle``: the loop's telemetry rows at full rate.

Rows come from the daemon's telemetry ring (core.cycle.TELEMETRY_FIELDS, SI units; u and drive_speed in
rev/s), fetched in blocks, so recording costs the control loop nothing. ``.csv`` gets a comment line, a
header line of field names and one row per control cycle; ``.npz`` gets one array per field. Rows the
ring overwrote before they were fetched (a stalled client) are counted and reported, never invented.

``pchps record --can trace.log [--seconds N]``: the raw bus (every frame, the daemon's own included) in
the format the file name asks python-can's logger for -- candump ``.log`` (what cantools and can-utils
read), ``.asc``, ``.blf``, ``.csv`` -- taken by the daemon on a bus handle of its own (ipc.cantap).
"""

from __future__ import annotations

import argparse
import base64
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .common import add_socket, connect, emit

NAME = "record"
HELP = "record the control loop's samples at full rate for N seconds or one cycle, to CSV or .npz"


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--seconds", type=float, help="record this long")
    g.add_argument("--cycle", action="store_true", help="record until the next press cycle has ended")
    p.add_argument("--start", action="store_true", help="--cycle: start the cycle too (owns motion)")
    p.add_argument("--condition", type=int, choices=(0, 1, 2, 3, 4), help="--start: Table 1 condition")
    p.add_argument("--timeout", type=float, default=120.0, help="--cycle: give up after this many seconds")
    p.add_argument("-o", "--output", help="telemetry file to write: .csv or .npz")
    p.add_argument("--can", metavar="FILE", help="record the raw bus instead (candump .log, .asc, .blf); "
                   "for --seconds, or until Ctrl-C")
    add_socket(p)


def write_rows(path: str | Path, fields: list[str], rows: np.ndarray, note: str = "") -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix == ".npz":
        arrays: dict[str, Any] = {f: rows[:, i] for i, f in enumerate(fields)}
        np.savez_compressed(p, **arrays)
    else:
        header = (f"# pchps record{': ' + note if note else ''}; SI units (m, m/s, Pa, s), u and drive_speed "
                  "in rev/s\n" + ",".join(fields))
        np.savetxt(p, rows, delimiter=",", fmt="%.10g", header=header, comments="")
    return p


def read_rows(path: str | Path) -> tuple[list[str], np.ndarray]:
    """(fields, rows) of a recording written by :func:`write_rows`."""
    p = Path(path)
    if p.suffix == ".npz":
        with np.load(p) as z:
            fields = list(z.files)
            return fields, np.column_stack([z[f] for f in fields]) if fields else np.zeros((0, 0))
    with p.open(encoding="utf-8") as fh:
        lines = [ln for ln in fh if ln.strip() and not ln.startswith("#")]
    if not lines:
        raise ValueError(f"{p}: no header line")
    fields = lines[0].strip().split(",")
    rows = np.loadtxt(lines[1:], delimiter=",", ndmin=2) if len(lines) > 1 else np.zeros((0, len(fields)))
    return fields, rows


def _fetch(c: Any, since: int) -> tuple[np.ndarray, int, int, list[str], float]:
    r = c.call("record.fetch", {"since": since})
    fields = r["fields"]
    data = np.frombuffer(base64.b64decode(r["data"]), dtype="<f8").reshape(r["rows"], len(fields))
    return data, r["next"], r["lost"], fields, r["period_s"]


def record_can(args: argparse.Namespace) -> int:
    import can

    path = Path(args.can)
    if path.suffix not in (".log", ".asc", ".blf", ".csv", ".trc"):
        print(f"pchps record: {path}: use .log (candump), .asc, .blf, .csv or .trc", file=sys.stderr)
        return 2
    if args.seconds is not None and not 0 < args.seconds <= 3600:
        print(f"pchps record: --seconds {args.seconds:g} is not allowed; expected (0, 3600]", file=sys.stderr)
        return 2
    path.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    info: dict[str, Any] = {}
    end = time.monotonic() + args.seconds if args.seconds else None
    with connect(args) as c:
        start = c.call("can.start")
        writer = can.Logger(str(path))
        try:
            while end is None or time.monotonic() < end:
                time.sleep(0.05)
                r = c.call("can.fetch")
                for ts, cid, ext, data in r["frames"]:
                    writer.on_message_received(can.Message(timestamp=ts, arbitration_id=cid, is_extended_id=ext,
                                                           data=bytes.fromhex(data), channel=start["channel"]))
                n += len(r["frames"])
        except KeyboardInterrupt:
            pass
        finally:
            writer.stop()
            info = c.call("can.stop")
    res = {"file": str(path), "frames": n, "dropped": info.get("dropped", 0), "channel": start["channel"]}
    emit(args, res, f"{path}: {n} frames from {start['interface']} {start['channel']}"
         + (f"; {res['dropped']} dropped (client too slow)" if res["dropped"] else ""))
    return 0 if n else 1


def execute(args: argparse.Namespace) -> int:
    if args.can:
        if args.output or args.cycle:
            print("pchps record: --can records the raw bus; use it without -o / --cycle", file=sys.stderr)
            return 2
        return record_can(args)
    if not args.output or (args.seconds is None and not args.cycle):
        print("pchps record: give -o FILE and --seconds N or --cycle (or --can FILE)", file=sys.stderr)
        return 2
    out = Path(args.output)
    if out.suffix not in (".csv", ".npz"):
        print(f"pchps record: {out}: use a .csv or .npz file name", file=sys.stderr)
        return 2
    if args.seconds is not None and not 0 < args.seconds <= 3600:
        print(f"pchps record: --seconds {args.seconds:g} is not allowed; expected (0, 3600]", file=sys.stderr)
        return 2
    blocks: list[np.ndarray] = []
    lost = 0
    with connect(args, timeout=5.0) as c:
        _, nxt, _, fields, period = _fetch(c, 2**62)  # "from now on"
        want = round(args.seconds / period) if args.seconds is not None else None
        got = 0
        before = c.call("status")["cycles_done"]
        if args.cycle and args.start:
            c.call("cycle.start", {"condition": args.condition} if args.condition is not None else None)
        deadline = time.monotonic() + (args.timeout if args.cycle else args.seconds + 10.0)
        seen_motion = False
        done_reason = ""
        while True:
            time.sleep(0.1)
            data, nxt, l, fields, period = _fetch(c, nxt)
            while len(data) and (want is None or got < want):
                lost += l
                take = data if want is None else data[:want - got]
                blocks.append(take)
                got += len(take)
                if len(data) < 4000:
                    break
                data, nxt, l, fields, period = _fetch(c, nxt)
            if want is not None and got >= want:
                done_reason = f"{got} rows ({got * period:g} s)"
                break
            if args.cycle:
                s = c.call("status")
                seen_motion = seen_motion or s["stage"] != "idle"
                if s["cycles_done"] > before and s["stage"] == "idle":
                    done_reason = "cycle done"
                    break
                if seen_motion and s["stage"] == "idle":
                    done_reason = "press stopped before the cycle ended"
                    break
            if time.monotonic() > deadline:
                done_reason = "timeout"
                break
    rows = np.concatenate(blocks) if blocks else np.zeros((0, len(fields)))
    path = write_rows(out, fields, rows, done_reason)
    res = {"file": str(path), "rows": len(rows), "seconds": round(len(rows) * period, 4), "lost_rows": lost,
           "ended": done_reason}
    emit(args, res, f"{path}: {len(rows)} rows, {len(rows) * period:g} s ({done_reason})"
         + (f"; {lost} rows lost (client too slow)" if lost else ""))
    return 0 if done_reason not in ("timeout", "press stopped before the cycle ended") and len(rows) else 1
