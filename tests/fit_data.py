"""Synthetic measurements for the fit tests: our simulator with known
parameters, driven by voltage commands, read by a noisy quantised laser,
and written as ROS 2 MCAP bags by the ``mcap`` library's ROS 2 writer
(``mcap_ros2.writer``: a recorder that knows nothing of ours)."""

from __future__ import annotations

import numpy as np

from mcdea_sim import scenes
from mcdea_sim.sensor import displacement_to_range
from mcdea_sim.simulator import Samples

#: step commands (s, side, V): both modes ring and decay after each step
STEP_COMMANDS = ((0.02, 0, 2000.0), (0.25, 1, 1500.0), (0.45, 0, 600.0), (0.65, 1, 0.0),
                 (0.80, 0, 1800.0))

RANGE_DEF = """std_msgs/Header header
uint8 ULTRASOUND=0
uint8 INFRARED=1
uint8 radiation_type
float32 field_of_view
float32 min_range
float32 max_range
float32 range
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
FLOAT64_DEF = "float64 data\n"


def commanded_scene(name: str = "paper_case_a", overrides: dict | None = None):
    """The scene with 0 V drive (the commands drive it)."""
    data = dict(scenes.load(name, overrides or {}).source)
    data["drive"] = {"I": {"kind": "constant", "value": 0.0},
                     "II": {"kind": "constant", "value": 0.0}}
    return scenes.from_mapping(data)


def simulate(overrides: dict, commands=STEP_COMMANDS, duration: float = 1.0,
             period: float = 1e-3, scene: str = "paper_case_a") -> Samples:
    sim = commanded_scene(scene, overrides).simulator(period)
    parts = []
    for at, side, volts in sorted(commands):
        parts.append(sim.set_command(side, volts, at_time=at))
    parts.append(sim.advance(duration, exact=True))
    return Samples.concat(parts)


def laser(samples: Samples, noise_std: float, resolution: float, seed: int = 1):
    """Readings of both lasers (m) with noise and quantisation."""
    scene = scenes.load("paper_case_a", {"sensor.noise_std": noise_std,
                                         "sensor.resolution": resolution})
    rng = np.random.default_rng(seed)
    return [displacement_to_range(samples.data[:, 1 + side], side, scene.sensor,
                                  samples.valid, rng) for side in (0, 1)]


def write_foreign_bag(path, times, readings, commands, origin_ns: int = 1_700_000_000_000_000_000,
                      log_delay_ns: int = 0, namespace: str = "") -> None:
    """A bare ROS 2 MCAP file from ``mcap_ros2.writer.Writer``: the two laser
    topics (stamped with ``origin + t``, logged ``log_delay_ns`` later) and the
    two command topics (logged at ``origin + t``), nothing else."""
    from mcap_ros2.writer import Writer
    with open(path, "wb") as f:
        writer = Writer(f)
        range_schema = writer.register_msgdef("sensor_msgs/msg/Range", RANGE_DEF)
        float_schema = writer.register_msgdef("std_msgs/msg/Float64", FLOAT64_DEF)
        events = []
        for side, name in enumerate(("I", "II")):
            for t, value in zip(times[side], readings[side]):
                events.append((round(t * 1e9) + origin_ns, 0, side, float(value)))
        for at, side, volts in commands:
            events.append((round(at * 1e9) + origin_ns, 1, side, float(volts)))
        events.sort()
        for stamp, kind, side, value in events:
            name = ("I", "II")[side]
            if kind == 0:
                msg = {"header": {"stamp": {"sec": stamp // 1_000_000_000,
                                            "nanosec": stamp % 1_000_000_000},
                                  "frame_id": f"laser_{name}"},
                       "radiation_type": 1, "field_of_view": 0.001, "min_range": 0.02,
                       "max_range": 0.04, "range": value}
                writer.write_message(f"{namespace}/laser_{name}/range", range_schema, msg,
                                     log_time=stamp + log_delay_ns, publish_time=stamp)
            else:
                writer.write_message(f"{namespace}/membrane_{name}/voltage", float_schema,
                                     {"data": value}, log_time=stamp, publish_time=stamp)
        writer.finish()
