"""Scenes: YAML files that say what is simulated.

A scene names the effects it enables (only those are compiled), their
parameters, the device, the drive of each membrane, the integrator and the
run. Files are untrusted input: they are read with ``yaml.safe_load`` and
every field is validated; an error names the field and what is allowed.

Top-level fields:

``name``, ``description``
    text
``device``
    :class:`mcdea_sim.device.DeviceParams` fields
``effects``
    mapping of effect name to its parameters (``{}`` for defaults)
``drive``
    ``I`` and ``II``: a signal each, ``{kind: ..., <fields>}``
``integrator``
    :class:`mcdea_sim.integrators.IntegratorSpec` fields
``initial``
    ``rest`` (no-voltage equilibrium), ``drive_equilibrium`` (equilibrium at
    the drive's t=0 voltages) or ``{d_I, d_II, v_I, v_II}`` in m and m/s
``run``
    ``duration`` (s) and ``sample_rate`` (Hz) of an offline run
``sensor``
    laser sensor model, :class:`mcdea_sim.sensor.LaserParams` fields
``changes``
    parameter steps and ramps during the run (:mod:`mcdea_sim.changes`):
    ``[{at: 10.0, set: {effects.viscosity.eta: 450}},
    {at: 20.0, ramp: {to: 30.0, set: {device.gap: 1.5e-3}}}]``
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import changes as change_schedule
from . import effects as effect_registry
from . import keys
from .device import DeviceParams
from .integrators import IntegratorSpec
from .model import Model
from .params import (
    ConfigError,
    Params,
    check_known_fields,
    is_finite_number,
    name_of,
    param,
    quote,
    yaml12_number,
)
from .sensor import LaserParams
from .signals import Constant, Signal, signal_from_mapping
from .simulator import Simulator

TOP_LEVEL = ("name", "description", "device", "effects", "drive", "integrator", "initial",
             "run", "sensor", "changes")
SIDES = keys.SIDES
INITIAL_CHOICES = ("rest", "drive_equilibrium")


@dataclasses.dataclass(frozen=True)
class RunParams(Params):
    section = "run"
    duration: float = param(1.0, "s", "offline run duration", 0.0, 1e7, low_open=True)
    sample_rate: float = param(1000.0, "Hz", "output sample rate", 0.0, 1e7, low_open=True)


@dataclasses.dataclass(frozen=True)
class Scene:
    name: str
    description: str
    device: DeviceParams
    effects: tuple[effect_registry.Effect, ...]
    drive: tuple[Signal, Signal]
    integrator: IntegratorSpec
    initial: str | tuple[float, float, float, float]
    run: RunParams
    sensor: LaserParams
    source: dict
    #: scheduled parameter changes, in time order (:mod:`mcdea_sim.changes`)
    changes: tuple[change_schedule.Change, ...] = ()

    def model(self) -> Model:
        """The compiled model of this scene (cached per process by effect set)."""
        return build_model(self.device, self.effects)

    def simulator(self, sample_period: float | None = None, model: Model | None = None
                  ) -> Simulator:
        """A simulator at the scene's initial state."""
        model = model or self.model()
        period = 1.0 / self.run.sample_rate if sample_period is None else sample_period
        sim = Simulator(model, self.integrator, self.drive, sample_period=period,
                        y0=self.initial_state(model), changes=self.changes)
        return sim

    def initial_state(self, model: Model) -> np.ndarray:
        if self.initial == "rest":
            return self.equilibrium((0.0, 0.0), model)
        if self.initial == "drive_equilibrium":
            volts = [float(s.at(np.array([0.0]))[0]) for s in self.drive]
            return self.equilibrium(volts, model)
        d_i, d_ii, v_i, v_ii = self.initial
        volts = [float(s.at(np.array([0.0]))[0]) for s in self.drive]
        return model.initial_state((d_i, d_ii), (v_i, v_ii), volts)

    def equilibrium(self, voltages=(0.0, 0.0), model: Model | None = None) -> np.ndarray:
        """Static rest state under constant ``voltages`` (V); a device that
        has none is a :class:`ConfigError` naming the parameters set away
        from their defaults (in-range values can still admit no equilibrium:
        a prestretch of 10, a mass of 1e-300 kg)."""
        model = model or self.model()
        try:
            with np.errstate(all="ignore"):
                return model.equilibrium(voltages)
        except (RuntimeError, ArithmeticError, ValueError) as exc:
            changed = self.changed_parameters()
            where = (f"parameters set away from their defaults: {', '.join(changed)}" if changed
                     else "all parameters at their defaults")
            detail = " ".join(str(exc).split())   # one line
            detail = detail[detail.find("(residual"):] if "(residual" in detail else detail
            raise ConfigError(f"scene {self.name}: no static equilibrium at "
                              f"{voltages[0]:g} V / {voltages[1]:g} V ({where}); {detail}") from None

    def changed_parameters(self) -> list[str]:
        """``section.field = value`` of every device and effect parameter that
        differs from its declared default."""
        out = []
        blocks = [("device", self.device)] + [(f"effects.{e.name}", e.params) for e in self.effects]
        for section, params in blocks:
            defaults = type(params)()
            for f in dataclasses.fields(params):
                value = getattr(params, f.name)
                if value != getattr(defaults, f.name):
                    out.append(f"{section}.{f.name} = {quote(value)}")
        return out

    def effect_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.effects)


