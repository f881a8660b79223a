"""``pchps eval``: the paper's Table 1 experiment, offline (no bus) or through the bus."""

from __future__ import annotations

import argparse

NAME = "eval"
HELP = "run the slow-down + hold experiment of the paper's Table 1 for pid, pidff and airc"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--condition", default="all", help="Table 1 condition 1|2|3|4, a comma list, or all")
    p.add_argument("--controller", default="all", help="pid|pidff|airc, a comma list, or all")
    p.add_argument("--plant", help="virtual-press YAML: a plant that differs from the nominal model "
                   "(e.g. config/virtual-press-offnominal.yaml); default: the built-in eval plant")
    p.add_argument("--disturbance", choices=("sine", "random_walk", "none"), default=None,
                   help="unknown force on the slide, 500 N at 0.5 Hz (default: sine on the built-in plant, the "
                   "file's own with --plant)")
    p.add_argument("--config", help="daemon YAML (controller gains, limits, cycle); default: built-in defaults")
    p.add_argument("--airc-preset", choices=("custom", "spec", "stiff", "paper"), default=None,
                   help="AIRC gain set: custom = the config's control.airc (default), spec = spec 4.4 as "
                   "written, stiff = spec 4.4 stiffer set, paper = the seed's printed gains")
    p.add_argument("--quadrants", type=int, choices=(1, 4), default=1,
                   help="1: pump with outlet check valve, u >= 0 (default); 4: four-quadrant pump, u >= -u_max")
    p.add_argument("--cycles", type=int, default=1, help="repeat the stroke N times, estimates carried over")
    p.add_argument("--bus", action="store_true", help="through the daemon and the virtual press over CAN")
    p.add_argument("--jobs", type=int, default=None, help="offline: parallel processes (default: CPU count)")
    p.add_argument("--json", action="store_true", help="print one JSON list of per-run objects")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown (for the README)")
    p.add_argument("--plot", metavar="DIR", help="write figures like the paper's Figs 6-9 into DIR")


def execute(args: argparse.Namespace) -> int:
    from ..evaluation.eval_cli import run_eval

    return run_eval(args)
