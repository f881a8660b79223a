"""What the client commands share: ``--socket``, ``--json``, connecting, printing status."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..ipc.client import Client
from ..settings import SocketSettings

DEFAULT_SOCKET = SocketSettings().path


def add_socket(p: argparse.ArgumentParser, json_flag: bool = True) -> None:
    p.add_argument("--socket", metavar="PATH", default=DEFAULT_SOCKET,
                   help=f"the daemon's control socket (default {DEFAULT_SOCKET})")
    if json_flag:
        p.add_argument("--json", action="store_true", help="print JSON (for scripts)")


def connect(args: argparse.Namespace, timeout: float = 5.0) -> Client:
    return Client(args.socket, timeout=timeout)


def emit(args: argparse.Namespace, obj: Any, text: str) -> None:
    if getattr(args, "json", False):
        print(json.dumps(obj, indent=2))
    else:
        print(text)
    sys.stdout.flush()


def _num(v: Any, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def format_status(s: dict[str, Any]) -> str:
    loop = s.get("loop") or {}
    late = loop.get("lateness_us") or {}
    act = s.get("active_fault")
    latched = s.get("latched_faults") or []
    own = s.get("owner")
    lines = [
        f"stage     {s.get('stage', '?'):<12} state {s.get('state', '?'):<9} drive {s.get('drive_state', '?')}",
        f"position  {_num(s.get('position_mm'), '10.3f')} mm  speed command {_num(s.get('speed_command_rpm'), '8.1f')}"
        " rpm",
        f"pressure  p1 {_num(s.get('p1_mpa'), '7.3f')} MPa   p2 {_num(s.get('p2_mpa'), '7.3f')} MPa",
        "fault     " + (f"{act['name']} ({act['level']}): {act['message']}" if act else "none"),
    ]
    if len(latched) > 1 or (latched and not act):
        lines.append("latched   " + ", ".join(f["name"] for f in latched))
    lines.append(f"loop      {loop.get('cycles', '?')} cycles, lost {loop.get('lost_cycles', '?')}, overruns "
                 f"{loop.get('overruns', '?')}, lateness p50 {late.get('p50', '?')} us p99 {late.get('p99', '?')} us")
    lat = loop.get("latency_us") or {}
    comp = loop.get("compute_us") or {}
    cycles, by_frame = loop.get("cycles"), loop.get("frame_triggered")
    wake = str(loop.get("cpu_wakeup_latency") or "")
    extra = [f"compute p99 {comp['p99']} us" if comp.get("p99") is not None else "",
             f"frame->command p99 {lat['p99']} us" if lat.get("p99") is not None else "",
             f"{100 * by_frame / cycles:.0f} % started by the frame" if cycles and by_frame is not None else "",
             f"cpu {loop['cpu_percent']} %" if loop.get("cpu_percent") is not None else "",
             str(loop.get("scheduling") or ""),
             "" if str(loop.get("cpu") or "not pinned") in ("not pinned", "not started") else str(loop["cpu"]),
             f"cpu wake-up latency {wake}" if wake and not wake.startswith("held") else ""]
    if any(extra):
        lines.append("          " + ", ".join(e for e in extra if e))
    lines.append(f"cycles    {s.get('cycles_done', 0)} done, frames rejected {s.get('frames_rejected', 0)}"
                 + (f", owner uid {own['uid']}/pid {own['pid']} ({own['kind']})" if own else ""))
    if s.get("pending_params"):
        lines.append("params    changes pending: they apply at standstill")
    return "\n".join(lines)