#: models of recent (device, effects) values; the compiled code is shared by
#: all values of one effect set (kernel_cache), so a model is cheap to make
#: again and a campaign or fit over many values must not keep them all
_MODEL_CACHE: collections.OrderedDict[str, Model] = collections.OrderedDict()
MODEL_CACHE_SIZE = 64


def build_model(device: DeviceParams, effects) -> Model:
    key = repr((device, [(e.name, e.params) for e in effects]))
    if key in _MODEL_CACHE:
        _MODEL_CACHE.move_to_end(key)
    else:
        fresh = [effect_registry.create(e.name, dataclasses.asdict(e.params)) for e in effects]
        _MODEL_CACHE[key] = Model(device, fresh)
        while len(_MODEL_CACHE) > MODEL_CACHE_SIZE:
            _MODEL_CACHE.popitem(last=False)
    return _MODEL_CACHE[key]


# ---- files ------------------------------------------------------------------
def scenes_dir() -> Path:
    """Directory of the shipped scenes (source tree or installed share dir)."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / "scenes", Path(sys.prefix) / "share" / "mcdea_ros" / "scenes"]
    try:
        from ament_index_python.packages import get_package_share_directory  # optional
        candidates.append(Path(get_package_share_directory("mcdea_ros")) / "scenes")
    except Exception:  # noqa: BLE001, S110 - no ament index outside ROS installs
        pass
    for path in candidates:
        if path.is_dir():
            return path
    return candidates[0]


def shipped_scenes() -> dict[str, Path]:
    """Shipped scene name -> file (names of hard scenes are ``hard/<name>``)."""
    root = scenes_dir()
    out = {}
    for path in sorted(root.rglob("*.yaml")):
        name = path.relative_to(root).with_suffix("").as_posix()
        out[name] = path
    return out


def resolve(name_or_path: str | Path) -> Path:
    """A shipped scene name or a path to a scene file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.exists():
        return path
    scenes = shipped_scenes()
    key = str(name_or_path).removesuffix(".yaml")
    if key in scenes:
        return scenes[key]
    raise ConfigError(f"scene {str(name_or_path)!r}: no such file and no shipped scene of that "
                      f"name; shipped: {', '.join(scenes)}")


#: largest scene file read, characters (files are untrusted input)
MAX_SCENE_CHARS = 1_000_000
#: most YAML nodes a scene may hold with every alias expanded: a file of
#: MAX_SCENE_CHARS without aliases holds fewer, while a few hundred bytes of
#: nested aliases (a "billion laughs") expand to 10^9 and more
MAX_SCENE_NODES = 500_000
#: deepest nesting of lists and mappings a YAML input may hold (a scene
#: needs 4: a ramp of a change of a schedule; YAML's composer and the checks
#: recurse once a level, and 10^5 nested ``[`` ran out of Python's stack)
MAX_YAML_DEPTH = 64


class _SafeUniqueKeyLoader(yaml.SafeLoader):
    """Safe YAML (no language-specific tags) that refuses duplicate keys:
    with two values for one field the file does not say what to simulate.
    Nesting deeper than :data:`MAX_YAML_DEPTH` is refused as it is composed."""

    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise ConfigError(f"line {mark.line + 1} column {mark.column + 1}: nested more "
                                  f"than {MAX_YAML_DEPTH} levels deep; lists and mappings may "
                                  f"nest at most {MAX_YAML_DEPTH} deep")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
                seen.add(key)
            except TypeError:  # an unhashable key: the constructor reports it
                duplicate = False
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {quote(key)}", key_node.start_mark)
        return super().construct_mapping(node, deep)


