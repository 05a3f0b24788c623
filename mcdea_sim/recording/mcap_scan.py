"""A streaming, damage-tolerant walk over the records of an MCAP file.

(Over 600 lines as one module: the record layouts, the chunk reader and
the resynchronisation after damage share one cursor and one way of
reporting damage, and are tested together by ``tests/test_recording_damage.py``.)

Why not only ``mcap``'s readers: :class:`mcap.stream_reader.StreamReader`
builds a Python object per message (measured in
``benchmarks/bench_recovery.py``: about 2.4 us per message, so 20 minutes
at 2 x 40 kHz, 96 million messages, take four minutes before any
decoding), and it stops at the first damaged byte. This walk

* reads the file record by record (memory: the largest record, a chunk,
  plus its decompressed records), in file order, so a truncated file is
  read up to its last complete record;
* decompresses each chunk once and checks its CRC, and finds its messages
  with numpy from the chunk's Message Index records (falling back to a
  walk of the records when the index is missing or does not match), so a
  chunk of 100 000 messages costs a few ms;
* reports Schema and Channel records wherever they are (data section,
  inside chunks, summary);
* on damage (a CRC that fails, a record that does not parse, bytes that
  are not a record) reports a :class:`Damage` and resynchronises at the
  next record that parses and is followed by another plausible record
  (a chunk must also pass its CRC), so intact chunks after a damaged one
  are kept. Message records are never resynchronisation targets: inside
  an uncompressed chunk they look like top-level records.

The events are :class:`Header`, :class:`Schema`, :class:`Channel`,
:class:`Metadata`, :class:`Attachment`, :class:`Chunk` (also used for runs
of top-level messages), :class:`Damage` and finally one :class:`End`.
Nothing here raises for malformed content; ``OSError`` from reading does.
"""

from __future__ import annotations

import dataclasses
import os
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .mcap_writer import (
    MAGIC,
    OP_ATTACHMENT,
    OP_ATTACHMENT_INDEX,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    OP_SUMMARY_OFFSET,
)

KNOWN_OPS = (OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX,
             OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA,
             OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END)
#: records the resynchronisation may land on (not Message: see the module docstring)
RESYNC_OPS = tuple(op for op in KNOWN_OPS if op not in (OP_MESSAGE, OP_HEADER))
#: a chunk's records may not claim more than this uncompressed, B (a damaged size field
#: would otherwise ask zstd for terabytes)
MAX_CHUNK_BYTES = 1 << 30
#: bytes searched per step while resynchronising, B
RESYNC_WINDOW = 1 << 20
#: top-level messages grouped into one Chunk event at most, B
LOOSE_BYTES = 4 << 20

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")     # channel id, sequence, log time, publish time
_MSG_HEAD = 9 + _MSG.size


class ScanError(Exception):
    """A record is malformed (the message says how)."""


# ---- events ---------------------------------------------------------------------------------
@dataclasses.dataclass
class Header:
    profile: str
    library: str


@dataclasses.dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclasses.dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


@dataclasses.dataclass
class Metadata:
    name: str
    metadata: dict


@dataclasses.dataclass
class Attachment:
    name: str
    media_type: str
    data: bytes
    log_time: int
    create_time: int


@dataclasses.dataclass
class Damage:
    """Bytes ``[offset, offset + length)`` were skipped."""
    offset: int
    length: int
    reason: str
    chunks: int = 0          # damaged chunks in them
    messages: int = 0        # messages of those chunks, per their Message Index records


@dataclasses.dataclass
class End:
    complete: bool           # Data End, summary and Footer read, nothing damaged
    truncated: bool          # the file ends inside a record (or has no footer)
    reason: str | None       # why the data section did not end properly


@dataclasses.dataclass
class Chunk:
    """The messages of one chunk (or a run of top-level messages), file order.

    ``records`` is the decompressed chunk; message ``k`` has its data at
    ``records[start[k]:start[k] + size[k]]``."""
    offset: int
    records: bytes
    channel: np.ndarray        # uint16
    sequence: np.ndarray       # uint32
    log_time: np.ndarray       # int64 ns
    publish_time: np.ndarray   # int64 ns
    start: np.ndarray          # int64
    size: np.ndarray           # int64

    def __len__(self) -> int:
        return len(self.channel)

    def data(self, k: int) -> bytes:
        s = int(self.start[k])
        return self.records[s:s + int(self.size[k])]

    def field(self, rows: np.ndarray, offset: int, dtype: str) -> np.ndarray:
        """The ``dtype`` value at byte ``offset`` of the data of messages ``rows``."""
        return _gather(np.frombuffer(self.records, np.uint8), self.start[rows] + offset, dtype)


