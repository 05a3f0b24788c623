"""Read recordings back, streaming: one pass for what a recording holds, more for its readings.

:func:`read` walks the file once (:mod:`.mcap_scan`: records in file order,
chunk CRCs checked) and keeps what is small: the definitions, the
``mcdea_sim`` metadata, per-topic counts and time ranges, and the
commands. The readings are not kept: :meth:`Recording.iter_readings`
walks the file again and yields them a chunk at a time, so memory does
not grow with the length of the recording (:attr:`Recording.readings`
concatenates them, for short recordings and tests).

Every problem is a :class:`~mcdea_sim.recording.bag.RecordingError` that
says what is wrong with which file and where; the CLI prints it and exits
with code 2. A truncated or damaged file is refused with the way to fix
it (``mcdea-sim recover``, :mod:`.recover`).

Times: log times are sim time plus ``log_time_offset_ns`` from the
``mcdea_sim`` metadata (0 offline; the ROS time of sim time 0 for a
node's recording), so everything here is in ns of sim time.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..changes import ParameterChange
from ..interface import APPLIED_FIELDS, AppliedField, channel_of
from . import bag, cdr
from .bag import CRC_KEY, RecordingError, metadata_crc
from .contents import Contents, contents
from .mcap_scan import Chunk, walk
from .recorder import METADATA_NAME, STATE_FIELDS, applied_packer, state_packer

RECOVER_HINT = "recover the readable part with: mcdea-sim recover {path} RECOVERED.mcap"
@dataclasses.dataclass
class Recording:
    """What a recording holds. Times are int ns of sim time."""
    path: Path
    mcap_path: Path
    complete: bool
    profile: str
    topics: dict[str, tuple[str, int]]        # topic -> (type, messages)
    info: dict[str, str] | None               # the mcdea_sim metadata (None: foreign bag)
    commands: list[tuple[np.ndarray, np.ndarray]]   # per side: (sim ns, volts received)
    applied: np.ndarray                       # rows of the interface.AppliedField columns
    log_times_ordered: bool
    reading_span: list[tuple[int, int, int]]  # per side: (first sim ns, last sim ns, count)
    log_offset_ns: int = 0
    damage: list = dataclasses.field(default_factory=list)
    reading_channels: dict = dataclasses.field(default_factory=dict)   # channel id -> side
    #: the parameter changes the recording side applied (``/mcdea/parameter_change``)
    parameter_changes: list[ParameterChange] = dataclasses.field(default_factory=list)
    #: per side, the waveform commands as received: ``(sim ns, labels, values)``
    waveforms: list = dataclasses.field(default_factory=lambda: [[], []])
    #: every change each membrane applied (``/mcdea/applied_state``), rows of
    #: ``recorder.STATE_FIELDS`` in the order they were recorded
    states: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros((0, len(STATE_FIELDS))))
    _readings: list | None = None

    @property
    def scene_yaml(self) -> str:
        return self.info["scene_yaml"]

    @property
    def commands_applied(self) -> int:
        """How many recorded commands were accepted (applied, maybe clamped)."""
        if not len(self.applied):
            return 0
        return int(self.applied[:, AppliedField.ACCEPTED].sum())

    def iter_readings(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """``(side, sim ns, range float32)`` blocks in file order (one per
        chunk and side). Raises :class:`RecordingError` if a message does
        not decode as a Range."""
        for event in walk(self.mcap_path):
            if not isinstance(event, Chunk) or not len(event):
                continue
            for cid, side in self.reading_channels.items():
                rows = np.flatnonzero(event.channel == cid)
                if len(rows):
                    values = _decode_ranges(self.mcap_path, event, rows)
                    yield side, event.log_time[rows] - self.log_offset_ns, values

    @property
    def readings(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per side: ``(sim ns, range float32)`` of every reading (in memory)."""
        if self._readings is None:
            parts: list[list] = [[], []]
            for side, ns, values in self.iter_readings():
                parts[side].append((ns, values))
            self._readings = [
                (np.concatenate([p[0] for p in ps]) if ps else np.zeros(0, np.int64),
                 np.concatenate([p[1] for p in ps]) if ps else np.zeros(0, np.float32))
                for ps in parts]
        return self._readings