def expanded_size(root: yaml.Node, limit: int) -> int:
    """Number of nodes of ``root`` with every alias expanded, counted on the
    composed graph without expanding it (each node once, by identity); stops
    with a :class:`ConfigError` past ``limit`` or at a node that contains
    itself."""
    sizes: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    open_nodes: set[int] = set()
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if key in sizes:
            continue
        if isinstance(node, yaml.ScalarNode):
            sizes[key] = 1
            continue
        children = ([n for pair in node.value for n in pair] if isinstance(node, yaml.MappingNode)
                    else list(node.value))
        if children_done:
            open_nodes.discard(key)
            sizes[key] = 1 + sum(sizes[id(c)] for c in children)
            if sizes[key] > limit:
                raise ConfigError(f"more than {limit} values with its aliases expanded (line "
                                  f"{node.start_mark.line + 1}); a scene has at most {limit}")
            continue
        if key in open_nodes:
            raise ConfigError(f"line {node.start_mark.line + 1}: an alias refers to a "
                              "node that contains it (a recursive structure)")
        open_nodes.add(key)
        stack.append((node, True))
        for child in children:
            if id(child) in open_nodes:
                raise ConfigError(f"line {child.start_mark.line + 1}: an alias refers to a "
                                  "node that contains it (a recursive structure)")
            if id(child) not in sizes:
                stack.append((child, False))
    return sizes[id(root)]


def safe_yaml(text: str, limit: int = MAX_SCENE_NODES):
    """Parse untrusted YAML: safe tags only, no duplicate keys, nesting at
    most :data:`MAX_YAML_DEPTH` deep, at most ``limit`` nodes with aliases
    expanded (checked on the composed graph before any value is built)."""
    loader = _SafeUniqueKeyLoader(text)
    try:
        root = loader.get_single_node()
        if root is None:
            return None
        expanded_size(root, limit)
        return loader.construct_document(root)
    finally:
        loader.dispose()


def read_yaml_file(path: str | Path, what: str, max_chars: int = MAX_SCENE_CHARS,
                   limit: int = MAX_SCENE_NODES):
    """The one guard of a YAML file given as input (a scene, a target file, a
    campaign spec): readable text of at most ``max_chars`` characters (no
    more is read), then :func:`safe_yaml` (safe tags, no duplicate keys,
    depth, aliases). Any problem is one :class:`ConfigError` naming
    ``what`` and the file."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read(max_chars + 1)
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{what} {path}: cannot read: {exc}") from None
    if len(text) > max_chars:
        raise ConfigError(f"{what} {path}: more than {max_chars} characters; a {what} file has "
                          f"at most {max_chars}")
    try:
        return safe_yaml(text, limit)
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        raise ConfigError(f"{what} {path}: not valid YAML: {detail}") from None
    except ConfigError as exc:
        raise ConfigError(f"{what} {path}: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{what} {path}: nested too deeply") from None


def load(name_or_path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scene:
    """Load and validate a scene; ``overrides`` maps dotted keys to values."""
    path = resolve(name_or_path)
    data = read_yaml_file(path, "scene")
    try:
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ConfigError(f"scene {path}: expected a mapping at the top level, got {type(data).__name__}")
        data = copy.deepcopy(dict(data))
        data.setdefault("name", path.stem)
        for key, value in (overrides or {}).items():
            apply_override(data, key, value)
        return from_mapping(data)
    except yaml.YAMLError as exc:
        raise ConfigError(f"scene {path}: not valid YAML: {exc}") from exc
    except RecursionError as exc:
        raise ConfigError(f"scene {path}: nested too deeply") from exc


def with_overrides(scene: Scene, overrides: Mapping[str, Any]) -> Scene:
    """``scene`` with dotted keys changed (as ``--set`` changes them), checked
    as a loaded scene is. A new value of the same effects costs no compile."""
    data = copy.deepcopy(dict(scene.source))
    for key, value in overrides.items():
        apply_override(data, key, value)
    return from_mapping(data)


def parse_value(raw: str, where: str, numbers: bool = False) -> Any:
    """A value given on the command line (``--set``, ``--each``, ``--grid``
    and the grid of a campaign file), read as YAML (numbers, booleans,
    lists); text that is not valid YAML stays as it is. ``numbers``: text
    that YAML 1.2 reads as a number (``1e-3``, which PyYAML's YAML 1.1 reads
    as text) is that number. Without it such text is kept, as in a scene
    file, for the field checks, which take it as a number where the field is
    one (``params.check_number``). ``where`` names the value in errors."""
    try:
        value = safe_yaml(raw)
    except (yaml.YAMLError, RecursionError):
        value = raw
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return yaml12_number(value) if numbers else value


def parse_override(text: str) -> tuple[str, Any]:
    """``dotted.key=value`` with the value read by :func:`parse_value`."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected dotted.key=value")
    key, raw = text.split("=", 1)
    return key.strip(), parse_value(raw, f"--set {key.strip()}")


