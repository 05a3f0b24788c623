"""Convert a ROS 2 MCAP recording of the device to a Rerun ``.rrd``.

The recording is read with the ``mcap`` reader and the ``mcap_ros2``
decoder (not with this project's recorder code), topics matched by their
ending so any namespace works:

- ``laser_I/range``, ``laser_II/range`` (``sensor_msgs/msg/Range``): the
  readings, turned back into displacements with
  :func:`mcdea_sim.sensor.range_to_displacement` and the sensor of the
  recording (the ``mcdea_sim`` metadata record) or the default
  :class:`~mcdea_sim.sensor.LaserParams`; out-of-range readings (REP 117
  infinities, NaN) become gaps. Time: the header stamp.
- ``membrane_I/voltage``, ``membrane_II/voltage`` (``std_msgs/msg/Float64``):
  the commands, held until the next one (zero-order hold). Before the first
  command the scene's own drive applies when the recording embeds the
  scene. When the ``mcdea/applied_command`` topic is present, the voltages
  actually applied (after limits) are used instead. Time: the log time.

Velocities are not recorded: the phase portrait uses the numerical
derivative of the displacement (``numpy.gradient``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import yaml

from ..model import SAMPLE_COLUMNS
from ..params import ConfigError
from ..sensor import LaserParams, range_to_displacement

READING_SUFFIXES = ("laser_I/range", "laser_II/range")
COMMAND_SUFFIXES = ("membrane_I/voltage", "membrane_II/voltage")
APPLIED_SUFFIX = "mcdea/applied_command"
METADATA_NAME = "mcdea_sim"
NS = 1e-9


@dataclasses.dataclass
class Decoded:
    """What the conversion needs from a recording (times in s)."""
    readings: list[tuple[np.ndarray, np.ndarray]]      # per side: (stamp s, range m)
    commands: list[tuple[np.ndarray, np.ndarray]]      # per side: (log time s, V)
    applied: list[tuple[np.ndarray, np.ndarray]] | None  # per side: (sim time s, V applied)
    info: dict[str, str] | None
    topics: dict[str, int]


def _side(topic: str, suffixes: tuple[str, ...]) -> int | None:
    for side, suffix in enumerate(suffixes):
        if topic.rstrip("/").endswith(suffix):
            return side
    return None


def find_mcap(path: str | Path) -> Path:
    """The .mcap file itself, or the single .mcap inside a bag directory."""
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*.mcap"))
        if len(found) != 1:
            raise ConfigError(f"{path}: a bag directory must hold exactly one .mcap file, found {len(found)}")
        return found[0]
    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    return path


def decode(path: str | Path) -> Decoded:
    """Read the device topics of an MCAP recording."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    mcap_path = find_mcap(path)
    readings: list[list] = [[], []]
    commands: list[list] = [[], []]
    applied: list[list] = [[], []]
    seen_applied = False
    topics: dict[str, int] = {}
    info = None
    try:
        with open(mcap_path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for meta in reader.iter_metadata():
                if meta.name == METADATA_NAME:
                    info = dict(meta.metadata)
            for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=True):
                topic = channel.topic
                topics[topic] = topics.get(topic, 0) + 1
                side = _side(topic, READING_SUFFIXES)
                if side is not None:
                    stamp = msg.header.stamp
                    readings[side].append((stamp.sec + stamp.nanosec * NS, msg.range))
                    continue
                side = _side(topic, COMMAND_SUFFIXES)
                if side is not None:
                    commands[side].append((message.log_time * NS, msg.data))
                    continue
                if topic.rstrip("/").endswith(APPLIED_SUFFIX):
                    seen_applied = True
                    side_code, sim_time, _, volts, accepted = list(msg.data)[:5]
                    if accepted:
                        applied[int(side_code)].append((sim_time, volts))
    except (McapError, OSError, ValueError, KeyError) as exc:
        raise ConfigError(f"{mcap_path}: cannot read as a ROS 2 MCAP recording: "
                          f"{type(exc).__name__}: {exc}") from exc
    if not any(readings):
        raise ConfigError(f"{mcap_path}: no laser readings (topics ending in "
                          f"{', '.join(READING_SUFFIXES)}); topics: {', '.join(topics) or 'none'}")

    def arrays(rows):
        a = np.asarray(rows, dtype=float).reshape(-1, 2)
        order = np.argsort(a[:, 0], kind="stable")
        return a[order, 0], a[order, 1]

    return Decoded([arrays(r) for r in readings], [arrays(c) for c in commands],
                   [arrays(a) for a in applied] if seen_applied else None, info, topics)


