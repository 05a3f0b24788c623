"""``mcdea-sim``: the offline command line of the simulator.

Each subcommand is a module of :mod:`mcdea_sim.commands` (its parser and
its run); this is the entry point: parse, run, and turn bad input and
Ctrl-C into one line and an exit code (:mod:`mcdea_sim.status`). A reader
of stdout that goes away (``mcdea-sim scenes | head -c 20``) ends the
command with the shell's code of a closed pipe, 141, silently: the reader
wanted no more.
"""

from __future__ import annotations

import os
import sys

from . import status
from .commands import build_parser
from .params import ConfigError


def main(argv: list[str] | None = None) -> int:
    try:
        code = _main(argv)
        sys.stdout.flush()          # a closed pipe shows here, not at the interpreter's exit
        return code
    except BrokenPipeError:
        _discard_stdout()
        return status.EXIT_PIPE_CLOSED


def _discard_stdout() -> None:
    """Point stdout at /dev/null: what is still buffered for the reader that
    went away is dropped, and the interpreter's last flush finds no pipe."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):   # not a file (a test's capture)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def _main(argv: list[str] | None) -> int:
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