def _info(mcap_path: Path, found: Contents) -> dict[str, str] | None:
    info = None
    for meta in found.metadata:
        if meta.name == METADATA_NAME:
            info = dict(meta.metadata)
            break
    if info is None:
        return None
    if CRC_KEY in info and metadata_crc(info) != info[CRC_KEY]:
        raise RecordingError(f"{mcap_path}: metadata '{METADATA_NAME}' is unreadable (its CRC does "
                             "not match: the record is damaged)")
    return info


def read(path: str | Path, allow_truncated: bool = False) -> Recording:
    """What a recording (a ``.mcap`` file or a bag directory) holds.

    Raises :class:`RecordingError` for a file that is not MCAP, damaged,
    truncated (unless ``allow_truncated``: then the readable part), or
    whose commands do not decode."""
    mcap_path, _ = bag.find_mcap(path)
    decoders: dict[int, tuple] = {}     # channel id -> (kind, side)
    collected: dict[int, list] = {}
    late: set[int] = set()              # channels whose messages came before their definition

    def kind_of(found: Contents, cid: int):
        channel = found.channels.get(cid)
        if channel is None:
            return None
        msgtype = found.schemas[channel.schema_id].name if channel.schema_id in found.schemas else ""
        ours = channel_of(channel.topic, msgtype)   # a channel of the table, in any namespace
        if ours is None:
            return ("other", 0)
        return (ours.role, ours.side or 0)

    def on_chunk(found: Contents, chunk: Chunk) -> None:
        for cid in np.unique(chunk.channel).tolist():
            if cid not in decoders:
                kind = kind_of(found, cid)
                if kind is None:
                    late.add(cid)
                    continue
                decoders[cid] = kind
            kind = decoders[cid][0]
            if kind in ("command", "applied", "change", "state", "waveform"):
                rows = np.flatnonzero(chunk.channel == cid)
                collected.setdefault(cid, []).extend(
                    (int(chunk.log_time[r]), chunk.data(r)) for r in rows.tolist())

    found = contents(mcap_path, on_chunk)
    if found.header is None:
        reason = found.end.reason if found.end else "no header"
        raise RecordingError(f"{mcap_path}: not an MCAP recording ({reason})")
    if found.damage and not allow_truncated:
        raise RecordingError(f"{mcap_path}: damaged MCAP file ({found.damage_text}); "
                             + RECOVER_HINT.format(path=path))
    if not found.end.complete and not allow_truncated:
        raise RecordingError(f"{mcap_path}: truncated or corrupt MCAP file (reading stopped: "
                             f"{found.end.reason or 'no footer'}); " + RECOVER_HINT.format(path=path))
    collected_kinds = ("command", "applied", "change", "state", "waveform")
    if late & {cid for cid in found.channels if kind_of(found, cid)[0] in collected_kinds}:
        # commands recorded before their channel's definition (a foreign or repaired file)
        wanted = {cid for cid in found.channels if kind_of(found, cid)[0] in collected_kinds}
        collected.clear()
        for event in walk(mcap_path):
            if isinstance(event, Chunk):
                for cid in wanted:
                    rows = np.flatnonzero(event.channel == cid)
                    collected.setdefault(cid, []).extend(
                        (int(event.log_time[r]), event.data(r)) for r in rows.tolist())
    for cid in found.channels:
        decoders.setdefault(cid, kind_of(found, cid))
    info = _info(mcap_path, found)
    offset = 0
    if info is not None:
        try:
            offset = int(info.get("log_time_offset_ns", "0"))
        except ValueError as exc:
            raise RecordingError(f"{mcap_path}: metadata '{METADATA_NAME}' is unreadable "
                                 f"(log_time_offset_ns = {info['log_time_offset_ns']!r})") from exc
    topics = {}
    for cid, channel in found.channels.items():
        schema = found.schemas.get(channel.schema_id)
        topics[channel.topic] = (schema.name if schema else "", found.counts.get(cid, 0))
        if found.counts.get(cid) and channel.message_encoding != "cdr":
            raise RecordingError(f"{mcap_path}: topic {channel.topic}: message encoding "
                                 f"{channel.message_encoding!r}; expected cdr")
    commands = [(np.zeros(0, np.int64), np.zeros(0)) for _ in range(2)]
    applied = np.zeros((0, len(APPLIED_FIELDS)))
    reading_channels = {}
    changes: list[ParameterChange] = []
    states = np.zeros((0, len(STATE_FIELDS)))
    waveforms: list[list] = [[], []]
    span = [(0, 0, 0), (0, 0, 0)]
    try:
        for cid, (kind, side) in decoders.items():
            if kind == "reading" and found.counts.get(cid):
                reading_channels[cid] = side
                span[side] = (found.first[cid] - offset, found.last[cid] - offset, found.counts[cid])
            items = collected.get(cid, [])
            if kind == "command" and items:
                commands[side] = (np.array([t for t, _ in items], np.int64) - offset,
                                  np.array([cdr.unpack_float64(d) for _, d in items]))
            elif kind == "applied" and items:
                packer = applied_packer()
                applied = np.array([packer.unpack(d) for _, d in items]).reshape(
                    -1, len(APPLIED_FIELDS))
            elif kind == "waveform" and items:
                for t, d in items:
                    labels, values = cdr.unpack_labelled(d)
                    waveforms[side].append((t - offset, labels, tuple(values)))
            elif kind == "state" and items:
                packer = state_packer()
                states = np.array([packer.unpack(d) for _, d in items]).reshape(-1, len(STATE_FIELDS))
            elif kind == "change" and items:
                for _, d in items:
                    key, values = cdr.unpack_labelled(d)
                    if len(values) != 2:
                        raise ValueError(f"parameter change with {len(values)} values; expected 2")
                    changes.append(ParameterChange(float(values[0]), key, float(values[1])))
    except (struct.error, ValueError) as exc:
        raise RecordingError(f"{mcap_path}: a command message does not decode as its type "
                             f"({exc})") from exc
    changes.sort(key=lambda c: c.time)
    return Recording(Path(path), mcap_path, found.end.complete, found.header.profile, topics,
                     info, commands, applied, not found.unordered, span, offset,
                     found.damage, reading_channels, parameter_changes=changes, states=states,
                     waveforms=waveforms)


