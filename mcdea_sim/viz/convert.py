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
derivative of the displacement (``numpy.gradient``).

Streaming, in flat memory whatever the recording's length: a first pass
(:func:`open_source`) reads the definitions, the metadata, the counts and
the commands (kept: 40 B each) and refuses a damaged file before anything
is written; the second (:func:`iter_readings`) decodes the readings a
chunk at a time into sample rows (:class:`SampleRows`: the values the
whole recording in memory would give), which go to
:class:`~mcdea_sim.viz.rerun_log.RunLogger` :data:`FEED_ROWS` at a time;
the logger keeps only the windows of its derived views (envelope 2 s,
spectrum 1 s) and sends each block's series and spectra as columns. Why
our scan and not the ``mcap`` library's stream reader: it builds a Python
object per message and stops at the first damaged byte
(``benchmarks/bench_recovery.py`` measures both). ``mcdea-sim
rerun-convert`` writes the ``.rrd`` under a temporary name and renames it
when complete (an existing one is refused unless ``--force``:
:class:`mcdea_sim.outputs.Output`).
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
#: rows given to the Rerun logger at a time (7 float64 each: about 1 MB); the logger
#: keeps its own history (the envelope's and the spectrum's windows) between blocks
FEED_ROWS = 20_000
#: the envelope of each row sees this much of the signal after it, s (no edge effect at the
#: end of a block: see RunLogger's lookahead_s)
LOOKAHEAD_S = 1.0
#: rows are final once both lasers have readings this much later, s (header stamps
#: a little out of order still fall in place)
HOLDBACK_S = 0.5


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


@dataclasses.dataclass
class Source:
    """A recording's first pass: what the conversion needs before the readings (times in s)."""
    mcap_path: Path
    info: dict[str, str] | None
    offset: int | None                          # log_time_offset_ns (None: foreign, header stamps)
    topics: dict[str, int]                      # topic -> messages
    wanted: dict[int, _Topic]                   # channel id -> decoding
    skipped: list[str]                          # topics with our names but another type
    readings: list[int]                         # messages per laser
    commands: list[tuple[np.ndarray, np.ndarray]]      # per side: (log time s, V)
    applied: list[tuple[np.ndarray, np.ndarray]] | None  # per side: (sim time s, V applied)
    span: tuple[float, float] | None            # first and last reading, s (ours; None: foreign)


def open_source(path: str | Path) -> Source:
    """The first pass over an MCAP recording (streaming): definitions,
    metadata, counts, damage, and the commands (small: kept). A damaged or
    truncated file is refused here, before anything is written."""
    from ..recording import bag
    from ..recording.contents import contents
    from ..recording.mcap_scan import walk
    from ..recording.reader import RECOVER_HINT

    mcap_path, _ = bag.find_mcap(path)
    blocks: dict[int, list] = {}      # command/applied channel id -> [(chunk log times, data)]
    late: set[int] = set()            # channels whose messages came before their definition

    def on_chunk(found, chunk) -> None:
        for cid in np.unique(chunk.channel).tolist():
            channel = found.channels.get(cid)
            if channel is None:
                late.add(cid)
                continue
            kind = _kind(channel.topic)
            if kind is not None and kind[0] != "reading":
                rows = np.flatnonzero(chunk.channel == cid)
                blocks.setdefault(cid, []).append(
                    (chunk.log_time[rows], [chunk.data(r) for r in rows.tolist()]))

    found = contents(mcap_path, on_chunk)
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
    if late & {cid for cid, t in wanted.items() if t.kind != "reading"}:
        blocks.clear()      # commands before their channel's definition: read them again
        for event in walk(mcap_path):
            if hasattr(event, "channel") and len(getattr(event, "log_time", ())):
                for cid, topic in wanted.items():
                    rows = np.flatnonzero(event.channel == cid)
                    if topic.kind != "reading" and len(rows):
                        blocks.setdefault(cid, []).append(
                            (event.log_time[rows], [event.data(r) for r in rows.tolist()]))
    topics = {ch.topic: found.counts.get(cid, 0) for cid, ch in found.channels.items()}
    readings = [0, 0]
    spans = []
    for cid, topic in wanted.items():
        if topic.kind == "reading" and found.counts.get(cid):
            readings[topic.side] += found.counts[cid]
            if offset is not None:
                spans.append(((found.first[cid] - offset) * NS, (found.last[cid] - offset) * NS))
    if not any(readings):
        raise ConfigError(f"{mcap_path}: no laser readings (topics ending in "
                          f"{', '.join(READING_SUFFIXES)} of type sensor_msgs/msg/Range); topics: "
                          f"{', '.join(topics) or 'none'}"
                          + (f"; of another type: {', '.join(skipped)}" if skipped else ""))
    parts: dict[str, list[list]] = {"command": [[], []], "applied": [[], []]}
    try:
        for cid, items in blocks.items():
            if cid in wanted:
                for log_times, data in items:
                    _decode_commands(wanted[cid], log_times, data, offset, parts)
    except (struct.error, ValueError, AttributeError, TypeError, IndexError,
            UnicodeDecodeError, KeyError) as exc:
        raise ConfigError(f"{mcap_path}: a message does not decode as its type "
                          f"({type(exc).__name__}: {exc})") from exc
    seen_applied = any(t.kind == "applied" for t in wanted.values())
    span = (min(a for a, _ in spans), max(b for _, b in spans)) if spans else None
    return Source(mcap_path, info, offset, topics, wanted, skipped, readings,
                  [_arrays(p) for p in parts["command"]],
                  [_arrays(p) for p in parts["applied"]] if seen_applied else None, span)


