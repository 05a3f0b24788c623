"""Convert a ROS 2 MCAP recording of the device to a Rerun ``.rrd``.

The recording is streamed with :func:`mcdea_sim.recording.mcap_scan.walk`
(a chunk at a time, CRCs checked; a damaged or truncated file is refused
with one line naming the damage and the ``recover`` command), topics
matched by their ending so any namespace works:

- ``laser_I/range``, ``laser_II/range`` (``sensor_msgs/msg/Range``): the
  readings, turned back into displacements with
  :func:`mcdea_sim.sensor.range_to_displacement` and the sensor of the
  recording (the ``mcdea_sim`` metadata record) or the default
  :class:`~mcdea_sim.sensor.LaserParams`; out-of-range readings (REP 117
  infinities, NaN) become gaps. Messages whose schema is this project's
  Range definition are decoded in bulk with numpy; any other definition
  (another ROS distribution, another writer) with the ``mcap_ros2``
  decoder. Topics with these names but another type are left out (noted).
- ``membrane_I/voltage``, ``membrane_II/voltage`` (``std_msgs/msg/Float64``,
  ``mcap_ros2`` decoder): the commands, held until the next one
  (zero-order hold). Before the first command the scene's own drive
  applies when the recording embeds the scene. When the
  ``mcdea/applied_command`` topic is present, the voltages actually
  applied (after limits) are used instead.

Time: in a recording of this simulator (``mcdea_sim`` metadata) sim time
(log time - ``log_time_offset_ns``) throughout; otherwise the readings'
header stamps and the commands' log times.

Velocities are not recorded: the phase portrait uses the numerical
derivative of the displacement (``numpy.gradient``). Memory: the input is
streamed, the samples logged are held (7 float64 per reading).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import struct
from pathlib import Path

import numpy as np
import yaml

from ..interface import CHANNELS, channels
from ..model import SAMPLE_COLUMNS
from ..params import ConfigError
from ..sensor import LaserParams, range_to_displacement

# the recorded channels (mcdea_sim.interface), matched by their ending in any namespace
READING_SUFFIXES = tuple(c.suffix for c in channels("reading"))
COMMAND_SUFFIXES = tuple(c.suffix for c in channels("command"))
APPLIED_SUFFIX = channels("applied")[0].suffix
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


class _Topic:
    """Decoding of one channel of interest."""

    def __init__(self, kind: str, side: int, channel, schema) -> None:
        self.kind, self.side, self.channel = kind, side, channel
        self.schema = schema
        self.fast = kind == "reading" and schema is not None and schema.data == _own_range()
        self._decode = None

    def decoder(self):
        if self._decode is None:
            from mcap.records import Schema
            from mcap_ros2.decoder import DecoderFactory
            s = self.schema
            try:   # the library prints its own complaint about a bad definition: not on our stderr
                with contextlib.redirect_stderr(io.StringIO()):
                    self._decode = DecoderFactory().decoder_for(
                        self.channel.message_encoding,
                        Schema(id=s.id, name=s.name, encoding=s.encoding, data=s.data))
            except Exception as exc:
                raise ConfigError(f"topic {self.channel.topic}: its {s.name} definition does not "
                                  f"parse ({type(exc).__name__})") from exc
            if self._decode is None:
                raise ConfigError(f"topic {self.channel.topic}: no decoder for encoding "
                                  f"{self.channel.message_encoding!r} / {s.encoding!r}")
        return self._decode


def _own_range() -> bytes:
    from ..recording import cdr
    return cdr.DEFINITIONS[cdr.RANGE].encode()


_TYPES = {c.role: c.schema for c in CHANNELS}


def _kind(topic: str) -> tuple[str, int] | None:
    side = _side(topic, READING_SUFFIXES)
    if side is not None:
        return "reading", side
    side = _side(topic, COMMAND_SUFFIXES)
    if side is not None:
        return "command", side
    if topic.rstrip("/").endswith(APPLIED_SUFFIX):
        return "applied", 0
    return None


def decode(path: str | Path) -> Decoded:
    """Read the device topics of an MCAP recording (streaming)."""
    from ..recording import bag
    from ..recording.contents import contents
    from ..recording.mcap_scan import walk
    from ..recording.reader import RECOVER_HINT

    mcap_path, _ = bag.find_mcap(path)
    found = contents(mcap_path)
    if found.header is None:
        raise ConfigError(f"{mcap_path}: cannot read as a ROS 2 MCAP recording: "
                          f"{found.end.reason if found.end else 'no header'}")
    if found.damage or not found.end.complete:
        why = found.damage_text or found.end.reason or "no footer"
        raise ConfigError(f"{mcap_path}: cannot read as a ROS 2 MCAP recording: damaged or "
                          f"truncated ({why}); " + RECOVER_HINT.format(path=path))
    info = None
    for meta in found.metadata:
        if meta.name == METADATA_NAME:
            info = dict(meta.metadata)
            break
    if info is not None and bag.CRC_KEY in info and bag.metadata_crc(info) != info[bag.CRC_KEY]:
        raise ConfigError(f"{mcap_path}: metadata '{METADATA_NAME}' is unreadable (its CRC does "
                          "not match: the record is damaged)")
    offset = None
    if info is not None:
        try:
            offset = int(info.get("log_time_offset_ns", "0"))
        except ValueError as exc:
            raise ConfigError(f"{mcap_path}: metadata '{METADATA_NAME}' is unreadable "
                              "(log_time_offset_ns)") from exc
    wanted: dict[int, _Topic] = {}
    skipped = []
    for cid, ch in found.channels.items():
        kind = _kind(ch.topic)
        if kind is None:
            continue
        schema = found.schemas.get(ch.schema_id)
        if schema is None or schema.name != _TYPES[kind[0]] or ch.message_encoding != "cdr":
            skipped.append(f"{ch.topic} ({schema.name if schema else 'no schema'})")
            continue
        wanted[cid] = _Topic(kind[0], kind[1], ch, schema)
    parts: dict[str, list[list]] = {"reading": [[], []], "command": [[], []], "applied": [[], []]}
    topics = {ch.topic: found.counts.get(cid, 0) for cid, ch in found.channels.items()}
    try:
        for event in walk(mcap_path):
            if not hasattr(event, "channel") or not len(getattr(event, "log_time", ())):
                continue
            for cid, topic in wanted.items():
                rows = np.flatnonzero(event.channel == cid)
                if len(rows):
                    _decode_rows(topic, event, rows, offset, parts)
    except (struct.error, ValueError, AttributeError, TypeError, IndexError,
            UnicodeDecodeError, KeyError) as exc:
        raise ConfigError(f"{mcap_path}: a message does not decode as its type "
                          f"({type(exc).__name__}: {exc})") from exc
    readings = [_arrays(p) for p in parts["reading"]]
    if not any(len(r[0]) for r in readings):
        raise ConfigError(f"{mcap_path}: no laser readings (topics ending in "
                          f"{', '.join(READING_SUFFIXES)} of type sensor_msgs/msg/Range); topics: "
                          f"{', '.join(topics) or 'none'}"
                          + (f"; of another type: {', '.join(skipped)}" if skipped else ""))
    seen_applied = any(t.kind == "applied" for t in wanted.values())
    return Decoded(readings, [_arrays(p) for p in parts["command"]],
                   [_arrays(p) for p in parts["applied"]] if seen_applied else None, info, topics)


def _arrays(blocks: list) -> tuple[np.ndarray, np.ndarray]:
    if not blocks:
        return np.zeros(0), np.zeros(0)
    t = np.concatenate([b[0] for b in blocks]).astype(float)
    v = np.concatenate([b[1] for b in blocks]).astype(float)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _decode_rows(topic: _Topic, chunk, rows: np.ndarray, offset: int | None, parts) -> None:
    """Times (s) and values of messages ``rows`` of ``chunk`` into ``parts``."""
    from ..recording import cdr
    log_s = (chunk.log_time[rows] - (offset or 0)) * NS
    if topic.kind == "reading":
        if topic.fast:
            from ..recording.reader import range_layout
            dtype = range_layout(chunk, rows)
            if dtype is not None:
                sec = chunk.field(rows, dtype.fields["sec"][1], "<i4").astype(np.int64)
                stamps = sec * 1_000_000_000 + chunk.field(rows, dtype.fields["nanosec"][1], "<u4")
                ranges = chunk.field(rows, dtype.fields["range"][1], "<f4")
            else:
                unpacked = [cdr.unpack_range(chunk.data(r)) for r in rows.tolist()]
                stamps = np.array([u[0] for u in unpacked], np.int64)
                ranges = np.array([u[2] for u in unpacked], np.float32)
            times = log_s if offset is not None else stamps * NS
        else:
            decode = topic.decoder()
            msgs = [decode(chunk.data(r)) for r in rows.tolist()]
            try:
                stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                                   for m in msgs], np.int64)
                ranges = np.array([float(m.range) for m in msgs])
            except AttributeError as exc:
                raise ConfigError(f"topic {topic.channel.topic}: its sensor_msgs/msg/Range "
                                  f"definition lacks a field ({exc})") from exc
            times = log_s if offset is not None else stamps * NS
        parts["reading"][topic.side].append((times, ranges))
        return
    decode = topic.decoder()
    msgs = [decode(chunk.data(r)) for r in rows.tolist()]
    if topic.kind == "command":
        parts["command"][topic.side].append((log_s, np.array([float(m.data) for m in msgs])))
        return
    for m in msgs:
        values = list(m.data)[:5]
        if len(values) < 5:
            raise ConfigError(f"topic {topic.channel.topic}: {len(values)} values, expected 5")
        side_code, sim_time, _, volts, accepted = values
        if accepted and int(side_code) in (0, 1):
            parts["applied"][int(side_code)].append((np.array([sim_time]), np.array([volts])))


def sensor_of(info: dict[str, str] | None) -> tuple[LaserParams, str]:
    """The recording's sensor (and where it came from)."""
    try:
        if info and info.get("sensor_yaml"):
            return LaserParams.from_mapping(yaml.safe_load(info["sensor_yaml"]), "sensor"), "recording"
        if info and info.get("scene_yaml"):
            data = yaml.safe_load(info["scene_yaml"]) or {}
            return LaserParams.from_mapping(data.get("sensor"), "sensor"), "recording scene"
    except (yaml.YAMLError, AttributeError, TypeError, ValueError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ConfigError(f"metadata '{METADATA_NAME}' is unreadable (its sensor: {first})") from exc
    return LaserParams(), "default LaserParams"


def _scene_drive(info: dict[str, str] | None):
    if not info or not info.get("scene_yaml"):
        return None
    from .. import scenes
    try:
        return scenes.from_mapping(yaml.safe_load(info["scene_yaml"])).drive
    except (ConfigError, yaml.YAMLError, AttributeError, TypeError, ValueError):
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
