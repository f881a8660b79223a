"""Control-loop timing with the control socket quiet, then flooded by other processes.

    .venv/bin/python bench/ipc_flood.py [--seconds 5] [--clients 4]

Runs the daemon and the virtual press on wall-clock threads (ipc.testing.SocketBench, realtime=True) and
prints, as JSON, the loop's cycle rate, lost cycles and lateness percentiles over a quiet window and over
a window in which ``--clients`` separate processes send requests (status, garbage, deep JSON, param list)
as fast as the server lets them. What the server serves in that window is printed too. On a shared or
loaded machine the quiet figures themselves move; compare the two windows of one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pchps_daemon.ipc.testing import FLOOD_PAYLOADS, SocketBench, start_flooders  # noqa: E402


def window(sb: SocketBench, seconds: float) -> dict[str, Any]:
    st = sb.daemon.loop.stats
    c0, l0, n0, t0 = st.cycles, st.lost_cycles, st.n, time.monotonic()
    r0 = sb.server.stats["requests"]
    time.sleep(seconds)
    dt = time.monotonic() - t0
    k = min(st.n - n0, len(st.lateness_ns))
    idx = (np.arange(st.n - k, st.n)) % len(st.lateness_ns)
    late = st.lateness_ns[idx] / 1e3
    return {"seconds": round(dt, 2), "cycles_per_s": round((st.cycles - c0) / dt, 1),
            "lost_per_s": round((st.lost_cycles - l0) / dt, 1),
            "lateness_us": {f"p{q:g}": round(float(np.percentile(late, q)), 1) for q in (50, 99, 99.9)},
            "requests_served_per_s": round((sb.server.stats["requests"] - r0) / dt, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--clients", type=int, default=4)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d, SocketBench(d, realtime=True) as sb:
        time.sleep(1.0)
        quiet = window(sb, a.seconds)
        procs = start_flooders(sb.socket_path, [FLOOD_PAYLOADS[i % 4] for i in range(a.clients)], a.seconds + 1.5)
        time.sleep(0.5)
        loud = window(sb, a.seconds)
        replies = [int(p.communicate(timeout=30)[0] or 0) for p in procs]
        after = window(sb, a.seconds)
    print(json.dumps({"quiet": quiet, "flooded": loud, "quiet_after": after, "flood_clients": a.clients,
                      "reply_bytes_read_by_flooders": replies}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
