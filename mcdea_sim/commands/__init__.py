"""The subcommands of ``mcdea-sim``, one module a command, and their registry.

Every module of this package that defines a :class:`~.base.Command`
subclass with a ``name`` is a subcommand: the registry finds them itself,
so adding a subcommand is adding its module (the recipe:
:mod:`mcdea_sim.commands.base`). :func:`build_parser` gives each its
parser, in the order of their ``position``; ``mcdea_sim.cli.main`` parses
and runs.
"""

from __future__ import annotations

from .. import __version__, checks
from ..registry import subclasses
from .base import Command

REGISTRY: dict[str, type[Command]] = subclasses(__name__, __path__, Command, "commands",
                                                 lambda c: (c.position, c.name))


def build_parser() -> checks.OneLineParser:
    """The parser of ``mcdea-sim``: every registered subcommand's, each
    parsed namespace carrying the command's run as ``func``."""
    parser = checks.OneLineParser(
        prog="mcdea-sim",
        description="Simulator of a magnetically coupled dielectric elastomer actuator (MCDEA).")
    parser.add_argument("--version", action="version", version=f"mcdea-sim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for cls in REGISTRY.values():
        command = cls()
        p = sub.add_parser(cls.name, help=cls.help, description=cls.description,
                           **cls.parser_options)
        command.add_arguments(p)
        p.set_defaults(func=command.run)
    return parser


__all__ = ["REGISTRY", "Command", "build_parser"]
