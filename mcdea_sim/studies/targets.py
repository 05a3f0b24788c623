"""Calibration targets: published numbers, each with the measurement that
reproduces it.

A target file (YAML; the paper's is ``targets/paper.yaml``) lists

``parameters``
    the scene fields a calibration may move (``device.gap``, ...), each
    with its physical bounds (``low``, ``high``), why they are the bounds
    (``why``) and whether it is fitted unless others are named (``fit``);
``starts``
    starting points of the fit (mappings of some of those keys to values);
``targets``
    the published numbers, each with its ``kind`` (how it is measured, one
    of :data:`KINDS`), ``source`` (figure or table of the publication),
    ``value`` and ``tolerance`` (its unit: Hz, s, or the second
    parameter's), ``weight``, the ``scene`` and its ``set`` overrides, and
    the kind's ``measure`` options.

Every measurement runs through the public functions of
:mod:`mcdea_sim.studies.experiments` (sweeps), :mod:`mcdea_sim.studies.orbits`
(continuation, bifurcations, two-parameter curves) and the scene's own
simulator (brute-force runs). One :class:`Evaluation` holds what was
computed at one parameter point, so targets measured from the same
computation (two peaks of one sweep, two period doublings of one branch)
share it.

A measurement says whether what it looks for exists. Where it does not (a
period doubling the branch never reaches), it still gives a value that
joins the real one continuously where the thing appears (the frequency of
the multiplier nearest -1; the second parameter's start value; a capped
onset time) and a ``gap``: how far it is from existing (``1 - |mu|``, or
minus the growth rate). :func:`residuals` turns both into numbers a least
squares fit can use: ``(value - published) / tolerance`` and
``gap`` over the scale of its unit.

To add a kind: a :class:`~mcdea_sim.params.Params` subclass for its
``measure`` options, a function ``measure(evaluation, target) ->
Measurement``, a function giving the command that measures it, and an entry
in :data:`KINDS`.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenes
from ..params import (
    ConfigError,
    Params,
    check_field,
    is_finite_number,
    name_of,
    param,
    quote,
)
from . import experiments, orbits

#: residual of a target whose measurement found nothing to measure (no
#: peak of that kind, no fold) or failed, in tolerances
MISSING_RESIDUAL = 3.0
#: gap (``1 - |mu|`` of the multiplier nearest -1) counted as one
#: tolerance in the existence residual of a period doubling: a period
#: doubling that is missing is a qualitative miss, so a multiplier 0.3 %
#: short of -1 already costs :data:`MISSING_RESIDUAL`
MULTIPLIER_GAP_SCALE = 0.001
#: a growth rate (1/s) this far below zero counts one tolerance (onset)
GROWTH_GAP_SCALE = 0.5
#: unit of a measurement's gap -> the gap counted as one tolerance ("flag":
#: present or not, the gap is 1)
GAP_SCALES = {"multiplier": MULTIPLIER_GAP_SCALE, "growth": GROWTH_GAP_SCALE, "flag": 1.0}
#: a real multiplier: imaginary part below this fraction of its modulus
REAL_TOL = 1e-9
#: largest target file read, characters (untrusted input, as a scene)
MAX_FILE_CHARS = 1_000_000
TOP_LEVEL = ("name", "description", "reference", "parameters", "starts", "targets")
TARGET_FIELDS = ("name", "kind", "source", "value", "tolerance", "weight", "scene", "set",
                 "measure", "measured", "note")
PARAMETER_FIELDS = ("low", "high", "why", "fit")
PICKS = ("highest", "lowest", "nearest")


# ---- measure options, one class per kind ------------------------------------------
#: ``param`` under another name: a field of these classes is called ``param``
declare = param


@dataclasses.dataclass(frozen=True)
class SweepPeakOptions(Params):
    """A chirp sweep (``mcdea-sim sweep``) and the peak of one kind."""
    section = "measure"
    start: float = declare(0.0, "Hz", "start frequency of the sweep", 0.0, 1e5)
    end: float = declare(120.0, "Hz", "end frequency of the sweep", 0.0, 1e5)
    rate: float = declare(1.0, "Hz/s", "sweep rate", 0.0, 1e5, low_open=True)
    sample_rate: float = declare(2000.0, "Hz", "samples per second analysed", 0.0, 1e7,
                               low_open=True)
    harmonic: str = declare("primary", "", "response harmonic of the peak",
                          choices=("super", "primary", "sub"))
    mode: str = declare("in-phase", "", "mode of the peak", choices=("in-phase", "antiphase"))


@dataclasses.dataclass(frozen=True)
class BranchOptions(Params):
    """A continuation of periodic orbits in ``param`` over ``[start, end]``
    (``mcdea-sim orbits``) and the bifurcation picked on it."""
    section = "measure"
    param: str = declare("drive.freq", None, "continuation parameter")
    start: float = declare(0.0, "-", "start of the continuation range", None, None)
    end: float = declare(1.0, "-", "end of the continuation range", None, None)
    pick: str = declare("nearest", "", "which bifurcation of the window (nearest: to the "
                      "published value)", choices=PICKS)
    window_low: float | None = declare(None, None, "bifurcations below this are not this "
                                     "target's (default: the whole range)")
    window_high: float | None = declare(None, None, "bifurcations above this are not this "
                                      "target's (default: the whole range)")
    settle: float = declare(4.0, "s", "brute-force run before shooting", 0.0, 1e3, low_open=True)
    max_step: float = declare(0.01, "-", "largest continuation step (scaled; 1 is the range): "
                            "small enough not to step over a narrow period-doubling interval",
                            0.0, 1.0, low_open=True)


@dataclasses.dataclass(frozen=True)
class BranchExistsOptions(Params):
    """A continuation with the period-two branches switched onto."""
    section = "measure"
    param: str = declare("drive.freq", None, "continuation parameter")
    start: float = declare(0.0, "-", "start of the continuation range", None, None)
    end: float = declare(1.0, "-", "end of the continuation range", None, None)
    settle: float = declare(4.0, "s", "brute-force run before shooting", 0.0, 1e3, low_open=True)
    max_step: float = declare(0.01, "-", "largest continuation step (scaled)", 0.0, 1.0,
                            low_open=True)


@dataclasses.dataclass(frozen=True)
class ThresholdOptions(Params):
    """A bifurcation of a one-parameter continuation followed in a second
    parameter (``orbits --follow``), and the extreme of the second parameter
    along the curve (where the bifurcation appears)."""
    section = "measure"
    bifurcation: str = declare("fold", "", "kind of bifurcation followed",
                             choices=("fold", "period_doubling"))
    param: str = declare("drive.freq", None, "first continuation parameter")
    start: float = declare(0.0, "-", "start of the first continuation's range", None, None)
    end: float = declare(1.0, "-", "end of the first continuation's range", None, None)
    pick: str = declare("highest", "", "which bifurcation of the range is followed",
                      choices=("highest", "lowest"))
    param2: str = declare("drive.I.ratio", None, "second parameter")
    to2: float = declare(0.0, "-", "where the curve takes the second parameter", None, None)
    extreme: str = declare("min", "", "the threshold is the curve's smallest (min) or largest "
                         "(max) value of the second parameter", choices=("min", "max"))
    settle: float = declare(4.0, "s", "brute-force run before shooting", 0.0, 1e3, low_open=True)
    max_step: float = declare(0.01, "-", "largest step of the first continuation (scaled)",
                            0.0, 1.0, low_open=True)
    max_points: int = declare(200, "-", "points of the curve", 2, 100000)


@dataclasses.dataclass(frozen=True)
class OnsetOptions(Params):
    """A brute-force run from the scene's initial state, the amplitude of
    the response at half the drive frequency in windows, and the time it
    sets in."""
    section = "measure"
    duration: float = declare(30.0, "s", "length of the run", 0.0, 1e4, low_open=True)
    coordinate: str = declare("d_I", "", "the response analysed: a magnet, or the in-phase "
                            "(d_I + d_II)/2 or antiphase (d_I - d_II)/2 coordinate",
                            choices=("d_I", "d_II", "in_phase", "antiphase"))
    window_periods: int = declare(16, "-", "analysis window, drive periods (even: a whole number "
                                "of subharmonic periods)", 2, 100000)
    level: float = declare(0.5, "-", "onset: the subharmonic amplitude reaches this fraction of "
                         "its settled value", 0.0, 1.0, low_open=True, high_open=True)
    settled_m: float = declare(1e-4, "m", "a subharmonic amplitude above this at the end of the "
                             "run counts as set in", 0.0, 1.0, low_open=True)
    reference_m: float = declare(1e-3, "m", "settled amplitude assumed when the run ends before "
                               "the onset (the growth is extrapolated to it)", 0.0, 1.0,
                               low_open=True)
    cap: float = declare(300.0, "s", "longest onset reported (no growth: this)", 0.0, 1e6,
                       low_open=True)
    seed_m: float = declare(0.0, "m", "added to d_I at the start (0: the scene's state; its "
                          "asymmetry is round-off)", 0.0, 1.0)


# ---- file ---------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Parameter:
    """A scene field a calibration may move, within physical bounds."""
    key: str
    low: float
    high: float
    why: str
    fit: bool = True      # fitted by default (else only when named)


@dataclasses.dataclass(frozen=True)
class Target:
    """One published number and how it is measured."""
    name: str
    kind: str
    source: str
    value: float
    tolerance: float
    weight: float
    scene: str
    set: tuple[tuple[str, Any], ...]
    measure: Params
    measured: float | None = None     # the experiment's number, where published (not fitted)
    note: str = ""

    @property
    def overrides(self) -> dict[str, Any]:
        return dict(self.set)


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
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"targets {path}: cannot read: {exc}") from exc
    if len(text) > MAX_FILE_CHARS:
        raise ConfigError(f"targets {path}: {len(text)} characters; at most {MAX_FILE_CHARS}")
    import yaml
    try:
        data = scenes.safe_yaml(text)
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        raise ConfigError(f"targets {path}: not valid YAML: {detail}") from None
    except ConfigError as exc:
        raise ConfigError(f"targets {path}: {exc}") from None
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
    for key in data:
        if key not in TOP_LEVEL:
            raise ConfigError(f"{name_of(key)}: unknown field; allowed: {', '.join(TOP_LEVEL)}")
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
        for field in spec:
            if field not in PARAMETER_FIELDS:
                raise ConfigError(f"{where}.{name_of(field)}: unknown field; allowed: "
                                  f"{', '.join(PARAMETER_FIELDS)}")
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
        for field in spec:
            if field not in TARGET_FIELDS:
                raise ConfigError(f"{where}.{name_of(field)}: unknown field; allowed: "
                                  f"{', '.join(TARGET_FIELDS)}")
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
    from .fit import parameter_value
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
    if isinstance(options, OnsetOptions):
        try:
            orbits.ParameterSpace(target.scene, target.overrides)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None


# ---- measurements ---------------------------------------------------------------------
@dataclasses.dataclass
class Measurement:
    """What one target's measurement found.

    ``value`` is in the target's unit. ``exists`` says whether the thing
    measured was found; where not, ``value`` is the continuous stand-in
    (module docstring) or None (nothing to stand in) and ``gap`` how far
    it is from existing (0 when it exists)."""
    value: float | None
    exists: bool
    gap: float = 0.0
    gap_unit: str = "flag"     # a key of GAP_SCALES
    detail: dict = dataclasses.field(default_factory=dict)
    failure: str = ""

    def as_dict(self) -> dict:
        return {"value": self.value, "exists": self.exists, "gap": self.gap,
                "gap_unit": self.gap_unit, "detail": self.detail, "failure": self.failure}

    @classmethod
    def from_dict(cls, d: Mapping) -> Measurement:
        return cls(d["value"], d["exists"], d.get("gap", 0.0), d.get("gap_unit", "flag"),
                   dict(d.get("detail", {})), d.get("failure", ""))


def residuals(target: Target, m: Measurement) -> tuple[float, float]:
    """``(value residual, existence residual)`` of a measurement, in
    tolerances and weighted: ``(value - published) / tolerance`` and
    ``gap`` over its unit's scale (:data:`GAP_SCALES`; at most
    :data:`MISSING_RESIDUAL`, and that where there is nothing
    to measure)."""
    w = math.sqrt(target.weight)
    if m.value is None:
        return 0.0, w * MISSING_RESIDUAL
    r_value = (m.value - target.value) / target.tolerance
    r_exist = 0.0 if m.exists else min(MISSING_RESIDUAL,
                                                   max(m.gap, 0.0) / GAP_SCALES[m.gap_unit])
    return w * r_value, w * r_exist


def met(target: Target, m: Measurement) -> bool:
    """Within the tolerance and found."""
    return m.exists and m.value is not None and abs(m.value - target.value) <= target.tolerance


class Evaluation:
    """Everything computed at one parameter point, shared by the targets.

    Parameters
    ----------
    values:
        Scene keys -> values set on every target's scene (the calibrated
        parameters, and ``--set`` values).
    """

    def __init__(self, values: Mapping[str, float] | None = None) -> None:
        self.values = {k: float(v) if is_finite_number(v) else v
                       for k, v in (values or {}).items()}
        self._cache: dict[tuple, Any] = {}

    def overrides(self, target: Target) -> dict[str, Any]:
        return {**target.overrides, **self.values}

    def cached(self, key: tuple, compute: Callable[[], Any]) -> Any:
        if key not in self._cache:
            try:
                self._cache[key] = (True, compute())
            except (ConfigError, orbits.OrbitFailure, ArithmeticError, ValueError) as exc:
                reason = exc.reason if isinstance(exc, orbits.OrbitFailure) else str(exc)
                self._cache[key] = (False, " ".join(reason.split()))
        ok, result = self._cache[key]
        if not ok:
            raise _Failed(result)
        return result

    def measure(self, target: Target) -> Measurement:
        try:
            return KINDS[target.kind].measure(self, target)
        except _Failed as exc:
            return Measurement(None, False, failure=str(exc))

    def measure_all(self, targets: Sequence[Target]) -> dict[str, Measurement]:
        return {t.name: self.measure(t) for t in targets}


class _Failed(Exception):
    pass


def _key(target: Target, ev: Evaluation, *extra) -> tuple:
    return (target.scene, tuple(sorted((k, repr(v)) for k, v in ev.overrides(target).items())),
            *extra)


def _set_args(overrides: Mapping[str, Any]) -> str:
    return "".join(f" --set {k}={v!r}" if isinstance(v, float) else f" --set {k}={v}"
                   for k, v in overrides.items())


# -- sweep peaks
def _sweep(ev: Evaluation, target: Target):
    o: SweepPeakOptions = target.measure

    def compute():
        scene = scenes.load(target.scene, ev.overrides(target))
        return experiments.sweep(scene, o.start, o.end, o.rate, o.sample_rate).peaks
    return ev.cached(_key(target, ev, "sweep", o.start, o.end, o.rate, o.sample_rate), compute)


def measure_sweep_peak(ev: Evaluation, target: Target) -> Measurement:
    """The drive frequency of the largest peak of the harmonic and mode asked for."""
    o: SweepPeakOptions = target.measure
    peaks = _sweep(ev, target)
    match = [p for p in peaks if p.harmonic == o.harmonic and p.mode == o.mode]
    detail = {"peaks": [[p.drive_hz, p.amplitude_m, p.harmonic, p.mode] for p in peaks]}
    if not match:
        return Measurement(None, False, detail=detail,
                           failure=f"no {o.harmonic}/{o.mode} peak in the sweep")
    best = max(match, key=lambda p: p.amplitude_m)
    detail["amplitude_m"] = best.amplitude_m
    return Measurement(float(best.drive_hz), True, detail=detail)


def command_sweep_peak(target: Target, values: Mapping[str, float]) -> str:
    o: SweepPeakOptions = target.measure
    return (f"mcdea-sim sweep {target.scene} --from {o.start:g} --to {o.end:g} "
            f"--rate {o.rate:g}" + _set_args({**target.overrides, **values}))


# -- branches
def _branch(ev: Evaluation, target: Target, switch: bool) -> orbits.BifurcationDiagram:
    o = target.measure

    def compute():
        space = orbits.ParameterSpace(target.scene, ev.overrides(target))
        options = orbits.ContinuationOptions(ds=min(orbits.DS_START, o.max_step),
                                             ds_max=o.max_step, switch=switch, settle_s=o.settle)
        result = orbits.compute(space, o.param, o.start, o.end, options)
        if not any(b.points for b in result.branches):
            reason = result.failures[0].reason if result.failures else "no orbit"
            raise orbits.OrbitFailure(reason)
        return result
    return ev.cached(_key(target, ev, "branch", o.param, o.start, o.end, o.settle,
                          o.max_step, switch), compute)


def _pick(params: Sequence[float], pick: str, near: float) -> float:
    if pick == "highest":
        return max(params)
    if pick == "lowest":
        return min(params)
    return min(params, key=lambda p: abs(p - near))


def nearest_to_minus_one(result: orbits.BifurcationDiagram, branch: int = 0,
                         window: tuple[float, float] = (-math.inf, math.inf)
                         ) -> tuple[float, float]:
    """``(parameter, |mu|)`` where a real negative multiplier of the branch
    comes closest to -1 in modulus from inside (parabola through the three
    points around the closest), within ``window``, or ``(nan, 0)`` when it
    has none."""
    points = sorted((p for p in result.branches[branch].points
                     if window[0] <= p.param <= window[1]), key=lambda p: p.param)
    xs, ys = [], []
    for p in points:
        real = [m.real for m in p.multipliers if abs(m.imag) <= REAL_TOL * abs(m) and m.real < 0]
        if real:
            xs.append(p.param)
            ys.append(-min(real))
    if not xs:
        return math.nan, 0.0
    i = int(np.argmax(ys))
    if 0 < i < len(xs) - 1 and xs[i - 1] < xs[i] < xs[i + 1]:
        coef = np.polyfit(xs[i - 1:i + 2], ys[i - 1:i + 2], 2)
        if coef[0] < 0:
            x = -coef[1] / (2 * coef[0])
            if xs[i - 1] <= x <= xs[i + 1]:
                return float(x), float(np.polyval(coef, x))
    return float(xs[i]), float(ys[i])


def _window(o: Params) -> tuple[float, float]:
    low = getattr(o, "window_low", None)
    high = getattr(o, "window_high", None)
    return (-math.inf if low is None else float(low), math.inf if high is None else float(high))


def _bifurcations(result: orbits.BifurcationDiagram, kind: str, branch: int | None = 0,
                  window: tuple[float, float] = (-math.inf, math.inf)) -> list[float]:
    return [float(b.param) for b in result.bifurcations if b.kind == kind
            and (branch is None or b.branch == branch) and window[0] <= b.param <= window[1]]


def measure_fold(ev: Evaluation, target: Target) -> Measurement:
    """The fold of the continuation picked (highest, lowest or nearest)."""
    o: BranchOptions = target.measure
    result = _branch(ev, target, switch=False)
    folds = _bifurcations(result, "fold", window=_window(o))
    detail = {"folds": folds, "failures": [f.reason for f in result.failures]}
    if not folds:
        return Measurement(None, False, detail=detail, failure="no fold in the range")
    return Measurement(_pick(folds, o.pick, target.value), True, detail=detail)


def measure_period_doubling(ev: Evaluation, target: Target) -> Measurement:
    """The period doubling of the continuation picked; where there is none,
    the parameter where a multiplier comes nearest -1 (where the period
    doublings are born), with ``gap = 1 - |mu|``."""
    o: BranchOptions = target.measure
    result = _branch(ev, target, switch=False)
    pds = _bifurcations(result, "period_doubling", window=_window(o))
    where, modulus = nearest_to_minus_one(result, window=_window(o))
    detail = {"period_doublings": pds, "nearest_minus_one": [where, modulus],
              "failures": [f.reason for f in result.failures]}
    if pds:
        return Measurement(_pick(pds, o.pick, target.value), True, detail=detail)
    if math.isnan(where):
        return Measurement(None, False, detail=detail, failure="no real negative multiplier")
    return Measurement(where, False, max(0.0, 1.0 - modulus), "multiplier", detail,
                       failure="no period doubling in the range")


def stable_period_two(result: orbits.BifurcationDiagram) -> list[tuple[float, float]]:
    """Parameter intervals over which a period-two branch of ``result`` is stable."""
    intervals = []
    for branch in result.branches:
        if branch.period_multiple < 2:
            continue
        pts = branch.points
        for a, b in itertools.pairwise(pts):
            if a.stable and b.stable:
                intervals.append((min(a.param, b.param), max(a.param, b.param)))
    intervals.sort()
    merged: list[list[float]] = []
    for lo, hi in intervals:
        if merged and lo <= merged[-1][1] + 1e-12:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return [(lo, hi) for lo, hi in merged]


def measure_period_doubled_branch(ev: Evaluation, target: Target) -> Measurement:
    """Whether a stable period-two orbit exists at the published parameter:
    the value is the parameter of the stable period-two set nearest to it
    (itself when inside); with no period-two branch, where a multiplier
    comes nearest -1, with its gap."""
    result = _branch(ev, target, switch=True)
    intervals = stable_period_two(result)
    pds = _bifurcations(result, "period_doubling")
    where, modulus = nearest_to_minus_one(result)
    detail = {"stable_period_two": [list(iv) for iv in intervals], "period_doublings": pds,
              "nearest_minus_one": [where, modulus],
              "failures": [f.reason for f in result.failures]}
    at = target.value
    if intervals:
        nearest = min((min(max(at, lo), hi) for lo, hi in intervals), key=lambda x: abs(x - at))
        return Measurement(float(nearest), True, detail=detail)
    if pds:
        # period-two branches but none stable: stand in with the doubling nearest
        near = _pick(pds, "nearest", at)
        return Measurement(near, False, 1.0, "flag", detail, failure="no stable period-two orbit")
    if math.isnan(where):
        return Measurement(None, False, detail=detail, failure="no real negative multiplier")
    return Measurement(where, False, max(0.0, 1.0 - modulus), "multiplier", detail,
                       failure="no period doubling in the range")


def measure_threshold(ev: Evaluation, target: Target) -> Measurement:
    """The extreme of the second parameter along the curve of the picked
    bifurcation: where it appears. Without the bifurcation at the start,
    the start value of the second parameter stands in (a period doubling
    with its multiplier gap)."""
    o: ThresholdOptions = target.measure
    result = _branch(ev, target, switch=False)
    found = _bifurcations(result, o.bifurcation)
    p2_start = orbits.ParameterSpace(target.scene, ev.overrides(target)).value(o.param2)
    detail: dict[str, Any] = {"start": found}
    if not found:
        if o.bifurcation == "period_doubling":
            where, modulus = nearest_to_minus_one(result)
            detail["nearest_minus_one"] = [where, modulus]
            if not math.isnan(where):
                return Measurement(p2_start, False, max(0.0, 1.0 - modulus),
                                   "multiplier", detail,
                                   failure="no period doubling at the start")
        return Measurement(None, False, detail=detail, failure=f"no {o.bifurcation} at the start")
    p1 = _pick(found, o.pick, target.value)
    bif = next(b for b in result.bifurcations if b.kind == o.bifurcation and b.param == p1)

    def compute():
        problem = result.branches[bif.branch].problem
        options = orbits.ContinuationOptions(max_points=o.max_points)
        return orbits.follow_curve(problem, bif, o.param2, o.to2, options)
    curve = ev.cached(_key(target, ev, "curve", o.param, o.start, o.end, o.settle, o.max_step,
                           o.bifurcation, p1, o.param2, o.to2, o.max_points), compute)
    values = [pt.param2 for pt in curve.points]
    if not values:
        return Measurement(None, False, detail={**detail, "stopped": curve.stopped},
                           failure=f"the curve did not start: {curve.stopped}")
    i = int(np.argmin(values) if o.extreme == "min" else np.argmax(values))
    turned = 0 < i < len(values) - 1
    detail.update({"curve_points": len(values), "stopped": curve.stopped,
                   "at": curve.points[i].param, "turned": turned})
    value = float(values[i])
    if not turned and curve.stopped.startswith(f"{o.param2} left the range"):
        # no turn between the start and to2: the bifurcation exists all the way
        return Measurement(value, True, detail=detail)
    if not turned:
        return Measurement(value, False, 1.0, "flag", detail,
                           failure=f"the curve stopped before it turned: {curve.stopped}")
    return Measurement(value, True, detail=detail)


def command_branch(target: Target, values: Mapping[str, float]) -> str:
    o = target.measure
    step = min(orbits.DS_START, o.max_step)
    text = (f"mcdea-sim orbits {target.scene} --param {o.param} --from {o.start:g} "
            f"--to {o.end:g} --step {step:g} --max-step {o.max_step:g}")
    if o.settle != 4.0:
        text += f" --settle {o.settle:g}"
    if target.kind in ("fold", "period_doubling", "threshold"):
        text += " --no-switch"
    if target.kind == "threshold":
        text += f" --follow {o.bifurcation} --param2 {o.param2} --to2 {o.to2:g}"
    return text + _set_args({**target.overrides, **values})


# -- onset from rest
def subharmonic_amplitude(t: np.ndarray, x: np.ndarray, drive_hz: float, window_periods: int
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude of the component of ``x`` at half the drive frequency in
    consecutive windows of ``window_periods`` drive periods (an even
    number: whole subharmonic periods, so the drive's harmonics project to
    zero); samples on a grid of whole fractions of the period. Returns
    (window centre times, amplitudes, m)."""
    period = 1.0 / drive_hz
    per_window = round(window_periods * period / (t[1] - t[0]))
    count = len(t) // per_window
    tt = t[:count * per_window].reshape(count, per_window)
    xx = x[:count * per_window].reshape(count, per_window)
    phase = np.pi * drive_hz * tt
    c = 2.0 * np.mean(xx * np.cos(phase), axis=1)
    s = 2.0 * np.mean(xx * np.sin(phase), axis=1)
    return tt.mean(axis=1), np.hypot(c, s)


