"""Read recordings back, and recover the readable part of a truncated one.

Reading streams the records with ``mcap``'s :class:`StreamReader` (chunk
CRCs checked), so a truncated file is recognised as such (no footer) rather
than failing somewhere in the middle. Every problem is a
:class:`~mcdea_sim.recording.bag.RecordingError` that says what is wrong
with which file; the CLI prints it and exits with code 2.

Recovery after a crash (SIGKILL, power loss): :func:`recover` copies every
complete record up to the first incomplete one (the chunk being written
when the process died) into a new, indexed file with a summary, and writes
a fresh ``metadata.yaml`` for a bag directory. What is lost is the chunk
that was open, at most ``flush_interval`` (0.5 s) plus the writer's queue.
"""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import numpy as np
import yaml

from . import bag, cdr
from .bag import RecordingError
from .mcap_writer import McapWriter
from .recorder import APPLIED_FIELDS, METADATA_NAME, applied_packer

RECOVER_HINT = "recover the readable part with: mcdea-sim recover {path} RECOVERED.mcap"


def _mcap():
    from mcap import records
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader
    return records, McapError, StreamReader


def iter_records(mcap_path: Path, state: dict):
    """Records of an MCAP file in file order (chunks expanded). Sets
    ``state['complete']`` when the footer was reached and ``state['error']``
    to the reason reading stopped early."""
    records, McapError, StreamReader = _mcap()
    state["complete"] = False
    state["error"] = None
    try:
        f = open(mcap_path, "rb")  # noqa: SIM115 - closed by the with below
    except OSError as exc:
        raise RecordingError(f"{mcap_path}: cannot open: {exc}") from exc
    with f:
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=False,
                                       validate_crcs=True).records:
                if isinstance(record, records.Footer):
                    state["complete"] = True
                yield record
        except (McapError, struct.error, ValueError, EOFError, OSError, KeyError,
                UnicodeDecodeError) as exc:
            state["error"] = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


@dataclasses.dataclass
class Recording:
    """What a recording holds, decoded. Times are int ns of sim time."""
    path: Path
    mcap_path: Path
    complete: bool
    profile: str
    topics: dict[str, tuple[str, int]]        # topic -> (type, messages)
    info: dict[str, str] | None               # the mcdea_sim metadata (None: foreign bag)
    readings: list[tuple[np.ndarray, np.ndarray]]   # per side: (log ns, range float32)
    commands: list[tuple[np.ndarray, np.ndarray]]   # per side: (log ns, volts received)
    applied: np.ndarray                       # rows side, sim_time_s, received, applied, accepted
    log_times_ordered: bool

    @property
    def scene_yaml(self) -> str:
        return self.info["scene_yaml"]


def _suffix_index(topic: str, names) -> int | None:
    for k, name in enumerate(names):
        if topic == name or topic.endswith(name):
            return k
    return None


def read(path: str | Path, allow_truncated: bool = False) -> Recording:
    """Decode a recording (a ``.mcap`` file or a bag directory).

    Raises :class:`RecordingError` for a file that is not MCAP, corrupt, not a
    ROS 2 recording of this simulator's topics, or truncated (unless
    ``allow_truncated``: then the readable part is returned)."""
    from .recorder import COMMAND_TOPICS, READING_TOPICS
    records, _, _ = _mcap()
    mcap_path, _ = bag.find_mcap(path)
    state: dict = {}
    schemas, channels = {}, {}
    profile = ""
    info = None
    per_channel: dict[int, list[tuple[int, bytes]]] = {}
    ordered = True
    last_time: dict[int, int] = {}
    seen_header = False
    for record in iter_records(mcap_path, state):
        if isinstance(record, records.Header):
            seen_header = True
            profile = record.profile
        elif isinstance(record, records.Schema):
            schemas[record.id] = record
        elif isinstance(record, records.Channel):
            channels[record.id] = record
        elif isinstance(record, records.Metadata) and record.name == METADATA_NAME:
            info = dict(record.metadata)
        elif isinstance(record, records.Message):
            per_channel.setdefault(record.channel_id, []).append((record.log_time, record.data))
            if record.log_time < last_time.get(record.channel_id, -1):
                ordered = False
            last_time[record.channel_id] = record.log_time
    if not seen_header:
        raise RecordingError(f"{mcap_path}: not an MCAP recording ({state['error'] or 'no header'})")
    if not state["complete"] and not allow_truncated:
        raise RecordingError(f"{mcap_path}: truncated or corrupt MCAP file (reading stopped: "
                             f"{state['error'] or 'no footer'}); "
                             + RECOVER_HINT.format(path=path))
    try:
        topics = {}
        readings = [(np.zeros(0, np.int64), np.zeros(0, np.float32)) for _ in range(2)]
        commands = [(np.zeros(0, np.int64), np.zeros(0)) for _ in range(2)]
        applied = np.zeros((0, len(APPLIED_FIELDS)))
        for cid, channel in channels.items():
            schema = schemas.get(channel.schema_id)
            msgtype = schema.name if schema is not None else ""
            msgs = per_channel.get(cid, [])
            topics[channel.topic] = (msgtype, len(msgs))
            if not msgs:
                continue
            if channel.message_encoding != "cdr":
                raise RecordingError(f"{mcap_path}: topic {channel.topic}: message encoding "
                                     f"{channel.message_encoding!r}; expected cdr")
            times = np.array([m[0] for m in msgs], dtype=np.int64)
            side = _suffix_index(channel.topic, READING_TOPICS)
            if side is not None and msgtype == cdr.RANGE:
                readings[side] = (times, _decode_ranges([m[1] for m in msgs]))
                continue
            side = _suffix_index(channel.topic, COMMAND_TOPICS)
            if side is not None and msgtype == cdr.FLOAT64:
                commands[side] = (times, np.array([cdr.unpack_float64(m[1]) for m in msgs]))
                continue
            if channel.topic.endswith("/mcdea/applied_command") and msgtype == cdr.FLOAT64_MULTI_ARRAY:
                packer = applied_packer()
                applied = np.array([packer.unpack(m[1]) for m in msgs]).reshape(-1, len(APPLIED_FIELDS))
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{mcap_path}: a message does not decode as its type ({exc})") from exc
    return Recording(Path(path), mcap_path, state["complete"], profile, topics, info, readings,
                     commands, applied, ordered)


