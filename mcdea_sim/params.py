"""Frozen, validated parameter dataclasses with units.

Every physical parameter of the simulator is a field declared with
:func:`param`, which records its unit, its allowed range and what it means.
Building a :class:`Params` subclass checks every field, so a bad value is an
error that names the field, the value and the allowed range; nothing runs
half-configured.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, ClassVar


class ConfigError(ValueError):
    """A scene, parameter file or option is invalid.

    The message always names the offending field (as a dotted path) and says
    what is allowed.
    """


def param(
    default: Any,
    unit: str,
    doc: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """Declare a parameter field.

    Parameters
    ----------
    default:
        Value used when the scene does not set the field.
    unit:
        SI unit of the value (``"-"`` for dimensionless, ``""`` for text).
    doc:
        Physical meaning, shown in error messages and documentation.
    low, high:
        Allowed range (``None``: unbounded on that side).
    low_open, high_open:
        Whether the bound itself is excluded.
    choices:
        For text fields, the allowed values.
    """
    meta = {"unit": unit, "doc": doc, "low": low, "high": high, "low_open": low_open,
            "high_open": high_open, "choices": choices}
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str:
    low, high = meta["low"], meta["high"]
    left = "(" if meta["low_open"] or low is None else "["
    right = ")" if meta["high_open"] or high is None else "]"
    low_text = "-inf" if low is None else f"{low:g}"
    high_text = "inf" if high is None else f"{high:g}"
    unit = f" {meta['unit']}" if meta["unit"] not in ("", "-") else ""
    return f"{left}{low_text}, {high_text}{right}{unit}"


def check_number(path: str, value: Any, meta: Mapping[str, Any]) -> float:
    """Return ``value`` as a float, or raise :class:`ConfigError` naming ``path``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(
            f"{path} = {value!r}: expected a number in {_range_text(meta)} ({meta['doc']})")
    number = float(value)
    low, high = meta["low"], meta["high"]
    too_low = low is not None and (number < low or (meta["low_open"] and number == low))
    too_high = high is not None and (number > high or (meta["high_open"] and number == high))
    if not math.isfinite(number) or too_low or too_high:
        raise ConfigError(
            f"{path} = {value!r} is out of range: allowed {_range_text(meta)} ({meta['doc']})")
    return number


def check_field(path: str, value: Any, meta: Mapping[str, Any]) -> Any:
    """Check one field against its declaration; return the normalised value."""
    if meta.get("choices"):
        if value not in meta["choices"]:
            raise ConfigError(f"{path} = {value!r}: allowed values are {', '.join(meta['choices'])}")
        return value
    if meta.get("unit") is None:
        return value
    return check_number(path, value, meta)


@dataclasses.dataclass(frozen=True)
class Params:
    """Base class of every parameter set.

    To add a new parameter set: subclass, decorate with
    ``@dataclasses.dataclass(frozen=True)``, declare each field with
    :func:`param`. Validation and scene parsing come for free.
    """

    #: dotted path of this block in the scene, used in error messages
    section: ClassVar[str] = "params"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = check_field(f"{self.section}.{f.name}", getattr(self, f.name), f.metadata)
            object.__setattr__(self, f.name, value)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, section: str | None = None):
        """Build from a scene mapping; unknown keys are an error listing the known ones."""
        section = section or cls.section
        data = {} if data is None else data
        if not isinstance(data, Mapping):
            raise ConfigError(f"{section}: expected a mapping of parameters, got {data!r}")
        known = {f.name: f for f in dataclasses.fields(cls)}
        values = {}
        for key, value in data.items():
            if key not in known:
                raise ConfigError(
                    f"{section}.{key}: unknown parameter; allowed: {', '.join(sorted(known)) or '(none)'}")
            values[key] = check_field(f"{section}.{key}", value, known[key].metadata)
        try:
            return cls(**values)
        except ConfigError as exc:
            # checks across fields name the class's default section: name this block
            message = str(exc)
            if section != cls.section and message.startswith(cls.section + "."):
                message = section + message[len(cls.section):]
            raise ConfigError(message) from None

    @classmethod
    def describe(cls) -> list[tuple[str, Any, str, str]]:
        """Rows ``(name, default, unit, meaning)`` for documentation."""
        return [(f.name, f.default, f.metadata.get("unit", ""), f.metadata.get("doc", ""))
                for f in dataclasses.fields(cls)]
