"""The target file: its format (:class:`TargetFile`, :class:`Target`,
:class:`Parameter`), reading it (:func:`load`) and its checks, each error
naming the field and what is allowed."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ... import scenes
from ...params import (
    ConfigError,
    check_field,
    check_known_fields,
    is_finite_number,
    name_of,
    quote,
)
from .. import orbits
from .kinds import KINDS
from .options import (
    BranchExistsOptions,
    BranchOptions,
    OnsetOptions,
    SweepPeakOptions,
    ThresholdOptions,
)
from .target import Target

#: largest target file read, characters (untrusted input, as a scene)
MAX_FILE_CHARS = 1_000_000
TOP_LEVEL = ("name", "description", "reference", "parameters", "starts", "targets")
TARGET_FIELDS = ("name", "kind", "source", "value", "tolerance", "weight", "scene", "set",
                 "measure", "measured", "note")
PARAMETER_FIELDS = ("low", "high", "why", "fit")


@dataclasses.dataclass(frozen=True)
class Parameter:
    """A scene field a calibration may move, within physical bounds."""
    key: str
    low: float
    high: float
    why: str
    fit: bool = True      # fitted by default (else only when named)


@dataclasses.dataclass(frozen=True)
class TargetFile:
    path: Path
    name: str
    description: str
    reference: str
    parameters: tuple[Parameter, ...]
    starts: tuple[tuple[tuple[str, float], ...], ...]
    targets: tuple[Target, ...]

    def target(self, name: str) -> Target:
        for t in self.targets:
            if t.name == name:
                return t
        raise ConfigError(f"no target {name!r} in {self.path}; it has "
                          f"{', '.join(t.name for t in self.targets)}")

    def subset(self, names: Sequence[str] | None) -> TargetFile:
        """The file with only the targets ``names`` (all when None or empty)."""
        if not names:
            return self
        chosen = tuple(self.target(n) for n in names)
        return dataclasses.replace(self, targets=chosen)


def targets_dir() -> Path:
    """Directory of the shipped target files: beside the shipped scenes
    (source tree or installed share dir)."""
    return scenes.scenes_dir().parent / "targets"


def resolve(name_or_path: str | Path) -> Path:
    """A shipped target file name (``paper``) or a path to one."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.exists():
        return path
    shipped = {p.stem: p for p in sorted(targets_dir().glob("*.yaml"))}
    key = str(name_or_path).removesuffix(".yaml")
    if key in shipped:
        return shipped[key]
    raise ConfigError(f"targets {str(name_or_path)!r}: no such file and no shipped target file "
                      f"of that name; shipped: {', '.join(shipped) or '(none)'}")


def load(name_or_path: str | Path) -> TargetFile:
    """Read and check a target file; a :class:`ConfigError` names the field
    and what is allowed."""
    path = resolve(name_or_path)
    data = scenes.read_yaml_file(path, "targets", MAX_FILE_CHARS)
    try:
        return from_mapping(data, path)
    except ConfigError as exc:
        raise ConfigError(f"targets {path}: {exc}") from None


def _text(value: Any, where: str, required: bool = False) -> str:
    if value is None and not required:
        return ""
    if not isinstance(value, str) or (required and not value.strip()):
        raise ConfigError(f"{where} = {quote(value)}: expected text")
    return value


def _number(value: Any, where: str, doc: str, low: float | None = None,
            low_open: bool = False) -> float:
    meta = {"unit": "-", "doc": doc, "low": low, "high": None, "low_open": low_open,
            "high_open": False, "choices": None}
    return float(check_field(where, value, meta))