def growth_rate(times: np.ndarray, amp: np.ndarray, upper: float) -> float:
    """Exponential growth rate (1/s) of ``amp``: a straight line through
    ``log(amp)`` over the windows after the first second and below
    ``upper``; nan when fewer than four such windows."""
    keep = (times > 1.0) & (amp < upper) & (amp > 0)
    if keep.sum() < 4:
        return math.nan
    slope, _ = np.polyfit(times[keep], np.log(amp[keep]), 1)
    return float(slope)


def onset_of(times: np.ndarray, amp: np.ndarray, o: OnsetOptions) -> tuple[float, bool, dict]:
    """``(onset time, found, detail)`` from subharmonic amplitudes in windows."""
    tail = amp[times > times[-1] - 1.0]
    final = float(np.median(tail)) if len(tail) else float(amp[-1])
    settled = final > o.settled_m and float(np.ptp(tail)) < 0.2 * final
    sigma = growth_rate(times, amp, 0.1 * (final if settled else o.reference_m))
    detail = {"final_m": final, "settled": bool(settled), "growth_per_s": sigma,
              "floor_m": float(np.min(amp[times > 1.0])) if (times > 1.0).any() else math.nan}
    if settled:
        level = o.level * final
        i = int(np.argmax(amp >= level))
        if i > 0:
            # log-linear between the windows around the crossing
            a0, a1 = math.log(amp[i - 1]), math.log(amp[i])
            w = (math.log(level) - a0) / (a1 - a0) if a1 != a0 else 0.0
            return float(times[i - 1] + w * (times[i] - times[i - 1])), True, detail
        return float(times[0]), True, detail
    if not math.isfinite(sigma) or sigma <= 0.0:
        return o.cap, False, detail
    level = o.level * o.reference_m
    onset = float(times[-1] + math.log(level / max(amp[-1], 1e-300)) / sigma)
    detail["extrapolated"] = True
    return min(onset, o.cap), True, detail


