"""Measurements from a recording: the laser readings and voltage commands
of any rosbag2 MCAP on the simulation's time line, with the scene that
simulates them (:func:`read_measurements`; the package docstring says how
each kind of recording is placed in time)."""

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

from ... import scenes
from ...interface import (
    APPLIED_FIELDS,
    APPLIED_TOPIC,
    COMMAND_TOPICS,
    READING_TOPICS,
    AppliedField,
)
from ...recording import bag
from ...recording.recorder import METADATA_NAME
from ...scenes import Scene
from ...signals import Signal
from .result import FitError

#: largest simulation sample period for readings on their own clock, s
#: (cubic interpolation error below 1e-8 m at 200 Hz and 2 mm)
MAX_SAMPLE_PERIOD = 2.5e-4
#: readings whose stamps and log times differ by more than this are timed by log time, s
STAMP_CLOCK_TOLERANCE = 1.0
#: topic roles (``--topics ROLE=NAME``) and their default names
TOPIC_ROLES = {"laser_I": READING_TOPICS[0], "laser_II": READING_TOPICS[1],
               "membrane_I": COMMAND_TOPICS[0], "membrane_II": COMMAND_TOPICS[1]}
RANGE_TYPE = "sensor_msgs/msg/Range"
FLOAT64_TYPE = "std_msgs/msg/Float64"
MULTI_ARRAY_TYPE = "std_msgs/msg/Float64MultiArray"
#: the fields read of each message type, and what each must be: a file's
#: definition of the type (it carries its own) must have them, or its
#: messages are another type under the same name
READ_FIELDS = {RANGE_TYPE: {"header.stamp.sec": int, "header.stamp.nanosec": int, "range": float},
               FLOAT64_TYPE: {"data": float},
               MULTI_ARRAY_TYPE: {"data": list}}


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
    from ...recording.bag import RecordingError
    from ...recording.contents import contents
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


def _check_fields(mcap_path: Path, topic: str, name: str, msg: Any) -> None:
    """Refuse (one line) a message whose type has the right name but not the
    fields read of it (:data:`READ_FIELDS`): the file's own definition of
    ``name`` is another one (short, or other field types)."""
    for dotted, kind in READ_FIELDS[name].items():
        value = msg
        for part in dotted.split("."):
            value = getattr(value, part, None)
        ok = (isinstance(value, (list, tuple)) if kind is list
              else isinstance(value, (int, float) if kind is float else int)
              and not isinstance(value, bool))
        if not ok:
            got = "no such field" if value is None else f"a {type(value).__name__}"
            raise FitError(f"{mcap_path}: topic {topic}: the file's definition of {name} is not "
                           f"{name}'s ({dotted}: {got}; it must be "
                           f"{'a sequence' if kind is list else 'a number'}): its messages cannot "
                           "be read as that type")


