"""Parameter campaigns: a grid of scene overrides, one experiment per point,
results in an xarray Dataset stored in zarr, computed on Dask.

A :class:`Campaign` is a scene (with fixed overrides), grid axes (each a
dotted scene key and its values, as ``--set`` takes them; ``drive.freq``
moves every AC-driven membrane together) and an experiment:

``steady``
    a fixed drive, ``settle`` s of settling, then over ``window`` s per
    membrane the amplitude (half peak to peak), the dominant response
    frequency, the harmonic and mode (as ``sweep --json`` names them,
    :func:`mcdea_sim.analysis.classify`) and the period seen in the
    Poincare section (1, 2, ..., 0 for not periodic).
``sweep``
    a chirp per point and its peaks (:func:`mcdea_sim.experiments.sweep`).

The grid is cut into blocks (one zarr chunk each); a block is one
:class:`~mcdea_sim.ensemble.Ensemble` call (lanes are bit for bit single
runs, so the result does not depend on how the grid is cut or where a
block runs). Blocks are computed in this process (``workers=0``), on a
LocalCluster of worker processes or on an existing Dask cluster; the client
writes each finished block into the store, data first and its ``done``
flags last (zarr writes each chunk file atomically), so a killed run loses
at most the blocks in flight and the same campaign run again computes only
the blocks not yet done. A block whose worker dies is run again by Dask on
another worker; every start is logged as a Dask event and the extra starts
are counted in the ``retries`` attribute.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import analysis, checks, experiments, scenes
from .params import ConfigError, Params, param

#: attribute that marks a store as a campaign's and holds its fingerprint
MARK = "mcdea_campaign"
#: points per block when no chunk size is given (a few seconds of work on
#: one core for steady points of 2 s; enough lanes for an ensemble call)
DEFAULT_CHUNK_POINTS = 32
#: seconds to wait for a scheduler to answer, and for its first worker
CONNECT_TIMEOUT_S = 5.0
WORKER_WAIT_S = 30.0
#: times the client resubmits a block that Dask gave up on (KilledWorker:
#: its workers died ``distributed.scheduler.allowed-failures`` times)
RESUBMITS = 3
#: text width of the stored names (harmonic, mode, event kinds)
NAME_DTYPE = "<U9"
KINDS_DTYPE = "<U64"
#: smallest oscillation analysed, m peak to peak (below: rounding noise of a
#: steady state, no frequency, harmonic or period is given)
MOTION_FLOOR_M = 1e-12
#: memory estimates of the budget check (checks.check_memory): a worker
#: process with the model compiled (183 MB measured for a 32-point block,
#: plus Dask), the bytes a block holds per sample of each lane (the samples,
#: 57 B, and the analysis' copies of them), and the client's per point (the
#: done flags, block list and coordinates) and per stored variable
WORKER_BYTES = 250e6
BLOCK_BYTES_PER_SAMPLE = 3 * experiments.SAMPLE_BYTES
CLIENT_BYTES_PER_POINT = 64
#: bytes of the store per point (its variables, compressed), and its metadata
STORE_BYTES_PER_POINT = 200
STORE_BYTES_FIXED = 1 << 20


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


def _variables(experiment: str, options: Params) -> dict[str, tuple[tuple[str, ...], str, Any, str]]:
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


def _extra_sizes(experiment: str, options: Params) -> dict[str, int]:
    if experiment == "steady":
        return {"membrane": 2}
    return {"peak": int(options.max_peaks)}


def _steady_point(samples, sim, scene, options: SteadyOptions, out: dict, j: int) -> None:
    keep = samples.t > options.settle
    data = samples.data[keep]
    t, d = data[:, 0], data[:, 1:3]
    v = data[:, 3:5]
    freqs = [s.ac_frequency() for s in scene.drive]
    point_hz = next((f for f in freqs if f is not None), math.nan)
    out["drive_hz"][j] = point_hz
    finite = bool(np.isfinite(samples.data).all() and samples.valid.all() and np.isfinite(sim.y).all())
    out["finite"][j] = finite
    for m in range(2):
        x, other = d[:, m], d[:, 1 - m]
        out["amplitude"][j, m] = 0.5 * (np.max(x) - np.min(x)) if len(x) else math.nan
        drive_hz = freqs[m] if freqs[m] is not None else point_hz
        if not finite or len(t) < 8 or not np.ptp(x) > MOTION_FLOOR_M:
            continue
        if math.isnan(drive_hz):
            out["response_hz"][j, m] = analysis.dominant_frequency(t, x)[0]
            continue
        f_resp, harmonic, mode = analysis.classify(t, x, other, drive_hz)
        clusters = analysis.period_multiple(t, x, v[:, m], drive_hz, rel_tol=options.rel_tol,
                                            limit=int(options.max_period))
        out["response_hz"][j, m] = f_resp
        out["harmonic"][j, m] = harmonic
        out["mode"][j, m] = mode
        out["period"][j, m] = clusters if clusters <= options.max_period else 0


def _sweep_point(samples, sim, chirp, options: SweepOptions, out: dict, j: int) -> None:
    peaks = experiments.sweep_peaks(samples, chirp, options.rate)
    out["n_peaks"][j] = len(peaks)
    out["finite"][j] = bool(np.isfinite(samples.data[:, :5]).all())
    for k, peak in enumerate(peaks[:int(options.max_peaks)]):
        out["peak_drive_hz"][j, k] = peak.drive_hz
        out["peak_amplitude"][j, k] = peak.amplitude_m
        out["peak_response_hz"][j, k] = peak.response_hz
        out["peak_harmonic"][j, k] = peak.harmonic
        out["peak_mode"][j, k] = peak.mode


def compute_block(payload: Mapping[str, Any], slices: Sequence[tuple[int, int]],
                  threads: int = 1) -> dict[str, np.ndarray]:
    """The results of one block of the grid (``slices``: ``(start, stop)``
    per axis), as one ensemble call per set of effects.

    ``payload`` is :meth:`Campaign.payload` (plain data: it travels to the
    workers). Returns variable name -> array of the block's shape (plus
    the variable's extra dims).
    """
    from .ensemble import Ensemble
    base = scenes.from_mapping(payload["scene"])
    experiment = payload["experiment"]
    options = experiment_options(experiment, payload["options"])
    axes = payload["axes"]
    shape = tuple(stop - start for start, stop in slices)
    points = list(np.ndindex(*shape))
    variables = _variables(experiment, options)
    sizes = _extra_sizes(experiment, options)
    out = {name: np.full((len(points), *(sizes[d] for d in dims)), fill, dtype=dtype)
           for name, (dims, dtype, fill, _) in variables.items()}
    lanes: dict[str, list[tuple[int, Any, Any, Any]]] = {}
    for j, index in enumerate(points):
        overrides = {key: values[start + i]
                     for (key, values), (start, _), i in zip(axes, slices, index)}
        try:
            scene = scenes.with_overrides(base, overrides)
            if experiment == "steady":
                sim = scene.simulator(sample_period=1.0 / options.sample_rate)
                duration, extra = options.settle + options.window, scene
            else:
                sim, duration, extra = experiments.sweep_setup(scene, options.f_from, options.f_to,
                                                               options.rate, options.sample_rate)
        except (ConfigError, ValueError, ArithmeticError) as exc:
            # a combination of values that is refused: stored, counted, the rest goes on
            out["error"][j] = str(exc)[:64]
            continue
        lanes.setdefault(sim.model.source, []).append((j, sim, extra, duration))
    for group in lanes.values():
        # one ensemble per set of effects (a key like gent.law changes the code)
        by_duration: dict[float, list] = {}
        for item in group:
            by_duration.setdefault(item[3], []).append(item)
        for duration, members in by_duration.items():
            ensemble = Ensemble([m[1] for m in members], threads=threads)
            results = ensemble.run(duration)
            for (j, sim, extra, _), samples in zip(members, results):
                out["guard_events"][j] = len(sim.events)
                out["guard_event_kinds"][j] = ",".join(sorted({e.kind for e in sim.events}))[:64]
                if experiment == "steady":
                    _steady_point(samples, sim, extra, options, out, j)
                else:
                    _sweep_point(samples, sim, extra, options, out, j)
    return {name: array.reshape(shape + array.shape[1:]) for name, array in out.items()}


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
    import yaml
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"campaign spec {path}: cannot read: {exc}".splitlines()[0]) from None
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
    import yaml
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return isinstance(data, Mapping) and "grid" in data


def check_installed() -> None:
    """Raise ImportError when Dask, xarray or zarr is missing."""
    import distributed  # noqa: F401
    import xarray  # noqa: F401
    import zarr  # noqa: F401


# ---- the store --------------------------------------------------------------
def _versions() -> dict:
    from importlib import metadata
    out = {"python": platform.python_version()}
    for dist in ("mcdea_ros", "numpy", "numba", "scipy", "dask", "distributed", "xarray", "zarr"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def check_output(campaign: Campaign, out: str | Path) -> bool:
    """Whether ``out`` already holds this campaign (True: resume); raises
    :class:`ConfigError` when it holds something else."""
    out = Path(out)
    if out.suffix != ".zarr":
        raise ConfigError(f"--out {out}: the result is a zarr store: the name must end in .zarr")
    if not out.exists():
        from .outputs import Output
        # a new store: its directory must exist (none is made) and take it
        Output("--out", out, (".zarr",), False,
               campaign.size * STORE_BYTES_PER_POINT + STORE_BYTES_FIXED)
        return False
    import zarr
    try:
        attrs = dict(zarr.open_group(str(out), mode="r").attrs)
    except Exception as exc:  # noqa: BLE001 - any unreadable store is refused the same way
        raise ConfigError(f"--out {out}: exists and is not a zarr store ({type(exc).__name__}); "
                          "choose another --out") from None
    if attrs.get(MARK) is None:
        raise ConfigError(f"--out {out}: exists and was not made by mcdea-sim campaign; choose another --out")
    if attrs[MARK] != campaign.fingerprint():
        stored = json.loads(attrs.get("campaign", "{}"))
        mine = json.loads(json.dumps(campaign.identity(), sort_keys=True, default=repr))
        differs = [k for k in mine if stored.get(k) != mine[k]] or ["fingerprint"]
        verb = "differs" if len(differs) == 1 else "differ"
        raise ConfigError(f"--out {out}: holds a different campaign (its {', '.join(differs)} "
                          f"{verb}); choose another --out or delete it")
    return True


def create_store(campaign: Campaign, out: str | Path) -> None:
    """An empty store of the campaign's Dataset: coordinates, attributes and
    the variables' metadata (no data chunk is written)."""
    import dask.array as da
    import xarray as xr
    import yaml
    block = campaign.block_shape()
    dims = tuple(a.key for a in campaign.axes)
    sizes = _extra_sizes(campaign.experiment, campaign.options)
    variables, encoding = {}, {}
    for name, (extra, dtype, fill, meaning) in _variables(campaign.experiment, campaign.options).items():
        shape = campaign.shape + tuple(sizes[d] for d in extra)
        chunks = block + tuple(sizes[d] for d in extra)
        variables[name] = xr.Variable(dims + extra, da.full(shape, fill, dtype=dtype, chunks=chunks),
                                      attrs={"description": meaning})
        encoding[name] = {"chunks": chunks}
    variables["done"] = xr.Variable(dims, da.zeros(campaign.shape, dtype=bool, chunks=block),
                                    attrs={"description": "the point is computed and stored"})
    encoding["done"] = {"chunks": block}
    coords = {a.key: np.array(a.values) for a in campaign.axes}
    if campaign.experiment == "steady":
        coords["membrane"] = np.array(["I", "II"])
    attrs = {MARK: campaign.fingerprint(),
             "campaign": json.dumps(campaign.identity(), sort_keys=True, default=repr),
             "scene_name": campaign.scene.name,
             "scene_yaml": yaml.safe_dump(campaign.scene.source, sort_keys=False),
             "experiment": campaign.experiment,
             "options": json.dumps(dataclasses.asdict(campaign.options)),
             "versions": json.dumps(_versions()),
             "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
             "retries": 0, "runs": 0, "points_failed": 0}
    ds = xr.Dataset(variables, coords=coords, attrs=attrs)
    ds.to_zarr(str(out), mode="w-", compute=False, zarr_format=2, consolidated=True,
               encoding=encoding)