def _decode_ranges(datas: list[bytes]) -> np.ndarray:
    """Range values (float32) of CDR ``sensor_msgs/msg/Range`` messages."""
    first = datas[0]
    _, frame_id, _ = cdr.unpack_range(first)
    dtype = cdr.range_payload_dtype(frame_id)
    if all(len(d) == dtype.itemsize for d in datas):
        rows = np.frombuffer(b"".join(datas), dtype=dtype)
        return rows["range"].copy()
    return np.array([cdr.unpack_range(d)[2] for d in datas], dtype=np.float32)


def scene_info(recording: Recording) -> dict[str, str]:
    """The simulator metadata of a recording made by :class:`Recorder`."""
    if recording.info is None:
        raise RecordingError(f"{recording.mcap_path}: no '{METADATA_NAME}' metadata record: not a "
                             "recording of mcdea-sim, so there is no scene to replay")
    for key in ("scene_yaml", "integrator_yaml", "sample_period_s", "initial_state"):
        if key not in recording.info:
            raise RecordingError(f"{recording.mcap_path}: metadata '{METADATA_NAME}' lacks {key!r}")
    return recording.info


def recover(src: str | Path, dst: str | Path) -> dict:
    """Copy the readable records of ``src`` (possibly truncated) into a
    complete, indexed recording ``dst`` (``.mcap`` file or bag directory);
    returns counts. Raises :class:`RecordingError` when nothing is readable."""
    records, _, _ = _mcap()
    mcap_path, _ = bag.find_mcap(src)
    out_mcap, out_dir = bag.layout(dst)
    if Path(dst).resolve() == Path(src).resolve() or out_mcap.resolve() == mcap_path.resolve():
        raise RecordingError(f"recover: output {dst} must differ from the input {src}")
    if out_dir is not None:
        if out_dir.exists() and any(out_dir.iterdir()):
            raise RecordingError(f"recover: output {out_dir} exists and is not empty")
        out_dir.mkdir(parents=True, exist_ok=True)
    state: dict = {}
    schema_map, channel_map, topics, schema_names = {}, {}, {}, {}
    writer = None
    info_name = None
    with open(out_mcap, "wb") as f:
        for record in iter_records(mcap_path, state):
            if isinstance(record, records.Header):
                writer = McapWriter(f, profile=record.profile,
                                    library=f"{record.library} (recovered by mcdea-sim)")
            elif writer is None:
                continue
            elif isinstance(record, records.Schema) and record.id not in schema_map:
                schema_map[record.id] = writer.add_schema(record.name, record.encoding, record.data)
                schema_names[record.id] = record.name
            elif isinstance(record, records.Channel) and record.id not in channel_map:
                cid = writer.add_channel(record.topic, record.message_encoding,
                                         schema_map.get(record.schema_id, 0), record.metadata)
                channel_map[record.id] = cid
                topics[cid] = (record, schema_names.get(record.schema_id, ""))
            elif isinstance(record, records.Message) and record.channel_id in channel_map:
                writer.add_message(channel_map[record.channel_id], record.log_time, record.data,
                                   record.publish_time, record.sequence)
            elif isinstance(record, records.Metadata) and record.name != "rosbag2":
                writer.add_metadata(record.name, record.metadata)
                info_name = info_name or record.name
            elif isinstance(record, records.Attachment):
                writer.add_attachment(record.name, record.media_type, record.data,
                                      record.log_time, record.create_time)
        if writer is None:
            raise RecordingError(f"{mcap_path}: not an MCAP recording, nothing to recover "
                                 f"({state['error'] or 'no header'})")
        writer.flush_chunk()
        meta = bag.bag_metadata(out_mcap.name, [_topic_entry(r, t, writer.channel_counts[c])
                                                for c, (r, t) in topics.items()],
                                writer.message_start or 0, writer.message_end or 0,
                                writer.message_count, {"generator": "mcdea_sim recover"})
        text = bag.dump_metadata(meta)
        writer.add_metadata("rosbag2", {"serialized_metadata": text})
        writer.finish()
    if out_dir is not None:
        (out_dir / "metadata.yaml").write_text(text)
    return {"messages": writer.message_count, "complete_input": state["complete"],
            "stopped_at": state["error"], "end_time_ns": writer.message_end or 0,
            "output": str(out_mcap)}


def _topic_entry(channel, msgtype: str, count: int) -> dict:
    qos = bag.Qos()
    try:
        profile = yaml.safe_load(channel.metadata.get("offered_qos_profiles", ""))[0]
        qos = bag.Qos(profile["reliability"], profile["durability"], profile["history"],
                      int(profile["depth"]))
    except (yaml.YAMLError, TypeError, KeyError, IndexError, ValueError):
        pass
    return {"name": channel.topic, "type": msgtype, "qos": qos,
            "type_hash": channel.metadata.get("topic_type_hash", cdr.TYPE_HASHES.get(msgtype, "")),
            "count": count}