def from_mapping(data: Any, path: Path | str = "<targets>") -> TargetFile:
    """Check a target file's mapping (as read from YAML) and build it."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"expected a mapping with {', '.join(TOP_LEVEL)}, got {quote(data)}")
    check_known_fields("", data, TOP_LEVEL)
    name = _text(data.get("name", Path(path).stem), "name", True)
    description = _text(data.get("description"), "description")
    reference = _text(data.get("reference"), "reference")
    parameters = _parameters(data.get("parameters"))
    targets = _targets(data.get("targets"))
    keys = [p.key for p in parameters]
    for target in targets:
        _check_scene(target, keys)
    starts = _starts(data.get("starts"), parameters)
    return TargetFile(Path(path), name, description, reference, parameters, starts, targets)


def _parameters(block: Any) -> tuple[Parameter, ...]:
    if block is None:
        return ()
    if not isinstance(block, Mapping):
        raise ConfigError(f"parameters = {quote(block)}: expected a mapping of scene keys "
                          "(device.gap, ...) to {low, high, why}")
    out = []
    for key, spec in block.items():
        where = f"parameters.{name_of(key)}"
        if not isinstance(key, str) or key.split(".")[0] not in ("device", "effects", "drive",
                                                                 "sensor"):
            raise ConfigError(f"{where}: expected a scene key device.FIELD, "
                              "effects.EFFECT.FIELD, drive.I|II.FIELD or sensor.FIELD")
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{where} = {quote(spec)}: expected a mapping with "
                              f"{', '.join(PARAMETER_FIELDS)}")
        check_known_fields(where, spec, PARAMETER_FIELDS)
        for field in ("low", "high"):
            if field not in spec:
                raise ConfigError(f"{where}.{field}: missing; a parameter needs its physical "
                                  "bounds low and high")
        low = _number(spec["low"], f"{where}.low", "lower physical bound", 0.0, True)
        high = _number(spec["high"], f"{where}.high", "upper physical bound", 0.0, True)
        if not low < high:
            raise ConfigError(f"{where}: low = {low:g} must be below high = {high:g}")
        fitted = spec.get("fit", True)
        if not isinstance(fitted, bool):
            raise ConfigError(f"{where}.fit = {quote(fitted)}: allowed values are true (fitted "
                              "unless --params says otherwise) and false (only when --params "
                              "names it)")
        out.append(Parameter(key, low, high, _text(spec.get("why"), f"{where}.why"), fitted))
    return tuple(out)


def _starts(block: Any, parameters: Sequence[Parameter]) -> tuple:
    if block is None:
        return ()
    if not isinstance(block, list):
        raise ConfigError(f"starts = {quote(block)}: expected a list of mappings of parameter "
                          "keys to values")
    by_key = {p.key: p for p in parameters}
    out = []
    for i, start in enumerate(block):
        where = f"starts[{i}]"
        if not isinstance(start, Mapping):
            raise ConfigError(f"{where} = {quote(start)}: expected a mapping of parameter keys "
                              "to values")
        values = []
        for key, value in start.items():
            if key not in by_key:
                raise ConfigError(f"{where}.{name_of(key)}: not one of the parameters; allowed: "
                                  f"{', '.join(by_key) or '(none)'}")
            p = by_key[key]
            meta = {"unit": "-", "doc": f"start within the bounds of {key}", "low": p.low,
                    "high": p.high, "low_open": False, "high_open": False, "choices": None}
            values.append((key, float(check_field(f"{where}.{key}", value, meta))))
        out.append(tuple(values))
    return tuple(out)


def _targets(block: Any) -> tuple[Target, ...]:
    if not isinstance(block, list) or not block:
        raise ConfigError(f"targets = {quote(block)}: expected a non-empty list of targets, "
                          f"each with {', '.join(TARGET_FIELDS)}")
    out = []
    names = set()
    for i, spec in enumerate(block):
        where = f"targets[{i}]"
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{where} = {quote(spec)}: expected a mapping with "
                              f"{', '.join(TARGET_FIELDS)}")
        check_known_fields(where, spec, TARGET_FIELDS)
        name = _text(spec.get("name"), f"{where}.name", True)
        where = f"targets[{i}] ({name})"
        if name in names:
            raise ConfigError(f"{where}.name: named twice; target names are unique")
        names.add(name)
        kind = spec.get("kind")
        if kind not in KINDS:
            raise ConfigError(f"{where}.kind = {quote(kind)}: allowed values are "
                              f"{', '.join(KINDS)}")
        for field in ("source", "value", "tolerance", "scene"):
            if field not in spec:
                raise ConfigError(f"{where}.{field}: missing; every target says its source, "
                                  "value, tolerance and scene")
        source = _text(spec["source"], f"{where}.source", True)
        value = _number(spec["value"], f"{where}.value", "published value")
        raw = spec["tolerance"]
        if isinstance(raw, str) and raw.strip().endswith("%"):
            try:
                number: Any = float(raw.strip()[:-1])
            except ValueError:
                number = raw
            percent = _number(number, f"{where}.tolerance",
                              "tolerance in the value's unit, or a percentage of it (2%)",
                              0.0, True)
            tolerance = abs(value) * percent / 100.0
            if tolerance == 0.0:
                raise ConfigError(f"{where}.tolerance = {quote(raw)}: a percentage of a value "
                                  "of 0 is 0; give the tolerance in the value's unit")
        else:
            tolerance = _number(raw, f"{where}.tolerance",
                                "tolerance in the value's unit, or a percentage of it (2%)",
                                0.0, True)
        weight = _number(spec.get("weight", 1.0), f"{where}.weight", "weight, >= 0", 0.0)
        scene = _text(spec["scene"], f"{where}.scene", True)
        overrides = spec.get("set") or {}
        if not isinstance(overrides, Mapping):
            raise ConfigError(f"{where}.set = {quote(overrides)}: expected a mapping of scene "
                              "keys to values (as --set takes them)")
        options_class = KINDS[kind].options
        measure = options_class.from_mapping(spec.get("measure"), f"{where}.measure")
        measured = spec.get("measured")
        if measured is not None:
            measured = _number(measured, f"{where}.measured", "the experiment's value")
        out.append(Target(name, kind, source, value, tolerance, weight, scene,
                          tuple((str(k), v) for k, v in overrides.items()), measure, measured,
                          _text(spec.get("note"), f"{where}.note")))
    return tuple(out)


def _check_scene(target: Target, keys: Sequence[str]) -> None:
    """The target's scene loads with its overrides and has every parameter
    the calibration may move, and the measurement's keys exist."""
    where = f"target {target.name}"
    try:
        scene = scenes.load(target.scene, target.overrides)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    from ..fit import parameter_value
    for key in keys:
        try:
            parameter_value(scene, key)
        except ConfigError as exc:
            detail = str(exc).split(": ", 1)[-1]
            raise ConfigError(f"parameters.{key}: not a field of {target.name}'s scene "
                              f"{target.scene} ({detail})") from None
    options = target.measure
    if isinstance(options, (BranchOptions, BranchExistsOptions, ThresholdOptions)):
        for field in ("param", "param2"):
            value = getattr(options, field, "")
            if not isinstance(value, str):
                raise ConfigError(f"{where}.measure.{field} = {quote(value)}: expected a scene "
                                  "key (drive.freq, drive.I.ratio, drive.II.phase, device.gap, ...)")
        for field in ("window_low", "window_high"):
            value = getattr(options, field, None)
            if value is not None and not is_finite_number(value):
                raise ConfigError(f"{where}.measure.{field} = {quote(value)}: expected a number "
                                  "(a value of the continuation parameter)")
        try:
            space = orbits.ParameterSpace(target.scene, target.overrides)
            space.value(options.param)
            if isinstance(options, ThresholdOptions):
                space.value(options.param2)
        except ConfigError as exc:
            raise ConfigError(f"{where}.measure: {exc}") from None
        if options.start == options.end:
            raise ConfigError(f"{where}.measure: start = end = {options.start:g}; the "
                              "continuation needs a range")
    if isinstance(options, SweepPeakOptions) and options.start == options.end:
        raise ConfigError(f"{where}.measure: start = end = {options.start:g}; a sweep "
                          "needs a range")
    if isinstance(options, SweepPeakOptions):   # the sweep must fit in memory
        from ..experiments import check_sample_budget
        check_sample_budget(abs(options.end - options.start) / options.rate, options.sample_rate,
                            "its sweep", f"{where}.measure.rate/sample_rate")
    if isinstance(options, OnsetOptions):
        try:
            orbits.ParameterSpace(target.scene, target.overrides)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