def blocks(campaign_shape: Sequence[int], block: Sequence[int]) -> list[tuple[tuple[int, int], ...]]:
    """Every block of the grid, C order, as ``(start, stop)`` per axis."""
    ranges = [range(0, n, b) for n, b in zip(campaign_shape, block)]
    out = []
    for starts in np.ndindex(*[len(r) for r in ranges]):
        out.append(tuple((r[i], min(r[i] + b, n))
                         for r, i, b, n in zip(ranges, starts, block, campaign_shape)))
    return out


class Store:
    """The zarr group of a campaign; the client is its only writer."""

    def __init__(self, out: str | Path) -> None:
        import zarr
        self.path = str(out)
        self.group = zarr.open_group(self.path, mode="r+")
        self.block = tuple(self.group["done"].chunks)

    def pending(self) -> list[tuple[tuple[int, int], ...]]:
        done = self.group["done"][...]
        return [b for b in blocks(done.shape, self.block)
                if not done[tuple(slice(s, e) for s, e in b)].all()]

    def write(self, block: Sequence[tuple[int, int]], arrays: Mapping[str, np.ndarray]) -> None:
        region = tuple(slice(s, e) for s, e in block)
        for name, array in arrays.items():
            self.group[name][region] = array
        self.group["done"][region] = True       # last: the block counts only when all is there

    def add_to_attrs(self, **counts: int) -> None:
        import zarr
        attrs = dict(self.group.attrs)
        self.group.attrs.update({k: int(attrs.get(k, 0)) + int(v) for k, v in counts.items()})
        zarr.consolidate_metadata(self.path, zarr_format=2)


