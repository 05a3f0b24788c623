"""A fast streaming scan of an MCAP file (for reading recordings back).

``mcap``'s StreamReader builds a Python object per message (about 15 us
each with our decoding), so a minute at 2 x 40 kHz would take over a minute
to read. This scan walks the records in file order (so it also reads the
complete part of a truncated file), decompresses each chunk once (its CRC
checked), finds message records with one ``struct`` call each and returns
every channel's messages as numpy arrays. Anything malformed ends the scan
with a reason; the caller decides whether that is an error.
"""

from __future__ import annotations

import dataclasses
import struct
import zlib
from pathlib import Path

import numpy as np

from .mcap_writer import (
    MAGIC,
    OP_ATTACHMENT,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
)

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")     # channel id, sequence, log time, publish time
_MSG_HEAD = 9 + _MSG.size


class ScanError(Exception):
    """The file is malformed here (the message says how)."""


@dataclasses.dataclass
class Messages:
    """Messages of one channel, in file order."""
    log_time: np.ndarray        # int64 ns
    publish_time: np.ndarray    # int64 ns
    sequence: np.ndarray        # uint32
    data: list[bytes]           # payloads


@dataclasses.dataclass
class Scan:
    profile: str = ""
    library: str = ""
    schemas: dict = dataclasses.field(default_factory=dict)    # id -> (name, encoding, data)
    channels: dict = dataclasses.field(default_factory=dict)   # id -> (topic, encoding, schema id, metadata)
    metadata: list = dataclasses.field(default_factory=list)   # (name, dict)
    attachments: list = dataclasses.field(default_factory=list)  # (name, media type, data, log, create)
    messages: dict = dataclasses.field(default_factory=dict)   # channel id -> Messages
    complete: bool = False       # the data section ended properly and the footer is there
    error: str | None = None     # why the scan stopped early
    header_seen: bool = False


def _str(buf, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ScanError("string runs past its record")
    return bytes(buf[pos + 4:end]).decode(), end


def _map(buf, pos: int) -> tuple[dict, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    out, p = {}, pos + 4
    while p < end:
        key, p = _str(buf, p)
        value, p = _str(buf, p)
        out[key] = value
    return out, end


def _decompress(name: str, data: bytes, size: int) -> bytes:
    if name == "":
        return data
    if name == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if name == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ScanError(f"unsupported chunk compression {name!r}")


class _Collector:
    def __init__(self) -> None:
        self.parts: dict[int, list] = {}

    def add(self, cid: int, seq: int, log: int, pub: int, data: bytes) -> None:
        p = self.parts.setdefault(cid, [[], [], [], []])
        p[0].append(log)
        p[1].append(pub)
        p[2].append(seq)
        p[3].append(data)

    def result(self) -> dict[int, Messages]:
        return {cid: Messages(np.array(p[0], dtype=np.int64), np.array(p[1], dtype=np.int64),
                              np.array(p[2], dtype=np.uint32), p[3])
                for cid, p in self.parts.items()}


def _scan_chunk(records: bytes, out: _Collector) -> None:
    pos, n = 0, len(records)
    unpack_rec, unpack_msg, add = _REC.unpack_from, _MSG.unpack_from, out.add
    while pos < n:
        if pos + 9 > n:
            raise ScanError("chunk ends inside a record header")
        op, length = unpack_rec(records, pos)
        end = pos + 9 + length
        if end > n:
            raise ScanError("a record runs past the end of its chunk")
        if op == OP_MESSAGE:
            if length < _MSG.size:
                raise ScanError("message record too short")
            cid, seq, log, pub = unpack_msg(records, pos + 9)
            add(cid, seq, log, pub, records[pos + _MSG_HEAD:end])
        pos = end


def scan(path: str | Path) -> Scan:
    """Scan ``path``; never raises for malformed content (see ``Scan.error``)."""
    result = Scan()
    out = _Collector()
    with open(path, "rb") as f:
        data = f.read()
    try:
        if data[:8] != MAGIC:
            raise ScanError("not an MCAP file (bad magic)" if data else "empty file")
        pos, n = 8, len(data)
        while True:
            if pos + 9 > n:
                raise ScanError("file ends inside a record header (truncated)")
            op, length = _REC.unpack_from(data, pos)
            body = pos + 9
            end = body + length
            if end > n:
                raise ScanError(f"record at byte {pos} runs past the end of the file (truncated)")
            if op == OP_HEADER:
                result.profile, p = _str(data, body)
                result.library, _ = _str(data, p)
                result.header_seen = True
            elif op == OP_SCHEMA:
                (sid,) = struct.unpack_from("<H", data, body)
                name, p = _str(data, body + 2)
                encoding, p = _str(data, p)
                (size,) = struct.unpack_from("<I", data, p)
                result.schemas[sid] = (name, encoding, bytes(data[p + 4:p + 4 + size]))
            elif op == OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", data, body)
                topic, p = _str(data, body + 4)
                encoding, p = _str(data, p)
                meta, _ = _map(data, p)
                result.channels[cid] = (topic, encoding, sid, meta)
            elif op == OP_MESSAGE:
                cid, seq, log, pub = _MSG.unpack_from(data, body)
                out.add(cid, seq, log, pub, data[body + _MSG.size:end])
            elif op == OP_CHUNK:
                _, _, size, crc = struct.unpack_from("<QQQI", data, body)
                compression, p = _str(data, body + 28)
                (clen,) = struct.unpack_from("<Q", data, p)
                if p + 8 + clen > end:
                    raise ScanError(f"chunk at byte {pos}: records run past the record")
                try:
                    records = _decompress(compression, data[p + 8:p + 8 + clen], size)
                except ScanError:
                    raise
                except Exception as exc:
                    raise ScanError(f"chunk at byte {pos} does not decompress ({exc})") from exc
                if len(records) != size or (crc and zlib.crc32(records) != crc):
                    raise ScanError(f"chunk at byte {pos}: CRC or size mismatch (damaged)")
                _scan_chunk(records, out)
            elif op == OP_METADATA:
                name, p = _str(data, body)
                meta, _ = _map(data, p)
                result.metadata.append((name, meta))
            elif op == OP_ATTACHMENT:
                log, create = struct.unpack_from("<QQ", data, body)
                name, p = _str(data, body + 16)
                media, p = _str(data, p)
                (size,) = struct.unpack_from("<Q", data, p)
                result.attachments.append((name, media, bytes(data[p + 8:p + 8 + size]), log, create))
            elif op == OP_DATA_END:
                result.complete = (n >= 8 + 29 and data[-8:] == MAGIC
                                   and data[n - 8 - 29] == OP_FOOTER)
                if not result.complete:
                    result.error = "no footer after the data section (truncated)"
                break
            elif op == OP_FOOTER:
                result.complete = data[end:end + 8] == MAGIC
                break
            pos = end
    except ScanError as exc:
        result.error = str(exc)
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        result.error = f"malformed record ({exc})"
    result.messages = out.result()
    return result
