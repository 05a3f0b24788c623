"""Parameter keys: one way to name a number of a scene.

A parameter key is a dotted name of one number the simulation reads:

``drive.freq``
    the frequency of every membrane driven at a frequency (a drive signal
    with a ``freq`` field above 0): they move together (:func:`driven_sides`)
``drive.I.<field>``, ``drive.II.<field>``
    a numeric field of one membrane's drive signal (``dc``, ``ac``,
    ``phase``, ``ratio``, ``rms``, ...)
``device.<field>``
    a field of :class:`mcdea_sim.device.DeviceParams`
``effects.<effect>.<field>``
    a parameter of an effect the scene enables
``sensor.<field>``
    a field of :class:`mcdea_sim.sensor.LaserParams`

:func:`lookup` reads a key on a scene (its value, unit, range), refusing a
key that names no number of that scene with one line naming what there
is; :func:`set_in` writes a key into a scene mapping (what ``--set``,
``--each``, campaigns, fits and the node's ``set`` parameter change, through
:func:`mcdea_sim.scenes.apply_override`). :func:`parameter_keys` lists every
key of a scene. Errors carry no option name: the caller puts its own
(``--set KEY: ...``, ``--param KEY: ...``) in front. :func:`keyed_items`
and :func:`span_of` read the per-parameter options (``--walk KEY=V``,
``--start KEY=V,KEY=V``, ``--bounds KEY=LO:HI``) of the studies that
estimate parameters.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator, Sequence
from typing import Any, Protocol

from .params import ConfigError
from .signals import Signal, signal_from_mapping


class SceneParts(Protocol):
    """What a key reads of a scene: a :class:`mcdea_sim.scenes.Scene` (the
    scenes module builds on this one, so it is named by its parts here)."""
    name: str
    drive: Sequence[Signal]
    device: Any
    sensor: Any
    effects: Sequence[Any]


#: the membranes, in the order of a scene's ``drive``
SIDES = ("I", "II")
#: the key of every driven membrane's frequency
DRIVE_FREQ = "drive.freq"
#: the forms of a parameter key, for errors
FORMS = ("drive.freq", "drive.I.FIELD", "drive.II.FIELD", "device.FIELD",
         "effects.EFFECT.FIELD", "sensor.FIELD")


def keyed_items(items: Iterable[str] | None, keys: Sequence[str], option: str, form: str,
                among: str = "--params", error: type[ConfigError] = ConfigError
                ) -> Iterator[tuple[str, str, str]]:
    """Each ``KEY=TEXT`` of ``items`` (an item may hold several, separated by
    commas) with KEY one of ``keys`` -> ``(part, KEY, TEXT)``; anything else
    is one line of ``error`` naming the option, the ``form`` and the keys."""
    for item in items or []:
        for part in item.split(","):
            key, sep, text = part.partition("=")
            key = key.strip()
            if not sep or key not in keys:
                raise error(f"{option} {part!r}: expected {form} with KEY one of {among} "
                            f"({', '.join(keys)})")
            yield part, key, text


def span_of(text: str, option: str, part: str, error: type[ConfigError] = ConfigError
         ) -> tuple[float, float]:
    """``LO:HI`` -> the two numbers (one line of ``error`` otherwise)."""
    try:
        low, high = (float(x) for x in text.split(":"))
    except ValueError:
        raise error(f"{option} {part!r}: expected KEY=LO:HI (two numbers)") from None
    return low, high


def driven_sides(drive: Sequence[Signal]) -> list[int]:
    """The membranes ``drive.freq`` moves: those whose signal has a ``freq``
    field above 0 (the one rule, for a scene's signals and a scene mapping's)."""
    return [k for k, s in enumerate(drive) if getattr(s, "freq", 0.0) > 0.0]


def _numeric(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One number of a scene named by ``key``: where it is (``sides`` for a
    drive key, the membranes it sets), its ``value``, ``unit`` and allowed
    range (``None``: open-ended)."""
    key: str
    field: str
    value: float
    unit: str
    doc: str
    low: float | None
    high: float | None
    low_open: bool = False
    high_open: bool = False
    sides: tuple[int, ...] = ()

    @property
    def is_drive(self) -> bool:
        return bool(self.sides)

    def bounds(self) -> tuple[float, float]:
        """The allowed range (``-inf``/``inf`` where open-ended; an open end
        moved inside by a relative 1e-9)."""
        low = -math.inf if self.low is None else float(self.low)
        high = math.inf if self.high is None else float(self.high)
        if self.low_open and math.isfinite(low):
            low += 1e-9 * max(abs(low), 1e-300)
        if self.high_open and math.isfinite(high):
            high -= 1e-9 * max(abs(high), 1e-300)
        return low, high


