"""Fit the device to measurements: identify parameters by nonlinear least squares.

Two kinds of measurement:

* **a recording** (:func:`read_measurements`): any rosbag2 MCAP (a bag
  directory or a bare ``.mcap`` file) with ``std_msgs/msg/Float64`` voltage
  commands and ``sensor_msgs/msg/Range`` laser readings, read with the
  ``mcap`` library's reader and the ``mcap_ros2`` decoder. A recording of
  ours (metadata record ``mcdea_sim``) is re-simulated as
  :mod:`mcdea_sim.recording.replay` does: its scene, integrator, sample
  period and the accepted commands of ``/mcdea/applied_command`` at their
  float64 sim times, readings at their log times (sim time). A recording
  made by anyone else (no metadata of ours) needs the scene (``--scene``):
  the device starts at rest at 0 V at the first message, each command is
  applied at its log time, and each reading is placed at its header stamp
  (at its log time when the stamps are on another clock). REP 117 readings
  (``+-Inf``, ``NaN``) are skipped.
* **resonance peaks** (:func:`fit_peaks`): the drive frequencies of the four
  case-(a) sweep peaks (super/primary, in-phase/antiphase), the paper's
  modelled ones by default.

:func:`fit` (time series) and :func:`fit_peaks` run scipy's bounded
``least_squares`` (trust region reflective) on parameters scaled by their
start values. Every evaluation simulates the trial point and one lane per
parameter, moved by ``RELATIVE_STEP``, so the forward-difference Jacobian
comes with each residual (``runs`` counts the lanes). Sweeps run their
lanes as one :class:`~mcdea_sim.ensemble.Ensemble` call; a recording's
commands are applied to every lane at the same float64 times, either as an
ensemble advanced command by command (``advance(t, exact=True)``, then each
lane's ``set_command``) or lane by lane with ``set_command(..., at_time=t)``
as replay does: the same samples bit for bit; :func:`simulate_lanes` says
which it takes and why. Standard errors come from the Jacobian at the
optimum, ``cov = s^2 (J^T J)^-1`` with ``s^2`` the residual variance, so
they assume independent reading errors (laser noise); for noise-free
recordings (ours: float32 readings) they come out too small.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import keys, scenes
from ..checks import range_text
from ..ensemble import Ensemble
from ..interface import (
    APPLIED_FIELDS,
    APPLIED_TOPIC,
    COMMAND_TOPICS,
    READING_TOPICS,
    AppliedField,
)
from ..params import ConfigError
from ..recording import bag
from ..recording.recorder import METADATA_NAME
from ..scenes import Scene
from ..sensor import SIGN, LaserParams
from ..simulator import Samples
from . import experiments

#: relative parameter step of the forward-difference Jacobian (time series):
#: large against the integrator's error (rtol 1e-9), small against the phase
#: drift a long oscillating record has per unit of relative change
RELATIVE_STEP = 1e-5
#: the same for peak frequencies: a peak moves smoothly only on scales of
#: about 1e-3 of its frequency (envelope windows, parabolic refinement)
PEAK_RELATIVE_STEP = 1e-2
#: residual of a reading the simulation could not produce (a failed step), m
FAILED_RESIDUAL_M = 0.01
#: largest simulation sample period for readings on their own clock, s
#: (cubic interpolation error below 1e-8 m at 200 Hz and 2 mm)
MAX_SAMPLE_PERIOD = 2.5e-4
#: readings whose stamps and log times differ by more than this are timed by log time, s
STAMP_CLOCK_TOLERANCE = 1.0
#: evaluations (ensemble calls) allowed before the fit counts as not converged
MAX_EVALUATIONS = 40
#: simulate_lanes runs the lanes as one ensemble up to this many command times
TOGETHER_MAX_ROUNDS = 2
#: default bounds: this factor below and above the start value
DEFAULT_BOUND_FACTOR = 3.0
#: a fit explains a recording when its residual RMS is within this factor of
#: the reading error the data allow (laser noise, resolution step / sqrt(12),
#: float32 rounding), where they are known (our recordings; a scene whose
#: sensor states its noise or resolution)
NOISE_FACTOR = 2.0
#: where the reading error is not known it is estimated from the residual
#: itself (white reading noise: the RMS of successive differences / sqrt(2);
#: a residual the model left, smooth, has small differences), and the
#: residual RMS must also stay below this fraction of the readings' own RMS
#: about their mean (a fit that explains less than 3/4 of the signal's
#: variance explains nothing the data allow)
SIGNAL_FRACTION = 0.5
#: a fitted parameter this close to a bound (relative to the bounds' span) is at it
AT_BOUND = 1e-6
#: the case-(a) forward sweep of the features mode: 0 -> 120 Hz at 1 Hz/s
SWEEP_FROM_HZ, SWEEP_TO_HZ, SWEEP_RATE = 0.0, 120.0, 1.0
#: the paper's modelled case-(a) peaks (Cao et al. 2019), Hz, in the order of PEAK_KINDS
PAPER_MODEL_PEAKS_HZ = (31.0, 41.8, 62.3, 87.0)
PEAK_KINDS = (("super", "in-phase"), ("super", "antiphase"), ("primary", "in-phase"),
              ("primary", "antiphase"))
#: topic roles (``--topics ROLE=NAME``) and their default names
TOPIC_ROLES = {"laser_I": READING_TOPICS[0], "laser_II": READING_TOPICS[1],
               "membrane_I": COMMAND_TOPICS[0], "membrane_II": COMMAND_TOPICS[1]}
RANGE_TYPE = "sensor_msgs/msg/Range"
FLOAT64_TYPE = "std_msgs/msg/Float64"


class FitError(ConfigError):
    """Measurements that cannot be fitted, or a fit that fails (the message says why)."""


# ---- measurements -----------------------------------------------------------
@dataclasses.dataclass
class Measurements:
    """Laser readings and voltage commands on the simulation's time line."""
    path: Path
    scene: Scene                                    # the scene simulated (drive included)
    sample_period: float                            # s, of the simulation
    t0: float                                       # s, start of the simulation
    initial_state: str                              # how the state at t0 is chosen
    readings: list[tuple[np.ndarray, np.ndarray]]   # per side: (t s, range m), finite only
    commands: list[tuple[float, int, float]]        # (t s, side, volts) in time order
    source: str                                     # "mcdea_sim" or "foreign"
    time_base: str                                  # how readings were placed in time
    skipped: dict[str, int]                         # readings/commands left out, by reason
    topics: dict[str, str]                          # role -> topic found
    note: str = ""                                  # what --scene replaced in a recording of ours
    noise_known: bool = False                       # the sensor's noise and resolution are known

    @property
    def n_readings(self) -> int:
        return sum(len(t) for t, _ in self.readings)

    @property
    def t_end(self) -> float:
        return max(float(t[-1]) for t, _ in self.readings if len(t))