def _mcap_messages(mcap_path: Path) -> tuple[list[tuple[str, str, int, Any]], dict[str, str]]:
    """``(schema name, topic, log ns, decoded message)`` of every Range,
    Float64 and Float64MultiArray message, read with the mcap library and
    mcap_ros2's decoder, and the type of every topic of the file. The first
    message of each schema is checked to have the fields read of it."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    messages: list[tuple[str, str, int, Any]] = []
    topic_types: dict[str, str] = {}
    try:
        with open(mcap_path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                topic_types.setdefault(channel.topic, schema.name if schema else "(no schema)")
                if schema is None or schema.name not in READ_FIELDS:
                    continue
                decoder = decoders.get(schema.id)
                if decoder is None:
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                    if decoder is None:
                        raise FitError(f"{mcap_path}: topic {channel.topic}: message encoding "
                                       f"{channel.message_encoding!r} cannot be decoded (ROS 2 cdr expected)")
                    decoders[schema.id] = decoder
                    msg = decoder(message.data)
                    _check_fields(mcap_path, channel.topic, schema.name, msg)
                else:
                    msg = decoder(message.data)
                messages.append((schema.name, channel.topic, message.log_time, msg))
    except FitError:
        raise
    except OSError as exc:
        raise FitError(f"{mcap_path}: cannot read: {exc}") from exc
    except Exception as exc:
        raise FitError(f"{mcap_path}: not a readable ROS 2 MCAP recording "
                       f"({type(exc).__name__}: {exc}); if it was cut short, "
                       f"recover it first: mcdea-sim recover {mcap_path} RECOVERED.mcap") from exc
    return messages, topic_types


def _library_read(mcap_path: Path, wanted: Mapping[str, str]):
    """Readings ``(log ns, stamp ns, range)`` per side, applied-command rows,
    commands ``(log ns, side, volts)``, the topic of each role and every
    topic, by the mcap library (any ROS 2 writer's bag)."""
    # mcap_ros2's message-definition parser prints its own complaint about a
    # damaged definition before raising: the one-line error below is enough
    with contextlib.redirect_stderr(io.StringIO()):
        messages, topic_types = _mcap_messages(mcap_path)
    available = sorted(topic_types)
    found = {role: _match_topic(name, available, name != TOPIC_ROLES[role])
             for role, name in wanted.items()}
    by_topic: dict[str, list[tuple[str, int, Any]]] = {}
    for name, topic, log_ns, msg in messages:
        by_topic.setdefault(topic, []).append((name, log_ns, msg))

    def decoded(role: str, msgtype: str) -> list[tuple[int, Any]]:
        topic = found[role]
        if topic and topic_types[topic] != msgtype:
            raise FitError(f"{mcap_path}: topic {topic} has type {topic_types[topic]}; {role} "
                           f"needs {msgtype}")
        rows = by_topic.get(topic, []) if topic else []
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
    found_type = topic_types[applied_topic] if applied_topic else MULTI_ARRAY_TYPE
    wrong = [found_type] if found_type != MULTI_ARRAY_TYPE else [
        f"{len(msg.data)} values" for _, _, msg in rows if len(msg.data) != width]
    if wrong:
        what = wrong[0]
        raise FitError(f"{mcap_path}: topic {applied_topic} has {what}; it must carry "
                       f"std_msgs/msg/Float64MultiArray of {width} values "
                       f"({', '.join(APPLIED_FIELDS)})")
    applied = np.array([list(msg.data) for _, _, msg in rows], dtype=float).reshape(-1, width)
    commands = [(log_ns, side, float(msg.data))
                for side, role in enumerate(("membrane_I", "membrane_II"))
                for log_ns, msg in decoded(role, FLOAT64_TYPE)]
    listed = [f"{t} ({topic_types[t]})" for t in available]
    return readings, applied, commands, found, listed


def _own_read(path: str | Path):
    """The same from :func:`mcdea_sim.recording.read` (a recording of ours:
    readings at their log time, which is sim time; our scanner decodes the
    fixed-size Range messages in bulk, 17x faster than decoding each one
    with mcap_ros2, README)."""
    from ...recording import read
    recording = read(path)
    offset = recording.log_offset_ns    # read() gives sim time: back to log times, as the library
    readings = [(ns + offset, ns + offset, value.astype(float)) for ns, value in recording.readings]
    commands = [(int(ns) + offset, side, float(v))
                for side, (times, volts) in enumerate(recording.commands) for ns, v in zip(times, volts)]
    found = {}
    for role, name in TOPIC_ROLES.items():
        found[role] = _match_topic(name, list(recording.topics), False)
    listed = [f"{t} ({recording.topics[t][0]})" for t in sorted(recording.topics)]
    applied = recording.applied
    if (recording.states[:, 1] == 1.0).any():
        # driven by waveform segments: every change as the device applied it
        from ...recording.replay import recorded_changes
        applied = recorded_changes(recording)
    return readings, applied, commands, found, listed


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
        sim_scene, initial, time_base, t0, period, readings_t, commands, note = _own_time_line(
            path, mcap_path, info, raw_readings, applied, raw_commands, scene, overrides)
    else:
        if scene is None:
            raise FitError(f"{mcap_path}: not a recording of mcdea-sim (no '{METADATA_NAME}' "
                           "metadata): give the device's scene with --scene")
        sim_scene, initial = _commanded_scene(scene, overrides), "rest at 0 V"
        time_base, t0, period, readings_t, commands = _foreign_time_line(raw_readings,
                                                                         raw_commands)
        note = ""
    good_commands = _finite_commands(commands, t0, skipped)
    readings = _kept_readings(readings_t, raw_readings, t0, window, skipped)
    sensor = sim_scene.sensor
    result = Measurements(Path(path), sim_scene, period, t0, initial, readings, good_commands,
                          "mcdea_sim" if ours else "foreign", time_base, skipped,
                          {role: topic for role, topic in found.items() if topic},
                          note,
                          ours or sensor.noise_std > 0 or sensor.resolution > 0)
    if result.n_readings == 0:
        raise FitError(f"{mcap_path}: no usable readings (all {skipped['nonfinite_readings']} "
                       f"not finite, {skipped['outside_window']} outside --window)")
    return result


def _own_time_line(path, mcap_path: Path, info: Mapping[str, str], raw_readings, applied,
                   raw_commands, scene, overrides):
    """A recording of ours on its simulation's time line: the scene to
    simulate, its initial state, the time base, t0, the sample period, the
    readings' times, the commands (the float64 sim times of
    ``/mcdea/applied_command``, as replay takes them) and what ``--scene``
    changed."""
    from ...recording import replay
    from ...recording.reader import Recording
    time_base = "log time - log_time_offset_ns (sim time)"
    t0 = float(info.get("initial_time_s", "0.0"))
    period = float(info["sample_period_s"])
    offset = int(info.get("log_time_offset_ns", "0"))   # a node's recording logs ROS time
    readings_t = [(log - offset) / 1e9 for log, _, _ in raw_readings]
    if isinstance(applied, list):   # the device's changes (replay.Change): waveform segments too
        applied, changes = np.zeros((0, len(APPLIED_FIELDS))), applied
    else:
        changes = None
    recording = Recording(Path(path), mcap_path, True, "ros2", {}, info,
                          commands=[], applied=np.zeros((0, len(APPLIED_FIELDS))),
                          log_times_ordered=True, reading_span=[(0, 0, 0), (0, 0, 0)])
    if changes is not None:
        commands = [(c.time, c.side, c.signal) for c in changes]
    elif len(applied):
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
    return (sim_scene, "the recorded scene's", time_base, t0, period, readings_t, commands,
            note)


def _foreign_time_line(raw_readings, raw_commands):
    """A recording made by anyone else on a time line from its first message:
    the time base (the readings' header stamps when they are on the log
    times' clock, else the log times), t0 = 0, the sample period (the
    readings' typical interval, at most MAX_SAMPLE_PERIOD), the readings'
    times and the commands at their log times."""
    lag = np.concatenate([(stamp - log) / 1e9 for log, stamp, _ in raw_readings])
    use_stamps = bool(np.all(np.abs(lag - np.median(lag)) < STAMP_CLOCK_TOLERANCE)
                      and abs(np.median(lag)) < STAMP_CLOCK_TOLERANCE)
    time_base = "header stamps" if use_stamps else "log time (stamps on another clock)"
    times = [stamp if use_stamps else log for log, stamp, _ in raw_readings]
    firsts = [int(t.min()) for t in times if len(t)] + [c[0] for c in raw_commands]
    origin = min(firsts)
    readings_t = [(t - origin) / 1e9 for t in times]
    commands = [((log - origin) / 1e9, side, v) for log, side, v in raw_commands]
    intervals = np.concatenate([np.diff(np.sort(t)) for t in readings_t if len(t) > 1] or
                               [np.array([MAX_SAMPLE_PERIOD])])
    intervals = intervals[intervals > 0]
    typical = float(np.median(intervals)) if len(intervals) else MAX_SAMPLE_PERIOD
    return time_base, 0.0, min(typical, MAX_SAMPLE_PERIOD), readings_t, commands


def _finite_commands(commands, t0: float, skipped: dict[str, int]) -> list[tuple[float, int, float]]:
    """The finite commands in time order, none before t0 (the others
    counted); a command is volts held, or a signal from its time on (a
    waveform segment the device applied)."""
    good = []
    for at, side, volts in commands:
        if isinstance(volts, Signal) or math.isfinite(volts):
            good.append((max(at, t0), side, volts))
        else:
            skipped["nonfinite_commands"] += 1
    good.sort(key=lambda c: c[0])
    return good


def _kept_readings(readings_t, raw_readings, t0: float, window: tuple[float, float] | None,
                   skipped: dict[str, int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per laser the finite readings from t0 on inside the window, in time
    order (the others counted)."""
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
    return readings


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