# ---- record parsing -----------------------------------------------------------------------
def _str(buf, pos: int, end: int) -> tuple[str, int]:
    if pos + 4 > end:
        raise ScanError("string length runs past its record")
    (n,) = struct.unpack_from("<I", buf, pos)
    stop = pos + 4 + n
    if stop > end:
        raise ScanError("string runs past its record")
    try:
        return bytes(buf[pos + 4:stop]).decode(), stop
    except UnicodeDecodeError as exc:
        raise ScanError("string is not UTF-8") from exc


def _map(buf, pos: int, end: int) -> tuple[dict, int]:
    if pos + 4 > end:
        raise ScanError("map length runs past its record")
    (n,) = struct.unpack_from("<I", buf, pos)
    stop = pos + 4 + n
    if stop > end:
        raise ScanError("map runs past its record")
    out, p = {}, pos + 4
    while p < stop:
        key, p = _str(buf, p, stop)
        value, p = _str(buf, p, stop)
        out[key] = value
    return out, stop


def _need(body: bytes, n: int, what: str) -> None:
    if len(body) < n:
        raise ScanError(f"{what} record too short")


def parse_schema(body: bytes) -> Schema:
    _need(body, 2 + 4 + 4 + 4, "schema")
    (sid,) = struct.unpack_from("<H", body, 0)
    end = len(body)
    name, p = _str(body, 2, end)
    encoding, p = _str(body, p, end)
    if p + 4 > end:
        raise ScanError("schema data length runs past its record")
    (size,) = struct.unpack_from("<I", body, p)
    if p + 4 + size > end:
        raise ScanError("schema data runs past its record")
    if sid == 0:
        raise ScanError("schema id 0 is reserved")
    return Schema(sid, name, encoding, bytes(body[p + 4:p + 4 + size]))


def parse_channel(body: bytes) -> Channel:
    _need(body, 4 + 4 + 4 + 4, "channel")
    cid, sid = struct.unpack_from("<HH", body, 0)
    end = len(body)
    topic, p = _str(body, 4, end)
    encoding, p = _str(body, p, end)
    meta, _ = _map(body, p, end)
    return Channel(cid, sid, topic, encoding, meta)


def parse_metadata(body: bytes) -> Metadata:
    _need(body, 8, "metadata")
    name, p = _str(body, 0, len(body))
    meta, _ = _map(body, p, len(body))
    return Metadata(name, meta)


def parse_attachment(body: bytes) -> Attachment:
    _need(body, 16 + 4 + 4 + 8 + 4, "attachment")
    log, create = struct.unpack_from("<QQ", body, 0)
    end = len(body) - 4
    name, p = _str(body, 16, end)
    media, p = _str(body, p, end)
    if p + 8 > end:
        raise ScanError("attachment data length runs past its record")
    (size,) = struct.unpack_from("<Q", body, p)
    if p + 8 + size > end:
        raise ScanError("attachment data runs past its record")
    (crc,) = struct.unpack_from("<I", body, p + 8 + size)
    if crc and zlib.crc32(body[:p + 8 + size]) != crc:
        raise ScanError("attachment CRC mismatch")
    return Attachment(name, media, bytes(body[p + 8:p + 8 + size]), log, create)


def _decompress(name: str, data: bytes, size: int) -> bytes:
    if name == "":
        return bytes(data)
    if name == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if name == "lz4":
        import lz4.frame
        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size)
        return out
    raise ScanError(f"unsupported chunk compression {name!r}")


def chunk_records(body: bytes) -> bytes:
    """The decompressed, CRC-checked records of a Chunk record body."""
    _need(body, 8 + 8 + 8 + 4 + 4 + 8, "chunk")
    size, crc = struct.unpack_from("<QI", body, 16)   # after the (unchecked) start and end times
    compression, p = _str(body, 28, len(body))
    if p + 8 > len(body):
        raise ScanError("chunk records length runs past its record")
    (clen,) = struct.unpack_from("<Q", body, p)
    if p + 8 + clen != len(body):
        raise ScanError("chunk records length does not match the record")
    if size > MAX_CHUNK_BYTES:
        raise ScanError(f"chunk claims {size} bytes uncompressed")
    try:
        records = _decompress(compression, body[p + 8:], size)
    except ScanError:
        raise
    except Exception as exc:
        raise ScanError(f"chunk does not decompress ({type(exc).__name__})") from exc
    if len(records) != size:
        raise ScanError("chunk size mismatch")
    if crc and zlib.crc32(records) != crc:
        raise ScanError("chunk CRC mismatch")
    return records


