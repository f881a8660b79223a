"""``pchps``: one module per command group, an explicit command list, ``main(argv) -> int``.

Exit status 0 only on success; errors go to stderr as one line naming what was wrong.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..errors import PchpsError
from . import bench, check, cycle, demo, evaluate, jog, param, plot, record, reset, run, status, stop, watch

COMMANDS = (run, status, watch, jog, cycle, stop, reset, param, record, plot, demo, evaluate, bench, check)
"""Each module has NAME, HELP, add_arguments(parser) and execute(args) -> int."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pchps", description="Position controller for pump-controlled "
                                "hydraulic presses: daemon, virtual press, evaluation and tools.")
    p.add_argument("--version", action="version", version="%(prog)s " + _version())
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in COMMANDS:
        sp = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(sp)
        sp.set_defaults(_execute=mod.execute)
    return p


def _version() -> str:
    from .. import __version__

    return __version__


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._execute(args))
    except PchpsError as exc:
        print(f"pchps {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