def measure_onset_time(ev: Evaluation, target: Target) -> Measurement:
    """Time from the start of a brute-force run until the response at half
    the drive frequency reaches ``level`` of its settled amplitude; when
    the run ends first, extrapolated with the measured growth rate to
    ``level * reference_m``; with no growth, ``cap`` and the negative
    growth rate as the gap."""
    o: OnsetOptions = target.measure

    def compute():
        scene = scenes.load(target.scene, ev.overrides(target))
        freq = orbits.ParameterSpace(target.scene, ev.overrides(target)).base_frequency(scene)
        sim = scene.simulator(sample_period=1.0 / (freq * 32))
        if o.seed_m:
            y = sim.y.copy()
            y[0] += o.seed_m
            sim.integrator.reset(sim.t, y)
        samples = sim.advance(o.duration, exact=True)
        if not samples.valid.all():
            raise ArithmeticError("the run failed a step")
        d_i, d_ii = samples.column("d_I"), samples.column("d_II")
        x = {"d_I": d_i, "d_II": d_ii, "in_phase": 0.5 * (d_i + d_ii),
             "antiphase": 0.5 * (d_i - d_ii)}[o.coordinate]
        return freq, subharmonic_amplitude(samples.t, x, freq, o.window_periods)
    freq, (times, amp) = ev.cached(_key(target, ev, "onset", o), compute)
    onset, found, detail = onset_of(times, amp, o)
    detail["drive_hz"] = freq
    floquet = ev.cached(_key(target, ev, "floquet"), lambda: floquet_growth(target, ev, freq))
    detail["growth_per_s_floquet"] = floquet
    if floquet > 0:
        # the seed that would set in at the published time: this run's seed
        # moved by the growth, or (no seed) the subharmonic amplitude at t = 0
        if o.seed_m and found:
            detail["seed_for_published_m"] = o.seed_m * math.exp(floquet * (onset - target.value))
        else:
            final = detail["final_m"] if detail["settled"] else o.reference_m
            detail["seed_for_published_m"] = o.level * final * math.exp(-floquet * target.value)
    if not found:
        sigma = detail["growth_per_s"]
        gap = -sigma if math.isfinite(sigma) else 1.0
        return Measurement(onset, False, max(gap, 0.0) + 1e-12, "growth", detail,
                           failure="the subharmonic does not grow")
    return Measurement(onset, True, detail=detail)


