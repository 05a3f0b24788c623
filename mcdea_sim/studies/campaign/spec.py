"""What a campaign is: its experiment and options, grid axes, scene, and the
checks made before any work (values, memory budget); the spec file.

An axis is a dotted scene key and its values, as ``--set`` takes them
(``drive.freq`` moves every AC-driven membrane together). The results an
experiment stores per point are :func:`result_variables`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ... import checks, scenes
from ...params import ConfigError, Params, param
from .. import experiments

#: points per block when no chunk size is given (a few seconds of work on
#: one core for steady points of 2 s; enough lanes for an ensemble call)
DEFAULT_CHUNK_POINTS = 32
#: text width of the stored names (harmonic, mode, event kinds)
NAME_DTYPE = "<U9"
KINDS_DTYPE = "<U64"
#: memory estimates of the budget check (checks.check_memory): a worker
#: process with the model compiled (183 MB measured for a 32-point block,
#: plus Dask), the bytes a block holds per sample of each lane (the samples,
#: 57 B, and the analysis' copies of them), and the client's per point (the
#: done flags, block list and coordinates) and per stored variable
WORKER_BYTES = 250e6
BLOCK_BYTES_PER_SAMPLE = 3 * experiments.SAMPLE_BYTES
CLIENT_BYTES_PER_POINT = 64


# ---- experiments ------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SteadyOptions(Params):
    section = "steady"
    settle: float = param(1.0, "s", "settling time before the analysis window", 0.0, 1e6)
    window: float = param(1.0, "s", "analysis window after settling", 0.0, 1e6, low_open=True)
    sample_rate: float = param(2000.0, "Hz", "sample rate of the analysed response", 0.0, 1e7,
                               low_open=True)
    max_period: float = param(8.0, "-", "largest period counted in the Poincare section "
                              "(more clusters: not periodic, stored as 0)", 1.0, 1000.0)
    rel_tol: float = param(0.02, "-", "Poincare cluster radius as a fraction of the range",
                           0.0, 1.0, low_open=True)


@dataclasses.dataclass(frozen=True)
class SweepOptions(Params):
    section = "sweep"
    f_from: float = param(0.0, "Hz", "sweep start frequency", 0.0, 1e6)
    f_to: float = param(120.0, "Hz", "sweep end frequency", 0.0, 1e6)
    rate: float = param(1.0, "Hz/s", "sweep rate", 0.0, 1e6, low_open=True)
    sample_rate: float = param(2000.0, "Hz", "output sample rate", 0.0, 1e7, low_open=True)
    max_peaks: float = param(8.0, "-", "peaks stored per point (more are counted in n_peaks)",
                             1.0, 1000.0)


EXPERIMENTS: dict[str, type[Params]] = {"steady": SteadyOptions, "sweep": SweepOptions}
#: option names in spec files and on the command line -> field names
OPTION_ALIASES = {"from": "f_from", "to": "f_to"}


def experiment_options(name: str, values: Mapping[str, Any] | None = None) -> Params:
    """The checked options of experiment ``name``."""
    if name not in EXPERIMENTS:
        raise ConfigError(f"--experiment {name!r}: unknown experiment; allowed: {', '.join(EXPERIMENTS)}")
    values = {OPTION_ALIASES.get(k, k): v for k, v in (values or {}).items()}
    return EXPERIMENTS[name].from_mapping(values, name)


def result_variables(experiment: str, options: Params) -> dict[str, tuple[tuple[str, ...], str, Any, str]]:
    """name -> (extra dims, dtype, fill, meaning) of an experiment's results."""
    common = {
        "finite": ((), "bool", False, "every sample finite and valid"),
        "guard_events": ((), "int32", -1, "guard events during the run"),
        "guard_event_kinds": ((), KINDS_DTYPE, "", "kinds of the guard events, comma separated"),
        "error": ((), KINDS_DTYPE, "", "why the point could not be run (empty: it ran)"),
    }
    if experiment == "steady":
        m = ("membrane",)
        return {
            "drive_hz": ((), "float64", math.nan, "drive frequency, Hz (first AC-driven membrane)"),
            "amplitude": (m, "float64", math.nan, "half peak to peak over the window, m"),
            "response_hz": (m, "float64", math.nan, "dominant response frequency, Hz"),
            "harmonic": (m, NAME_DTYPE, "", "super, primary or sub"),
            "mode": (m, NAME_DTYPE, "", "in-phase or antiphase"),
            "period": (m, "int16", -1, ("drive periods to repeat in the Poincare section "
                                       "(0: not periodic)")),
            **common,
        }
    p = ("peak",)
    return {
        "n_peaks": ((), "int16", -1, "resonance peaks found"),
        "peak_drive_hz": (p, "float64", math.nan, "drive frequency at the peak, Hz"),
        "peak_amplitude": (p, "float64", math.nan, "half peak to peak of d_I at the peak, m"),
        "peak_response_hz": (p, "float64", math.nan, "dominant response frequency, Hz"),
        "peak_harmonic": (p, NAME_DTYPE, "", "super, primary or sub"),
        "peak_mode": (p, NAME_DTYPE, "", "in-phase or antiphase"),
        **common,
    }


