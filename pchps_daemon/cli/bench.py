"""``pchps bench plant|loop``: benchmarks that print figures (JSON)."""

from __future__ import annotations

import argparse
import json

NAME = "bench"
HELP = "benchmarks: plant real-time factor, control-loop timing"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=("plant", "loop"))
    p.add_argument("--seconds", type=float, default=10.0, help="loop: how long to run")
    p.add_argument("--json", action="store_true", help="print JSON (always JSON for now)")


def execute(args: argparse.Namespace) -> int:
    if args.what == "plant":
        from ..evaluation.plant_bench import run_plant_bench

        print(json.dumps(run_plant_bench(), indent=2))
        return 0
    from ..evaluation.loop_bench import run_loop_bench

    print(json.dumps(run_loop_bench(args.seconds), indent=2))
    return 0
