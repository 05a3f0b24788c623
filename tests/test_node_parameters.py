"""The parameters of the nodes (``mcdea_ros.parameters.declare``) take what
``ros2 launch``, ``-p`` and ``ros2 param set`` produce: an integer where a
float is declared (``real_time_factor:=2`` stopped the device node at start
with a type error)."""

from __future__ import annotations

import os

import pytest

rclpy = pytest.importorskip("rclpy")

pytestmark = pytest.mark.ros


@pytest.fixture
def context():
    ctx = rclpy.Context()
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _node(context, args, cls=None):
    rclpy.init(args=args, context=context, domain_id=150 + os.getpid() % 50)
    if cls is None:
        from rclpy.node import Node
        return Node("declare_test", context=context)
    return cls(context=context)


def test_an_integer_override_of_a_float_parameter_is_that_float(context):
    from mcdea_ros.parameters import declare
    node = _node(context, ["--ros-args", "-p", "rate:=2", "-p", "gain:=3"])
    try:
        assert declare(node, "rate", 0.0, "a rate", 0.0, 100.0) == 2.0
        assert node.get_parameter("rate").type_ == rclpy.Parameter.Type.DOUBLE
        gain = declare(node, "gain", 1.5, "a gain", 0.0, 10.0, live=True)
        assert gain == 3.0 and isinstance(gain, float)
        result = node.set_parameters([rclpy.Parameter("gain", value=4)])[0]   # ros2 param set
        assert result.successful, result.reason
        assert node.get_parameter("gain").value == 4.0
        assert node.get_parameter("gain").type_ == rclpy.Parameter.Type.DOUBLE
        out = node.set_parameters([rclpy.Parameter("gain", value=11)])[0]     # range on the float
        assert not out.successful
        assert declare(node, "count", 3, "a count", 0, 10) == 3               # ints stay ints
    finally:
        node.destroy_node()


def test_an_integer_out_of_range_is_still_refused(context):
    from rclpy.exceptions import InvalidParameterValueException

    from mcdea_ros.parameters import declare
    node = _node(context, ["--ros-args", "-p", "rate:=200"])
    try:
        with pytest.raises(InvalidParameterValueException):
            declare(node, "rate", 0.0, "a rate", 0.0, 100.0)
    finally:
        node.destroy_node()


def test_the_device_node_takes_real_time_factor_written_as_an_integer(context):
    """``ros2 launch ... real_time_factor:=2``: the managed device node
    declares its parameters without compiling anything."""
    from mcdea_ros.lifecycle_node import ManagedSimNode
    node = _node(context, ["--ros-args", "-p", "real_time_factor:=2", "-p", "clock_mode:=free_run"],
                 ManagedSimNode)
    try:
        assert node.get_parameter("real_time_factor").value == 2.0
    finally:
        node.destroy_node()


# ---- scene overrides: one syntax in every node (a string array; the ';' string an alias) ----
GAP_AND_ETA = ["device.gap=1.3e-3", "effects.viscosity.eta=400"]


@pytest.mark.parametrize("value", ["[device.gap=1.3e-3, effects.viscosity.eta=400]",
                                   "device.gap=1.3e-3; effects.viscosity.eta=400"],
                         ids=["array", "joined"])
def test_a_string_array_parameter_takes_its_joined_string_alias(context, value):
    from mcdea_ros.parameters import declare
    node = _node(context, ["--ros-args", "-p", f"set:={value}"])
    try:
        assert declare(node, "set", [""], "overrides", live=True) == GAP_AND_ETA
        assert node.get_parameter("set").type_ == rclpy.Parameter.Type.STRING_ARRAY
        result = node.set_parameters([rclpy.Parameter("set", value="device.gap=1.2e-3")])[0]
        assert result.successful, result.reason                               # ros2 param set
        assert node.get_parameter("set").value == ["device.gap=1.2e-3"]
        assert node.set_parameters([rclpy.Parameter("set", value="")])[0].successful
        assert node.get_parameter("set").value == [""]                        # no override
    finally:
        node.destroy_node()


@pytest.mark.parametrize("value", ["[device.gap=1.3e-3, effects.viscosity.eta=400]",
                                   "device.gap=1.3e-3;effects.viscosity.eta=400"],
                         ids=["array", "joined"])
def test_the_device_node_takes_set_as_an_array_or_a_joined_string(context, value):
    """The device and twin took ``set`` as a ';'-joined string, the drive
    node ``overrides`` as an array: every node takes ``set`` as an array
    now (as ``ros2 launch`` passes a list), the string as its alias."""
    from mcdea_ros.lifecycle_node import ManagedSimNode
    from mcdea_ros.sim_node import load_scene
    node = _node(context, ["--ros-args", "-p", f"set:={value}"], ManagedSimNode)
    try:
        p = node.current_parameters()
        assert p["set"] == GAP_AND_ETA
        scene = load_scene(p)
        assert scene.device.gap == 1.3e-3
        assert next(e.params for e in scene.effects if e.name == "viscosity").eta == 400.0
    finally:
        node.destroy_node()


@pytest.mark.parametrize("args, deprecated", [
    (["-p", "set:=[drive.I.freq=40.0]"], False),
    (["-p", "set:=drive.I.freq=40.0"], False),
    (["-p", "overrides:=[drive.I.freq=40.0]"], True),
], ids=["set", "set-joined", "overrides"])
def test_the_drive_node_takes_set_and_overrides_as_its_deprecated_alias(context, capfd, args,
                                                                         deprecated):
    from mcdea_ros.drive_node import DriveNode
    node = _node(context, ["--ros-args", *args], DriveNode)
    try:
        assert node.signals[0].freq == 40.0, node.signals[0]
    finally:
        node.destroy_node()
    warned = "parameter overrides is deprecated: use set" in capfd.readouterr().err
    assert warned == deprecated


def test_the_drive_node_refuses_set_and_overrides_together(context):
    from mcdea_ros.drive_node import DriveNode
    from mcdea_sim.params import ConfigError
    with pytest.raises(ConfigError, match="overrides is a deprecated alias of set"):
        _node(context, ["--ros-args", "-p", "set:=[drive.I.freq=40.0]",
                        "-p", "overrides:=[drive.I.freq=50.0]"], DriveNode)
