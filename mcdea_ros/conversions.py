"""The one module that converts between ROS messages and core types.

Readings: a :class:`mcdea_sim.simulator.Samples` chunk becomes
``sensor_msgs/Range`` messages through :mod:`mcdea_sim.sensor`
(``range_I = standoff - d_I``, ``range_II = standoff + d_II``; REP 117
-Inf/+Inf/NaN for too close/too far/invalid; ``variance`` the sensor's
noise and quantisation), and back again for
controllers. Times: seconds <-> ``builtin_interfaces/Time``. Commands:
``std_msgs/Float64`` volts -> float; a waveform command -> a labelled
``std_msgs/Float64MultiArray`` (:func:`waveform_msg`).
"""

from __future__ import annotations

import copy
import math

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Range
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from mcdea_sim.recording import cdr
from mcdea_sim.sensor import (
    LaserParams,
    displacement_to_range,
    range_to_displacement,
    reading_variance,
)
from mcdea_sim.simulator import Samples
from mcdea_sim.waveforms import WaveformCommand

#: sample column of the displacement of magnet I and II (see mcdea_sim.codes.SAMPLE_COLUMNS)
DISPLACEMENT_COLUMN = (1, 2)
NS_PER_S = 1_000_000_000


def seconds_to_ns(seconds: float) -> int:
    """Seconds to integer nanoseconds, rounded to the nearest ns."""
    return round(seconds * 1e9)


def set_stamp(stamp: Time, ns: int) -> None:
    """Write integer nanoseconds into a ``builtin_interfaces/Time`` in place."""
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)


def stamp_to_seconds(stamp: Time) -> float:
    """``builtin_interfaces/Time`` to seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_to_ns(stamp: Time) -> int:
    return stamp.sec * NS_PER_S + stamp.nanosec


def range_template(sensor: LaserParams, frame_id: str) -> Range:
    """A ``Range`` message with the constant fields of one laser filled in."""
    msg = Range()
    msg.header.frame_id = frame_id
    msg.radiation_type = Range.INFRARED
    msg.field_of_view = float(sensor.field_of_view)
    msg.min_range = float(sensor.min_range)
    msg.max_range = float(sensor.max_range)
    msg.variance = float(reading_variance(sensor))
    return msg


def sample_readings(samples: Samples, sensor: LaserParams,
                    rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Readings (m, REP 117 values) of laser I and II for every sample row."""
    readings = []
    for side in (0, 1):
        d = samples.data[:, DISPLACEMENT_COLUMN[side]]
        readings.append(displacement_to_range(d, side, sensor, valid=samples.valid, rng=rng))
    return readings[0], readings[1]


class RangeSerializer:
    """CDR bytes of many ``Range`` messages of one laser at once.

    Publishing serialized bytes costs about a quarter of publishing a Python
    message in rclpy, which is what lets free run go far beyond real time.
    The layout comes from :mod:`mcdea_sim.recording.cdr` (checked there
    against an independent CDR implementation); :meth:`self_check` verifies
    at start that this ROS distribution's ``Range`` reads it back (a distro
    whose ``Range`` has no ``variance`` field would fail, and the node then
    publishes Python messages instead).
    """

    def __init__(self, sensor: LaserParams, frame_id: str) -> None:
        self.template = cdr.range_template(frame_id, sensor.field_of_view, sensor.min_range,
                                           sensor.max_range, reading_variance(sensor))
        self.size = self.template.dtype.itemsize
        self.message = range_template(sensor, frame_id)

    def pack(self, stamps_ns: np.ndarray, readings: np.ndarray) -> bytes:
        """Concatenated messages (``self.size`` bytes each) for stamps (ns) and readings (m)."""
        return cdr.range_payloads(self.template, stamps_ns, readings).tobytes()

    def self_check(self) -> bool:
        """Whether rclpy reads the packed bytes as the same message it
        serializes itself (compared as messages: rclpy leaves its padding
        bytes uninitialised, so the bytes may differ there)."""
        stamp, reading = 1_500_000_123, 0.025
        expected = fill_range(copy.deepcopy(self.message), reading, stamp)
        try:
            # through rclpy's own bytes, so both sides carry float32 values
            expected = deserialize_message(serialize_message(expected), Range)
            packed = self.pack(np.array([stamp]), np.array([reading]))
            return len(packed) == self.size and deserialize_message(packed, Range) == expected
        except Exception:  # noqa: BLE001 - any failure means: do not use the fast path
            return False


def fill_range(msg: Range, reading: float, stamp_ns: int) -> Range:
    """Set the reading (m) and stamp (ns) of a template message in place."""
    set_stamp(msg.header.stamp, stamp_ns)
    msg.range = float(reading)
    return msg


def range_msg_to_displacement(msg: Range, side: int, sensor: LaserParams) -> float:
    """Magnet displacement (m) of a reading; NaN when the reading is out of
    range or invalid (REP 117 -Inf/+Inf/NaN)."""
    reading = float(msg.range)
    if not math.isfinite(reading):
        return math.nan
    return float(range_to_displacement(reading, side, sensor))


def ranges_to_displacement(readings: np.ndarray, side: int, sensor: LaserParams) -> np.ndarray:
    """Vectorised :func:`range_msg_to_displacement` on readings (m)."""
    readings = np.asarray(readings, dtype=float)
    d = range_to_displacement(readings, side, sensor)
    return np.where(np.isfinite(readings), d, math.nan)


def volts_from_command(msg) -> float:
    """Volts of a ``std_msgs/Float64`` command."""
    return float(msg.data)


def labelled_array(labels, values) -> Float64MultiArray:
    """A ``Float64MultiArray`` whose ``layout.dim[0].label`` names its values, comma-separated."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=",".join(labels), size=len(values),
                                          stride=len(values))]
    msg.data = [float(v) for v in values]
    return msg


def waveform_msg(command: WaveformCommand, start: float | None = None) -> Float64MultiArray:
    """The message of a waveform command (its set fields), starting at
    ``start`` (s of simulation time) when given."""
    labels, values = command.fields()
    if start is not None:
        labels, values = (*[n for n in labels if n != "start"], "start"), (
            *[v for n, v in zip(labels, values, strict=True) if n != "start"], float(start))
    return labelled_array(labels, values)
