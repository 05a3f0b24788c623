"""Recording and replay: rosbag2-compatible MCAP bags of a simulation (no ROS needed).

The channels a recording holds are named in :mod:`mcdea_sim.interface`
(``CHANNELS``).

* :class:`Recorder` (``recorder.py``): a sink for every sample and every
  voltage command, written by a background thread to a ROS 2 MCAP file or
  bag directory (``bag.py``), with our own fast MCAP writer
  (``mcap_writer.py``) and CDR packers (``cdr.py``).
* :func:`read` (``reader.py``, streaming scan in ``mcap_scan.py``): what a
  recording holds, its readings a chunk at a time, one clear error for a
  damaged, truncated or foreign file;
* :func:`recover` (``recover.py``): every intact record of any MCAP
  writer's damaged or truncated file, in log-time order, into a new one.
* :func:`record_run`, :func:`resimulate`, :func:`compare` (``replay.py``):
  offline recording and bit-identical lockstep replay.
"""

from ..interface import (
    APPLIED_FIELDS,
    APPLIED_TOPIC,
    COMMAND_TOPICS,
    FRAME_IDS,
    READING_TOPICS,
    AppliedField,
    Qos,
)
from .bag import RecordingError
from .reader import Recording, read
from .recorder import Recorder
from .recover import recover
from .replay import Comparison, command_schedule, compare, record_run, resimulate

__all__ = [
    "APPLIED_FIELDS",
    "APPLIED_TOPIC",
    "COMMAND_TOPICS",
    "FRAME_IDS",
    "READING_TOPICS",
    "AppliedField",
    "Comparison",
    "Qos",
    "Recorder",
    "Recording",
    "RecordingError",
    "command_schedule",
    "compare",
    "read",
    "record_run",
    "recover",
    "resimulate",
]