def floquet_growth(target: Target, ev: Evaluation, freq: float) -> float:
    """Growth rate (1/s) of the fastest-growing perturbation of the
    period-one orbit at the drive frequency, ``f ln|mu|`` of its largest
    multiplier (negative when the orbit is stable): the rate a subharmonic
    grows at from any seed, by continuation's shooting (independent of the
    run's round-off)."""
    space = orbits.ParameterSpace(target.scene, ev.overrides(target))
    result = orbits.compute(space, "drive.freq", freq, freq * 1.0001,
                            orbits.ContinuationOptions(switch=False, max_points=2))
    if not result.branches or not result.branches[0].points:
        raise orbits.OrbitFailure("no period-one orbit at the drive frequency")
    start = result.branches[0].points[0]
    if result.branches[0].period_multiple != 1:
        raise orbits.OrbitFailure("the run settles to a period-two orbit: no period-one orbit "
                                  "to grow from")
    return float(freq * math.log(np.max(np.abs(start.multipliers))))


def command_onset(target: Target, values: Mapping[str, float]) -> str:
    o: OnsetOptions = target.measure
    return (f"mcdea-sim run {target.scene} --duration {o.duration:g} --out onset.npz"
            + _set_args({**target.overrides, **values})
            + f" (then the amplitude of {o.coordinate} at half the drive frequency in windows "
              f"of {o.window_periods:g} periods)")


