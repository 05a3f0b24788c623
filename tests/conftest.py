"""Test configuration: make tests/reference.py importable; hypothesis profiles.

The property tests draw the same examples on every run by default (profile
``repeatable``: ``derandomize``), so a CI run is reproducible and cannot
turn red on a draw no earlier run made. ``HYPOTHESIS_PROFILE=explore``
draws fresh random examples, ten times as many, to look for new failures.
"""

import os
import pathlib
import sys

from hypothesis import settings

sys.path.insert(0, str(pathlib.Path(__file__).parent))

settings.register_profile("repeatable", derandomize=True, database=None, max_examples=150)
settings.register_profile("explore", derandomize=False, max_examples=1500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))