def _arrays(blocks: list) -> tuple[np.ndarray, np.ndarray]:
    if not blocks:
        return np.zeros(0), np.zeros(0)
    t = np.concatenate([b[0] for b in blocks]).astype(float)
    v = np.concatenate([b[1] for b in blocks]).astype(float)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _decode_commands(topic: _Topic, log_times: np.ndarray, data: list[bytes], offset: int | None,
                     parts) -> None:
    """Times (s) and volts of command or applied messages into ``parts``."""
    log_s = (log_times - (offset or 0)) * NS
    decode = topic.decoder()
    msgs = [decode(d) for d in data]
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


def iter_readings(source: Source):
    """``(side, times s, ranges m)`` per chunk and laser, in file order (the second pass)."""
    from ..recording.mcap_scan import walk

    try:
        for event in walk(source.mcap_path):
            if not hasattr(event, "channel") or not len(getattr(event, "log_time", ())):
                continue
            for cid, topic in source.wanted.items():
                if topic.kind != "reading":
                    continue
                rows = np.flatnonzero(event.channel == cid)
                if len(rows):
                    yield (topic.side, *_decode_readings(topic, event, rows, source.offset))
    except (struct.error, ValueError, AttributeError, TypeError, IndexError,
            UnicodeDecodeError, KeyError) as exc:
        raise ConfigError(f"{source.mcap_path}: a message does not decode as its type "
                          f"({type(exc).__name__}: {exc})") from exc


