"""``mcdea-sim bench``: the benchmarks of the source checkout.

``bench accuracy`` hands every argument, ``--help`` too, to
``benchmarks/bench_accuracy.py``: its parser is the one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .base import Command

#: the benchmarks of the source checkout: beside the package in an editable
#: install, absent from an installed wheel
BENCHMARKS_DIR = Path(__file__).resolve().parents[2] / "benchmarks"


class BenchCommand(Command):
    name = "bench"
    position = 70
    help = "benchmarks (accuracy against cost)"
    description = "Benchmarks of the simulator (from the source checkout)."

    def add_arguments(self, p) -> None:
        bench_sub = p.add_subparsers(dest="bench_command", required=True)
        # every argument, --help too, goes to benchmarks/bench_accuracy.py: its parser is the one
        accuracy = bench_sub.add_parser(
            "accuracy", help="work-precision table of every integrator, scipy beside it "
                             "(benchmarks/bench_accuracy.py)",
            add_help=False, prefix_chars="\0")
        accuracy.add_argument("args", nargs=argparse.REMAINDER)

    def run(self, args) -> int:
        # the one bench subcommand: accuracy
        script = BENCHMARKS_DIR / "bench_accuracy.py"
        if not script.is_file():
            print(f"mcdea-sim: error: bench accuracy runs the source checkout's "
                  f"benchmarks/bench_accuracy.py, and this install has none ({script} is missing)",
                  file=sys.stderr)
            return 2
        if str(BENCHMARKS_DIR) not in sys.path:
            sys.path.insert(0, str(BENCHMARKS_DIR))
        import bench_accuracy
        return bench_accuracy.main(args.args, prog="mcdea-sim bench accuracy")
