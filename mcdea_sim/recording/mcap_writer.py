"""A small, fast MCAP writer (format version 0, https://mcap.dev/spec).

Why not ``mcap.writer.Writer``: it costs about 5 us per message in Python,
which at 2 x 40 kHz would take half a core of the real-time process. Here
fixed-size messages are packed in bulk as numpy structured arrays (one
record layout per channel), so a second of both lasers costs a few ms.
The output is an ordinary indexed MCAP file: chunks (zstd, lz4 or none)
each followed by its Message Index records, then Data End, a summary
(Schemas, Channels, Statistics, Chunk/Attachment/Metadata Indexes),
Summary Offsets and the Footer, with every CRC filled in. The tests read
the files with ``mcap``'s reader (CRCs checked) and with ``rosbags``.

Crash safety: :meth:`McapWriter.flush_chunk` closes the open chunk and
writes it to the file; everything before the last written chunk survives a
SIGKILL and can be recovered (:func:`mcdea_sim.recording.recover.recover`);
after a write error :meth:`McapWriter.rollback` continues from the last
complete record, so :meth:`McapWriter.finish` can still close the file.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from typing import BinaryIO

import numpy as np

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

COMPRESSIONS = ("zstd", "lz4", "none")
#: zstd level: 3 is the library default; higher levels cost more CPU than they save here
ZSTD_LEVEL = 3
#: bytes of a Message record before its data: opcode, length, channel, sequence, log/publish time
MESSAGE_PREFIX = 1 + 8 + 2 + 4 + 8 + 8


def _str(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def _bytes32(data: bytes) -> bytes:
    return struct.pack("<I", len(data)) + data


def _map_str(items: Mapping[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in items.items())
    return _bytes32(body)


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def message_record_dtype(payload: np.dtype) -> np.dtype:
    """Packed dtype of whole Message records whose data is one ``payload``."""
    return np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel_id", "<u2"),
                     ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8"),
                     ("data", payload)])


class _Compressor:
    def __init__(self, name: str) -> None:
        if name not in COMPRESSIONS:
            raise ValueError(f"compression = {name!r}: allowed values are {', '.join(COMPRESSIONS)}")
        self.name = "" if name == "none" else name
        if name == "zstd":
            import zstandard
            self._compress = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
        elif name == "lz4":
            import lz4.frame
            self._compress = lz4.frame.compress
        else:
            self._compress = bytes

    def __call__(self, data: bytes) -> bytes:
        return self._compress(data)


class McapWriter:
    """Write an MCAP file to a binary stream.

    Parameters
    ----------
    stream:
        Binary file opened for writing (seekability not needed).
    profile, library:
        Header fields (``ros2`` for ROS 2 bags).
    compression:
        ``zstd`` (default), ``lz4`` or ``none``.
    chunk_size:
        Uncompressed bytes after which the open chunk is written, B.
    """

    def __init__(self, stream: BinaryIO, profile: str = "ros2", library: str = "mcdea_sim",
                 compression: str = "zstd", chunk_size: int = 8 << 20) -> None:
        self._stream = stream
        self._compress = _Compressor(compression)
        self.chunk_size = int(chunk_size)
        self._pos = 0
        self._data_crc = 0
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._channel_ids: list[int] = []
        self._sequence: dict[int, int] = {}
        self._chunk_indexes: list[bytes] = []
        self._attachment_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self.message_count = 0
        self.channel_counts: dict[int, int] = {}
        self.message_start = None
        self.message_end = None
        self.chunk_count = 0
        self._open_chunk()
        self._write(MAGIC + _record(OP_HEADER, _str(profile) + _str(library)))
        self._mark_good()

    # ---- low level ------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._pos += len(data)

    def _open_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._chunk_bytes = 0
        self._chunk_start: int | None = None
        self._chunk_end: int | None = None
        # per channel: lists of (log_time array, offset array) in the uncompressed chunk
        self._index: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._single: dict[int, list[tuple[int, int]]] = {}   # add_message entries

    def _mark_good(self) -> None:
        """Remember the state after the last record known to be written (for
        :meth:`rollback`)."""
        self._good = (self._pos, self._data_crc, len(self._chunk_indexes),
                      len(self._attachment_indexes), len(self._metadata_indexes),
                      self.message_count, dict(self.channel_counts), self.message_start,
                      self.message_end, self.chunk_count)

    @property
    def good_end(self) -> int:
        """File offset after the last record written and flushed, B."""
        return self._good[0]

    def rollback(self, stream: BinaryIO) -> None:
        """Continue on ``stream`` (the same file, truncated at :attr:`good_end`)
        as if nothing after :attr:`good_end` had been written: after a write
        error, :meth:`finish` can then still close the file properly."""
        (self._pos, self._data_crc, chunks, attachments, metadata, self.message_count,
         counts, self.message_start, self.message_end, self.chunk_count) = self._good
        del self._chunk_indexes[chunks:]
        del self._attachment_indexes[attachments:]
        del self._metadata_indexes[metadata:]
        self.channel_counts = dict(counts)
        self._stream = stream
        self._open_chunk()

    # ---- definitions ----------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes, schema_id: int | None = None) -> int:
        """Register a schema (written to the data section and the summary); its
        id (``schema_id``, or the next free one)."""
        if schema_id is None:
            schema_id = len(self._schemas) + 1
        record = _record(OP_SCHEMA, struct.pack("<H", schema_id) + _str(name) + _str(encoding)
                         + _bytes32(data))
        self._schemas.append(record)
        self._write(record)
        return schema_id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: Mapping[str, str] | None = None, channel_id: int | None = None) -> int:
        """Register a channel; its id (``channel_id``, or the next free one)."""
        if channel_id is None:
            channel_id = len(self._channels) + 1
        record = _record(OP_CHANNEL, struct.pack("<HH", channel_id, schema_id) + _str(topic)
                         + _str(message_encoding) + _map_str(metadata or {}))
        self._channels.append(record)
        self._channel_ids.append(channel_id)
        self._sequence[channel_id] = 0
        self.channel_counts[channel_id] = 0
        self._write(record)
        return channel_id

    def add_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        """A Metadata record (name -> string map), indexed in the summary."""
        self.flush_chunk()
        record = _record(OP_METADATA, _str(name) + _map_str(metadata))
        self._metadata_indexes.append(_record(
            OP_METADATA_INDEX, struct.pack("<QQ", self._pos, len(record)) + _str(name)))
        self._write(record)
        self._stream.flush()
        self._mark_good()

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0,
                       create_time: int = 0) -> None:
        """An Attachment record (a file embedded in the recording)."""
        self.flush_chunk()
        body = (struct.pack("<QQ", log_time, create_time) + _str(name) + _str(media_type)
                + struct.pack("<Q", len(data)) + data)
        record = _record(OP_ATTACHMENT, body + struct.pack("<I", zlib.crc32(body)))
        self._attachment_indexes.append(_record(
            OP_ATTACHMENT_INDEX, struct.pack("<QQQQQ", self._pos, len(record), log_time,
                                             create_time, len(data))
            + _str(name) + _str(media_type)))
        self._write(record)
        self._stream.flush()
        self._mark_good()

    # ---- messages -------------------------------------------------------------
    def _note_times(self, channel_id: int, log_times: np.ndarray, offsets: np.ndarray) -> None:
        lo, hi = int(log_times.min()), int(log_times.max())
        self._chunk_start = lo if self._chunk_start is None else min(lo, self._chunk_start)
        self._chunk_end = hi if self._chunk_end is None else max(hi, self._chunk_end)
        self._index.setdefault(channel_id, []).append((log_times, offsets))
        n = len(log_times)
        self.channel_counts[channel_id] += n
        self.message_count += n

    def add_message(self, channel_id: int, log_time: int, data: bytes,
                    publish_time: int | None = None, sequence: int | None = None) -> None:
        """One message (the slow path, for low-rate topics); times in int ns;
        ``sequence`` defaults to a per-channel counter."""
        if sequence is None:
            sequence = self._sequence[channel_id]
            self._sequence[channel_id] = (sequence + 1) & 0xFFFFFFFF
        publish_time = log_time if publish_time is None else publish_time
        record = struct.pack("<BQHIQQ", OP_MESSAGE, 2 + 4 + 8 + 8 + len(data), channel_id,
                             sequence, log_time, publish_time) + data
        self._single.setdefault(channel_id, []).append((log_time, self._chunk_bytes))
        self._chunk_start = log_time if self._chunk_start is None else min(log_time, self._chunk_start)
        self._chunk_end = log_time if self._chunk_end is None else max(log_time, self._chunk_end)
        self.channel_counts[channel_id] += 1
        self.message_count += 1
        self._parts.append(record)
        self._chunk_bytes += len(record)
        if self._chunk_bytes >= self.chunk_size:
            self.flush_chunk()

    def add_interleaved(self, channel_ids: Sequence[int], log_times: np.ndarray,
                        payloads: Sequence[np.ndarray]) -> None:
        """``n`` messages on each of ``channel_ids`` at the same ``log_times``
        (int ns), interleaved in time order; ``payloads[k]`` is a structured
        array of ``n`` fixed-size message data for channel ``k`` (publish
        time = log time)."""
        n = len(log_times)
        if n == 0:
            return
        log_times = np.asarray(log_times, dtype=np.uint64)
        record_types = [message_record_dtype(p.dtype) for p in payloads]
        row = np.empty(n, dtype=np.dtype([(f"m{k}", t) for k, t in enumerate(record_types)]))
        row_size = row.dtype.itemsize
        base = self._chunk_bytes
        offset_in_row = 0
        for k, (cid, payload, rtype) in enumerate(zip(channel_ids, payloads, record_types)):
            rec = row[f"m{k}"]
            rec["opcode"] = OP_MESSAGE
            rec["length"] = rtype.itemsize - 9
            rec["channel_id"] = cid
            seq0 = self._sequence[cid]
            rec["sequence"] = (seq0 + np.arange(n, dtype=np.uint64)) & 0xFFFFFFFF
            self._sequence[cid] = (seq0 + n) & 0xFFFFFFFF
            rec["log_time"] = log_times
            rec["publish_time"] = log_times
            rec["data"] = payload
            offsets = base + offset_in_row + np.arange(n, dtype=np.uint64) * np.uint64(row_size)
            self._note_times(cid, log_times, offsets)
            offset_in_row += rtype.itemsize
        data = row.tobytes()
        self._parts.append(data)
        self._chunk_bytes += len(data)
        if self._chunk_bytes >= self.chunk_size:
            self.flush_chunk()

    def add_records(self, records: bytes, channel_ids: np.ndarray, log_times: np.ndarray,
                    offsets: np.ndarray) -> None:
        """Whole Message records, back to back (as copied from another file):
        message ``k`` is on ``channel_ids[k]`` at ``log_times[k]`` (int ns) and
        starts at byte ``offsets[k]`` of ``records``. Their sequence numbers
        are kept."""
        if not len(channel_ids):
            return
        base = np.uint64(self._chunk_bytes)
        channel_ids = np.asarray(channel_ids)
        log_times = np.asarray(log_times, dtype=np.uint64)
        offsets = np.asarray(offsets, dtype=np.uint64) + base
        for cid in np.unique(channel_ids).tolist():
            rows = channel_ids == cid
            self._note_times(cid, log_times[rows], offsets[rows])
        self._parts.append(records)
        self._chunk_bytes += len(records)
        if self._chunk_bytes >= self.chunk_size:
            self.flush_chunk()

    @property
    def pending_bytes(self) -> int:
        """Uncompressed bytes in the open (not yet written) chunk."""
        return self._chunk_bytes

    def flush_chunk(self) -> None:
        """Write the open chunk and its Message Indexes, then flush the stream."""
        if not self._chunk_bytes:
            return
        records = b"".join(self._parts)
        compressed = self._compress(records)
        body = (struct.pack("<QQQI", self._chunk_start, self._chunk_end, len(records),
                            zlib.crc32(records))
                + _str(self._compress.name) + struct.pack("<Q", len(compressed)))
        chunk_start = self._pos
        head = struct.pack("<BQ", OP_CHUNK, len(body) + len(compressed)) + body
        self._write(head)
        self._write(compressed)
        chunk_length = self._pos - chunk_start
        index_offsets = {}
        index_start = self._pos
        for cid in sorted(set(self._index) | set(self._single)):
            parts = self._index.get(cid, [])
            if cid in self._single:
                single = np.array(self._single[cid], dtype=np.uint64).reshape(-1, 2)
                parts = parts + [(single[:, 0], single[:, 1])]
            times = np.concatenate([t for t, _ in parts])
            offsets = np.concatenate([o for _, o in parts])
            order = np.argsort(times, kind="stable")
            pairs = np.empty((len(times), 2), dtype="<u8")
            pairs[:, 0] = times[order]
            pairs[:, 1] = offsets[order]
            index_offsets[cid] = self._pos
            self._write(_record(OP_MESSAGE_INDEX, struct.pack("<H", cid)
                                + _bytes32(pairs.tobytes())))
        index_length = self._pos - index_start
        offsets_map = b"".join(struct.pack("<HQ", c, o) for c, o in index_offsets.items())
        self._chunk_indexes.append(_record(
            OP_CHUNK_INDEX,
            struct.pack("<QQQQ", self._chunk_start, self._chunk_end, chunk_start, chunk_length)
            + _bytes32(offsets_map) + struct.pack("<Q", index_length) + _str(self._compress.name)
            + struct.pack("<QQ", len(compressed), len(records))))
        if self.message_start is None:
            self.message_start = self._chunk_start
        self.message_start = min(self.message_start, self._chunk_start)
        self.message_end = (self._chunk_end if self.message_end is None
                            else max(self.message_end, self._chunk_end))
        self.chunk_count += 1
        self._open_chunk()
        self._stream.flush()
        self._mark_good()

    # ---- end ------------------------------------------------------------------
    def finish(self) -> None:
        """Write the last chunk, Data End, summary, summary offsets and footer."""
        self.flush_chunk()
        self._write(_record(OP_DATA_END, struct.pack("<I", self._data_crc)))
        summary_start = self._pos
        summary_crc = 0
        groups = []

        def group(opcode: int, records: list[bytes]) -> None:
            nonlocal summary_crc
            if not records:
                return
            start = self._pos
            data = b"".join(records)
            self._stream.write(data)
            summary_crc = zlib.crc32(data, summary_crc)
            self._pos += len(data)
            groups.append((opcode, start, len(data)))

        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self.channel_counts.items())
        statistics = _record(OP_STATISTICS, struct.pack(
            "<QHIIIIQQ", self.message_count, len(self._schemas), len(self._channels),
            len(self._attachment_indexes), len(self._metadata_indexes), self.chunk_count,
            self.message_start or 0, self.message_end or 0) + _bytes32(counts))
        group(OP_SCHEMA, self._schemas)
        group(OP_CHANNEL, self._channels)
        group(OP_STATISTICS, [statistics])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_ATTACHMENT_INDEX, self._attachment_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        offsets_start = self._pos
        offsets = [_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, length))
                   for op, start, length in groups]
        group(OP_SUMMARY_OFFSET, offsets)
        groups.pop()
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 8 + 8 + 4, summary_start, offsets_start)
        summary_crc = zlib.crc32(footer_head, summary_crc)
        self._stream.write(footer_head + struct.pack("<I", summary_crc) + MAGIC)
        self._stream.flush()