def _decode_readings(topic: _Topic, chunk, rows: np.ndarray, offset: int | None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Times (s: sim time for ours, else header stamps) and ranges of messages ``rows``."""
    from ..recording import cdr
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
    if offset is not None:
        return (chunk.log_time[rows] - offset) * NS, ranges.astype(float)
    return stamps * NS, ranges.astype(float)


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



def _gradient(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``numpy.gradient(x, t)`` (second-order central differences inside,
    first-order at the ends) with its formula for unevenly spaced ``t``
    always: numpy switches to another formula when a block's spacing happens
    to be even, which rounds differently, so a row's velocity would depend
    on the block it was converted in."""
    out = np.empty(len(x))
    if len(x) < 2:
        out[:] = 0.0
        return out
    dt = np.diff(t)
    hd, hs = dt[:-1], dt[1:]
    out[1:-1] = (-hs / (hd * (hd + hs)) * x[:-2] + (hs - hd) / (hd * hs) * x[1:-1]
                 + hd / (hs * (hd + hs)) * x[2:])
    out[0] = (x[1] - x[0]) / dt[0]
    out[-1] = (x[-1] - x[-2]) / dt[-1]
    return out

class SampleRows:
    """Sample rows ``t, d_I, d_II, v_I, v_II, phi_I, phi_II`` (SI) on the
    times of laser I (or II if I has none), built as the readings stream in.

    :meth:`add` takes a block of one laser's readings; :meth:`take` returns
    the rows that are final: those more than :data:`HOLDBACK_S` behind the
    newest reading of both lasers (so readings a little out of time order,
    header stamps, still fall in place, and the other laser is read between
    its neighbours), and all of them at the end. Each value is what the
    whole recording in memory gives: the other laser's displacement at the
    same time or interpolated linearly between its neighbours (NaN outside
    its readings), the velocity ``numpy.gradient`` with the neighbouring
    rows on both sides (one-sided at the two ends of the recording), the
    voltage the command held then. A reading that comes after rows later
    than it were given out is dropped and counted (:attr:`late`)."""

    def __init__(self, source: Source, sensor: LaserParams) -> None:
        self.sensor = sensor
        self.base = 0 if source.readings[0] else 1
        self.other = 1 - self.base
        self.has_other = source.readings[self.other] > 0
        self._t = [np.zeros(0), np.zeros(0)]      # pending times per laser, s (sorted)
        self._d = [np.zeros(0), np.zeros(0)]      # their displacements, m
        self.newest = [-np.inf, -np.inf]
        self._prev: np.ndarray | None = None      # t, d_I, d_II of the last row given out
        self.late = 0
        drive = _scene_drive(source.info)
        commands = source.applied if source.applied is not None else source.commands
        self._held = [(commands[k][0], commands[k][1], drive[k].at if drive is not None else None)
                      for k in (0, 1)]
        self.rows_out = 0

    def add(self, side: int, times: np.ndarray, ranges: np.ndarray) -> None:
        disp = np.where(np.isfinite(ranges), range_to_displacement(ranges, side, self.sensor), np.nan)
        if side == self.base and self._prev is not None:
            fresh = times > self._prev[0]
            self.late += int((~fresh).sum())
            times, disp = times[fresh], disp[fresh]
        if not len(times):
            return
        self.newest[side] = max(self.newest[side], float(times.max()))
        t, d = np.concatenate([self._t[side], times]), np.concatenate([self._d[side], disp])
        if np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            t, d = t[order], d[order]
        self._t[side], self._d[side] = t, d

    def take(self, final: bool = False) -> np.ndarray:
        """The rows that are final now (shape [n, 7]; all of them if ``final``)."""
        t_base, d_base = self._t[self.base], self._d[self.base]
        if final:
            n = len(t_base)
        else:
            newest = self.newest[self.base] if not self.has_other else min(self.newest)
            n = int(np.searchsorted(t_base, newest - HOLDBACK_S, side="right"))
            n = min(n, len(t_base) - 1)       # one row after them: their velocity's neighbour
        if n <= 0:
            return np.zeros((0, len(SAMPLE_COLUMNS)))
        m = min(n + 1, len(t_base))           # the given-out rows and the neighbour after them
        t = t_base[:m]
        d = [None, None]
        d[self.base] = d_base[:m]
        d[self.other] = self._at(t) if self.has_other else np.full(m, np.nan)
        # the velocity with the neighbours on both sides (one-sided only at the recording's ends)
        if self._prev is not None:
            t_ext = np.concatenate([[self._prev[0]], t])
            d_ext = [np.concatenate([[self._prev[1 + k]], d[k]]) for k in (0, 1)]
            first = 1
        else:
            t_ext, d_ext, first = t, d, 0
        if len(t_ext) > 1:
            v = [_gradient(x, t_ext)[first:first + n] for x in d_ext]
        else:
            v = [np.zeros(n), np.zeros(n)]
        t, d = t[:n], [d[0][:n], d[1][:n]]
        phi = [held(t, *self._held[k]) for k in (0, 1)]
        rows = np.column_stack([t, d[0], d[1], v[0], v[1], phi[0], phi[1]])
        self._prev = rows[-1, :3].copy()
        self._t[self.base], self._d[self.base] = t_base[n:], d_base[n:]
        if self.has_other:    # keep the other laser's reading just before the next row
            t_o = self._t[self.other]
            keep = max(0, int(np.searchsorted(t_o, t[-1], side="right")) - 1)
            self._t[self.other], self._d[self.other] = t_o[keep:], self._d[self.other][keep:]
        self.rows_out += n
        return rows

    def _at(self, t: np.ndarray) -> np.ndarray:
        """The other laser's displacement at times ``t`` (its own value at the
        same time, else linear between its neighbours, NaN outside)."""
        t_o, d_o = self._t[self.other], self._d[self.other]
        if not len(t_o):
            return np.full(len(t), np.nan)
        pos = np.minimum(np.searchsorted(t_o, t), len(t_o) - 1)
        same = t_o[pos] == t
        out = np.interp(t, t_o, d_o, left=np.nan, right=np.nan)
        out[same] = d_o[pos[same]]
        return out


def _feed(logger, block: np.ndarray, keep: bool) -> list[np.ndarray]:
    """Feed ``block`` to ``logger`` :data:`FEED_ROWS` rows at a time; with
    ``keep``, the last part shorter than that is returned, not fed."""
    n = len(block) // FEED_ROWS * FEED_ROWS if keep else len(block)
    for lo in range(0, n, FEED_ROWS):
        logger.feed(block[lo:min(lo + FEED_ROWS, n)])
    return [block[n:]] if n < len(block) else []


def _stream(source: Source, rows: SampleRows, logger) -> float:
    """Log every reading of ``source`` through ``logger``, :data:`FEED_ROWS`
    rows at a time; the time of the first row, s (0 if none)."""
    first = None
    pending: list[np.ndarray] = []
    count = 0
    for side, times, ranges in iter_readings(source):
        rows.add(side, times, ranges)
        block = rows.take()
        if len(block):
            pending.append(block)
            count += len(block)
            first = float(block[0, 0]) if first is None else first
        if count >= FEED_ROWS:
            pending = _feed(logger, np.concatenate(pending), keep=True)
            count = sum(len(p) for p in pending)
    block = rows.take(final=True)
    if len(block):
        pending.append(block)
        first = float(block[0, 0]) if first is None else first
    if pending:
        _feed(logger, np.concatenate(pending), keep=False)
    logger.finish()
    return 0.0 if first is None else first


def convert(mcap_in: str | Path, rrd_out: str | Path) -> dict:
    """Write the .rrd ``rrd_out`` from the recording ``mcap_in``, streaming;
    returns a summary (samples, topics, sensor source). ``mcdea-sim
    rerun-convert`` gives it a temporary path and renames it when complete
    (:class:`mcdea_sim.outputs.Output`: an existing output only with
    ``--force``, nothing left after a failure)."""
    from . import rerun_log

    if Path(rrd_out).suffix != ".rrd":
        raise ConfigError(f"{rrd_out}: the output file must end in .rrd")
    source = open_source(mcap_in)
    sensor, sensor_source = sensor_of(source.info)
    rows = SampleRows(source, sensor)
    rec = rerun_log.open_recording(rrd_out, span=source.span)
    try:
        logger = rerun_log.RunLogger(rec, lookahead_s=LOOKAHEAD_S)
        first = _stream(source, rows, logger)
        name = (source.info or {}).get("scene_name", "unknown scene")
        topics = "\n".join(f"- `{topic}`: {n} messages" for topic, n in source.topics.items())
        voltage = "applied commands (mcdea/applied_command)" if source.applied is not None \
            else "commands as received (membrane_*/voltage)"
        late = (f"- {rows.late} readings out of time order by more than {HOLDBACK_S:g} s left "
                "out\n" if rows.late else "")
        rerun_log.log_notes(rec, f"# Recording {Path(mcap_in).name} ({name})\n\n{topics}\n\n"
                                 f"- displacement from the laser readings with the {sensor_source} "
                                 f"sensor (standoff {sensor.standoff} m)\n- voltage: {voltage}, "
                                 f"held\n- velocity: numerical derivative of the displacement\n"
                                 f"- samples: {rows.rows_out}, spectra: {logger.spectra_logged}\n"
                                 f"{late}")
        rec.set_time(rerun_log.TIMELINE, duration=first)
        rec.log(rerun_log.EVENTS, rerun_log.rr.TextLog(
            "guard events are not recorded in MCAP recordings (the node counts them in "
            "/diagnostics)", level=rerun_log.rr.TextLogLevel.INFO))
        rec.reset_time()
    finally:   # closed on an error too (the command removes the partial file then)
        rerun_log.close_recording(rec)
    return {"samples": rows.rows_out, "topics": source.topics, "sensor": sensor_source,
            "late_readings": rows.late, "spectra": logger.spectra_logged}
