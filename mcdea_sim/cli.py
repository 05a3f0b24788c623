"""``mcdea-sim``: the offline command line of the simulator.

Each subcommand is a module of :mod:`mcdea_sim.commands` (its parser and
its run); this is the entry point: parse, run, and turn bad input and
Ctrl-C into one line and an exit code (:mod:`mcdea_sim.status`).
"""

from __future__ import annotations

import sys

from . import status
from .commands import build_parser
from .params import ConfigError


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:      # --help (0) or a malformed argument (2, one line)
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"mcdea-sim: error: {exc}", file=sys.stderr)
        return status.EXIT_REFUSED
    except KeyboardInterrupt:      # outputs being written were removed on the way out
        print("\nmcdea-sim: interrupted", file=sys.stderr)
        return status.EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