def _strided(raw, dt: np.dtype, first: int, stride: int, n: int) -> np.ndarray:
    return np.ndarray((n,), dt, buffer=raw, offset=first, strides=(stride,)).copy()


def _gather(buf: np.ndarray, pos: np.ndarray, dtype: str) -> np.ndarray:
    """Little-endian values of ``dtype`` at byte offsets ``pos`` of ``buf``.

    Offsets in a constant stride, or alternating between two (two channels
    interleaved, as this project's recorder writes), are read as strided
    views (memory speed); others with a 2-D fancy index (several times slower)."""
    dt = np.dtype(dtype)
    raw = buf.data if isinstance(buf, np.ndarray) else memoryview(buf)
    n = len(pos)
    if n == 0:
        return np.zeros(0, dt)
    for period in (1, 2):
        if n >= 2 * period:
            steps = pos[period:] - pos[:-period]
            stride = int(steps[0])
            if stride > 0 and np.all(steps == stride):
                out = np.empty(n, dt)
                for k in range(period):
                    count = len(range(k, n, period))
                    out[k::period] = _strided(raw, dt, int(pos[k]), stride, count)
                return out
    return np.ascontiguousarray(np.asarray(buf)[pos[:, None] + np.arange(dt.itemsize)]).view(dt).ravel()


def _walk_records(records: bytes, lo: int, hi: int, messages: list, others: list) -> None:
    """Walk ``records[lo:hi]`` record by record (message offsets into
    ``messages``, other records as ``(op, body)`` into ``others``)."""
    pos = lo
    unpack = _REC.unpack_from
    while pos < hi:
        if pos + 9 > hi:
            raise ScanError("chunk ends inside a record header")
        op, length = unpack(records, pos)
        end = pos + 9 + length
        if end > hi:
            raise ScanError("a record runs past the end of its chunk")
        if op == OP_MESSAGE:
            if length < _MSG.size:
                raise ScanError("message record too short")
            messages.append(pos)
        elif op in (OP_SCHEMA, OP_CHANNEL):
            others.append((op, records[pos + 9:end]))
        pos = end


def messages_of(offset: int, records: bytes, index: dict[int, np.ndarray] | None):
    """The :class:`Chunk` of ``records`` and its Schema/Channel records.

    ``index``: channel id -> uint64 array of (log time, offset) pairs from the
    chunk's Message Index records (``None``: walk the records)."""
    n = len(records)
    buf = np.frombuffer(records, np.uint8)
    others: list = []
    offsets = None
    if index:
        offsets = _indexed_offsets(records, buf, index, others)
    if offsets is None:
        found: list[int] = []
        others = []
        _walk_records(records, 0, n, found, others)
        offsets = np.array(found, dtype=np.int64)
    if len(offsets):
        lengths = _gather(buf, offsets + 1, "<u8").astype(np.int64)
        channel = _gather(buf, offsets + 9, "<u2")
        sequence = _gather(buf, offsets + 11, "<u4")
        log = _gather(buf, offsets + 15, "<u8").view(np.int64)
        pub = _gather(buf, offsets + 23, "<u8").view(np.int64)
        start = offsets + _MSG_HEAD
        size = lengths - _MSG.size
    else:
        channel = np.zeros(0, np.uint16)
        sequence = np.zeros(0, np.uint32)
        log = pub = start = size = np.zeros(0, np.int64)
    return Chunk(offset, records, channel, sequence, log, pub, start, size), others


def _indexed_offsets(records: bytes, buf: np.ndarray, index: dict, others: list):
    """Message offsets from the index, checked against the records; None
    when they do not describe the chunk exactly."""
    n = len(records)
    parts = [pairs[1::2].astype(np.int64) for pairs in index.values()]
    if not parts:
        return None
    offsets = np.sort(np.concatenate(parts))     # (np.unique hashes: 20 times slower here)
    if len(offsets) > 1 and np.any(offsets[1:] == offsets[:-1]):
        offsets = offsets[np.concatenate([[True], offsets[1:] != offsets[:-1]])]
    if not len(offsets) or offsets[0] < 0 or offsets[-1] + _MSG_HEAD > n:
        return None
    if not np.all(buf[offsets] == OP_MESSAGE):
        return None
    lengths = _gather(buf, offsets + 1, "<u8")
    if np.any(lengths < _MSG.size) or np.any(lengths > n):
        return None
    ends = offsets + 9 + lengths.astype(np.int64)
    if ends[-1] > n or np.any(ends[:-1] > offsets[1:]):
        return None
    gaps = np.flatnonzero(np.concatenate([[offsets[0]], offsets[1:] - ends[:-1], [n - ends[-1]]]))
    bounds = np.concatenate([[0], ends])
    stops = np.concatenate([offsets, [n]])
    for g in gaps:     # schema/channel records between messages (few)
        extra: list[int] = []
        try:
            _walk_records(records, int(bounds[g]), int(stops[g]), extra, others)
        except ScanError:
            return None
        if extra:      # a message the index does not list
            return None
    return offsets