def extra_sizes(experiment: str, options: Params) -> dict[str, int]:
    if experiment == "steady":
        return {"membrane": 2}
    return {"peak": int(options.max_peaks)}


# ---- the campaign -----------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Axis:
    """One grid key and its values (numbers or text, as ``--set`` takes them)."""
    key: str
    values: tuple


def parse_grid(text: str) -> Axis:
    """``KEY=FROM:TO:N`` (N evenly spaced values, ends included), ``KEY=V1,V2,...``
    or ``KEY=V``."""
    if "=" not in text:
        raise ConfigError(f"--grid {text!r}: expected KEY=FROM:TO:N or KEY=V1,V2,...")
    key, raw = text.split("=", 1)
    return axis_from_value(key.strip(), raw.strip(), f"--grid {text}")


def axis_from_value(key: str, raw: Any, where: str) -> Axis:
    """An axis from a spec value: ``"FROM:TO:N"``, ``"V1,V2"``, a list, a
    mapping ``{from, to, n}`` or one value."""
    if not key:
        raise ConfigError(f"{where}: empty key")
    if isinstance(raw, Mapping):
        unknown = set(raw) - {"from", "to", "n"}
        if unknown or not {"from", "to", "n"} <= set(raw):
            raise ConfigError(f"{where}: a range is a mapping with from, to and n")
        return _linspace(key, raw["from"], raw["to"], raw["n"], where)
    if isinstance(raw, str) and raw.count(":") == 2 and "," not in raw:
        low, high, n = (scenes.parse_value(part, where, numbers=True) for part in raw.split(":"))
        return _linspace(key, low, high, n, where)
    if isinstance(raw, str):
        values = [scenes.parse_value(part, where, numbers=True) for part in raw.split(",")]
    elif isinstance(raw, (list, tuple)):
        values = list(raw)
    else:
        values = [raw]
    if not values or any(v is None or v == "" for v in values):
        raise ConfigError(f"{where}: empty value; expected KEY=FROM:TO:N or KEY=V1,V2,...")
    for v in values:
        if not isinstance(v, (bool, int, float, str)):
            raise ConfigError(f"{where}: a value is {type(v).__name__} {v!r:.60}; each value of an "
                              "axis is a number or a word (KEY=V1,V2,... or a flat list)")
    numeric = [isinstance(v, (int, float)) and not isinstance(v, bool) for v in values]
    if any(numeric) and not all(numeric):
        raise ConfigError(f"{where}: mixes numbers and text")
    if all(numeric):
        values = [float(v) for v in values]
    if len(set(values)) != len(values):
        raise ConfigError(f"{where}: a value is listed twice")
    return Axis(key, tuple(values))


