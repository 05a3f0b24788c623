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
import re
import reprlib
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar


class ConfigError(ValueError):
    """A scene, parameter file or option is invalid.

    The message always names the offending field (as a dotted path) and says
    what is allowed.
    """


#: longest quote of a value in an error message, characters: a value from a
#: file can be huge (an alias bomb), its full repr would not end
MAX_QUOTE = 80

_QUOTE = reprlib.Repr()
_QUOTE.maxlevel = 3
_QUOTE.maxlist = _QUOTE.maxtuple = _QUOTE.maxdict = _QUOTE.maxset = 4
_QUOTE.maxstring = _QUOTE.maxother = _QUOTE.maxlong = MAX_QUOTE


def quote(value: Any) -> str:
    """``repr(value)`` for an error message, bounded to about
    :data:`MAX_QUOTE` characters without building the whole repr (nested
    values are cut with ``...``)."""
    if isinstance(value, float):
        return repr(value)
    text = _QUOTE.repr(value)
    if len(text) > MAX_QUOTE:
        text = text[:MAX_QUOTE - 3] + "..."
    return text


def name_of(key: Any) -> str:
    """A mapping key for a dotted path in a message: as written when it is
    short text, else quoted and bounded like a value."""
    return key if isinstance(key, str) and len(key) <= MAX_QUOTE else quote(key)


#: numbers YAML 1.2 reads as floats and YAML 1.1 (PyYAML) as text: an
#: exponent without a dot or without a sign (4e4, 1.0e6, 1e-3)
YAML12_FLOAT = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+")


def check_known_fields(where: str, mapping: Mapping, allowed: Sequence[str]) -> None:
    """Refuse a field of ``mapping`` not in ``allowed``, in one line naming it
    (``where.field``; ``field`` alone for an empty ``where``) and the allowed ones."""
    for key in mapping:
        if key not in allowed:
            prefix = f"{where}." if where else ""
            raise ConfigError(f"{prefix}{name_of(key)}: unknown field; allowed: "
                              f"{', '.join(allowed)}")


def yaml12_number(value: Any) -> Any:
    """``value`` as a float if it is text that YAML 1.2 reads as a number
    (:data:`YAML12_FLOAT`: ``4e4``, ``1e-3``), else ``value`` unchanged."""
    if isinstance(value, str) and YAML12_FLOAT.fullmatch(value.strip()):
        return float(value)
    return value


def is_finite_number(value: Any) -> bool:
    """Whether ``value`` is a number (not a bool) that is a finite float (an
    integer too large for a float is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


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


def same_as(params_class: type, name: str) -> Any:
    """A field declared as field ``name`` of ``params_class`` is (default,
    unit, meaning, range): for a parameter set that carries another's
    settings, so that each setting is declared once."""
    field = {f.name: f for f in dataclasses.fields(params_class)}[name]
    return dataclasses.field(default=field.default, metadata=field.metadata)


def _range_text(meta: Mapping[str, Any]) -> str:
    low, high = meta["low"], meta["high"]
    left = "(" if meta["low_open"] or low is None else "["
    right = ")" if meta["high_open"] or high is None else "]"
    low_text = "-inf" if low is None else f"{low:g}"
    high_text = "inf" if high is None else f"{high:g}"
    return f"{left}{low_text}, {high_text}{right}{_unit_text(meta)}"


def _unit_text(meta: Mapping[str, Any]) -> str:
    return f" {meta['unit']}" if meta["unit"] not in ("", "-") else ""


def check_number(path: str, value: Any, meta: Mapping[str, Any]) -> float:
    """Return ``value`` as a float, or raise :class:`ConfigError` naming ``path``.

    Text that YAML 1.2 reads as a number (``4e4``, ``1.0e6``) counts as one:
    PyYAML follows YAML 1.1, which needs ``4.0e+4``."""
    value = yaml12_number(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(
            f"{path} = {quote(value)}: expected a number in {_range_text(meta)} ({meta['doc']})")
    try:
        number = float(value)
    except OverflowError:   # an integer with hundreds of digits
        number = math.inf if value > 0 else -math.inf
    low, high = meta["low"], meta["high"]
    too_low = low is not None and (number < low or (meta["low_open"] and number == low))
    too_high = high is not None and (number > high or (meta["high_open"] and number == high))
    if not math.isfinite(number) and low is None and high is None:
        raise ConfigError(f"{path} = {quote(value)} is not a finite number: allowed any finite "
                          f"number{_unit_text(meta)} ({meta['doc']})")
    if not math.isfinite(number) or too_low or too_high:
        raise ConfigError(
            f"{path} = {quote(value)} is out of range: allowed {_range_text(meta)} ({meta['doc']})")
    return number


def check_field(path: str, value: Any, meta: Mapping[str, Any]) -> Any:
    """Check one field against its declaration; return the normalised value."""
    if meta.get("choices"):
        if value not in meta["choices"]:
            raise ConfigError(f"{path} = {quote(value)}: allowed values are "
                              f"{', '.join(meta['choices'])}")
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
            raise ConfigError(f"{section}: expected a mapping of parameters, got {quote(data)}")
        known = {f.name: f for f in dataclasses.fields(cls)}
        values = {}
        for key, value in data.items():
            if key not in known:
                raise ConfigError(
                    f"{section}.{name_of(key)}: unknown parameter; allowed: {', '.join(sorted(known)) or '(none)'}")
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