# ---- the walk -------------------------------------------------------------------------------
class _File:
    def __init__(self, f) -> None:
        self.f = f
        self.size = os.fstat(f.fileno()).st_size

    def read(self, pos: int, n: int) -> bytes:
        self.f.seek(pos)
        return self.f.read(n)

    def header(self, pos: int) -> tuple[int, int] | None:
        raw = self.read(pos, 9)
        return _REC.unpack(raw) if len(raw) == 9 else None


def _parse(op: int, body: bytes):
    """The event of a record (None for records the walk does not report)."""
    if op == OP_SCHEMA:
        return parse_schema(body)
    if op == OP_CHANNEL:
        return parse_channel(body)
    if op == OP_METADATA:
        return parse_metadata(body)
    if op == OP_ATTACHMENT:
        return parse_attachment(body)
    if op == OP_HEADER:
        profile, p = _str(body, 0, len(body))
        library, _ = _str(body, p, len(body))
        return Header(profile, library)
    if op == OP_MESSAGE:
        _need(body, _MSG.size, "message")
    elif op == OP_MESSAGE_INDEX:
        _need(body, 6, "message index")
        (size,) = struct.unpack_from("<I", body, 2)
        if 6 + size > len(body) or size % 16:
            raise ScanError("message index length does not match its record")
    elif op == OP_DATA_END:
        _need(body, 4, "data end")
    elif op == OP_FOOTER:
        _need(body, 20, "footer")
    elif op == OP_CHUNK:
        chunk_records(body)
    return None


def _plausible_next(src: _File, pos: int) -> bool:
    """Whether a record can start at ``pos`` (or the file ends there)."""
    if pos == src.size or (pos + 8 == src.size and src.read(pos, 8) == MAGIC):
        return True
    head = src.header(pos)
    return head is not None and head[0] in KNOWN_OPS and pos + 9 + head[1] <= src.size


def _resync(src: _File, start: int) -> int | None:
    """The first offset ``>= start`` where an intact record begins (None: none)."""
    pos = start
    ops = np.array(RESYNC_OPS, np.uint8)
    while pos + 9 <= src.size:
        window = src.read(pos, RESYNC_WINDOW + 8)
        buf = np.frombuffer(window, np.uint8)
        usable = len(buf) - 8
        if usable <= 0:
            return None
        cand = np.flatnonzero(np.isin(buf[:usable], ops))
        if len(cand):
            lengths = _gather(buf, cand + 1, "<u8")
            limit = src.size - (pos + cand + 9)
            cand = cand[lengths.astype(np.float64) <= limit]
        for c in cand.tolist():
            at = pos + c
            op, length = src.header(at)
            body = src.read(at + 9, length)
            try:
                _parse(op, body)
            except (ScanError, struct.error):
                continue
            if _plausible_next(src, at + 9 + length):
                return at
        pos += usable
    return None


def walk(path: str | Path) -> Iterator:
    """The records of ``path`` as events (see the module docstring)."""
    with open(path, "rb") as f:
        yield from _walk(_File(f))