def _holder(scene: SceneParts, key: str) -> tuple[Any, str, tuple[int, ...]]:
    """The parameter block ``key`` points into, what to call it, and the drive sides."""
    parts = key.split(".")
    if key == DRIVE_FREQ:
        sides = tuple(driven_sides(scene.drive))
        if not sides:
            raise ConfigError("no membrane is driven at a frequency (a drive.I/II signal "
                              "with a freq field above 0)")
        return scene.drive[sides[0]], "drive has", sides
    if parts[0] == "drive" and len(parts) == 3 and parts[1] in SIDES:
        side = SIDES.index(parts[1])
        signal = scene.drive[side]
        return signal, f"drive.{parts[1]} is a {signal.kind} signal with", (side,)
    if parts[0] == "device" and len(parts) == 2:
        return scene.device, "device has", ()
    if parts[0] == "sensor" and len(parts) == 2:
        return scene.sensor, "sensor has", ()
    if parts[0] == "effects" and len(parts) == 3:
        by_name = {e.name: e for e in scene.effects}
        if parts[1] not in by_name:
            raise ConfigError(f"no effect {parts[1]!r}: scene {scene.name!r} does not enable the "
                              f"effect {parts[1]!r}; it has {', '.join(by_name) or 'none'}")
        return by_name[parts[1]].params, f"effect {parts[1]} has", ()
    raise ConfigError(f"not a parameter; allowed are {', '.join(FORMS)}")


def lookup(scene: SceneParts, key: str) -> Parameter:
    """The number ``key`` names in ``scene``; a :class:`ConfigError` (one
    line, no option name) when it names none."""
    holder, what, sides = _holder(scene, key)
    name = key.split(".")[-1]
    fields = {f.name: f for f in dataclasses.fields(holder)}
    value = getattr(holder, name, None) if name in fields else None
    if not _numeric(value):
        numeric = [n for n in fields if _numeric(getattr(holder, n))]
        section = key.rsplit(".", 1)[0]
        raise ConfigError(f"no such {section} field: {what} no numeric field {name!r}; its "
                          f"numeric fields are {', '.join(numeric)}")
    meta = fields[name].metadata
    return Parameter(key, name, float(value), meta.get("unit", ""), meta.get("doc", ""),
                     meta.get("low"), meta.get("high"), bool(meta.get("low_open")),
                     bool(meta.get("high_open")), sides)


def value(scene: SceneParts, key: str) -> float:
    """The scene's value of ``key``."""
    return lookup(scene, key).value


def bounds(scene: SceneParts, key: str) -> tuple[float, float]:
    """The range the scene allows for ``key`` (see :meth:`Parameter.bounds`)."""
    return lookup(scene, key).bounds()


def parameter_keys(scene: SceneParts) -> list[str]:
    """Every parameter key of ``scene``: ``drive.freq`` when a membrane is
    driven at a frequency, then each numeric field of the drives, the
    device, the enabled effects and the sensor."""
    keys = [DRIVE_FREQ] if driven_sides(scene.drive) else []
    blocks = [(f"drive.{side}", signal) for side, signal in zip(SIDES, scene.drive)]
    blocks += [("device", scene.device)]
    blocks += [(f"effects.{e.name}", e.params) for e in scene.effects]
    blocks += [("sensor", scene.sensor)]
    for prefix, holder in blocks:
        keys += [f"{prefix}.{f.name}" for f in dataclasses.fields(holder)
                 if _numeric(getattr(holder, f.name))]
    return keys


def set_in(data: dict, key: str, new: Any) -> None:
    """Set the dotted ``key`` in a scene mapping ``data`` (as read from
    YAML; checked when the scene is built from it). ``drive.freq`` sets the
    ``freq`` of every membrane :func:`driven_sides` names; any other key
    sets the field it names, making the mappings on its way."""
    if key == DRIVE_FREQ:
        drive = data.get("drive") if isinstance(data.get("drive"), dict) else {}
        signals = [signal_from_mapping(drive.get(side), f"drive.{side}") for side in SIDES]
        sides = [SIDES[k] for k in driven_sides(signals)]
        if not sides:
            raise ConfigError("no membrane's drive has a freq field above 0")
        for side in sides:
            drive[side]["freq"] = new
        return
    parts = key.split(".")
    if not all(parts):
        raise ConfigError("empty field name")
    node = data
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:
            child = {}
            node[part] = child
        if not isinstance(child, dict):
            raise ConfigError(f"{part!r} is not a mapping")
        node = child
    node[parts[-1]] = new
