"""Checks every subcommand shares: numeric options, budgets, the one-line error.

* **Numeric options** (:func:`number`, :func:`whole`, :func:`field`) are
  argparse ``type=`` functions built on :func:`mcdea_sim.params.check_number`,
  so a command-line number is checked as a scene field is: finite, within
  its declared range, with the option named in the message. ``nan``,
  ``inf``, negatives and absurd sizes are refused in one line, exit code 2,
  the same way by every subcommand.
* **Budgets** (:func:`check_memory`, :func:`check_points`): what a command
  will hold or do, computed before it starts, against a limit taken from
  the machine (half of its memory) or a point count. Both can be raised
  with an environment variable, which the message names.
* :class:`OneLineParser`: argparse's errors (a missing or malformed
  argument) as one line ``mcdea-sim: error: ...`` with exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .params import ConfigError, check_number

#: environment variable that sets the memory budget (bytes; suffix K, M, G or T)
MEMORY_ENV = "MCDEA_MEMORY_BUDGET"
#: the default memory budget: this fraction of the machine's memory (a
#: command shares the machine with others)
MEMORY_FRACTION = 0.5
#: environment variable that sets the point budget
POINTS_ENV = "MCDEA_MAX_POINTS"
#: default largest number of points (campaign grid points, ensemble lanes):
#: about 13 hours of steady points at 219 points/s per core on 2 cores
DEFAULT_MAX_POINTS = 10_000_000

_SIZE = re.compile(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([kKmMgGtT]?)(?:i?[bB])?\s*")
_UNITS = {"": 1, "k": 2 ** 10, "m": 2 ** 20, "g": 2 ** 30, "t": 2 ** 40}


# ---- numbers ---------------------------------------------------------------------
def _meta(unit: str, doc: str, low: float | None, high: float | None, low_open: bool,
          high_open: bool) -> dict:
    return {"unit": unit, "doc": doc, "low": low, "high": high, "low_open": low_open,
            "high_open": high_open, "choices": None}


def _as_type(check: Callable[[str], Any], name: str) -> Callable[[str], Any]:
    """``check`` as an argparse type: a ConfigError becomes argparse's own
    error (printed by :class:`OneLineParser` as one line)."""
    def parse(text: str):
        try:
            return check(text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = name
    return parse


def _float(option: str, text: str, meta: dict) -> float:
    try:
        value = float(text)
    except ValueError:
        value = text          # check_number names it as not a number
    return check_number(option, value, meta)


def number(option: str, unit: str, doc: str, low: float | None = None,
           high: float | None = None, *, low_open: bool = False,
           high_open: bool = False) -> Callable[[str], float]:
    """An argparse type for a real option: finite and within ``[low, high]``
    (open ends with ``low_open``/``high_open``); ``unit`` and ``doc`` go into
    the message."""
    meta = _meta(unit, doc, low, high, low_open, high_open)
    return _as_type(lambda text: _float(option, text, meta), "number")


def check_whole(option: str, value: Any, doc: str, low: int, high: int) -> int:
    """``value`` as a whole number within ``[low, high]``, or a
    :class:`ConfigError` in the format of :func:`check_number`."""
    meta = _meta("", doc, low, high, False, False)
    if isinstance(value, str):
        text = value.strip()
        try:
            value = int(text)
        except ValueError:
            try:
                value = float(text)
            except ValueError:
                pass
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{option} = {value!r}: expected a whole number in [{low}, {high}] ({doc})")
    return int(check_number(option, value, meta))


def whole(option: str, doc: str, low: int, high: int) -> Callable[[str], int]:
    """An argparse type for a count: a whole number within ``[low, high]``."""
    return _as_type(lambda text: check_whole(option, text, doc, low, high), "whole number")


def field(option: str, params_class: type, name: str) -> Callable[[str], float]:
    """An argparse type checked with the declaration of a parameter field
    (the range of ``params_class.name``), named as the option."""
    meta = next(f.metadata for f in dataclasses.fields(params_class) if f.name == name)
    return _as_type(lambda text: _float(option, text, dict(meta)), "number")


def range_text(low: float, high: float, unit: str = "") -> str:
    """``[low, high] unit`` for a message: numbers as ``%g``, with a bound
    nudged inside an open end (1e-309 for 0) shown as the end itself."""
    def show(x: float) -> str:
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return f"{0.0 if abs(x) < 1e-300 else x:g}"
    return f"[{show(low)}, {show(high)}]" + (f" {unit}" if unit not in ("", "-") else "")


# ---- budgets ---------------------------------------------------------------------
def machine_memory() -> int:
    """Bytes of memory this process may use: the machine's, or its control
    group's limit when that is lower."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 2 ** 33
    for limit_file in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(limit_file).read_text(encoding="ascii").strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < total:
            total = int(text)
    return int(total)