def _linspace(key: str, low: Any, high: Any, n: Any, where: str) -> Axis:
    for name, value in (("FROM", low), ("TO", high)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where}: {name} = {value!r}: expected a finite number")
    if isinstance(n, bool) or not isinstance(n, int) and not (isinstance(n, float) and n.is_integer()):
        raise ConfigError(f"{where}: N = {n!r}: expected a whole number of points")
    n = int(n) if isinstance(n, float) else n
    if n < 1:
        raise ConfigError(f"{where}: N = {n!r}: a grid axis needs at least 1 point")
    checks.check_points(where, "the axis", n)     # before its values are made
    if n > 1 and low == high:
        raise ConfigError(f"{where}: FROM = TO with N = {n}: the values would repeat")
    return Axis(key, tuple(float(v) for v in np.linspace(float(low), float(high), int(n))))


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A checked campaign: everything needed to compute and store it."""
    scene: scenes.Scene          # the base scene, fixed overrides applied
    axes: tuple[Axis, ...]
    experiment: str
    options: Params
    chunk_points: int = DEFAULT_CHUNK_POINTS

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def payload(self) -> dict:
        """Plain data a worker rebuilds the campaign's points from."""
        return {"scene": self.scene.source, "axes": [(a.key, list(a.values)) for a in self.axes],
                "experiment": self.experiment, "options": dataclasses.asdict(self.options)}

    def identity(self) -> dict:
        """What makes two campaigns the same (not the chunking, not where it runs)."""
        return {"scene": self.scene.source, "grid": {a.key: list(a.values) for a in self.axes},
                "experiment": self.experiment, "options": dataclasses.asdict(self.options)}

    def fingerprint(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True, default=repr)
        return hashlib.sha256(text.encode()).hexdigest()

    def block_shape(self) -> tuple[int, ...]:
        """Grid points per block along each axis: whole trailing axes while
        they fit in ``chunk_points``, then part of the next one."""
        left = max(1, self.chunk_points)
        block = []
        for n in reversed(self.shape):
            take = max(1, min(n, left))
            block.append(take)
            left = max(1, left // take)
        return tuple(reversed(block))


def build(scene_ref: str | Path, fixed: Mapping[str, Any] | None, axes: Sequence[Axis],
          experiment: str = "steady", options: Mapping[str, Any] | None = None,
          chunk_points: int | None = None) -> Campaign:
    """Check a campaign before any work: the scene and fixed overrides,
    every grid value of every key alone (its field's range), the
    experiment and its options. Raises :class:`ConfigError` (one line)."""
    scene = scenes.load(scene_ref, fixed)
    checked_options = experiment_options(experiment, options)
    if not axes:
        raise ConfigError("campaign: no --grid KEY=FROM:TO:N; a campaign needs at least one axis")
    checks.check_points("--grid", f"the grid ({' x '.join(str(len(a.values)) for a in axes)})",
                        math.prod(len(a.values) for a in axes))
    seen = set()
    for axis in axes:
        if axis.key in seen:
            raise ConfigError(f"--grid {axis.key}: given twice")
        if axis.key in (fixed or {}):
            raise ConfigError(f"--grid {axis.key}: also fixed by --set")
        seen.add(axis.key)
        numeric = all(isinstance(v, float) for v in axis.values)
        # a field's range is an interval: the ends of a numeric axis stand for all its values
        for value in ((min(axis.values), max(axis.values)) if numeric else axis.values):
            try:
                scenes.with_overrides(scene, {axis.key: value})
            except ConfigError as exc:
                reason = str(exc).removeprefix(f"--set {axis.key}: ")
                raise ConfigError(f"--grid {axis.key}={value!r}: {reason}") from None
    if experiment == "sweep":
        experiments.sweep_setup(scene, checked_options.f_from, checked_options.f_to,
                                checked_options.rate)
    if chunk_points is not None and (isinstance(chunk_points, bool) or chunk_points < 1):
        raise ConfigError(f"--chunk {chunk_points!r}: at least 1 point per chunk")
    return Campaign(scene, tuple(axes), experiment, checked_options,
                    chunk_points or DEFAULT_CHUNK_POINTS)


def samples_per_point(campaign: Campaign) -> float:
    """Samples one point's run holds (settling and window, or the whole sweep)."""
    o = campaign.options
    if campaign.experiment == "steady":
        return (o.settle + o.window) * o.sample_rate + 1
    return abs(o.f_to - o.f_from) / o.rate * o.sample_rate + 1


def check_budget(campaign: Campaign, workers: int | None, scheduler: str | None) -> None:
    """Refuse (one line) a campaign whose client and workers would hold more
    than the memory budget (:func:`mcdea_sim.checks.check_memory`): every
    worker process (:data:`WORKER_BYTES`) holds one block's runs at a time,
    the client a few bytes per grid point."""
    block_points = math.prod(campaign.block_shape())
    block = block_points * samples_per_point(campaign) * BLOCK_BYTES_PER_SAMPLE
    client = campaign.size * CLIENT_BYTES_PER_POINT
    if workers == 0:
        total, where = client + block, "this process"
    elif scheduler:
        # the cluster's workers are elsewhere: each must hold a block, as one here would
        total, where = max(client, WORKER_BYTES + block), "a worker of the cluster"
    else:
        n = workers or os.cpu_count() or 1
        total, where = client + n * (WORKER_BYTES + block), f"{n} LocalCluster workers"
    checks.check_memory("--workers/--chunk/--settle/--window/--sample-rate",
                        f"{where} running chunks of {block_points} points of "
                        f"{samples_per_point(campaign):.3g} samples each", total,
                        "use fewer --workers, a smaller --chunk, or fewer samples per point")


def load_spec(path: str | Path) -> dict:
    """A campaign spec file: ``scene``, ``set``, ``grid``, ``experiment``
    (a name or ``{name: ..., <options>}``), ``out``, ``chunk``,
    ``workers``, ``scheduler``. A relative scene path is taken from the
    spec's folder when it exists there."""
    path = Path(path)
    data = scenes.read_yaml_file(path, "campaign spec")
    if not isinstance(data, Mapping):
        raise ConfigError(f"campaign spec {path}: expected a mapping at the top level")
    allowed = ("scene", "set", "grid", "experiment", "out", "chunk", "workers", "scheduler")
    for key in data:
        if key not in allowed:
            raise ConfigError(f"campaign spec {path}: {key}: unknown field; allowed: {', '.join(allowed)}")
    if "scene" not in data:
        raise ConfigError(f"campaign spec {path}: scene: missing")
    scene = str(data["scene"])
    beside = path.parent / scene
    if beside.suffix in (".yaml", ".yml") and beside.exists():
        scene = str(beside)
    grid = data.get("grid") or {}
    fixed = data.get("set") or {}
    if not isinstance(grid, Mapping) or not isinstance(fixed, Mapping):
        raise ConfigError(f"campaign spec {path}: grid and set are mappings of KEY to values")
    experiment = data.get("experiment", "steady")
    options: dict = {}
    if isinstance(experiment, Mapping):
        options = {k: v for k, v in experiment.items() if k != "name"}
        experiment = experiment.get("name", "steady")
    return {"scene": scene, "set": dict(fixed),
            "axes": [axis_from_value(str(k), v, f"{path}: grid.{k}") for k, v in grid.items()],
            "experiment": str(experiment), "options": options, "out": data.get("out"),
            "chunk": data.get("chunk"), "workers": data.get("workers"),
            "scheduler": data.get("scheduler")}


def is_spec(path: str | Path) -> bool:
    """Whether a YAML file is a campaign spec (it has a ``grid``), not a scene."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml") or not path.is_file():
        return False
    try:
        data = scenes.read_yaml_file(path, "campaign spec")
    except ConfigError:     # read as a scene, whose load says what is wrong
        return False
    return isinstance(data, Mapping) and "grid" in data


def check_installed() -> None:
    """Raise ImportError when Dask, xarray or zarr is missing."""
    import distributed  # noqa: F401
    import xarray  # noqa: F401
    import zarr  # noqa: F401
