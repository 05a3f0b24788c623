"""The shipped URDF (urdf/mcdea.urdf), read by the ROS URDF parser
(urdf_parser_py, from urdfdom-py), against the sensor model of the node's
default scene: each laser's beam (+x of its frame, as sensor_msgs/Range
defines it) passes through its magnet, and the distance along the beam from
the laser to the magnet at a displacement d is the reading
mcdea_sim.sensor.displacement_to_range gives for d."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mcdea_sim import interface, scenes
from mcdea_sim.sensor import (
    displacement_to_range,
    laser_height,
    magnet_height,
    range_to_displacement,
)

urdf = pytest.importorskip("urdf_parser_py.urdf")

URDF_PATH = Path(__file__).resolve().parents[1] / "urdf" / "mcdea.urdf"
SCENE = scenes.load("paper_case_a")   # the node's default scene


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


@pytest.fixture(scope="module")
def robot():
    return urdf.URDF.from_xml_string(URDF_PATH.read_text())


def joint_to(robot, child: str):
    (joint,) = [j for j in robot.joints if j.child == child]
    return joint


def test_frames_are_the_nodes(robot):
    names = {link.name for link in robot.links}
    assert {interface.DEVICE_FRAME, *interface.FRAME_IDS, "magnet_I", "magnet_II"} <= names
    assert robot.get_root() == interface.DEVICE_FRAME
    for frame in interface.FRAME_IDS:
        assert joint_to(robot, frame).type == "fixed"
        assert joint_to(robot, frame).parent == interface.DEVICE_FRAME


@pytest.mark.parametrize("side", [0, 1], ids=interface.SIDES)
def test_each_beam_reads_its_magnet_as_the_sensor_model_does(robot, side):
    name = interface.SIDES[side]
    sensor, gap = SCENE.sensor, SCENE.device.gap
    laser = joint_to(robot, f"laser_{name}")
    magnet = joint_to(robot, f"magnet_{name}")
    assert magnet.type == "prismatic" and magnet.parent == interface.DEVICE_FRAME
    axis = np.array(magnet.axis, dtype=float)
    np.testing.assert_allclose(axis, [0, 0, 1])          # d positive up, in the device frame
    laser_at = np.array(laser.origin.xyz, dtype=float)
    beam = rpy_matrix(laser.origin.rpy) @ np.array([1.0, 0.0, 0.0])
    magnet_flat = np.array(magnet.origin.xyz, dtype=float)
    assert magnet_flat[2] == pytest.approx(magnet_height(side, gap), abs=1e-9)
    assert laser_at[2] == pytest.approx(laser_height(side, sensor, gap), abs=1e-9)
    for d in np.linspace(-0.009, 0.009, 7):
        to_magnet = magnet_flat + axis * d - laser_at
        along = float(to_magnet @ beam)
        across = np.linalg.norm(to_magnet - along * beam)
        assert across < 1e-12, "the beam passes through the magnet"
        assert along == pytest.approx(float(displacement_to_range(d, side, sensor)), abs=1e-9)
    # the joint's limits are the measurable range: the displacements of min and max range
    ends = sorted(float(range_to_displacement(r, side, sensor))
                  for r in (sensor.min_range, sensor.max_range))
    assert [magnet.limit.lower, magnet.limit.upper] == pytest.approx(ends, abs=1e-9)
