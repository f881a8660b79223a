"""``pchps bench plant|loop``: benchmarks that print figures (JSON)."""

from __future__ import annotations

import argparse
import json
import os
import sys

NAME = "bench"
HELP = "benchmarks: plant real-time factor, control-loop timing"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=("plant", "loop"))
    p.add_argument("--seconds", type=float, default=10.0, help="loop: how long to run")
    p.add_argument("--json", action="store_true", help="print JSON (always JSON for now)")
    p.add_argument("--priority", type=int, default=0,
                   help="loop: SCHED_FIFO priority for the loop, the press and cyclictest (0 = SCHED_OTHER)")
    p.add_argument("--no-cyclictest", action="store_true", help="loop: skip the cyclictest comparison")
    p.add_argument("--cpu-latency-us", type=int, default=0,
                   help="loop: PM QoS CPU wake-up latency limit the daemon holds (loop.cpu_latency_us; -1: none)")
    p.add_argument("--trigger", choices=("position", "deadline"), default="position",
                   help="loop: what starts a cycle (loop.trigger; default position: the frame, deadline as guard)")
    p.add_argument("--cpu", type=int, default=-1,
                   help="loop: pin the loop thread (and cyclictest) to this CPU and everything else to the others, "
                        "as with an isolated core (loop.cpu; default -1: not pinned)")
    p.add_argument("--sections", action="store_true",
                   help="loop: time each part of the cycle and say how the slowest 1 %% of cycles differ "
                        "(adds ~1 us per cycle)")
    p.add_argument("--no-reference", action="store_true",
                   help="plant: skip the solve_ivp reference comparison (needs SciPy, takes a few seconds)")
    p.add_argument("--condition", type=int, choices=(1, 2, 3, 4), default=None,
                   help="plant: Table 1 condition of the recorded cycle (default: the config's)")


def execute(args: argparse.Namespace) -> int:
    if args.what == "plant":
        from ..evaluation.plant_bench import run_plant_bench

        print(json.dumps(run_plant_bench(args.condition, reference=not args.no_reference), indent=2))
        return 0
    from ..evaluation.loop_bench import run_loop_bench

    if not 1.0 <= args.seconds <= 3600.0:
        print(f"pchps bench loop: --seconds {args.seconds:g} out of range; allowed 1..3600", file=sys.stderr)
        return 2
    if not -1 <= args.cpu_latency_us <= 10_000:
        print(f"pchps bench loop: --cpu-latency-us {args.cpu_latency_us} out of range; allowed -1..10000",
              file=sys.stderr)
        return 2
    if not 0 <= args.priority <= 99:
        print(f"pchps bench loop: --priority {args.priority} out of range; allowed 0..99", file=sys.stderr)
        return 2
    cpus = sorted(os.sched_getaffinity(0))
    if args.cpu != -1 and (args.cpu not in cpus or len(cpus) < 2):
        print(f"pchps bench loop: --cpu {args.cpu} is not allowed; expected -1 or one of {cpus} "
              "(with at least one other CPU left for the rest)", file=sys.stderr)
        return 2
    print(json.dumps(run_loop_bench(args.seconds, priority=args.priority, cyclictest=not args.no_cyclictest,
                                    trigger=args.trigger, cpu_latency_us=args.cpu_latency_us,
                                    sections=args.sections, cpu=args.cpu), indent=2))
    return 0
