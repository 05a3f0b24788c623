"""Read recordings back, and recover the readable part of a truncated one.

Reading walks the records in file order (:mod:`.mcap_scan`, chunk CRCs
checked), so a truncated file is recognised as such (no footer) rather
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
from .mcap_scan import Scan, scan
from .mcap_writer import McapWriter
from .recorder import APPLIED_FIELDS, METADATA_NAME, applied_packer

RECOVER_HINT = "recover the readable part with: mcdea-sim recover {path} RECOVERED.mcap"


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
    mcap_path, _ = bag.find_mcap(path)
    found = _scan(mcap_path)
    if not found.header_seen:
        raise RecordingError(f"{mcap_path}: not an MCAP recording ({found.error or 'no header'})")
    if not found.complete and not allow_truncated:
        raise RecordingError(f"{mcap_path}: truncated or corrupt MCAP file (reading stopped: "
                             f"{found.error or 'no footer'}); " + RECOVER_HINT.format(path=path))
    info = None
    for name, meta in found.metadata:
        if name == METADATA_NAME:
            info = dict(meta)
    try:
        topics = {}
        readings = [(np.zeros(0, np.int64), np.zeros(0, np.float32)) for _ in range(2)]
        commands = [(np.zeros(0, np.int64), np.zeros(0)) for _ in range(2)]
        applied = np.zeros((0, len(APPLIED_FIELDS)))
        ordered = True
        for cid, (topic, encoding, sid, _) in found.channels.items():
            msgtype = found.schemas.get(sid, ("",))[0]
            msgs = found.messages.get(cid)
            topics[topic] = (msgtype, 0 if msgs is None else len(msgs.log_time))
            if msgs is None or not len(msgs.log_time):
                continue
            if encoding != "cdr":
                raise RecordingError(f"{mcap_path}: topic {topic}: message encoding "
                                     f"{encoding!r}; expected cdr")
            times = msgs.log_time
            ordered &= bool(np.all(np.diff(times) >= 0))
            side = _suffix_index(topic, READING_TOPICS)
            if side is not None and msgtype == cdr.RANGE:
                readings[side] = (times, _decode_ranges(msgs.data))
                continue
            side = _suffix_index(topic, COMMAND_TOPICS)
            if side is not None and msgtype == cdr.FLOAT64:
                commands[side] = (times, np.array([cdr.unpack_float64(d) for d in msgs.data]))
                continue
            if topic.endswith("/mcdea/applied_command") and msgtype == cdr.FLOAT64_MULTI_ARRAY:
                packer = applied_packer()
                applied = np.array([packer.unpack(d) for d in msgs.data]).reshape(
                    -1, len(APPLIED_FIELDS))
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{mcap_path}: a message does not decode as its type ({exc})") from exc
    return Recording(Path(path), mcap_path, found.complete, found.profile, topics, info, readings,
                     commands, applied, ordered)


def _scan(mcap_path: Path) -> Scan:
    try:
        return scan(mcap_path)
    except OSError as exc:
        raise RecordingError(f"{mcap_path}: cannot read: {exc}") from exc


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
    mcap_path, _ = bag.find_mcap(src)
    out_mcap, out_dir = bag.layout(dst)
    if Path(dst).resolve() == Path(src).resolve() or out_mcap.resolve() == mcap_path.resolve():
        raise RecordingError(f"recover: output {dst} must differ from the input {src}")
    if out_dir is not None:
        if out_dir.exists() and any(out_dir.iterdir()):
            raise RecordingError(f"recover: output {out_dir} exists and is not empty")
        out_dir.mkdir(parents=True, exist_ok=True)
    found = _scan(mcap_path)
    if not found.header_seen:
        raise RecordingError(f"{mcap_path}: not an MCAP recording, nothing to recover "
                             f"({found.error or 'no header'})")
    topics = {}
    with open(out_mcap, "wb") as f:
        writer = McapWriter(f, profile=found.profile,
                            library=f"{found.library} (recovered by mcdea-sim)")
        schema_map = {sid: writer.add_schema(name, encoding, data)
                      for sid, (name, encoding, data) in found.schemas.items()}
        channel_map = {}
        for cid, (topic, encoding, sid, meta) in found.channels.items():
            channel_map[cid] = writer.add_channel(topic, encoding, schema_map.get(sid, 0), meta)
            topics[channel_map[cid]] = (topic, found.schemas.get(sid, ("",))[0], meta)
        for name, meta in found.metadata:
            if name != "rosbag2":
                writer.add_metadata(name, meta)
        for name, media, data, log, create in found.attachments:
            writer.add_attachment(name, media, data, log, create)
        for cid, msgs in found.messages.items():
            if cid not in channel_map:
                continue
            out_cid = channel_map[cid]
            for log, pub, seq, data in zip(msgs.log_time.tolist(), msgs.publish_time.tolist(),
                                           msgs.sequence.tolist(), msgs.data):
                writer.add_message(out_cid, log, data, pub, seq)
        writer.flush_chunk()
        meta = bag.bag_metadata(out_mcap.name, [_topic_entry(t, ty, m, writer.channel_counts[c])
                                                for c, (t, ty, m) in topics.items()],
                                writer.message_start or 0, writer.message_end or 0,
                                writer.message_count, {"generator": "mcdea_sim recover"})
        text = bag.dump_metadata(meta)
        writer.add_metadata("rosbag2", {"serialized_metadata": text})
        writer.finish()
    if out_dir is not None:
        (out_dir / "metadata.yaml").write_text(text)
    return {"messages": writer.message_count, "complete_input": found.complete,
            "stopped_at": found.error, "end_time_ns": writer.message_end or 0,
            "output": str(out_mcap)}


def _topic_entry(topic: str, msgtype: str, metadata: dict, count: int) -> dict:
    qos = bag.Qos()
    try:
        profile = yaml.safe_load(metadata.get("offered_qos_profiles", ""))[0]
        qos = bag.Qos(profile["reliability"], profile["durability"], profile["history"],
                      int(profile["depth"]))
    except (yaml.YAMLError, TypeError, KeyError, IndexError, ValueError):
        pass
    return {"name": topic, "type": msgtype, "qos": qos,
            "type_hash": metadata.get("topic_type_hash", cdr.TYPE_HASHES.get(msgtype, "")),
            "count": count}
