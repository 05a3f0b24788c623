"""The subcommands of ``mcdea-sim``, one module a command, and their registry.

Every module of this package that defines a :class:`~.base.Command`
subclass with a ``name`` is a subcommand: the registry finds them itself,
so adding a subcommand is adding its module (the recipe:
:mod:`mcdea_sim.commands.base`). :func:`build_parser` gives each its
parser, in the order of their ``position``; ``mcdea_sim.cli.main`` parses
and runs.
"""

from __future__ import annotations

import importlib
import pkgutil

from .. import checks
from .base import Command


def _discover() -> dict[str, type[Command]]:
    found: dict[str, type[Command]] = {}
    for info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{info.name}")
        for value in vars(module).values():
            if (isinstance(value, type) and issubclass(value, Command) and value.name
                    and value.__module__ == module.__name__):
                if value.name in found:
                    raise ImportError(f"commands {found[value.name].__module__} and "
                                      f"{module.__name__} both are named {value.name!r}")
                found[value.name] = value
    return {cls.name: cls for cls in sorted(found.values(), key=lambda c: (c.position, c.name))}


REGISTRY: dict[str, type[Command]] = _discover()


def build_parser() -> checks.OneLineParser:
    """The parser of ``mcdea-sim``: every registered subcommand's, each
    parsed namespace carrying the command's run as ``func``."""
    parser = checks.OneLineParser(
        prog="mcdea-sim",
        description="Simulator of a magnetically coupled dielectric elastomer actuator (MCDEA).")
    sub = parser.add_subparsers(dest="command", required=True)
    for cls in REGISTRY.values():
        command = cls()
        p = sub.add_parser(cls.name, help=cls.help, description=cls.description,
                           **cls.parser_options)
        command.add_arguments(p)
        p.set_defaults(func=command.run)
    return parser


__all__ = ["REGISTRY", "Command", "build_parser"]
