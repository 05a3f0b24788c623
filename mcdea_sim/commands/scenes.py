"""``mcdea-sim scenes``: list the shipped scenes."""

from __future__ import annotations

from .. import scenes
from ..params import ConfigError
from .base import Command


class ScenesCommand(Command):
    name = "scenes"
    position = 10
    help = "list the shipped scenes"
    description = "List the shipped scenes with their descriptions."

    def run(self, args) -> int:
        for name, path in scenes.shipped_scenes().items():
            try:
                description = scenes.load(path).description.strip().splitlines()[0]
            except (ConfigError, IndexError):
                description = ""
            print(f"{name:32s} {description}")
        return 0