def parse_size(text: str) -> int:
    """``8G``, ``512M``, ``1.5e9`` -> bytes (K, M, G, T are powers of 1024)."""
    match = _SIZE.fullmatch(text or "")
    if not match:
        raise ConfigError(f"{MEMORY_ENV}={text!r}: expected a size such as 8G, 512M or 2e9 (bytes)")
    value = float(match.group(1)) * _UNITS[match.group(2).lower()]
    if not (math.isfinite(value) and value >= 1):
        raise ConfigError(f"{MEMORY_ENV}={text!r}: expected a positive size")
    return int(value)


def memory_budget() -> tuple[int, str]:
    """``(bytes, where it comes from)``: :data:`MEMORY_ENV` if set, else
    :data:`MEMORY_FRACTION` of :func:`machine_memory`."""
    text = os.environ.get(MEMORY_ENV)
    if text:
        return parse_size(text), f"{MEMORY_ENV}={text}"
    total = machine_memory()
    return int(MEMORY_FRACTION * total), f"half of this machine's {format_bytes(total)}"


def format_bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if abs(n) >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def check_memory(options: str, what: str, nbytes: float, advice: str) -> None:
    """Refuse (:class:`ConfigError`, one line) when ``what`` would hold more
    than the memory budget: ``options`` set it, ``advice`` says how to
    hold less."""
    budget, source = memory_budget()
    if not nbytes <= budget:
        raise ConfigError(f"{options}: {what} would hold about {format_bytes(nbytes)}; the memory "
                          f"budget is {format_bytes(budget)} ({source}): {advice}, or raise the "
                          f"budget with {MEMORY_ENV}=SIZE (e.g. 16G)")


def point_budget() -> int:
    """The largest number of points a command takes (:data:`POINTS_ENV`, else
    :data:`DEFAULT_MAX_POINTS`)."""
    text = os.environ.get(POINTS_ENV)
    if not text:
        return DEFAULT_MAX_POINTS
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 1):
        raise ConfigError(f"{POINTS_ENV}={text!r}: expected a positive whole number")
    return int(value)


def check_points(options: str, what: str, count: float) -> None:
    """Refuse (one line) more than :func:`point_budget` points."""
    limit = point_budget()
    if not count <= limit:
        raise ConfigError(f"{options}: {what} has {count:.4g} points; at most {limit:.4g} are "
                          f"allowed: use fewer points, or raise the limit with {POINTS_ENV}=N")


# ---- argparse -------------------------------------------------------------------
_ARGUMENT_PREFIX = re.compile(r"^argument ([^:]+): ")


class OneLineParser(argparse.ArgumentParser):
    """argparse with its errors as one line on stderr, exit code 2
    (``mcdea-sim: error: ...``; ``--help`` still prints the usage)."""

    def error(self, message: str):
        match = _ARGUMENT_PREFIX.match(message)
        if match:
            rest = message[match.end():]
            names = [name.strip() for name in match.group(1).split("/")]
            # our types name the option themselves: drop argparse's prefix
            if any(rest.startswith(name) for name in names):
                message = rest
        message = " ".join(message.split())
        sys.stderr.write(f"mcdea-sim: error: {message} (see {self.prog} --help)\n")
        sys.exit(2)


__all__ = ["DEFAULT_MAX_POINTS", "MEMORY_ENV", "POINTS_ENV", "OneLineParser", "check_memory",
           "check_points", "check_whole", "field", "format_bytes", "machine_memory",
           "memory_budget", "number", "point_budget", "range_text", "whole"]
