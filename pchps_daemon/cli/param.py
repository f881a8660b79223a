"""``pchps param list | get NAME | set NAME VALUE``: every tunable with unit and allowed range.

A value is read as YAML (``1.5``, ``2e6``, ``true``, ``airc``, ``[1, 2]``) and checked by the config
loader's own rules: out of range is refused with the range. Accepted changes persist atomically to the
daemon's state file; the reply says when they take effect (now at standstill, at the next standstill,
or at the next daemon start).
"""

from __future__ import annotations

import argparse
from typing import Any

import yaml

from .. import config as config_mod
from .common import add_socket, connect, emit

NAME = "param"
HELP = "list, get or set tunable parameters (validated, persisted, applied at standstill)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=("list", "get", "set"))
    p.add_argument("name", nargs="?", help="dotted name, e.g. cycle.hold_time_s (get, set; list: a prefix)")
    p.add_argument("value", nargs="?", help="set: the new value (read as YAML: 1.5, 2e6, true, airc)")
    add_socket(p)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _line(r: dict[str, Any]) -> str:
    unit = "" if r["unit"] == "-" else f" {r['unit']}"
    return f"{r['name']:<44} {_fmt(r['value']):>12}{unit:<10} {r['range']:<22} {r['doc']}"


def execute(args: argparse.Namespace) -> int:
    if args.action in ("get", "set") and not args.name:
        print(f"pchps param {args.action}: NAME is required ('pchps param list' shows them)")
        return 2
    if args.action == "set" and args.value is None:
        print("pchps param set: VALUE is required")
        return 2
    with connect(args) as c:
        if args.action == "list":
            rows = c.call("param.list")["params"]
            if args.name:
                rows = [r for r in rows if r["name"].startswith(args.name)]
            emit(args, rows, "\n".join(_line(r) for r in rows))
            return 0
        if args.action == "get":
            r = c.call("param.get", {"name": args.name})
            emit(args, r, _line(r) + f"\n  default {_fmt(r['default'])}, source {r['source']}, "
                 f"changes apply at {r['applies']}")
            return 0
        try:  # the config loader's YAML rules, so 4e-3 is a number here as in the file
            value = yaml.load(args.value, Loader=config_mod._Loader)
        except yaml.YAMLError:
            value = args.value
        if value is None or isinstance(value, dict):
            value = args.value
        r = c.call("param.set", {"name": args.name, "value": value})
    kept = f"; kept in {r['persisted']}" if r.get("persisted") else "; not persisted (no state file)"
    emit(args, r, f"{r['name']}: {_fmt(r['old'])} -> {_fmt(r['new'])}: {r['applies']}{kept}")
    return 0
