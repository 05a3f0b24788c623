"""What every subcommand of ``mcdea-sim`` is, and the pieces several share.

A subcommand is a :class:`Command`: one module of :mod:`mcdea_sim.commands`
holds it, its parser (:meth:`Command.add_arguments`) and its run
(:meth:`Command.run`). To add a subcommand:

1. add a module to ``mcdea_sim/commands/`` with a :class:`Command` subclass
   that sets :attr:`~Command.name`, :attr:`~Command.position` (its place in
   ``mcdea-sim --help``), :attr:`~Command.help` and
   :attr:`~Command.description`; the registry (:mod:`mcdea_sim.commands`)
   finds it;
2. declare its arguments in ``add_arguments`` with the checks of
   :mod:`mcdea_sim.checks` (a bad value is one line, exit 2, before any work);
3. do the work in ``run(args)``: bad input raises
   :class:`~mcdea_sim.params.ConfigError` (one line, exit 2), the result says
   when it is not one (:class:`mcdea_sim.status.Status`, exit 3);
4. keep the module's top-level imports light (every command's parser is built
   at start-up): import what the work needs inside ``run``;
5. add its exit codes and problems to ``docs/cli.md`` (the command reference
   of the docs is generated from the parser) and its cases to
   ``tests/test_cli_matrix.py``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

from .. import scenes
from ..outputs import sample_output_size
from ..params import ConfigError

#: bytes of a figure (--plot: a response diagram, a fit's time series)
PLOT_BYTES = 1 << 20


class Command:
    """One subcommand: its name, its parser and its run (see the module docstring)."""

    #: the word on the command line
    name: ClassVar[str] = ""
    #: place in the list of ``mcdea-sim --help`` (smaller first)
    position: ClassVar[int] = 0
    #: the line of ``mcdea-sim --help``, and the text of ``mcdea-sim NAME --help``
    help: ClassVar[str] = ""
    description: ClassVar[str] = ""
    #: further keyword arguments of its parser (``formatter_class``, ...)
    parser_options: ClassVar[Mapping[str, Any]] = {}

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """Declare the command's arguments on its ``parser``."""

    def run(self, args: argparse.Namespace) -> int:
        """Do the work; the exit code (:mod:`mcdea_sim.status`)."""
        raise NotImplementedError


def scene_overrides(items: list[str] | None) -> dict:
    """``--set KEY=VALUE`` items as a mapping of scene overrides."""
    return dict(scenes.parse_override(item) for item in (items or []))


def check_rrd(path: str | None, option: str = "--rerun") -> None:
    """Refuse (one line) a Rerun output whose name does not end in .rrd."""
    if path is not None and Path(path).suffix != ".rrd":
        raise ConfigError(f"{option} {path}: the file must end in .rrd")


def rrd_size(samples: float) -> float:
    """Estimated bytes of a run's Rerun recording of ``samples`` samples."""
    return sample_output_size(".rrd", samples)


class Progress:
    """A one-line progress bar on a terminal (stderr); silent otherwise."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled and sys.stderr.isatty()

    def callback(self):
        """``self`` when it shows anything, else None (no progress chunks)."""
        return self if self.enabled else None

    def __call__(self, fraction: float) -> None:
        if self.enabled:
            bar = "#" * int(30 * fraction)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * fraction:5.1f}%")
            if fraction >= 1.0:
                sys.stderr.write("\n")
            sys.stderr.flush()
