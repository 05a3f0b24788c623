"""Recover every intact record of a damaged or truncated MCAP file, in log-time order.

Two passes of :func:`mcdea_sim.recording.mcap_scan.walk` (streaming,
damage-tolerant, any writer's files):

1. collect the Schemas and Channels wherever they are (data section,
   inside chunks, summary), the Metadata and Attachments, and the time
   range of every intact chunk; note what was skipped;
2. copy the Message records of the intact chunks, byte for byte (ids,
   sequence numbers and times kept), into a new indexed file, merged into
   log-time order: a message is written once no later chunk of the input
   can hold an earlier one. Memory: the chunks that overlap in log time
   (one or two for a recording of this simulator or ``ros2 bag record``).

Messages whose channel (or the channel's schema) is defined nowhere
intact cannot be decoded and are dropped, counted in the report.
A bag directory gets a fresh ``metadata.yaml``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import yaml

from ..interface import Qos
from ..outputs import Output
from . import bag, cdr
from .bag import RecordingError
from .contents import Contents, contents
from .mcap_scan import Chunk, End, walk
from .mcap_writer import McapWriter

_HEAD = 9 + 2 + 4 + 8 + 8     # a Message record's bytes before its data


class _Pool:
    """Message records waiting to be written (bytes and per-message arrays)."""

    def __init__(self) -> None:
        self.data = np.zeros(0, np.uint8)
        self.channel = np.zeros(0, np.uint16)
        self.log = np.zeros(0, np.int64)
        self.start = np.zeros(0, np.int64)     # record start in data
        self.length = np.zeros(0, np.int64)    # record length (header included)

    def __len__(self) -> int:
        return len(self.channel)

    def add(self, chunk: Chunk, keep: np.ndarray) -> None:
        base = len(self.data)
        self.data = np.concatenate([self.data, np.frombuffer(chunk.records, np.uint8)])
        self.channel = np.concatenate([self.channel, chunk.channel[keep]])
        self.log = np.concatenate([self.log, chunk.log_time[keep]])
        self.start = np.concatenate([self.start, chunk.start[keep] - _HEAD + base])
        self.length = np.concatenate([self.length, chunk.size[keep] + _HEAD])

    def take(self, rows: np.ndarray) -> tuple[bytes, np.ndarray, np.ndarray, np.ndarray]:
        """Records ``rows`` back to back: ``(bytes, channels, log times, offsets)``.
        Runs of records that lie back to back in the pool are copied as one slice."""
        starts, lengths = self.start[rows], self.length[rows]
        out_start = (np.cumsum(lengths) - lengths).astype(np.int64)
        if not len(rows):
            return b"", self.channel[rows], self.log[rows], out_start
        breaks = np.flatnonzero(starts[1:] != starts[:-1] + lengths[:-1]) + 1
        firsts = np.concatenate([[0], breaks]).tolist()
        lasts = (np.concatenate([breaks, [len(rows)]]) - 1).tolist()
        view = memoryview(self.data)
        data = b"".join(view[int(starts[a]):int(starts[b] + lengths[b])] for a, b in zip(firsts, lasts))
        return data, self.channel[rows], self.log[rows], out_start

    def keep_only(self, rows: np.ndarray) -> None:
        data, channel, log, start = self.take(rows)
        self.data = np.frombuffer(data, np.uint8)
        self.channel, self.log, self.start = channel, log, start
        self.length = self.length[rows]


def recover(src: str | Path, dst: str | Path, force: bool = False) -> dict:
    """Copy every intact record of ``src`` into a complete, indexed
    recording ``dst`` (``.mcap`` file or new bag directory); returns a
    report (messages written, what was skipped). Raises
    :class:`RecordingError` when the input is not MCAP at all, or ``dst``
    exists (a ``.mcap`` file, unless ``force``; a directory that is not
    empty). The output is written under a temporary name and renamed when
    complete."""
    mcap_path, _ = bag.find_mcap(src)
    out_mcap, out_dir = bag.layout(dst)
    if Path(dst).resolve() == Path(src).resolve() or out_mcap.resolve() == mcap_path.resolve():
        raise RecordingError(f"recover: output {dst} must differ from the input {src}")
    if out_dir is not None and out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise RecordingError(f"recover: output {out_dir} exists and is not an empty directory")
    if out_dir is None and out_mcap.exists() and not force:
        raise RecordingError(f"recover: output {out_mcap} exists; give --force to replace it")
    spans: list[tuple[int, int]] = []      # per chunk event: (min log ns, messages)

    def on_chunk(found: Contents, chunk: Chunk) -> None:
        spans.append((int(chunk.log_time.min()) if len(chunk) else np.iinfo(np.int64).max,
                      len(chunk)))

    found = contents(mcap_path, on_chunk)
    if found.header is None:
        raise RecordingError(f"{mcap_path}: not an MCAP recording, nothing to recover "
                             f"({found.end.reason if found.end else 'no header'})")
    # the smallest log time in this chunk event or any later one
    later_min = np.minimum.accumulate(np.array([s[0] for s in spans] + [np.iinfo(np.int64).max],
                                               dtype=np.int64)[::-1])[::-1]
    usable = {cid for cid, ch in found.channels.items()
              if ch.schema_id == 0 or ch.schema_id in found.schemas}
    made_dir = out_dir is not None and not out_dir.exists()
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    dropped = 0
    pool = _Pool()
    try:
        # written under a temporary name, renamed when complete: never a partial output
        with Output("recover: output", out_mcap, (".mcap",), force).writing() as partial:
            try:
                f = open(partial, "wb")  # noqa: SIM115 - closed below
            except OSError as exc:
                raise RecordingError(f"recover: cannot create {out_mcap}: {exc}") from exc
            with f:
                writer = McapWriter(f, profile=found.header.profile,
                                    library=f"{found.header.library} (recovered by mcdea-sim)")
                for sid, schema in sorted(found.schemas.items()):
                    writer.add_schema(schema.name, schema.encoding, schema.data, schema_id=sid)
                for cid in sorted(usable):
                    ch = found.channels[cid]
                    writer.add_channel(ch.topic, ch.message_encoding, ch.schema_id, ch.metadata, channel_id=cid)
                for meta in found.metadata:
                    if meta.name != "rosbag2":
                        writer.add_metadata(meta.name, meta.metadata)
                for a in found.attachments:
                    writer.add_attachment(a.name, a.media_type, a.data, a.log_time, a.create_time)
                k = 0
                for event in walk(mcap_path):
                    if not isinstance(event, Chunk):
                        continue
                    if k >= len(spans):
                        raise RecordingError(f"{mcap_path}: the file changed while it was recovered")
                    k += 1
                    if not len(event):
                        continue
                    keep = np.isin(event.channel, list(usable))
                    dropped += int((~keep).sum())
                    pool.add(event, np.flatnonzero(keep))
                    bound = later_min[k]
                    ready = pool.log < bound
                    if ready.any():
                        rows = np.flatnonzero(ready)
                        rows = rows[np.argsort(pool.log[rows], kind="stable")]
                        writer.add_records(*pool.take(rows))
                        pool.keep_only(np.flatnonzero(~ready))
                if len(pool):
                    rows = np.argsort(pool.log, kind="stable")
                    writer.add_records(*pool.take(rows))
                writer.flush_chunk()
                topics = [_topic_entry(found, cid, writer.channel_counts[cid]) for cid in sorted(usable)]
                meta = bag.bag_metadata(out_mcap.name, topics, writer.message_start or 0,
                                        writer.message_end or 0, writer.message_count,
                                        {"generator": "mcdea_sim recover"})
                text = bag.dump_metadata(meta)
                writer.add_metadata("rosbag2", {"serialized_metadata": text})
                writer.finish()
        if out_dir is not None:
            with Output("recover: output", out_dir / "metadata.yaml", force=True).writing() as partial:
                partial.write_text(text)
    except BaseException:
        if made_dir:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise
    end: End = found.end
    return {"messages": writer.message_count, "complete_input": bool(end and end.complete),
            "stopped_at": None if end is None else end.reason,
            "start_time_ns": writer.message_start or 0, "end_time_ns": writer.message_end or 0,
            "skipped_bytes": sum(d.length for d in found.damage),
            "skipped_regions": len(found.damage),
            "skipped_chunks": sum(d.chunks for d in found.damage),
            "skipped_messages_indexed": sum(d.messages for d in found.damage),
            "dropped_messages_undefined_channel": dropped,
            "damage": [f"{d.reason} ({d.length} bytes)" for d in found.damage],
            "output": str(out_mcap)}


def _topic_entry(found: Contents, cid: int, count: int) -> dict:
    ch = found.channels[cid]
    schema = found.schemas.get(ch.schema_id)
    msgtype = schema.name if schema else ""
    qos = Qos()
    try:
        profile = yaml.safe_load(ch.metadata.get("offered_qos_profiles", ""))[0]
        qos = Qos(profile["reliability"], profile["durability"], profile["history"],
                      int(profile["depth"]))
    except (yaml.YAMLError, TypeError, KeyError, IndexError, ValueError, AttributeError):
        pass
    return {"name": ch.topic, "type": msgtype, "qos": qos,
            "type_hash": ch.metadata.get("topic_type_hash", cdr.TYPE_HASHES.get(msgtype, "")),
            "count": count}