def parse_window(text: str | None) -> tuple[float, float] | None:
    """``T0:T1`` (s, either side may be empty) -> ``(t0, t1)``."""
    if text is None:
        return None
    try:
        lo, hi = text.split(":")
        window = (float(lo) if lo.strip() else -math.inf, float(hi) if hi.strip() else math.inf)
    except ValueError:
        raise FitError(f"--window {text!r}: expected T0:T1 in seconds, e.g. 0.5:3") from None
    if not window[0] < window[1] or math.isnan(window[0]) or math.isnan(window[1]):
        raise FitError(f"--window {text!r}: T0 must be below T1")
    return window


def parse_topics(items: Sequence[str] | None) -> dict[str, str]:
    """``ROLE=TOPIC`` items -> the topic of each role (defaults: ours)."""
    topics = dict(TOPIC_ROLES)
    for item in items or []:
        role, sep, name = item.partition("=")
        if not sep or role not in TOPIC_ROLES or not name.startswith("/"):
            raise FitError(f"--topics {item!r}: expected ROLE=/topic with ROLE one of "
                           f"{', '.join(TOPIC_ROLES)}")
        topics[role] = name
    return topics


def _match_topic(wanted: str, available: Sequence[str], explicit: bool) -> str | None:
    """The channel topic of a role: the name itself, or (for our default
    names) the one name under a namespace that ends with it."""
    if wanted in available:
        return wanted
    if explicit:
        return None
    found = [t for t in available if t.endswith(wanted)]
    if len(found) > 1:
        raise FitError(f"topics {', '.join(found)} all end in {wanted}: choose one with "
                       f"--topics ROLE={found[0]}")
    return found[0] if found else None


def _intact_metadata(mcap_path: Path) -> dict[str, dict[str, str]]:
    """The metadata records of an intact MCAP file, by our streaming scanner
    (:func:`mcdea_sim.recording.contents.contents`: bounded memory, every
    record checked). A damaged or cut file is refused here: the mcap
    library's seeking reader trusts the lengths in the file, and one flipped
    byte made it allocate 1.7 GB (tests/test_recording_damage.py's fuzz test)."""
    from ..recording.bag import RecordingError
    from ..recording.contents import contents
    try:
        found = contents(mcap_path)
    except RecordingError as exc:
        raise FitError(str(exc)) from exc
    if found.end is None or not found.end.complete:
        reason = found.end.reason if found.end is not None else "not an MCAP file"
        raise FitError(f"{mcap_path}: not a readable MCAP recording as it stands ({reason}); "
                       f"if it was cut short or damaged, recover it first: "
                       f"mcdea-sim recover {mcap_path} RECOVERED.mcap")
    return {record.name: dict(record.metadata) for record in found.metadata}


