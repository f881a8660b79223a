"""Print the fault table with measured figures: detection time, time to the safe state, slide stop distance.

Runs every case of ``tests/faults/test_fault_table.py`` on the pure-core rig (truth plant, lockstep,
deterministic) and prints, per case: the fault, its reaction floor, the time bound the test asserts, the
detection time measured from the injection, the time from detection to the safe command, the slide speed at
injection and how far the true slide travelled from detection to rest.

    .venv/bin/python bench/fault_table.py [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pchps_daemon.core.faults import FLOOR
from tests.faults.rig import Rig, ready_rig
from tests.faults.test_fault_table import CASES, _rig_for


def measure() -> list[dict[str, object]]:
    base = ready_rig()
    snaps: dict[object, Rig] = {}
    out: list[dict[str, object]] = []
    for c in CASES:
        r = _rig_for(c, base, snaps)  # type: ignore[arg-type]
        v0 = r.plant.v
        c.inject(r)
        took = r.run_until(lambda x, c=c: x.latched(c.code), c.bound_s + 1.0)
        y_det = r.plant.y
        safe = 0.0 if r.sent.is_safe else r.run_until(lambda x: x.sent.is_safe, 1.0)
        r.run(0.6)
        out.append({"case": c.name, "fault": c.code.name.lower(), "reaction": FLOOR[c.code].name.lower(),
                    "bound_ms": round(c.bound_s * 1e3, 1),
                    "detected_ms": None if took is None else round(took * 1e3, 1),
                    "to_safe_ms": None if safe is None else round(safe * 1e3, 1),
                    "speed_mm_s": round(v0 * 1e3, 1), "stop_mm": round((r.plant.y - y_det) * 1e3, 2)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON document instead of the table")
    rows = measure()
    if ap.parse_args().json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{'case':28s} {'fault':22s} {'reaction':16s} {'bound ms':>9s} {'found ms':>9s} {'->safe ms':>9s} "
          f"{'v mm/s':>8s} {'stop mm':>8s}")
    for w in rows:
        print(f"{w['case']:28s} {w['fault']:22s} {w['reaction']:16s} {w['bound_ms']:9.1f} {w['detected_ms']!s:>9s} "
              f"{w['to_safe_ms']!s:>9s} {w['speed_mm_s']:8.1f} {w['stop_mm']:8.2f}")


if __name__ == "__main__":
    main()