def apply_override(data: dict, dotted: str, value: Any) -> None:
    """Set ``dotted`` in a scene mapping (:func:`mcdea_sim.keys.set_in`).
    ``drive.freq`` sets the frequency of every membrane driven at a
    frequency (:func:`mcdea_sim.keys.driven_sides`): they move together."""
    if dotted != keys.DRIVE_FREQ:
        parts = dotted.split(".")
        if not all(parts):
            raise ConfigError(f"--set {dotted!r}: empty field name")
        if parts[0] not in TOP_LEVEL:
            raise ConfigError(f"--set {dotted}: unknown field {parts[0]!r}; allowed: {', '.join(TOP_LEVEL)}")
    try:
        keys.set_in(data, dotted, value)
    except ConfigError as exc:
        raise ConfigError(f"--set {dotted}: {exc}") from None


def from_mapping(data: Mapping[str, Any]) -> Scene:
    """Validate a scene mapping (as read from YAML) and build the scene."""
    for key in data:
        if key not in TOP_LEVEL:
            raise ConfigError(f"{name_of(key)}: unknown scene field; allowed: {', '.join(TOP_LEVEL)}")
    name = data.get("name", "scene")
    description = data.get("description", "")
    if not isinstance(name, str):
        raise ConfigError(f"name = {quote(name)}: expected text")
    if not isinstance(description, str):
        raise ConfigError(f"description = {quote(description)}: expected text")
    device = DeviceParams.from_mapping(data.get("device"), "device")
    effects = _effects(data.get("effects"))
    drive = _drive(data.get("drive"))
    integrator = IntegratorSpec.from_mapping(data.get("integrator"), "integrator")
    initial = _initial(data.get("initial", "rest"))
    run = RunParams.from_mapping(data.get("run"), "run")
    sensor = LaserParams.from_mapping(data.get("sensor"), "sensor")
    changes = change_schedule.parse(data.get("changes"), device, effects)
    return Scene(name=name, description=description, device=device, effects=effects,
                 drive=drive, integrator=integrator, initial=initial, run=run, sensor=sensor,
                 source=dict(data), changes=changes)


def _effects(block: Any) -> tuple[effect_registry.Effect, ...]:
    if block is None:
        raise ConfigError("effects: missing; a scene must name the effects it simulates; "
                          f"allowed: {', '.join(effect_registry.REGISTRY)}")
    if isinstance(block, list):
        for item in block:
            if not isinstance(item, str):
                raise ConfigError(f"effects: list items must be effect names, got {quote(item)}")
        block = {name: {} for name in block}
    if not isinstance(block, Mapping):
        raise ConfigError(f"effects: expected a mapping of effect name to parameters, got {quote(block)}")
    return tuple(effect_registry.create(name_of(name), params) for name, params in block.items())


def _drive(block: Any) -> tuple[Signal, Signal]:
    if block is None:
        return (Constant(), Constant())
    if not isinstance(block, Mapping):
        raise ConfigError(f"drive: expected a mapping with keys I and II, got {quote(block)}")
    for key in block:
        if key not in SIDES:
            raise ConfigError(f"drive.{name_of(key)}: unknown membrane; allowed: I, II")
    return tuple(signal_from_mapping(block.get(side), f"drive.{side}") for side in SIDES)


def _initial(block: Any):
    if isinstance(block, str):
        if block not in INITIAL_CHOICES:
            raise ConfigError(f"initial = {quote(block)}: allowed values are "
                              f"{', '.join(INITIAL_CHOICES)} or a mapping d_I, d_II, v_I, v_II")
        return block
    if not isinstance(block, Mapping):
        raise ConfigError(f"initial = {quote(block)}: allowed values are "
                          f"{', '.join(INITIAL_CHOICES)} or a mapping d_I, d_II, v_I, v_II")
    allowed = ("d_I", "d_II", "v_I", "v_II")
    check_known_fields("initial", block, allowed)
    values = []
    for key in allowed:
        value = block.get(key, 0.0)
        if not is_finite_number(value):
            raise ConfigError(f"initial.{key} = {quote(value)}: expected a finite number (m or m/s)")
        values.append(float(value))
    return tuple(values)
