"""``pchps eval``: the paper's Table 1 experiment, offline (no bus) or through the bus."""

from __future__ import annotations

import argparse

NAME = "eval"
HELP = "run the slow-down + hold experiment of the paper's Table 1 for pid, pidff and airc"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--condition", default="all", choices=("1", "2", "3", "4", "all"))
    p.add_argument("--controller", default="all", choices=("pid", "pidff", "airc", "all"))
    p.add_argument("--plant", help="virtual-press YAML: a plant that differs from the nominal model")
    p.add_argument("--cycles", type=int, default=1, help="repeat the stroke N times, estimates carried over")
    p.add_argument("--bus", action="store_true", help="through the daemon and the virtual press over CAN")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="DIR", help="write figures like the paper's Figs 6-9")


def execute(args: argparse.Namespace) -> int:
    from ..evaluation.eval_cli import run_eval

    return run_eval(args)
