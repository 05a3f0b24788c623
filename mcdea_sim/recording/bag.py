"""Bag layout: where the MCAP file goes, rosbag2 ``metadata.yaml``.

A recording path is either

* ``NAME.mcap``: one bare MCAP file (ROS 2 profile); rosbag2 reads single
  MCAP files since Iron (``ros2 bag info NAME.mcap``), rosbags and Foxglove
  open it directly;
* anything else: a rosbag2 bag directory ``NAME/`` holding ``NAME_0.mcap``
  and ``metadata.yaml`` (format version 9, as Jazzy/Kilted write it). This
  is what ``ros2 bag record`` produces and what every rosbag2 version
  accepts, so it is the safest choice for ``ros2 bag info/play``.

``metadata.yaml`` needs the final message counts, so it is written when the
recording is closed (and by :func:`mcdea_sim.recording.recover.recover`
after a crash).
"""

from __future__ import annotations

import zlib
from pathlib import Path

import yaml

from ..params import ConfigError

BAG_VERSION = 9
ROS_DISTRO = "kilted"


class RecordingError(ConfigError):
    """A recording cannot be written, read or replayed (the message says why)."""


def layout(path: str | Path) -> tuple[Path, Path | None]:
    """``(mcap_file, bag_directory or None)`` of a recording path to write."""
    path = Path(path)
    if path.suffix == ".mcap":
        return path, None
    return path / f"{path.name}_0.mcap", path


def find_mcap(path: str | Path) -> tuple[Path, Path | None]:
    """``(mcap_file, bag_directory or None)`` of an existing recording."""
    path = Path(path)
    if path.is_dir():
        meta = path / "metadata.yaml"
        if meta.is_file():
            try:
                info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
                files = [path / str(f) for f in info["relative_file_paths"]]
            except (yaml.YAMLError, KeyError, TypeError, OSError, UnicodeDecodeError,
                    ValueError) as exc:
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise RecordingError(f"{meta}: not a rosbag2 metadata file ({first})") from exc
            if len(files) != 1:
                raise RecordingError(f"{meta}: {len(files)} storage files; only single-file bags "
                                     "are supported")
            return files[0], path
        found = sorted(path.glob("*.mcap"))
        if len(found) != 1:
            raise RecordingError(f"{path}: a bag directory needs metadata.yaml or exactly one "
                                 f".mcap file, found {len(found)}")
        return found[0], path
    if not path.exists():
        raise RecordingError(f"{path}: no such recording (no such file or bag directory)")
    return path, None


def bag_metadata(mcap_name: str, topics: list[dict], start_ns: int, end_ns: int,
                 message_count: int, custom: dict[str, str] | None = None) -> dict:
    """rosbag2 ``metadata.yaml`` content (version 9). ``topics``: dicts with
    name, type, qos (:class:`mcdea_sim.interface.Qos`), type_hash, count."""
    duration = max(0, end_ns - start_ns) if message_count else 0
    entries = [{"topic_metadata": {"name": t["name"], "type": t["type"],
                                   "serialization_format": "cdr",
                                   "offered_qos_profiles": [t["qos"].as_profile()],
                                   "type_description_hash": t["type_hash"]},
                "message_count": int(t["count"])} for t in topics]
    return {"rosbag2_bagfile_information": {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(start_ns if message_count else 0)},
        "message_count": int(message_count),
        "topics_with_message_count": entries,
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [mcap_name],
        "files": [{"path": mcap_name,
                   "starting_time": {"nanoseconds_since_epoch": int(start_ns if message_count else 0)},
                   "duration": {"nanoseconds": int(duration)},
                   "message_count": int(message_count)}],
        "custom_data": dict(custom or {}),
        "ros_distro": ROS_DISTRO,
    }}


#: the key of a Metadata record map holding the CRC-32 of its other entries
CRC_KEY = "metadata_crc32"


def metadata_crc(entries: dict[str, str]) -> str:
    """CRC-32 (hex) of a Metadata record map without its :data:`CRC_KEY`
    entry (MCAP Metadata records carry no CRC of their own)."""
    crc = 0
    for key in sorted(entries):
        if key != CRC_KEY:
            crc = zlib.crc32(key.encode() + b"\0" + entries[key].encode() + b"\0", crc)
    return f"{crc:08x}"


def dump_metadata(meta: dict) -> str:
    return yaml.safe_dump(meta, sort_keys=False)
