"""Recording and replay: rosbag2-compatible MCAP bags of a simulation (no ROS needed).

* :class:`Recorder` (``recorder.py``): a sink for every sample and every
  voltage command, written by a background thread to a ROS 2 MCAP file or
  bag directory (``bag.py``), with our own fast MCAP writer
  (``mcap_writer.py``) and CDR packers (``cdr.py``).
* :func:`read`, :func:`recover` (``reader.py``): decode a recording, clear
  errors for corrupt or truncated files, rebuild a truncated file.
* :func:`record_run`, :func:`resimulate`, :func:`compare` (``replay.py``):
  offline recording and bit-identical lockstep replay.
"""

from .bag import Qos, RecordingError
from .reader import Recording, read
from .recorder import (
                       APPLIED_FIELDS,
                       APPLIED_TOPIC,
                       COMMAND_TOPICS,
                       FRAME_IDS,
                       READING_TOPICS,
                       Recorder,
)
from .recover import recover
from .replay import Comparison, command_schedule, compare, record_run, resimulate

__all__ = [
                       "APPLIED_FIELDS",
                       "APPLIED_TOPIC",
                       "COMMAND_TOPICS",
                       "FRAME_IDS",
                       "READING_TOPICS",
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