@dataclasses.dataclass(frozen=True)
class Kind:
    options: type[Params]
    measure: Callable[[Evaluation, Target], Measurement]
    command: Callable[[Target, Mapping[str, float]], str]
    unit: str
    doc: str


#: target kinds: name -> options, measurement, command, unit of the value
KINDS: dict[str, Kind] = {
    "sweep_peak": Kind(SweepPeakOptions, measure_sweep_peak, command_sweep_peak, "Hz",
                       "drive frequency of the largest sweep peak of a harmonic and mode"),
    "fold": Kind(BranchOptions, measure_fold, command_branch, "param",
                 "location of a fold of a continuation"),
    "period_doubling": Kind(BranchOptions, measure_period_doubling, command_branch, "param",
                            "location of a period doubling of a continuation"),
    "period_doubled_branch": Kind(BranchExistsOptions, measure_period_doubled_branch,
                                  command_branch, "param",
                                  "a stable period-two orbit at the published parameter"),
    "threshold": Kind(ThresholdOptions, measure_threshold, command_branch, "param2",
                      "where a bifurcation appears in a second parameter (two-parameter curve)"),
    "onset_time": Kind(OnsetOptions, measure_onset_time, command_onset, "s",
                       "onset of the subharmonic in a brute-force run from the scene's start"),
}


__all__ = ["KINDS", "Evaluation", "Measurement", "Parameter", "Target", "TargetFile",
           "load", "met", "residuals", "resolve", "targets_dir"]