def points_failed(out: str | Path) -> int:
    """Points of the store whose ``error`` is set, this run's and earlier
    runs' (the store's ``points_failed`` attribute)."""
    import zarr
    return int(zarr.open_group(str(out), mode="r").attrs.get("points_failed", 0))


def open_result(out: str | Path):
    """The campaign's Dataset (``xarray.open_zarr``, loaded)."""
    import xarray as xr
    with xr.open_zarr(str(out)) as ds:
        return ds.load()


# ---- running ----------------------------------------------------------------
@dataclasses.dataclass
class RunReport:
    out: str
    points: int
    points_stored_before: int
    points_computed: int
    points_failed: int
    blocks_computed: int
    retries: int
    engine: str
    workers: int
    wall_s: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _dask_task(payload: Mapping[str, Any], block: Sequence[tuple[int, int]], block_id: int,
               topic: str) -> dict[str, np.ndarray]:
    """A block on a Dask worker: its start is logged as an event first, so
    the client counts a block that runs twice (its worker died)."""
    from distributed import get_worker
    get_worker().log_event(topic, {"block": block_id})
    return compute_block(payload, block, threads=1)


def connect(scheduler: str | None, workers: int | None):
    """A Dask client: to ``scheduler`` (``tcp://HOST:PORT``, refused after
    a short timeout), or to a new LocalCluster of ``workers`` processes
    with one thread each. Returns (client, cluster or None)."""
    import logging

    from distributed import Client, LocalCluster
    if scheduler:
        probe_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except ValueError:
            raise ConfigError(f"--scheduler {scheduler}: not a scheduler address "
                              "(tcp://HOST:PORT)") from None
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: no scheduler answered within "
                              f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__})") from None
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (OSError, TimeoutError) as exc:
            client.close()
            raise ConfigError(f"--scheduler {scheduler}: no worker joined within {WORKER_WAIT_S:g} s") from exc
        return client, None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def probe_scheduler(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Ask ``address`` who it is (Dask's ``identity``), all within
    ``timeout`` s: a :class:`ConfigError` when nothing answers as a Dask
    scheduler in time (``Client`` alone waits without end on a port that
    accepts the connection and never replies, or on an HTTP server)."""
    import asyncio

    from distributed.comm import connect
    from distributed.comm.core import CommClosedError

    async def ask() -> Any:
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(ask(), timeout))
    except ValueError:
        raise ConfigError(f"--scheduler {address}: not a scheduler address (tcp://HOST:PORT)") from None
    except (OSError, TimeoutError, CommClosedError) as exc:
        raise ConfigError(f"--scheduler {address}: no scheduler answered within {timeout:g} s "
                          f"({type(exc).__name__})") from None
    except Exception as exc:  # noqa: BLE001 - whatever a non-Dask peer makes the protocol raise
        raise ConfigError(f"--scheduler {address}: the peer is not a Dask scheduler "
                          f"({type(exc).__name__})") from None
    if not isinstance(reply, Mapping) or reply.get("type") != "Scheduler":
        raise ConfigError(f"--scheduler {address}: the peer is not a Dask scheduler "
                          f"(it answered {str(reply)[:60]!r})")


def run(campaign: Campaign, out: str | Path, *, scheduler: str | None = None,
        workers: int | None = None, client=None,
        progress: Callable[[float], None] | None = None) -> RunReport:
    """Compute every block of ``campaign`` not yet stored in ``out``.

    Parameters
    ----------
    scheduler:
        Address of an existing Dask scheduler (``tcp://HOST:PORT``).
    workers:
        Worker processes of the LocalCluster started when there is no
        scheduler (default: one per core); 0 computes in this process
        without Dask.
    client:
        An existing ``distributed.Client`` to use (not closed).
    progress:
        Optional ``progress(fraction of the grid stored)``.
    """
    start = time.perf_counter()
    resume = check_output(campaign, out)
    own_client = cluster = None
    if client is None and workers != 0:
        own_client, cluster = connect(scheduler, workers)
        client = own_client
    try:
        if not resume:
            try:
                create_store(campaign, out)
            except BaseException:     # a store half made (disk full) is no store: not kept
                from .outputs import remove
                remove(Path(out))
                raise
        store = Store(out)
        pending = store.pending()
        total = campaign.size
        stored_before = total - sum(_points(b) for b in pending)
        counts = {"done": stored_before, "failed": 0}

        def finished(block, arrays) -> None:
            store.write(block, arrays)
            counts["done"] += _points(block)
            counts["failed"] += int(np.count_nonzero(arrays["error"] != ""))
            if progress:
                progress(counts["done"] / total)

        if progress:
            progress(stored_before / total)
        payload = campaign.payload()
        if client is None:
            for block in pending:
                finished(block, compute_block(payload, block, threads=1))
            retries, engine, nworkers = 0, "this process", 0
        else:
            retries = _run_dask(client, payload, pending, finished)
            engine = "dask " + str(client.scheduler.address)
            nworkers = len(client.scheduler_info(n_workers=-1)["workers"])
        store.add_to_attrs(retries=retries, runs=1, points_failed=counts["failed"])
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
    return RunReport(str(out), total, stored_before, counts["done"] - stored_before,
                     counts["failed"], len(pending), retries, engine, nworkers,
                     time.perf_counter() - start)


def _points(block: Sequence[tuple[int, int]]) -> int:
    return int(np.prod([e - s for s, e in block]))


def _run_dask(client, payload, pending, finished) -> int:
    """Submit the blocks (a bounded number in flight), write each as it
    finishes; returns the retries (extra starts of a block)."""
    from distributed import as_completed
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker
    topic = f"mcdea-campaign-{os.getpid()}-{time.monotonic_ns()}"
    starts: dict[int, int] = {}

    def on_event(event) -> None:
        _, message = event
        starts[message["block"]] = starts.get(message["block"], 0) + 1

    client.subscribe_topic(topic, on_event)
    try:
        threads = max(1, sum(client.nthreads().values()))
        window = 2 * threads + 2
        queue = list(enumerate(pending))[::-1]
        futures = as_completed()
        ids = {}
        attempts: dict[int, int] = {}

        def submit(block_id: int, block) -> None:
            future = client.submit(_dask_task, payload, block, block_id, topic, pure=False)
            ids[future.key] = (block_id, block)
            futures.add(future)

        while queue and len(ids) < window:
            submit(*queue.pop())
        for future in futures:
            block_id, block = ids.pop(future.key)
            try:
                arrays = future.result()
            except (KilledWorker, FutureCancelledError):
                attempts[block_id] = attempts.get(block_id, 0) + 1
                if attempts[block_id] > RESUBMITS:
                    raise
                submit(block_id, block)
                continue
            finished(block, arrays)
            future.release()
            while queue and len(ids) < window:
                submit(*queue.pop())
    finally:
        client.unsubscribe_topic(topic)
    # every start is logged, resubmitted ones too: the extra starts are the retries
    return sum(max(0, n - 1) for n in starts.values())


__all__ = [
    "EXPERIMENTS",
    "Axis",
    "Campaign",
    "RunReport",
    "SteadyOptions",
    "SweepOptions",
    "build",
    "check_output",
    "compute_block",
    "connect",
    "load_spec",
    "open_result",
    "parse_grid",
    "run",
]
