"""Tune the PID and PIDFF baselines on the nominal eval plant by grid search, and print the grid.

Method (documented in core/control/pid.py): the built-in ``pchps eval`` plant (virtual-press defaults,
one-quadrant pump, 500 N 0.5 Hz sine disturbance), Table 1 conditions 1-4, one stroke each; cost = mean over
the conditions of (max |tracking error| + 10 x final positioning error) in mm, i.e. the two figures the
paper reports with the final error weighted to the same scale. Every grid point is a complete run of the
same offline experiment as ``pchps eval``. Gains where the loop hits a fault or diverges score inf.

    .venv/bin/python bench/tune_baselines.py [--controller pid|pidff|all] [--jobs N] [--kp ..] [--ki ..] [--kd ..]

Pass 1 is the default grid; where its optimum sits on the grid's edge, pass 2 extends the grid that way
(the commands and results are in core/control/pid.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pchps_daemon.evaluation.experiment import CONDITIONS, cost, eval_plant, run_matrix
from pchps_daemon.settings import DaemonConfig

GRID = {
    "kp": (1e4, 2e4, 4e4, 8e4),
    "ki": (0.0, 2e4, 4e4, 1e5, 2e5),
    "kd": (0.0, 25.0, 50.0, 100.0),
}


def evaluate(name: str, kp: float, ki: float, kd: float, jobs: int | None) -> dict[str, object]:
    base = DaemonConfig()
    g = getattr(base.control, name)
    cfg = dataclasses.replace(base, control=dataclasses.replace(
        base.control, **{name: dataclasses.replace(g, kp=kp, ki=ki, kd=kd)}))
    try:
        res = run_matrix([name], CONDITIONS, eval_plant(), cfg, jobs=jobs)
        c = cost(res)
        mx = max(float(r.metrics["max_tracking_error_mm"] or 0.0) for r in res)
        fin = max(float(r.metrics["final_error_mm"] or 0.0) for r in res)
    except (RuntimeError, ValueError, FloatingPointError) as exc:
        return {"controller": name, "kp": kp, "ki": ki, "kd": kd, "cost": float("inf"), "error": str(exc)}
    return {"controller": name, "kp": kp, "ki": ki, "kd": kd, "cost": round(c, 4),
            "worst_max_tracking_error_mm": round(mx, 4), "worst_final_error_mm": round(fin, 4)}


def select(rows: list[dict[str, object]], tol: float = 0.02) -> dict[str, object]:
    """Among the gain sets within ``tol`` of the best cost, the lowest Kp, then the lowest Ki (the most
    stability margin for practically the same figures), then the lowest cost."""
    best = min(float(r["cost"]) for r in rows)  # type: ignore[arg-type]
    near = [r for r in rows if float(r["cost"]) <= best * (1.0 + tol)]  # type: ignore[arg-type]
    return min(near, key=lambda r: (float(r["kp"]), float(r["ki"]), float(r["cost"])))  # type: ignore[arg-type]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--controller", default="all", choices=("pid", "pidff", "all"))
    ap.add_argument("--jobs", type=int, default=None)
    for k, v in GRID.items():
        ap.add_argument(f"--{k}", type=float, nargs="+", default=list(v), help=f"grid of {k} (default {v})")
    a = ap.parse_args()
    grid = (a.kp, a.ki, a.kd)
    names = ("pid", "pidff") if a.controller == "all" else (a.controller,)
    best = {}
    for name in names:
        rows = [evaluate(name, kp, ki, kd, a.jobs) for kp, ki, kd in itertools.product(*grid)]
        rows.sort(key=lambda r: float(r["cost"]))  # type: ignore[arg-type]
        for r in rows:
            print(json.dumps(r), flush=True)
        best[name] = select(rows)
    print(json.dumps({"best": best}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
