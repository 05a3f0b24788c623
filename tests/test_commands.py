"""The registry of subcommands: every module of mcdea_sim/commands/ is one
command named after it, and ``mcdea-sim`` parses exactly those, in order."""

from __future__ import annotations

import argparse
import importlib
import pkgutil

from mcdea_sim import commands
from mcdea_sim.commands.base import Command

#: modules of the package that are not a command
NOT_COMMANDS = {"base"}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_module_is_one_command_named_after_it():
    modules = [info.name for info in pkgutil.iter_modules(commands.__path__)
               if info.name not in NOT_COMMANDS]
    assert len(modules) == len(commands.REGISTRY)
    for name in modules:
        module = importlib.import_module(f"mcdea_sim.commands.{name}")
        found = [value for value in vars(module).values()
                 if isinstance(value, type) and issubclass(value, Command)
                 and value.__module__ == module.__name__]
        assert len(found) == 1, (name, found)
        assert found[0].name.replace("-", "_") == name
        assert commands.REGISTRY[found[0].name] is found[0]
        assert found[0].help and found[0].description, name


def test_the_parser_holds_the_registry_in_the_order_of_positions():
    parser = commands.build_parser()
    assert list(_subparsers(parser)) == list(commands.REGISTRY)
    positions = [cls.position for cls in commands.REGISTRY.values()]
    assert positions == sorted(positions) and len(set(positions)) == len(positions)
    for argv in (["scenes"], ["equilibrium", "minimal"], ["bench", "accuracy", "--quick"]):
        args = parser.parse_args(argv)       # parsed, not run: func is the command's own run
        assert isinstance(args.func.__self__, commands.REGISTRY[argv[0]])
