"""Cost of one controller period in CPython (the 1 kHz budget), and of one offline plant period.

    .venv/bin/python bench/controller_step.py [--steps N]

Prints JSON: mean and p99 microseconds per ``step()`` for pid, pidff, airc on a recorded-like input
(Table 1 condition 4 reference, noisy measurements), and per ``Plant.step`` of the truth plant.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pchps_daemon.core.control.base import ControlInput
from pchps_daemon.core.plant import Plant, PlantInputs
from pchps_daemon.core.trajectory import SCurve, table1
from pchps_daemon.evaluation.experiment import controller_for, eval_plant
from pchps_daemon.settings import DaemonConfig


def _stats(ns: np.ndarray) -> dict[str, float]:
    us = ns / 1e3
    return {"mean_us": round(float(us.mean()), 2), "p99_us": round(float(np.percentile(us, 99)), 2)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    n = ap.parse_args().steps
    cfg = DaemonConfig()
    lim, travel = table1(4)
    curve = SCurve.plan(0.27, travel, lim)
    rng = np.random.default_rng(0)
    out: dict[str, object] = {}
    ref = [0.0, 0.0, 0.0, 0.0]
    for name in ("pid", "pidff", "airc"):
        c = controller_for(cfg, name)
        inp = ControlInput(y=0.27, p1=0.3e6, p2=1.2e6, ref_pos=0.27)
        c.start(inp, 0.0)
        ts = np.empty(n)
        for k in range(n):
            curve.sample_into((k % 5500) * 1e-3, ref)
            inp.ref_pos, inp.ref_vel, inp.ref_acc, inp.ref_jerk = ref
            inp.y = ref[0] + 1e-6 * round(rng.normal(0.0, 5.0))
            inp.p1 = 0.3e6 + rng.normal(0.0, 5e3)
            t0 = time.perf_counter_ns()
            c.step(inp)
            ts[k] = time.perf_counter_ns() - t0
        out[name] = _stats(ts)
    plant = Plant(eval_plant().plant, y0=0.27)
    pin = PlantInputs(3.0, True, (True, False, False, False))
    ts = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter_ns()
        plant.step(pin, 1e-3)
        ts[k] = time.perf_counter_ns() - t0
    out["plant_period"] = _stats(ts)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
