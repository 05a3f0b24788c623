"""ROS 2 message types of a recording: definitions, type hashes and CDR packers.

Pure Python (no ROS). The definitions are the full concatenated ``ros2msg``
texts (the message, then every nested type after a line of 80 ``=``) that
rosbag2 stores as MCAP schemas; ``sensor_msgs/msg/Range`` is the Jazzy/Kilted
definition (with ``variance``). The tests check texts, hashes and bytes
against the independent ``rosbags`` type store.

CDR (little endian): a 4-byte encapsulation header ``00 01 00 00``, then
the fields, each aligned to its size *relative to the byte after the
header*; a string is a uint32 length (counting the NUL), the bytes, a NUL.
Range readings are packed in bulk with a numpy structured dtype (one fixed
layout per frame id), commands one at a time with :mod:`struct`.
"""

from __future__ import annotations

import struct

import numpy as np

from ..interface import FLOAT64, FLOAT64_MULTI_ARRAY, RANGE

SEPARATOR = "=" * 80


_TIME_DEF = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER_DEF = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"

#: full concatenated message definitions (schema data, encoding ``ros2msg``)
DEFINITIONS: dict[str, str] = {
    FLOAT64: "float64 data\n",
    RANGE: ("uint8 ULTRASOUND=0\nuint8 INFRARED=1\nstd_msgs/Header header\nuint8 radiation_type\n"
            "float32 field_of_view\nfloat32 min_range\nfloat32 max_range\nfloat32 range\n"
            "float32 variance\n"
            f"{SEPARATOR}\n{_HEADER_DEF}{SEPARATOR}\n{_TIME_DEF}"),
    FLOAT64_MULTI_ARRAY: ("std_msgs/MultiArrayLayout layout\nfloat64[] data\n"
                          f"{SEPARATOR}\nMSG: std_msgs/MultiArrayLayout\n"
                          "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n"
                          f"{SEPARATOR}\nMSG: std_msgs/MultiArrayDimension\n"
                          "string label\nuint32 size\nuint32 stride\n"),
}

#: REP 2011 type description hashes (``topic_type_hash`` / ``type_description_hash``)
TYPE_HASHES: dict[str, str] = {
    FLOAT64: "RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a",
    RANGE: "RIHS01_b42b62562e93cbfe9d42b82fe5994dfa3d63d7d5c90a317981703f7388adff3a",
    FLOAT64_MULTI_ARRAY: "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f",
}

ENCAPSULATION = b"\x00\x01\x00\x00"   # CDR, little endian
RANGE_INFRARED = 1                    # sensor_msgs/Range.INFRARED (a laser)
NS_PER_S = 1_000_000_000

_FLOAT64 = struct.Struct("<4sd")      # the float64 sits at offset 0 after the header: no padding


def pack_float64(value: float) -> bytes:
    """CDR bytes of a ``std_msgs/msg/Float64`` holding ``value``."""
    return _FLOAT64.pack(ENCAPSULATION, value)


def unpack_float64(data: bytes) -> float:
    return _FLOAT64.unpack_from(data)[1]