def _mcap_messages(mcap_path: Path) -> list[tuple[str, str, int, Any]]:
    """``(schema name, topic, log ns, decoded message)`` of every Range and
    Float64 message, read with the mcap library and mcap_ros2's decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    messages: list[tuple[str, str, int, Any]] = []
    try:
        with open(mcap_path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if schema is None or schema.name not in (RANGE_TYPE, FLOAT64_TYPE,
                                                         "std_msgs/msg/Float64MultiArray"):
                    continue
                decoder = decoders.get(schema.id)
                if decoder is None:
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                    if decoder is None:
                        raise FitError(f"{mcap_path}: topic {channel.topic}: message encoding "
                                       f"{channel.message_encoding!r} cannot be decoded (ROS 2 cdr expected)")
                    decoders[schema.id] = decoder
                messages.append((schema.name, channel.topic, message.log_time, decoder(message.data)))
    except FitError:
        raise
    except OSError as exc:
        raise FitError(f"{mcap_path}: cannot read: {exc}") from exc
    except Exception as exc:
        raise FitError(f"{mcap_path}: not a readable ROS 2 MCAP recording "
                       f"({type(exc).__name__}: {exc}); if it was cut short, "
                       f"recover it first: mcdea-sim recover {mcap_path} RECOVERED.mcap") from exc
    return messages


def _library_read(mcap_path: Path, wanted: Mapping[str, str]):
    """Readings ``(log ns, stamp ns, range)`` per side, applied-command rows,
    commands ``(log ns, side, volts)``, the topic of each role and every
    topic, by the mcap library (any ROS 2 writer's bag)."""
    # mcap_ros2's message-definition parser prints its own complaint about a
    # damaged definition before raising: the one-line error below is enough
    with contextlib.redirect_stderr(io.StringIO()):
        messages = _mcap_messages(mcap_path)
    available = sorted({m[1] for m in messages})
    found = {role: _match_topic(name, available, name != TOPIC_ROLES[role])
             for role, name in wanted.items()}
    by_topic: dict[str, list[tuple[str, int, Any]]] = {}
    for name, topic, log_ns, msg in messages:
        by_topic.setdefault(topic, []).append((name, log_ns, msg))

    def decoded(role: str, msgtype: str) -> list[tuple[int, Any]]:
        topic = found[role]
        rows = by_topic.get(topic, []) if topic else []
        if rows and rows[0][0] != msgtype:
            raise FitError(f"{mcap_path}: topic {topic} has type {rows[0][0]}; {role} needs {msgtype}")
        return sorted(((log_ns, msg) for _, log_ns, msg in rows), key=lambda r: r[0])

    readings = []
    for role in ("laser_I", "laser_II"):
        rows = decoded(role, RANGE_TYPE)
        log = np.array([r[0] for r in rows], dtype=np.int64)
        stamp = np.array([r[1].header.stamp.sec * 1_000_000_000 + r[1].header.stamp.nanosec
                          for r in rows], dtype=np.int64)
        readings.append((log, stamp, np.array([r[1].range for r in rows], dtype=float)))
    applied_topic = _match_topic(APPLIED_TOPIC, available, False)
    rows = by_topic.get(applied_topic or "", [])
    width = len(APPLIED_FIELDS)
    for name, _, msg in rows:
        if name != "std_msgs/msg/Float64MultiArray" or len(msg.data) != width:
            what = name if name != "std_msgs/msg/Float64MultiArray" else f"{len(msg.data)} values"
            raise FitError(f"{mcap_path}: topic {applied_topic} has {what}; it must carry "
                           f"std_msgs/msg/Float64MultiArray of {width} values "
                           f"({', '.join(APPLIED_FIELDS)})")
    applied = np.array([list(msg.data) for _, _, msg in rows], dtype=float).reshape(-1, width)
    commands = [(log_ns, side, float(msg.data))
                for side, role in enumerate(("membrane_I", "membrane_II"))
                for log_ns, msg in decoded(role, FLOAT64_TYPE)]
    return readings, applied, commands, found, available


def _own_read(path: str | Path):
    """The same from :func:`mcdea_sim.recording.read` (a recording of ours:
    readings at their log time, which is sim time; our scanner decodes the
    fixed-size Range messages in bulk, 17x faster than decoding each one
    with mcap_ros2, README)."""
    from ..recording import read
    recording = read(path)
    offset = recording.log_offset_ns    # read() gives sim time: back to log times, as the library
    readings = [(ns + offset, ns + offset, value.astype(float)) for ns, value in recording.readings]
    commands = [(int(ns) + offset, side, float(v))
                for side, (times, volts) in enumerate(recording.commands) for ns, v in zip(times, volts)]
    found = {}
    for role, name in TOPIC_ROLES.items():
        found[role] = _match_topic(name, list(recording.topics), False)
    return readings, recording.applied, commands, found, sorted(recording.topics)


def read_measurements(path: str | Path, scene: str | Path | None = None,
                      overrides: Mapping[str, Any] | None = None,
                      topics: Mapping[str, str] | None = None,
                      window: tuple[float, float] | None = None,
                      library: bool = False) -> Measurements:
    """Readings and commands of a recording, with the scene to simulate them.

    Parameters
    ----------
    path:
        A ``.mcap`` file or a rosbag2 bag directory holding one.
    scene:
        Scene to simulate (required for a recording without our metadata;
        for ours it replaces the recorded one). Its drive is replaced by
        0 V on both membranes: the commands drive the device.
    overrides:
        Scene fields to change (``--set``), also the start of a fit.
    topics:
        Topic of each role (:data:`TOPIC_ROLES`); explicit names match exactly.
    window:
        Only readings with ``t0 <= t <= t1`` (s on the simulation's time line) are fitted.
    library:
        Read a recording of ours with the mcap library too (otherwise with
        :func:`mcdea_sim.recording.read`, faster; the same values, tested).
    """
    from ..recording import replay
    from ..recording.reader import Recording
    mcap_path, _ = bag.find_mcap(path)
    info = _intact_metadata(mcap_path).get(METADATA_NAME)
    ours = info is not None and "scene_yaml" in info
    wanted = dict(TOPIC_ROLES) if topics is None else dict(topics)
    if ours and wanted == TOPIC_ROLES and not library:
        raw_readings, applied, raw_commands, found, available = _own_read(path)
    else:
        raw_readings, applied, raw_commands, found, available = _library_read(mcap_path, wanted)
    skipped = {"nonfinite_readings": 0, "outside_window": 0, "nonfinite_commands": 0}
    if sum(len(r[2]) for r in raw_readings) == 0:
        wanted_text = ", ".join(wanted[r] for r in ("laser_I", "laser_II"))
        raise FitError(f"{mcap_path}: no sensor_msgs/msg/Range readings on {wanted_text} "
                       f"(topics in the file: {', '.join(available) or 'none'}; choose with "
                       "--topics laser_I=/name)")

    if ours:
        time_base = "log time - log_time_offset_ns (sim time)"
        t0 = float(info.get("initial_time_s", "0.0"))
        period = float(info["sample_period_s"])
        offset = int(info.get("log_time_offset_ns", "0"))   # a node's recording logs ROS time
        readings_t = [(log - offset) / 1e9 for log, _, _ in raw_readings]
        recording = Recording(Path(path), mcap_path, True, "ros2", {}, info,
                              commands=[], applied=np.zeros((0, len(APPLIED_FIELDS))), log_times_ordered=True,
                              reading_span=[(0, 0, 0), (0, 0, 0)])
        initial = "the recorded scene's"
        if len(applied):    # the float64 sim times of /mcdea/applied_command, as replay
            commands = [(float(r[AppliedField.SIM_TIME_S]), int(r[AppliedField.SIDE]),
                         float(r[AppliedField.VOLTS_APPLIED])) for r in applied
                        if r[AppliedField.ACCEPTED]]
        else:
            commands = [((log - offset) / 1e9, side, v) for log, side, v in raw_commands]
        note = ""
        if scene is None:
            sim_scene = replay.replay_scene(recording, dict(overrides or {}))
        else:
            sim_scene, note = _own_with_scene(mcap_path, replay.replay_scene(recording), scene,
                                              overrides, len(commands))
    else:
        if scene is None:
            raise FitError(f"{mcap_path}: not a recording of mcdea-sim (no '{METADATA_NAME}' "
                           "metadata): give the device's scene with --scene")
        sim_scene, initial = _commanded_scene(scene, overrides), "rest at 0 V"
        lag = np.concatenate([(stamp - log) / 1e9 for log, stamp, _ in raw_readings])
        use_stamps = bool(np.all(np.abs(lag - np.median(lag)) < STAMP_CLOCK_TOLERANCE)
                          and abs(np.median(lag)) < STAMP_CLOCK_TOLERANCE)
        time_base = "header stamps" if use_stamps else "log time (stamps on another clock)"
        times = [stamp if use_stamps else log for log, stamp, _ in raw_readings]
        firsts = [int(t.min()) for t in times if len(t)] + [c[0] for c in raw_commands]
        origin = min(firsts)
        readings_t = [(t - origin) / 1e9 for t in times]
        commands = [((log - origin) / 1e9, side, v) for log, side, v in raw_commands]
        t0 = 0.0
        intervals = np.concatenate([np.diff(np.sort(t)) for t in readings_t if len(t) > 1] or
                                   [np.array([MAX_SAMPLE_PERIOD])])
        intervals = intervals[intervals > 0]
        typical = float(np.median(intervals)) if len(intervals) else MAX_SAMPLE_PERIOD
        period = min(typical, MAX_SAMPLE_PERIOD)

    good_commands = []
    for at, side, volts in commands:
        if math.isfinite(volts):
            good_commands.append((max(at, t0), side, volts))
        else:
            skipped["nonfinite_commands"] += 1
    good_commands.sort(key=lambda c: c[0])

    readings = []
    for t, (_, _, value) in zip(readings_t, raw_readings):
        finite = np.isfinite(value)
        skipped["nonfinite_readings"] += int((~finite).sum())
        keep = finite & (t >= t0)
        if window is not None:
            inside = (t >= window[0]) & (t <= window[1])
            skipped["outside_window"] += int((keep & ~inside).sum())
            keep &= inside
        order = np.argsort(t[keep], kind="stable")
        readings.append((t[keep][order], value[keep][order]))
    sensor = sim_scene.sensor
    result = Measurements(Path(path), sim_scene, period, t0, initial, readings, good_commands,
                          "mcdea_sim" if ours else "foreign", time_base, skipped,
                          {role: topic for role, topic in found.items() if topic},
                          note if ours else "",
                          ours or sensor.noise_std > 0 or sensor.resolution > 0)
    if result.n_readings == 0:
        raise FitError(f"{mcap_path}: no usable readings (all {skipped['nonfinite_readings']} "
                       f"not finite, {skipped['outside_window']} outside --window)")
    return result


def _own_with_scene(mcap_path: Path, recorded: Scene, scene: str | Path,
                    overrides: Mapping[str, Any] | None, n_commands: int) -> tuple[Scene, str]:
    """``--scene`` with a recording of ours: the scene's device and effect
    parameters replace the recorded ones; the recording keeps its drive,
    commands, integrator, sensor and initial state. Returns the scene to
    simulate and one line saying what was replaced; a scene with other
    effects is refused (it is another model than the one that made the
    readings)."""
    given = scenes.load(scene)
    if set(given.effect_names()) != set(recorded.effect_names()):
        raise FitError(f"--scene {scene}: {mcap_path} is a recording of mcdea-sim made with the "
                       f"effects {', '.join(recorded.effect_names())}; scene {given.name} has "
                       f"{', '.join(given.effect_names())}: --scene replaces only the device and "
                       "effect parameters of a recording of ours; choose a scene with the same "
                       "effects, or leave out --scene to fit the recorded scene")
    data = copy.deepcopy(dict(recorded.source))
    data["device"] = dict(given.source.get("device") or {})
    data["effects"] = {e.name: dict((given.source.get("effects") or {}).get(e.name) or {})
                       if isinstance(given.source.get("effects"), Mapping) else {}
                       for e in recorded.effects}
    for key, value in (overrides or {}).items():
        scenes.apply_override(data, key, value)
    merged = scenes.from_mapping(data)
    changed = []
    blocks = [("device", recorded.device, merged.device)] + [
        (f"effects.{a.name}", a.params, next(b for b in merged.effects if b.name == a.name).params)
        for a in recorded.effects]
    for section, old, new in blocks:
        for f in dataclasses.fields(old):
            before, after = getattr(old, f.name), getattr(new, f.name)
            if before != after:
                changed.append(f"{section}.{f.name} {before:g} -> {after:g}"
                               if isinstance(before, float) and isinstance(after, float)
                               else f"{section}.{f.name} {before!r} -> {after!r}")
    what = "; ".join(changed) if changed else "no value differs"
    kept = (f"the recording's drive, {n_commands} commands, integrator "
            f"{recorded.integrator.label()} and sensor are kept")
    note = (f"{mcap_path} is a recording of mcdea-sim (scene {recorded.name}): --scene "
            f"{given.name} replaces its device and effect parameters ({what}); {kept}")
    return merged, note


def _commanded_scene(scene: str | Path, overrides: Mapping[str, Any] | None) -> Scene:
    """The scene with 0 V on both membranes (the commands drive it) and a rest start."""
    loaded = scenes.load(scene, dict(overrides or {}))
    data = dict(loaded.source)
    data["drive"] = {"I": {"kind": "constant", "value": 0.0},
                     "II": {"kind": "constant", "value": 0.0}}
    if data.get("initial", "rest") == "drive_equilibrium":
        data["initial"] = "rest"
    return scenes.from_mapping(data)


# ---- parameters -------------------------------------------------------------
def parameter_value(scene: Scene, key: str) -> float:
    """The value of a parameter key (:mod:`mcdea_sim.keys`: ``drive.freq``,
    ``device.gap``, ``effects.viscosity.eta``, ``sensor.standoff``,
    ``drive.I.dc``); a :class:`FitError` naming what exists when the scene
    has no such number."""
    return _parameter(scene, key).value


def parameter_range(scene: Scene, key: str) -> tuple[float, float]:
    """The range a scene allows for ``key`` (``-inf``/``inf`` where open-ended;
    an open end moved inside by a relative 1e-9)."""
    return _parameter(scene, key).bounds()


def _parameter(scene: Scene, key: str) -> keys.Parameter:
    try:
        return keys.lookup(scene, key)
    except ConfigError as exc:
        raise FitError(f"--params {key}: {exc}") from None


def parse_bounds(items: Sequence[str] | None, keys: Sequence[str], start: Sequence[float],
                 allowed: Sequence[tuple[float, float]] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``KEY=LO:HI`` items -> lower and upper bounds (physical units); the
    default is a factor :data:`DEFAULT_BOUND_FACTOR` either side of the start,
    within the range the scene allows (``allowed``, per key)."""
    allowed = list(allowed or [(-math.inf, math.inf)] * len(keys))
    lo = np.array([max(min(s / DEFAULT_BOUND_FACTOR, s * DEFAULT_BOUND_FACTOR), a[0])
                   for s, a in zip(start, allowed)])
    hi = np.array([min(max(s / DEFAULT_BOUND_FACTOR, s * DEFAULT_BOUND_FACTOR), a[1])
                   for s, a in zip(start, allowed)])
    for item in items or []:
        key, sep, span = item.partition("=")
        if not sep or key not in keys:
            raise FitError(f"--bounds {item!r}: expected KEY=LO:HI with KEY one of "
                           f"--params ({', '.join(keys)})")
        try:
            low, high = (float(x) for x in span.split(":"))
        except ValueError:
            raise FitError(f"--bounds {item!r}: expected KEY=LO:HI (two numbers)") from None
        if not (math.isfinite(low) and math.isfinite(high)):
            raise FitError(f"--bounds {item!r}: LO and HI must be finite numbers")
        if not low < high:
            raise FitError(f"--bounds {item!r}: LO must be below HI")
        i = list(keys).index(key)
        if low < allowed[i][0] or high > allowed[i][1]:
            raise FitError(f"--bounds {item!r}: the scene allows {key} only within "
                           f"{range_text(*allowed[i])}")
        lo[i], hi[i] = low, high
    for key, s, a, b in zip(keys, start, lo, hi):
        if s == 0.0:
            raise FitError(f"--params {key}: the start value is 0; parameters are scaled by "
                           "their start, give a non-zero one with --set")
        if not a < s < b:
            raise FitError(f"--bounds {key}={range_text(a, b)[1:-1].replace(', ', ':')} exclude "
                           f"the start value {s:g} (change the start with --set {key}=...)")
    return lo, hi


# ---- the fit ----------------------------------------------------------------
@dataclasses.dataclass
class FitResult:
    """What a fit found."""
    keys: list[str]
    start: np.ndarray
    fitted: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    rms_before: float            # residual RMS at the start (m, or relative for peaks)
    rms_after: float
    n_residuals: int
    runs: int                    # simulated trajectories (ensemble lanes)
    evaluations: int             # ensemble calls
    message: str
    extra: dict = dataclasses.field(default_factory=dict)
    converged: bool = True       # the optimizer's own criterion (not: evaluations ran out)
    at_bound: list[str] = dataclasses.field(default_factory=list)   # keys ended at a bound
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    #: what the fit found wrong with itself: (kind, one-line reason), kinds of
    #: :data:`mcdea_sim.status.KINDS`; empty when the fit fitted
    problems: list[tuple[str, str]] = dataclasses.field(default_factory=list)

    @property
    def fitted_ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        """Everything, as plain data (non-finite numbers stay: write it with
        :func:`mcdea_sim.status.dumps`, which makes them null with
        :meth:`null_reasons`)."""
        return {"converged": self.converged,
                "parameters": {k: {"start": float(s), "fitted": float(f), "stderr": float(e),
                                   "relative_change": float(f / s - 1.0),
                                   "at_bound": k in self.at_bound,
                                   "bounds": ([float(self.lower[i]), float(self.upper[i])]
                                              if self.lower is not None else None)}
                               for i, (k, s, f, e) in enumerate(zip(self.keys, self.start,
                                                                    self.fitted, self.stderr))},
                "correlation": [[float(c) for c in row] for row in self.correlation],
                "rms_before": self.rms_before, "rms_after": self.rms_after,
                "residuals": self.n_residuals, "runs": self.runs,
                "evaluations": self.evaluations, "message": self.message,
                "problems": [{"kind": k, "message": m} for k, m in self.problems], **self.extra}

    def null_reasons(self) -> dict[str, str]:
        """Why a value of :meth:`as_dict` that is not finite is null (by its JSON path)."""
        reasons = {}
        for i, key in enumerate(self.keys):
            if not math.isfinite(self.stderr[i]):
                reasons[f"parameters.{key}.stderr"] = (
                    "not finite: the data do not determine this parameter (J^T J is singular)")
            for j in range(len(self.keys)):
                reasons[f"correlation[{i}][{j}]"] = "not finite: a standard error is zero or not finite"
        for when in ("before", "after"):
            reasons[f"max_relative_error_{when}"] = "a peak is missing from the sweep"
        return reasons


class _Problem:
    """Residuals and their Jacobian in scaled parameters ``x = theta / theta_start``,
    computed together by one ensemble call per new ``x``."""

    def __init__(self, keys, start, residuals_of_lanes, step):
        self.keys = list(keys)
        self.start = np.asarray(start, dtype=float)
        self.residuals_of_lanes = residuals_of_lanes
        self.step = step
        self.runs = 0
        self.evaluations = 0
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def theta(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float) * self.start

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1], self._cache[2]
        # each lane moves one parameter up; at an upper bound it moves down
        points = [x]
        steps = []
        for i in range(len(x)):
            h = self.step * max(1.0, abs(x[i]))
            if x[i] + h > self.upper[i]:
                h = -h
            moved = x.copy()
            moved[i] += h
            points.append(moved)
            steps.append(h)
        values = self.residuals_of_lanes([self.theta(p) for p in points])
        self.runs += len(points)
        self.evaluations += 1
        base = values[0]
        jac = np.column_stack([(v - base) / h for v, h in zip(values[1:], steps)])
        self._cache = (x.copy(), base, jac)
        return base, jac

    def fun(self, x):
        return self.evaluate(x)[0]

    def jac(self, x):
        return self.evaluate(x)[1]

    def solve(self, lower, upper, max_evaluations=MAX_EVALUATIONS) -> FitResult:
        from scipy.optimize import least_squares
        lo, hi = np.asarray(lower) / self.start, np.asarray(upper) / self.start
        self.upper = np.maximum(lo, hi)
        x0 = np.ones(len(self.keys))
        r0 = self.fun(x0)
        try:
            res = least_squares(self.fun, x0, jac=self.jac, bounds=(np.minimum(lo, hi),
                                                                     np.maximum(lo, hi)),
                                method="trf", x_scale=1.0, max_nfev=max_evaluations)
        except ValueError as exc:
            raise FitError(f"the fit could not run: {exc}") from exc
        if res.status < 0:
            raise FitError(f"the fit could not run: {res.message}")
        r, jac = self.evaluate(res.x)
        self.final_residual = r
        fitted = self.theta(res.x)
        m, p = len(r), len(self.keys)
        dof = max(m - p, 1)
        s2 = float(r @ r) / dof
        jac_phys = jac / self.start       # per physical unit
        try:
            cov = s2 * np.linalg.inv(jac_phys.T @ jac_phys)
        except np.linalg.LinAlgError:
            cov = np.full((p, p), np.inf)
        stderr = np.sqrt(np.abs(np.diag(cov)))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(stderr, stderr)
        lower, upper = np.minimum(lo, hi) * self.start, np.maximum(lo, hi) * self.start
        at_bound = [k for k, f, a, b, active in zip(self.keys, fitted, lower, upper, res.active_mask)
                    if active != 0 or min(f - a, b - f) <= AT_BOUND * abs(b - a)]
        result = FitResult(self.keys, self.start.copy(), fitted, stderr, corr,
                           float(np.sqrt(np.mean(r0 ** 2))), float(np.sqrt(np.mean(r ** 2))),
                           m, self.runs, self.evaluations, str(res.message),
                           converged=res.status > 0, at_bound=at_bound, lower=lower, upper=upper)
        if not result.converged:
            result.problems.append(("not_converged", (
                f"the fit did not converge: {res.message} after {self.evaluations} evaluations "
                f"({self.runs} runs); narrow --bounds, shorten --window or start closer with --set")))
        for k in at_bound:
            i = self.keys.index(k)
            side = "lower" if fitted[i] - lower[i] <= upper[i] - fitted[i] else "upper"
            result.problems.append(("at_bound", (
                f"{k} ended at its {side} bound {fitted[i]:.6g} (bounds {lower[i]:.6g}:"
                f"{upper[i]:.6g}): the best value may lie outside; widen --bounds {k}=LO:HI")))
        for k, e in zip(self.keys, stderr):
            if not math.isfinite(e):
                result.problems.append(("stderr_not_finite", (
                    f"{k}: the standard error is not finite: the data do not determine it "
                    "(fit fewer parameters or data that excite it)")))
        return result


def simulate_lanes(data: Measurements, lane_scenes: Sequence[Scene],
                   together: bool | None = None, threads: int | None = None) -> list[Samples]:
    """Simulate every scene with the measurements' commands.

    ``together``: one :class:`Ensemble` advanced command by command (every
    lane to the command's float64 time with ``exact=True``, then each lane's
    ``set_command``); otherwise each lane alone with ``set_command(...,
    at_time=t)`` as replay does. Both give each lane the same samples bit
    for bit (``tests/test_fit.py``). Default (None): together when the
    commands fall at no more than :data:`TOGETHER_MAX_ROUNDS` times
    (``benchmarks/bench_fit.py``: each ensemble call costs a parallel
    region, which on a loaded machine costs more than a short stretch of
    stepping)."""
    t_end = data.t_end + data.sample_period
    commands = [c for c in data.commands if c[0] <= t_end]
    times = sorted({c[0] for c in commands})
    if together is None:
        together = len(times) <= TOGETHER_MAX_ROUNDS
    sims = [s.simulator(data.sample_period) for s in lane_scenes]
    for sim in sims:
        if data.t0 != sim.t:
            sim.integrator.reset(data.t0, sim.y.copy())
    if not together:
        out = []
        for sim in sims:
            parts = [sim.set_command(side, volts, at_time=at) for at, side, volts in commands]
            parts.append(sim.advance(t_end, exact=True))
            out.append(Samples.concat(parts))
        return out
    ensemble = Ensemble(sims, threads)
    lanes: list[list[Samples]] = [[] for _ in sims]
    pending = iter(commands)
    command = next(pending, None)
    for at in times:
        if at > min(ensemble.t):
            for lane, samples in enumerate(ensemble.advance(at, exact=True)):
                lanes[lane].append(samples)
        while command is not None and command[0] == at:
            for sim in sims:
                sim.set_command(command[1], command[2])
            command = next(pending, None)
    for lane, samples in enumerate(ensemble.advance(t_end, exact=True)):
        lanes[lane].append(samples)
    return [Samples.concat(p) for p in lanes]


def predicted_ranges(samples: Samples, times: np.ndarray, side: int, sensor: LaserParams
                     ) -> np.ndarray:
    """Noise-free readings (m) at ``times`` from simulated samples: cubic
    interpolation of the displacement between samples (exact on the
    sample grid); NaN where the simulation was not valid."""
    from scipy.interpolate import CubicSpline
    t = samples.t
    d = samples.data[:, 1 + side]
    keep = np.concatenate([[True], np.diff(t) > 0])
    t, d, valid = t[keep], d[keep], samples.valid[keep]
    if not valid.all() or len(t) < 4:
        return np.full(len(times), np.nan)
    period = t[1] - t[0]
    # readings within 1 ns of a sample are that sample (log times are integer ns)
    k = np.rint((times - t[0]) / period).astype(np.int64)
    on_grid = (k >= 0) & (k < len(t)) & (np.abs(t[np.clip(k, 0, len(t) - 1)] - times) < 1e-9)
    d_at = np.empty(len(times))
    d_at[on_grid] = d[k[on_grid]]
    if (~on_grid).any():
        d_at[~on_grid] = CubicSpline(t, d)(times[~on_grid])
    return sensor.standoff + SIGN[side] * d_at


def _lane_scenes(scene: Scene, keys: Sequence[str], thetas: Sequence[np.ndarray]) -> list[Scene]:
    return [scenes.with_overrides(scene, {k: float(v) for k, v in zip(keys, theta)})
            for theta in thetas]


def time_series_residuals(data: Measurements, keys: Sequence[str], thetas) -> list[np.ndarray]:
    """Simulated minus measured readings (um) of each parameter vector."""
    lane_scenes = _lane_scenes(data.scene, keys, thetas)
    out = []
    for lane_scene, samples in zip(lane_scenes, simulate_lanes(data, lane_scenes)):
        parts = []
        for side, (t, measured) in enumerate(data.readings):
            if not len(t):
                continue
            simulated = predicted_ranges(samples, t, side, lane_scene.sensor)
            r = (simulated - measured) * 1e6
            parts.append(np.where(np.isfinite(r), r, FAILED_RESIDUAL_M * 1e6))
        out.append(np.concatenate(parts))
    return out


def fit(data: Measurements, keys: Sequence[str], bounds: Sequence[str] | None = None,
        max_evaluations: int = MAX_EVALUATIONS) -> FitResult:
    """Fit ``keys`` (scene fields) to the readings of ``data`` by bounded least squares."""
    keys = _unique(keys)
    start = [parameter_value(data.scene, k) for k in keys]
    lower, upper = parse_bounds(bounds, keys, start, [parameter_range(data.scene, k) for k in keys])
    problem = _Problem(keys, start, lambda thetas: time_series_residuals(data, keys, thetas),
                       RELATIVE_STEP)
    result = problem.solve(lower, upper, max_evaluations)
    result.rms_before *= 1e-6
    result.rms_after *= 1e-6
    allowed, basis = residual_allowed(data, problem.final_residual * 1e-6)
    if not result.rms_after <= allowed:
        result.problems.append(("residual_too_large", (
            f"the residual RMS {result.rms_after:.4g} m is above what the data allow, "
            f"{allowed:.4g} m ({basis}): the model does not explain the readings")))
    result.extra = {"recording": str(data.path), "source": data.source,
                    "scene": data.scene.name, "time_base": data.time_base,
                    "sample_period_s": data.sample_period, "commands": len(data.commands),
                    "readings": data.n_readings, "skipped": data.skipped, "topics": data.topics,
                    "rms_unit": "m", "rms_allowed": allowed, "rms_allowed_basis": basis}
    if data.note:
        result.extra["scene_replaced"] = data.note
    return result


def residual_allowed(data: Measurements, residual: np.ndarray) -> tuple[float, str]:
    """The largest residual RMS (m) of a fit that explains ``data``, and what
    it rests on. Where the sensor's noise and resolution are known:
    :data:`NOISE_FACTOR` times the reading error (noise, resolution step /
    sqrt(12), float32 rounding of the Range message). Elsewhere the reading
    error is estimated from ``residual`` (m, side I then side II, in time
    order): RMS of successive differences / sqrt(2), white noise's RMS; and
    the residual must also be below :data:`SIGNAL_FRACTION` of the readings'
    RMS about their mean."""
    values = np.concatenate([v for _, v in data.readings if len(v)])
    rounding = float(np.sqrt(np.mean(np.spacing(np.abs(values).astype(np.float32))
                                     .astype(float) ** 2) / 12.0))
    if data.noise_known:
        sensor = data.scene.sensor
        error = math.sqrt(sensor.noise_std ** 2 + sensor.resolution ** 2 / 12.0 + rounding ** 2)
        return NOISE_FACTOR * error, (f"{NOISE_FACTOR:g} x the reading error {error:.3g} m: noise "
                                      f"{sensor.noise_std:g} m, resolution {sensor.resolution:g} m, "
                                      "float32 rounding")
    signal = float(np.sqrt(np.mean(np.concatenate(
        [(v - np.mean(v)) ** 2 for _, v in data.readings if len(v)]))))
    steps, start = [], 0
    for t, _ in data.readings:
        part = residual[start:start + len(t)]
        start += len(t)
        if len(part) > 1:
            steps.append(np.diff(part))
    noise = float(np.sqrt(np.mean(np.concatenate(steps) ** 2) / 2.0)) if steps else math.inf
    allowed = min(max(NOISE_FACTOR * noise, NOISE_FACTOR * rounding), SIGNAL_FRACTION * signal)
    return allowed, (f"the sensor's noise is not stated: {NOISE_FACTOR:g} x the reading noise "
                     f"{noise:.3g} m estimated from the residual's successive differences, at "
                     f"most {SIGNAL_FRACTION:g} x the readings' RMS {signal:.3g} m about their mean")


def _unique(keys: Sequence[str]) -> list[str]:
    keys = [k.strip() for k in keys if k.strip()]
    if not keys:
        raise FitError("--params: name at least one parameter, e.g. device.gap")
    if len(set(keys)) != len(keys):
        raise FitError(f"--params {','.join(keys)}: a parameter is named twice")
    return keys


def series(data: Measurements, keys: Sequence[str], thetas) -> list[list[np.ndarray]]:
    """Simulated readings at the measurement times for each parameter vector
    (per vector, per side), for plots."""
    lane_scenes = _lane_scenes(data.scene, keys, thetas)
    return [[predicted_ranges(samples, t, side, sc.sensor) if len(t) else t
             for side, (t, _) in enumerate(data.readings)]
            for sc, samples in zip(lane_scenes, simulate_lanes(data, lane_scenes))]


# ---- features: sweep peaks --------------------------------------------------
def parse_peaks(text: str | None) -> tuple[float, ...]:
    """``--target-peaks F1,F2,F3,F4`` (Hz, in the order of PEAK_KINDS); default the paper's."""
    if text is None or text == "":
        return PAPER_MODEL_PEAKS_HZ
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise FitError(f"--target-peaks {text!r}: expected four frequencies in Hz, "
                       "e.g. 31,41.8,62.3,87") from None
    if len(values) != len(PEAK_KINDS) or not all(math.isfinite(v) and v > 0 for v in values):
        raise FitError(f"--target-peaks {text!r}: expected four positive frequencies (Hz) of "
                       + ", ".join(f"{h}/{m}" for h, m in PEAK_KINDS))
    return values


def sweep_peaks(lane_scenes: Sequence[Scene]) -> list[list[float | None]]:
    """The case-(a) forward sweep of every scene as one ensemble; per scene
    the drive frequency of the largest peak of each of PEAK_KINDS (None: missing)."""
    setups = [experiments.sweep_setup(s, SWEEP_FROM_HZ, SWEEP_TO_HZ, SWEEP_RATE) for s in lane_scenes]
    results = Ensemble([sim for sim, _, _ in setups]).run(setups[0][1])
    out = []
    for (_, _, chirp), samples in zip(setups, results):
        peaks = experiments.sweep_peaks(samples, chirp, SWEEP_RATE)
        row = []
        for harmonic, mode in PEAK_KINDS:
            match = [p for p in peaks if p.harmonic == harmonic and p.mode == mode]
            row.append(max(match, key=lambda p: p.amplitude_m).drive_hz if match else None)
        out.append(row)
    return out


def fit_peaks(scene: Scene, keys: Sequence[str], targets: Sequence[float] = PAPER_MODEL_PEAKS_HZ,
              bounds: Sequence[str] | None = None, max_evaluations: int = MAX_EVALUATIONS
              ) -> FitResult:
    """Fit ``keys`` so that the sweep's four peaks come to ``targets`` (Hz):
    least squares on the relative peak errors."""
    keys = _unique(keys)
    start = [parameter_value(scene, k) for k in keys]
    lower, upper = parse_bounds(bounds, keys, start, [parameter_range(scene, k) for k in keys])
    targets = np.asarray(targets, dtype=float)
    seen: list[dict] = []

    def residuals(thetas):
        rows = sweep_peaks(_lane_scenes(scene, keys, thetas))
        out = []
        for theta, row in zip(thetas, rows):
            peaks = np.array([np.nan if p is None else p for p in row])
            rel = peaks / targets - 1.0
            seen.append({"values": [float(v) for v in theta], "peaks_hz": [None if p is None else float(p)
                                                                           for p in row]})
            out.append(np.where(np.isfinite(rel), rel, 1.0))
        return out

    problem = _Problem(keys, start, residuals, PEAK_RELATIVE_STEP)
    result = problem.solve(lower, upper, max_evaluations)
    # the start and the optimum were swept as the base lanes of evaluations
    rows = {tuple(t["values"]): t["peaks_hz"] for t in seen}
    before, after = (rows.get(tuple(float(v) for v in theta)) for theta in (result.start, result.fitted))
    if before is None or after is None:
        before, after = sweep_peaks(_lane_scenes(scene, keys, [result.start, result.fitted]))
        result.runs += 2
    errors = [[None if p is None else p / t - 1.0 for p, t in zip(row, targets)]
              for row in (before, after)]
    missing = [f"{h}/{m}" for (h, m), p in zip(PEAK_KINDS, after) if p is None]
    if missing:
        result.problems.append(("peak_missing", f"the fitted sweep has no {', '.join(missing)} peak"))
    # what the peaks allow: each is read to about a window of the sweep (uniform: w / sqrt(12))
    resolution = min(1.0, max(0.1, 0.5 / SWEEP_RATE)) * SWEEP_RATE / math.sqrt(12.0)
    allowed = NOISE_FACTOR * float(np.sqrt(np.mean((resolution / targets) ** 2)))
    if not missing and not result.rms_after <= allowed:
        result.problems.append(("residual_too_large", (
            f"the RMS peak error {100 * result.rms_after:.3g} % is above what the peaks allow, "
            f"{100 * allowed:.3g} % ({NOISE_FACTOR:g} x their resolution, a sweep window of "
            f"{resolution * math.sqrt(12.0):g} Hz): no parameter values in the bounds put the "
            "peaks on the targets")))
    result.extra = {"scene": scene.name, "target_peaks_hz": [float(t) for t in targets],
                    "peak_kinds": [f"{h}/{m}" for h, m in PEAK_KINDS],
                    "peaks_before_hz": before, "peaks_after_hz": after,
                    "max_relative_error_before": _worst(errors[0]),
                    "max_relative_error_after": _worst(errors[1]),
                    "rms_unit": "relative", "rms_allowed": allowed, "trials": seen}
    return result


def _worst(errors: Sequence[float | None]) -> float:
    return math.inf if any(e is None for e in errors) else float(max(abs(e) for e in errors))


# ---- report -----------------------------------------------------------------
def format_report(result: FitResult) -> str:
    """The text report of a fit."""
    x = result.extra
    lines = []
    if "recording" in x:
        skipped = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in x["skipped"].items() if v)
        lines.append(f"{x['recording']}: {x['source']} recording, scene {x['scene']}, "
                     f"{x['readings']} readings ({x['time_base']}), {x['commands']} commands"
                     + (f"; skipped {skipped}" if skipped else ""))
    else:
        lines.append(f"scene {x['scene']}: sweep peaks {SWEEP_FROM_HZ:g} -> {SWEEP_TO_HZ:g} Hz "
                     f"at {SWEEP_RATE:g} Hz/s against " + ", ".join(f"{t:g}" for t in x["target_peaks_hz"])
                     + " Hz")
    lines.append(f"{'parameter':28s} {'start':>12s} {'fitted':>12s} {'std error':>11s} {'change':>8s}")
    for k, s, f, e in zip(result.keys, result.start, result.fitted, result.stderr):
        lines.append(f"{k:28s} {s:12.6g} {f:12.6g} {e:11.3g} {100 * (f / s - 1):+7.2f}%")
    if len(result.keys) > 1:
        lines.append("correlation: " + "; ".join(
            f"{result.keys[i]} / {result.keys[j]} {result.correlation[i, j]:+.3f}"
            for i in range(len(result.keys)) for j in range(i + 1, len(result.keys))))
    unit = " m" if x.get("rms_unit") == "m" else " (relative)"
    lines.append(f"residual RMS {result.rms_before:.4g}{unit} before, {result.rms_after:.4g}{unit} "
                 f"after; {result.n_residuals} residuals, {result.runs} runs in "
                 f"{result.evaluations} evaluations")
    allowed = x.get("rms_allowed")
    verdict = "fitted" if result.fitted_ok else "NOT FITTED (warnings on stderr)"
    lines.append(f"{verdict}: optimizer {'converged' if result.converged else 'did not converge'} "
                 f"({result.message})" + (f"; residual allowed {allowed:.4g}{unit}"
                                          if allowed is not None else ""))
    if "peaks_after_hz" in x:
        for label, key, worst in (("before", "peaks_before_hz", "max_relative_error_before"),
                                  ("after", "peaks_after_hz", "max_relative_error_after")):
            text = "  ".join("missing" if p is None else f"{p:6.2f}" for p in x[key])
            lines.append(f"peaks {label:6s} {text} Hz, largest error {100 * x[worst]:.2f} %")
    return "\n".join(lines)


def plot_time_series(data: Measurements, result: FitResult, path: str | Path) -> None:
    """Measured against simulated readings before and after the fit, written
    to ``path`` via a temporary file (nothing half-written)."""
    import os

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    before, after = series(data, result.keys, [result.start, result.fitted])
    sides = [k for k, (t, _) in enumerate(data.readings) if len(t)]
    fig, axes = plt.subplots(len(sides), 1, figsize=(9, 3.2 * len(sides)), squeeze=False,
                             sharex=True)
    for ax, side in zip(axes[:, 0], sides):
        t, measured = data.readings[side]
        ax.plot(t, measured * 1e3, ".", ms=2, color="0.4", label="measured")
        ax.plot(t, before[side] * 1e3, "-", lw=0.8, color="tab:orange", label="start")
        ax.plot(t, after[side] * 1e3, "-", lw=0.8, color="tab:blue", label="fitted")
        ax.set_ylabel(f"laser {('I', 'II')[side]} range, mm")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time, s")
    fitted = ", ".join(f"{k} = {v:.5g}" for k, v in zip(result.keys, result.fitted))
    axes[0, 0].set_title(f"{data.path.name}: {fitted}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    try:
        fig.savefig(tmp)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)


PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def check_plot_path(path: str | None) -> None:
    if path is None:
        return
    p = Path(path)
    if p.suffix not in PLOT_SUFFIXES:
        raise FitError(f"--plot {path}: allowed suffixes are {', '.join(PLOT_SUFFIXES)}")
    if not p.parent.exists() or not p.parent.is_dir():
        raise FitError(f"--plot {path}: directory {p.parent} does not exist")


__all__ = ["FitError", "FitResult", "Measurements", "fit", "fit_peaks", "format_report",
           "parameter_value", "read_measurements", "simulate_lanes", "sweep_peaks"]

