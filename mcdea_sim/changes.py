"""Devices that change during a run: parameter steps and ramps at set times.

A scene may schedule changes of its device and effect parameters (the
``changes`` block): a step sets values at a time, a ramp moves them
linearly from the values they hold at its start to the values given, in
equal steps of ``step`` seconds (default :data:`RAMP_STEP`), reaching them
at ``to``::

    changes:
      - {at: 10.0, set: {effects.viscosity.eta: 450}}
      - {at: 20.0, ramp: {to: 30.0, set: {device.gap: 1.5e-3}}}

Every parameter is runtime data in the input array ``u`` (see
:class:`mcdea_sim.model.Model`), so a change compiles nothing: the
:class:`~mcdea_sim.simulator.Simulator` integrates exactly to each change
time (an exact cut, as a command is), writes the new values into ``u`` and
goes on; it logs each change (:attr:`Simulator.parameter_changes`), the
recorder writes them to the ``/mcdea/parameter_change`` channel and replay
re-applies them from the recorded scene. Keys are named as ``--set`` names
them: ``device.FIELD`` and ``effects.EFFECT.FIELD`` (numeric fields of
effects the scene enables; not options that choose code, such as
``gent.law``).

:class:`ParameterSlots` writes parameter values into ``u``: for each key it
finds the slots of ``u`` it moves and, where they are affine in the value
(gap, viscosity, mass, ... ), writes them with one multiply-add (the twin
writes every member's parameters at every update); otherwise it
recomputes the parameter block (:func:`mcdea_sim.model.parameter_values`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from . import effects as effect_registry
from .device import DeviceParams
from .model import parameter_values
from .params import (
    ConfigError,
    check_known_fields,
    is_finite_number,
    name_of,
    quote,
    yaml12_number,
)

#: default time between the values of a ramp, s (each is an exact cut)
RAMP_STEP = 1e-3
#: most entries a changes block may hold (scene files are untrusted input)
MAX_ENTRIES = 10_000
#: most values one ramp may take (duration / step)
MAX_RAMP_STEPS = 100_000_000
#: relative size of the probes that find a key's slots and check they are affine
PROBE = 1e-3
#: largest relative misfit of an affine slot at a third probe
AFFINE_TOLERANCE = 1e-12
#: the name of a changes entry's fields
ENTRY_FIELDS = ("at", "set", "ramp")
RAMP_FIELDS = ("to", "set", "step")


@dataclasses.dataclass(frozen=True)
class Change:
    """One scheduled change: at ``at`` (s) set ``values`` (a step), or
    with ``until`` ramp to them, reaching them at ``until`` (s) in steps of
    ``step`` (s) from the values they held at ``at`` (``start``)."""
    at: float
    values: tuple[tuple[str, float], ...]
    until: float | None = None
    step: float = RAMP_STEP
    start: tuple[tuple[str, float], ...] = ()

    @property
    def is_ramp(self) -> bool:
        return self.until is not None

    @property
    def end(self) -> float:
        return self.at if self.until is None else self.until

    def as_dict(self) -> dict:
        values = {k: v for k, v in self.values}
        if self.until is None:
            return {"at": self.at, "set": values}
        return {"at": self.at, "ramp": {"to": self.until, "set": values, "step": self.step}}


@dataclasses.dataclass(frozen=True)
class ParameterChange:
    """A change the simulator applied: ``key`` took ``value`` at ``time`` (s)."""
    time: float
    key: str
    value: float

    def as_dict(self) -> dict:
        return {"time": self.time, "key": self.key, "value": self.value}


# ---- keys ---------------------------------------------------------------------
def runtime_keys(device: DeviceParams, effects: Sequence[effect_registry.Effect]) -> list[str]:
    """Every key a change (or the twin) may move: the numeric fields of the
    device and of the enabled effects."""
    keys = [f"device.{f.name}" for f in dataclasses.fields(device) if _numeric(getattr(device, f.name))]
    for effect in effects:
        keys += [f"effects.{effect.name}.{f.name}" for f in dataclasses.fields(effect.params)
                 if _numeric(getattr(effect.params, f.name))]
    return keys


def _numeric(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_key(key: Any, device: DeviceParams, effects: Sequence[effect_registry.Effect],
              where: str) -> str:
    """``key`` if it names a parameter that can change at run time; else a
    :class:`ConfigError` naming ``where`` and the allowed keys."""
    allowed = runtime_keys(device, effects)
    if not isinstance(key, str) or key not in allowed:
        text = name_of(key)
        hint = ""
        if isinstance(key, str):
            parts = key.split(".")
            enabled = {e.name for e in effects}
            if parts[0] == "effects" and len(parts) == 3 and parts[1] not in enabled:
                hint = (f" (the scene does not enable the effect {parts[1]!r}; it has "
                        f"{', '.join(sorted(enabled))})")
            elif parts[0] not in ("device", "effects"):
                hint = " (only device.FIELD and effects.EFFECT.FIELD are runtime parameters)"
        raise ConfigError(f"{where}.{text}: not a parameter that can change during a run{hint}; "
                          f"allowed: {', '.join(allowed)}")
    return key


def current_value(key: str, device: DeviceParams, effects: Sequence[effect_registry.Effect]) -> float:
    """The value of a runtime key in ``device`` / ``effects``."""
    parts = key.split(".")
    if parts[0] == "device":
        return float(getattr(device, parts[1]))
    effect = next(e for e in effects if e.name == parts[1])
    return float(getattr(effect.params, parts[2]))


def with_values(device: DeviceParams, effects: Sequence[effect_registry.Effect],
                values: Mapping[str, float], where: str = "changes"
                ) -> tuple[DeviceParams, list[effect_registry.Effect]]:
    """``device`` and ``effects`` with runtime keys set to ``values``, checked
    as a scene is (an error names ``where``, the field and its range). An
    effect whose new values choose other code is refused."""
    device_block = {k.split(".")[1]: v for k, v in values.items() if k.startswith("device.")}
    if device_block:
        data = dataclasses.asdict(device) | device_block
        try:
            device = DeviceParams.from_mapping(data, "device")
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    out = []
    for effect in effects:
        prefix = f"effects.{effect.name}."
        block = {k[len(prefix):]: v for k, v in values.items() if k.startswith(prefix)}
        if not block:
            out.append(effect)
            continue
        try:
            moved = effect_registry.create(effect.name, dataclasses.asdict(effect.params) | block)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        if moved.variant() != effect.variant():
            raise ConfigError(f"{where}: {', '.join(prefix + k for k in block)} = "
                              f"{', '.join(quote(v) for v in block.values())} chooses other "
                              f"compiled code for effect {effect.name!r} (options "
                              f"{effect.variant()} -> {moved.variant()}); only values that keep "
                              "the code can change during a run")
        out.append(moved)
    return device, out


# ---- the scene block ------------------------------------------------------------
def _time(value: Any, where: str) -> float:
    value = yaml12_number(value)
    if not is_finite_number(value) or value < 0:
        raise ConfigError(f"{where} = {quote(value)}: expected a time in [0, inf) s")
    return float(value)


def _values(block: Any, where: str, device, effects) -> dict[str, float]:
    if not isinstance(block, Mapping) or not block:
        raise ConfigError(f"{where} = {quote(block)}: expected a mapping of parameter to value, "
                          "e.g. {effects.viscosity.eta: 450}")
    out = {}
    for key, value in block.items():
        check_key(key, device, effects, where)
        value = yaml12_number(value)
        if not is_finite_number(value):
            raise ConfigError(f"{where}.{key} = {quote(value)}: expected a number")
        out[key] = float(value)
    return out


def parse(block: Any, device: DeviceParams, effects: Sequence[effect_registry.Effect]
          ) -> tuple[Change, ...]:
    """Validate a scene's ``changes`` block against its device and effects.

    An error names the entry (``changes[2].ramp.to``), the field and what
    is allowed: times are finite and not negative, a ramp ends after it
    starts, keys are runtime parameters, every value (and every state the
    schedule passes through) is within the field's range, and two entries
    never move one key at the same time (overlapping ramps)."""
    if block is None:
        return ()
    if not isinstance(block, (list, tuple)):
        raise ConfigError(f"changes = {quote(block)}: expected a list of "
                          "{at: T, set: {KEY: VALUE}} or {at: T, ramp: {to: T1, set: {...}}}")
    if len(block) > MAX_ENTRIES:
        raise ConfigError(f"changes: {len(block)} entries; at most {MAX_ENTRIES}")
    entries = []
    for i, item in enumerate(block):
        where = f"changes[{i}]"
        if not isinstance(item, Mapping):
            raise ConfigError(f"{where} = {quote(item)}: expected a mapping with at and set "
                              "(a step) or at and ramp")
        check_known_fields(where, item, ENTRY_FIELDS)
        if "at" not in item:
            raise ConfigError(f"{where}.at: missing; the time of the change, s")
        at = _time(item["at"], f"{where}.at")
        if ("set" in item) == ("ramp" in item):
            raise ConfigError(f"{where}: give exactly one of set (a step) or ramp")
        if "set" in item:
            values = _values(item["set"], f"{where}.set", device, effects)
            entries.append((i, Change(at, tuple(values.items()))))
            continue
        ramp = item["ramp"]
        if not isinstance(ramp, Mapping):
            raise ConfigError(f"{where}.ramp = {quote(ramp)}: expected a mapping with to, set "
                              "and optionally step")
        check_known_fields(f"{where}.ramp", ramp, RAMP_FIELDS)
        for key in ("to", "set"):
            if key not in ramp:
                raise ConfigError(f"{where}.ramp.{key}: missing")
        until = _time(ramp["to"], f"{where}.ramp.to")
        if not until > at:
            raise ConfigError(f"{where}.ramp.to = {quote(ramp['to'])}: must be after at = {at!r} s")
        step = yaml12_number(ramp.get("step", RAMP_STEP))
        if not is_finite_number(step) or step <= 0:
            raise ConfigError(f"{where}.ramp.step = {quote(step)}: expected a time in (0, inf) s")
        if (until - at) / step > MAX_RAMP_STEPS:
            raise ConfigError(f"{where}.ramp.step = {step!r}: {(until - at) / step:.3g} values "
                              f"from {at!r} to {until!r} s; at most {MAX_RAMP_STEPS}")
        values = _values(ramp["set"], f"{where}.ramp.set", device, effects)
        entries.append((i, Change(at, tuple(values.items()), until, float(step))))
    # in time order (stable: entries at one time apply in file order)
    entries.sort(key=lambda e: e[1].at)
    state = {}
    busy: dict[str, tuple[float, int]] = {}   # key -> (end of the entry moving it, entry index)
    out = []
    for i, change in entries:
        where = f"changes[{i}]"
        for key, _ in change.values:
            if key in busy and change.at < busy[key][0]:
                raise ConfigError(f"{where}: {key} at {change.at!r} s while changes[{busy[key][1]}] "
                                  f"ramps it until {busy[key][0]!r} s; one change of a key at a time")
            busy[key] = (change.end, i)
        start = tuple((k, state.get(k, current_value(k, device, effects))) for k, _ in change.values)
        state.update(dict(change.values))
        with_values(device, effects, state, where)   # every state passed through is a valid device
        out.append(dataclasses.replace(change, start=start) if change.is_ramp else change)
    return tuple(out)


def to_source(changes: Sequence[Change]) -> list[dict]:
    """The ``changes`` block of a scene mapping (entries in time order)."""
    return [c.as_dict() for c in changes]


# ---- the schedule a simulator follows --------------------------------------------
class Schedule:
    """When the values of a scene's :class:`Change` entries take effect.

    A step takes effect at its time; a ramp at ``at + j * step`` for
    ``j = 1, 2, ...`` and at its end, each time with the value
    ``start + (target - start) * min(j * step / (to - at), 1)``. These are
    the cut times of the simulator (:meth:`next_time`)."""

    def __init__(self, changes: Sequence[Change]) -> None:
        self.changes = tuple(sorted(changes, key=lambda c: c.at))
        self.keys = tuple(dict.fromkeys(k for c in self.changes for k, _ in c.values))

    def __bool__(self) -> bool:
        return bool(self.changes)

    def next_time(self, after: float) -> float | None:
        """The first time after ``after`` (s) at which a value changes, or None."""
        best = math.inf
        for c in self.changes:
            if c.until is None:
                if c.at > after:
                    best = min(best, c.at)
                continue
            if after < c.at:
                best = min(best, min(c.until, c.at + c.step))
                continue
            if after >= c.until:
                continue
            j = math.floor((after - c.at) / c.step + 1e-9) + 1
            best = min(best, min(c.at + j * c.step, c.until))
        return None if best == math.inf else best

    def values_at(self, t: float) -> dict[str, float]:
        """The value of every scheduled key at ``t`` (s) that an entry has set
        by then (keys no entry has reached yet are left out)."""
        out: dict[str, float] = {}
        for c in self.changes:   # in time order: a later entry wins
            if t < c.at:
                break
            if c.until is None:
                out.update(dict(c.values))
                continue
            start = dict(c.start)
            if t >= c.until:
                out.update(dict(c.values))
                continue
            j = math.floor((t - c.at) / c.step + 1e-9)
            fraction = min(j * c.step / (c.until - c.at), 1.0)
            for key, target in c.values:
                out[key] = start[key] + (target - start[key]) * fraction
        return out


# ---- writing values into u ---------------------------------------------------------
class ParameterSlots:
    """Write values of runtime keys into the parameter block of ``u``.

    Parameters
    ----------
    device, effects:
        The device and effects of the model (the base values: every key not
        written keeps its value from them).
    keys:
        The runtime keys to write (checked: :func:`check_key`).
    where:
        What names the keys in errors (``changes``, ``--params``).
    """

    def __init__(self, device: DeviceParams, effects: Sequence[effect_registry.Effect],
                 keys: Sequence[str], where: str = "--params") -> None:
        self.device = device
        self.effects = list(effects)
        self.keys = tuple(check_key(k, device, effects, where) for k in keys)
        self.base = np.array([current_value(k, device, effects) for k in self.keys])
        names = tuple(parameter_values(device, effects))
        self.names = names
        base_block = self.block({})
        touched: list[np.ndarray] = []
        self._affine: list[tuple[np.ndarray, np.ndarray] | None] = []
        for i, key in enumerate(self.keys):
            v0 = self.base[i] if self.base[i] != 0.0 else 1.0
            probes = [v0 * (1.0 + PROBE), v0 * (1.0 - PROBE), v0 * (1.0 + 2.0 * PROBE)]
            try:
                blocks = [self.block({key: p}) for p in probes]
            except ConfigError:   # a value at the edge of its range: use the exact path
                touched.append(np.arange(len(names)))
                self._affine.append(None)
                continue
            moved = np.flatnonzero((blocks[0] != base_block) | (blocks[1] != base_block))
            touched.append(moved)
            slope = (blocks[0][moved] - blocks[1][moved]) / (probes[0] - probes[1])
            offset = blocks[0][moved] - slope * probes[0]
            predicted = slope * probes[2] + offset
            scale = np.maximum(np.abs(blocks[2][moved]), 1e-300)
            affine = bool(np.all(np.abs(predicted - blocks[2][moved]) <= AFFINE_TOLERANCE * scale))
            self._affine.append((slope, offset) if affine else None)
        #: index (into the parameter block) of the slots each key moves
        self.slots = touched
        together = np.concatenate(touched) if touched else np.zeros(0, np.int64)
        #: whether one multiply-add per key writes them (affine, no slot shared by two keys)
        self.fast = (all(a is not None for a in self._affine)
                     and len(np.unique(together)) == len(together))
        self.index = np.unique(together).astype(np.int64)

    def block(self, values: Mapping[str, float]) -> np.ndarray:
        """The whole parameter block with ``values`` set (checked as a scene is)."""
        device, effects = with_values(self.device, self.effects, values)
        return np.array(list(parameter_values(device, effects).values()), dtype=float)

    def slot_values(self, values: np.ndarray) -> np.ndarray:
        """Values of the slots :attr:`index` for rows of key values
        (``values[m, i]``: key ``i`` of row ``m``); one row per row."""
        values = np.atleast_2d(np.asarray(values, dtype=float))
        out = np.empty((values.shape[0], len(self.index)))
        if self.fast:
            position = {int(s): j for j, s in enumerate(self.index)}
            for i, (slope, offset) in enumerate(self._affine):   # type: ignore[misc]
                cols = [position[int(s)] for s in self.slots[i]]
                out[:, cols] = values[:, i:i + 1] * slope + offset
            return out
        for m, row in enumerate(values):
            out[m] = self.block(dict(zip(self.keys, row.tolist())))[self.index]
        return out


__all__ = ["RAMP_STEP", "Change", "ParameterChange", "ParameterSlots", "Schedule", "check_key",
           "parse", "runtime_keys", "to_source", "with_values"]