def range_layout(chunk: Chunk, rows: np.ndarray) -> np.dtype | None:
    """The packed layout of the Range messages ``rows`` when they all share
    the first one's (this project's CDR layout, one frame id length), else None."""
    sizes = chunk.size[rows]
    _, frame_id, _ = cdr.unpack_range(chunk.data(int(rows[0])))
    dtype = cdr.range_payload_dtype(frame_id)
    if np.all(sizes == dtype.itemsize) and chunk.data(int(rows[0]))[:4] == cdr.ENCAPSULATION:
        return dtype
    return None


def _decode_ranges(mcap_path: Path, chunk: Chunk, rows: np.ndarray) -> np.ndarray:
    """Range values (float32) of the CDR ``sensor_msgs/msg/Range`` messages ``rows``."""
    try:
        dtype = range_layout(chunk, rows)
        if dtype is not None:
            return chunk.field(rows, dtype.fields["range"][1], "<f4")
        return np.array([cdr.unpack_range(chunk.data(r))[2] for r in rows.tolist()],
                        dtype=np.float32)
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{mcap_path}: chunk at byte {chunk.offset}: a reading does not "
                             f"decode as a sensor_msgs/msg/Range ({exc})") from exc


def scene_info(recording: Recording) -> dict[str, str]:
    """The simulator metadata of a recording made by :class:`Recorder`."""
    if recording.info is None:
        raise RecordingError(f"{recording.mcap_path}: no '{METADATA_NAME}' metadata record: not a "
                             "recording of mcdea-sim, so there is no scene to replay")
    for key in ("scene_yaml", "integrator_yaml", "sample_period_s", "initial_state"):
        if key not in recording.info:
            raise RecordingError(f"{recording.mcap_path}: metadata '{METADATA_NAME}' is unreadable "
                                 f"(it lacks {key!r})")
    return recording.info
