"""``pchps demo``: one full press cycle, daemon and virtual press talking only CAN frames."""

from __future__ import annotations

import argparse
import json

from .. import config as config_mod
from ..evaluation.cycle_report import format_table, plot_cycle, stage_table
from ..runtime.simulated import SimulatedBench
from ..settings import DaemonConfig
from ..virtual_press.settings import VirtualPressConfig

NAME = "demo"
HELP = "run one press cycle (daemon + virtual press on the in-process virtual CAN bus), print a table, plot"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="daemon YAML (default: built-in defaults)")
    p.add_argument("--plant", help="virtual-press YAML (default: built-in defaults)")
    p.add_argument("--condition", type=int, choices=(0, 1, 2, 3, 4), default=None,
                   help="paper Table 1 condition for slow-down (default: the config's, 1)")
    p.add_argument("--controller", choices=("pid", "pidff", "airc"), default=None,
                   help="controller for slow-down and hold (default: the config's, airc)")
    p.add_argument("--plot", default="out/demo.png", help="PNG to write (default out/demo.png)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument("--realtime", action="store_true",
                   help="daemon and press on their own 1 kHz threads against the wall clock "
                        "(default: lockstep on a simulated clock, deterministic)")


def execute(args: argparse.Namespace) -> int:
    import dataclasses
    import logging

    # the daemon logs every fault, the start-up "restarted" latch included; the demo reports faults itself
    logging.getLogger("pchps").setLevel(logging.ERROR)

    cfg = config_mod.load(DaemonConfig, args.config) if args.config else DaemonConfig()
    if args.controller:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, slow_down=args.controller,
                                                                   hold=args.controller))
    vp = config_mod.load(VirtualPressConfig, args.plant) if args.plant else VirtualPressConfig()
    with SimulatedBench(cfg, vp, realtime=args.realtime) as bench:
        bench.prepare()
        rows = bench.run_cycle(args.condition)
        target = bench.daemon.core.seq.target_m
        d = bench.daemon
        faults = [f.as_dict() for f in d.core.sup.latched.values()]
        loop = d.loop.stats.summary()
    table = stage_table(rows, cfg, target)
    if args.json:
        print(json.dumps({"stages": table, "faults": faults, "loop": loop}, indent=2))
    else:
        ctl = cfg.control.slow_down
        cond = args.condition if args.condition is not None else cfg.cycle.condition
        print(f"press cycle: condition {cond}, controller {ctl}, target {target * 1e3:.3f} mm")
        print(format_table(table))
        lat = loop["lateness_us"]
        assert isinstance(lat, dict)
        if args.realtime:
            print(f"loop: {loop['cycles']} cycles, lost {loop['lost_cycles']}, lateness p50 {lat['p50']} us, "
                  f"p99 {lat['p99']} us")
        else:
            print(f"clock: simulated lockstep, {loop['cycles']} cycles of {cfg.loop.period_s * 1e3:g} ms "
                  "(use --realtime for wall-clock threads)")
        if faults:
            print("faults:", "; ".join(f"{f['name']}: {f['message']}" for f in faults))
    if args.plot:
        path = plot_cycle(rows, args.plot, title=f"pchps demo: condition "
                          f"{args.condition or cfg.cycle.condition}, {cfg.control.slow_down}")
        if not args.json:
            print(f"plot: {path}")
    return 0 if not faults and table else 1