def _walk(src: _File) -> Iterator:
    if src.read(0, 8) != MAGIC:
        yield End(False, False, "not an MCAP file (bad magic)" if src.size else "empty file")
        return
    pos = 8
    damaged = False
    data_end = False
    footer = False
    truncated = False
    reason = None
    loose: list[bytes] = []
    loose_bytes = 0
    loose_at = 0
    damage: Damage | None = None     # the open damage report (counts the lost messages)

    def flush_loose():
        nonlocal loose, loose_bytes
        if not loose:
            return None
        records = b"".join(loose)
        loose, loose_bytes = [], 0
        chunk, _ = messages_of(loose_at, records, None)
        return chunk

    while True:
        if pos >= src.size:
            if not footer:
                truncated = True
                reason = reason or "no footer (truncated)"
            break
        if footer:
            break
        head = src.header(pos)
        problem = None
        if head is None:
            problem = "file ends inside a record header (truncated)"
        else:
            op, length = head
            if op not in KNOWN_OPS:
                problem = f"unknown record opcode 0x{op:02x}"
            elif pos + 9 + length > src.size:
                problem = "record runs past the end of the file (truncated)"
        if problem is None:
            body = src.read(pos + 9, length)
            end = pos + 9 + length
            if op == OP_MESSAGE_INDEX and damage is not None and damage.chunks:
                damage.messages += max(0, (len(body) - 6) // 16)
                pos = end
                continue
            if op != OP_MESSAGE:
                chunk = flush_loose()
                if chunk is not None:
                    yield chunk
            try:
                if op == OP_MESSAGE:
                    _parse(op, body)
                    if not loose:
                        loose_at = pos
                    loose.append(struct.pack("<BQ", op, length) + body)
                    loose_bytes += 9 + length
                    if loose_bytes >= LOOSE_BYTES:
                        yield flush_loose()
                elif op == OP_CHUNK:
                    records = chunk_records(body)
                    index, after = _message_indexes(src, end)
                    chunk, others = messages_of(pos, records, index)
                    for rop, rbody in others:
                        try:
                            yield _parse(rop, rbody)
                        except (ScanError, struct.error):
                            pass
                    yield chunk
                    damage = None
                    pos = after
                    continue
                else:
                    event = _parse(op, body)
                    if event is not None:
                        yield event
                    if op == OP_DATA_END:
                        data_end = True
                    elif op == OP_FOOTER:
                        footer = src.read(end, 8) == MAGIC
                        if not footer:
                            reason = reason or "footer without closing magic (truncated)"
                            truncated = True
                            break
                damage = None
                pos = end
                continue
            except (ScanError, struct.error) as exc:
                problem = f"{_name(op)} record: {exc}"
                if op == OP_CHUNK and _plausible_next(src, end):
                    # the record's frame holds: skip just this chunk
                    damaged = True
                    damage = Damage(pos, end - pos, f"chunk at byte {pos}: {exc}", chunks=1)
                    yield damage
                    reason = reason or damage.reason
                    pos = end
                    continue
        # the record frame is broken: search for the next intact record
        chunk = flush_loose()
        if chunk is not None:
            yield chunk
        nxt = None if head is None else _resync(src, pos + 1)
        reason = reason or f"at byte {pos}: {problem}"
        if nxt is None:     # nothing intact after it: the tail is lost
            if "truncated" in problem:
                truncated = True
            else:
                damaged = True
            yield Damage(pos, src.size - pos, f"at byte {pos}: {problem}")
            break
        damaged = True
        damage = Damage(pos, nxt - pos, f"at byte {pos}: {problem}")
        yield damage
        damage = None
        pos = nxt
    chunk = flush_loose()
    if chunk is not None:
        yield chunk
    complete = data_end and footer and not damaged and not truncated
    if not data_end and reason is None:
        reason = "no Data End record (truncated)"
    yield End(complete, truncated or not footer, None if complete else reason)


def _message_indexes(src: _File, pos: int) -> tuple[dict[int, np.ndarray], int]:
    """The Message Index records starting at ``pos`` (channel id -> pairs) and
    the offset after them."""
    index: dict[int, np.ndarray] = {}
    while True:
        head = src.header(pos)
        if head is None or head[0] != OP_MESSAGE_INDEX or pos + 9 + head[1] > src.size:
            return index, pos
        body = src.read(pos + 9, head[1])
        try:
            _parse(OP_MESSAGE_INDEX, body)
        except (ScanError, struct.error):
            return index, pos
        (cid,) = struct.unpack_from("<H", body, 0)
        (size,) = struct.unpack_from("<I", body, 2)
        index[cid] = np.frombuffer(body, "<u8", size // 8, 6)
        pos += 9 + head[1]


_NAMES = {OP_HEADER: "header", OP_FOOTER: "footer", OP_SCHEMA: "schema", OP_CHANNEL: "channel",
          OP_MESSAGE: "message", OP_CHUNK: "chunk", OP_MESSAGE_INDEX: "message index",
          OP_CHUNK_INDEX: "chunk index", OP_ATTACHMENT: "attachment",
          OP_ATTACHMENT_INDEX: "attachment index", OP_STATISTICS: "statistics",
          OP_METADATA: "metadata", OP_METADATA_INDEX: "metadata index",
          OP_SUMMARY_OFFSET: "summary offset", OP_DATA_END: "data end"}


def _name(op: int) -> str:
    return _NAMES.get(op, f"0x{op:02x}")
