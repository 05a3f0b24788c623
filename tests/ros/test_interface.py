"""The interface table against ROS itself (no DDS): every topic's type is a
message class of this ROS install, its QoS becomes the rclpy profile the
README promises, and the recorded channels' schemas are the types of the
topics they record (rosbags' type store names them independently)."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from mcdea_ros import ros_interface as ri
from mcdea_sim import interface

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("topic", interface.TOPICS, ids=lambda t: t.name)
def test_every_topic_type_is_a_message_class(topic):
    cls = ri.message_class(topic.msgtype)
    assert cls.__module__.startswith(topic.msgtype.split("/")[0])
    assert cls.__name__ == topic.msgtype.rsplit("/", 1)[1]
    cls()   # constructible


def test_qos_profiles_as_documented():
    # readings: REP 2003, the system default profile, reliable
    readings = ri.qos_profile(interface.READINGS[0].qos)
    system_default = rclpy.qos.qos_profile_system_default
    assert (readings.reliability, readings.durability, readings.history, readings.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, HistoryPolicy.SYSTEM_DEFAULT,
        system_default.depth)
    # the package's own consumers: best effort (sensor data), deep enough for a catch-up burst
    consumers = ri.qos_profile(interface.READING_SUBSCRIPTION_QOS)
    assert (consumers.reliability, consumers.depth) == (ReliabilityPolicy.BEST_EFFORT, 100)
    applied = ri.qos_profile(interface.APPLIED_VOLTAGES[0].qos)
    assert (applied.reliability, applied.durability, applied.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1)
    commands = ri.qos_profile(interface.COMMANDS[1].qos)
    assert (commands.reliability, commands.depth) == (ReliabilityPolicy.RELIABLE, 10)
    # /clock and /diagnostics: what rclpy makes of a bare depth of 10
    default = rclpy.qos.QoSProfile(depth=10)
    for topic in (interface.CLOCK, interface.DIAGNOSTICS):
        assert ri.qos_profile(topic.qos) == default


def test_channels_record_the_topics_types_and_are_found_in_any_namespace():
    rosbags = pytest.importorskip("rosbags.typesys")
    store = rosbags.get_typestore(rosbags.Stores.ROS2_KILTED)
    by_name = {"/" + t.name: t for t in interface.TOPICS}
    for channel in interface.CHANNELS:
        assert channel.schema in store.types
        if channel.role not in ("applied", "change", "state"):
            assert by_name[channel.topic].msgtype == channel.schema
            assert by_name[channel.topic].side_index == channel.side
        assert interface.channel_of("/left" + channel.topic, channel.schema) == channel
        assert interface.channel_of(channel.topic, "std_msgs/msg/String") is None


@pytest.mark.parametrize("svc", interface.SERVICES, ids=lambda s: s.name)
def test_every_service_type_is_a_service_class(svc):
    cls = ri.message_class(svc.srvtype)
    assert cls.__name__ == svc.srvtype.rsplit("/", 1)[1]
    cls.Request(), cls.Response()