def sensor_of(info: dict[str, str] | None) -> tuple[LaserParams, str]:
    """The recording's sensor (and where it came from)."""
    if info and info.get("sensor_yaml"):
        return LaserParams.from_mapping(yaml.safe_load(info["sensor_yaml"]), "sensor"), "recording"
    if info and info.get("scene_yaml"):
        data = yaml.safe_load(info["scene_yaml"]) or {}
        return LaserParams.from_mapping(data.get("sensor"), "sensor"), "recording scene"
    return LaserParams(), "default LaserParams"


def _scene_drive(info: dict[str, str] | None):
    if not info or not info.get("scene_yaml"):
        return None
    from .. import scenes
    try:
        return scenes.from_mapping(yaml.safe_load(info["scene_yaml"])).drive
    except ConfigError:
        return None


def held(times: np.ndarray, cmd_t: np.ndarray, cmd_v: np.ndarray, before) -> np.ndarray:
    """Zero-order hold of commands ``(cmd_t, cmd_v)`` at ``times``; before the
    first command ``before(times)`` (or NaN when None)."""
    idx = np.searchsorted(cmd_t, times, side="right") - 1
    out = np.where(idx >= 0, cmd_v[np.clip(idx, 0, None)] if len(cmd_v) else np.nan, np.nan)
    early = idx < 0
    if before is not None and early.any():
        out[early] = before(times[early])
    return out


def sample_rows(decoded: Decoded) -> tuple[np.ndarray, LaserParams, str]:
    """Sample rows ``t, d_I, d_II, v_I, v_II, phi_I, phi_II`` (SI) on the time
    stamps of laser I (or II if I is empty)."""
    sensor, source = sensor_of(decoded.info)
    base = 0 if len(decoded.readings[0][0]) else 1
    t = decoded.readings[base][0]
    d = []
    for side in (0, 1):
        ts, r = decoded.readings[side]
        disp = np.where(np.isfinite(r), range_to_displacement(r, side, sensor), np.nan)
        if len(ts) == 0:
            d.append(np.full(len(t), np.nan))
        elif len(ts) == len(t) and np.array_equal(ts, t):
            d.append(disp)
        else:
            d.append(np.interp(t, ts, disp, left=np.nan, right=np.nan))
    v = [np.gradient(x, t) if len(t) > 1 else np.zeros_like(x) for x in d]
    drive = _scene_drive(decoded.info)
    phi = []
    for side in (0, 1):
        source_cmds = decoded.applied if decoded.applied is not None else decoded.commands
        cmd_t, cmd_v = source_cmds[side]
        phi.append(held(t, cmd_t, cmd_v, drive[side].at if drive is not None else None))
    rows = np.column_stack([t, d[0], d[1], v[0], v[1], phi[0], phi[1]])
    assert rows.shape[1] == len(SAMPLE_COLUMNS)
    return rows, sensor, source


def convert(mcap_in: str | Path, rrd_out: str | Path) -> dict:
    """Write the .rrd ``rrd_out`` from the recording ``mcap_in``; returns a
    summary (samples, topics, sensor source)."""
    from . import rerun_log

    if Path(rrd_out).suffix != ".rrd":
        raise ConfigError(f"{rrd_out}: the output file must end in .rrd")
    decoded = decode(mcap_in)
    rows, sensor, source = sample_rows(decoded)
    rec = rerun_log.open_recording(rrd_out)
    logger = rerun_log.log_samples(rec, rows)
    name = (decoded.info or {}).get("scene_name", "unknown scene")
    topics = "\n".join(f"- `{topic}`: {count} messages" for topic, count in decoded.topics.items())
    voltage = "applied commands (mcdea/applied_command)" if decoded.applied is not None \
        else "commands as received (membrane_*/voltage)"
    rerun_log.log_notes(rec, f"# Recording {Path(mcap_in).name} ({name})\n\n{topics}\n\n"
                             f"- displacement from the laser readings with the {source} sensor "
                             f"(standoff {sensor.standoff} m)\n- voltage: {voltage}, held\n"
                             f"- velocity: numerical derivative of the displacement\n"
                             f"- samples: {len(rows)}, spectra: {logger.spectra_logged}\n")
    rec.set_time(rerun_log.TIMELINE, duration=float(rows[0, 0]))
    rec.log(rerun_log.EVENTS, rerun_log.rr.TextLog("guard events are not recorded in MCAP recordings "
                                                   "(the node counts them in /diagnostics)",
                                                   level=rerun_log.rr.TextLogLevel.INFO))
    rec.reset_time()
    rerun_log.close_recording(rec)
    return {"samples": len(rows), "topics": decoded.topics, "sensor": source}