def _cdr_string(text: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at ``offset`` (already 4-aligned) and the offset after it."""
    raw = text.encode() + b"\x00"
    return struct.pack("<I", len(raw)) + raw, offset + 4 + len(raw)


class MultiArrayPacker:
    """``std_msgs/msg/Float64MultiArray`` with one labelled dimension of fixed size.

    The layout (label, size, stride) is constant, so its bytes are computed
    once; only the float64 values change.
    """

    def __init__(self, label: str, size: int) -> None:
        body, off = b"", 0
        body += struct.pack("<I", 1)                  # dim: a sequence of one dimension
        off += 4
        text, off = _cdr_string(label, off)
        body += text
        pad = (-off) % 4
        body += b"\x00" * pad + struct.pack("<III", size, size, 0)   # size, stride, data_offset
        off += pad + 12
        body += struct.pack("<I", size)              # data: sequence length
        off += 4
        pad = (-off) % 8                              # float64 elements are 8-aligned
        body += b"\x00" * pad
        self.prefix = ENCAPSULATION + body
        self.size = size
        self._values = struct.Struct(f"<{size}d")

    def pack(self, values) -> bytes:
        return self.prefix + self._values.pack(*values)

    def unpack(self, data: bytes) -> tuple[float, ...]:
        if len(data) != len(self.prefix) + 8 * self.size or not data.startswith(self.prefix):
            raise ValueError("not a Float64MultiArray with the expected layout")
        return self._values.unpack_from(data, len(self.prefix))


def unpack_labelled(data: bytes) -> tuple[str, tuple[float, ...]]:
    """Label and values of a ``std_msgs/msg/Float64MultiArray`` with one
    dimension (as :class:`MultiArrayPacker` writes it, or any CDR writer)."""
    if data[:4] != ENCAPSULATION:
        raise ValueError("not little-endian CDR")
    (dims,) = struct.unpack_from("<I", data, 4)
    if dims != 1:
        raise ValueError(f"{dims} dimensions; expected 1")
    (n,) = struct.unpack_from("<I", data, 8)
    if n < 1 or 12 + n > len(data):
        raise ValueError("label length past the end")
    label = data[12:12 + n - 1].decode()
    off = 12 + n
    off += (-(off - 4)) % 4
    off += 12                                        # size, stride, data_offset
    (count,) = struct.unpack_from("<I", data, off)
    off += 4
    off += (-(off - 4)) % 8
    if off + 8 * count != len(data):
        raise ValueError("data length does not match the message size")
    return label, struct.unpack_from(f"<{count}d", data, off)


def range_payload_dtype(frame_id: str) -> np.dtype:
    """Packed numpy dtype of the CDR bytes of a ``sensor_msgs/msg/Range``
    (Jazzy/Kilted, with ``variance``) whose header has ``frame_id``."""
    fid = len(frame_id.encode()) + 1
    after_uint8 = 12 + fid + 1                       # sec, nanosec, strlen, chars, radiation_type
    pad = (-after_uint8) % 4
    fields = [("encapsulation", "V4"), ("sec", "<i4"), ("nanosec", "<u4"), ("frame_len", "<u4"),
              ("frame_id", f"S{fid}"), ("radiation_type", "u1")]
    if pad:
        fields.append(("pad", f"V{pad}"))
    fields += [(name, "<f4") for name in ("field_of_view", "min_range", "max_range", "range",
                                          "variance")]
    return np.dtype(fields)


def range_template(frame_id: str, field_of_view: float, min_range: float, max_range: float,
                   variance: float = 0.0) -> np.ndarray:
    """One Range payload (a 1-element structured array) with the constant fields set."""
    row = np.zeros(1, dtype=range_payload_dtype(frame_id))
    row["encapsulation"] = np.frombuffer(ENCAPSULATION, dtype="V4")[0]
    row["frame_len"] = len(frame_id.encode()) + 1
    row["frame_id"] = frame_id.encode()
    row["radiation_type"] = RANGE_INFRARED
    row["field_of_view"] = field_of_view
    row["min_range"] = min_range
    row["max_range"] = max_range
    row["variance"] = variance
    return row


def range_payloads(template: np.ndarray, stamps_ns: np.ndarray, readings: np.ndarray) -> np.ndarray:
    """Range payloads of a :func:`range_template`, one per stamp (ns) and
    reading (m), as a structured array (``.tobytes()``: the messages back to back)."""
    rows = np.repeat(template, len(readings))
    rows["sec"], rows["nanosec"] = np.divmod(np.asarray(stamps_ns, dtype=np.int64), NS_PER_S)
    rows["range"] = readings
    return rows


def unpack_range(data: bytes) -> tuple[int, str, float]:
    """Stamp (ns), frame id and range (m, float32 widened) of a Range message."""
    sec, nanosec, n = struct.unpack_from("<iII", data, 4)
    frame_id = data[16:16 + n - 1].decode()
    off = 16 + n + 1
    off += (-(off - 4)) % 4
    (reading,) = struct.unpack_from("<f", data, off + 12)
    return sec * NS_PER_S + nanosec, frame_id, reading


def unpack_joint_state(data: bytes) -> tuple[int, str, tuple[float, ...]]:
    """Stamp (ns), frame id and positions of a ``sensor_msgs/JointState``
    message (its names, velocities and efforts are skipped): the device's
    applied states, taken in bulk without rclpy's deserialisation."""
    def align(off: int, n: int) -> int:
        return off + (-(off - 4)) % n
    sec, nanosec, n = struct.unpack_from("<iII", data, 4)
    frame_id = data[16:16 + n - 1].decode()
    off = align(16 + n, 4)
    (names,) = struct.unpack_from("<I", data, off)
    off += 4
    for _ in range(names):
        off = align(off, 4)
        (length,) = struct.unpack_from("<I", data, off)
        off += 4 + length
    off = align(off, 4)
    (count,) = struct.unpack_from("<I", data, off)
    off = align(off + 4, 8)
    position = struct.unpack_from(f"<{count}d", data, off)
    return sec * NS_PER_S + nanosec, frame_id, position


def seconds_to_ns(seconds) -> np.ndarray | int:
    """Sim seconds to integer nanoseconds, rounded to the nearest ns (as the node stamps)."""
    if np.ndim(seconds):
        return np.rint(np.asarray(seconds, dtype=float) * 1e9).astype(np.int64)
    return round(float(seconds) * 1e9)
