"""The interface table (:mod:`mcdea_sim.interface`) turned into rclpy objects.

:func:`qos_profile` makes a ``QoSProfile`` of a table :class:`~mcdea_sim.interface.Qos`,
:func:`message_class` the message class of a type name
(``std_msgs/msg/Float64``), and :func:`publisher` / :func:`subscription`
create a node's endpoint for a table :class:`~mcdea_sim.interface.Topic`.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mcdea_sim.interface import Qos, Topic

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE,
               "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
_HISTORY = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}


def qos_profile(qos: Qos) -> QoSProfile:
    """The rclpy profile of a table QoS."""
    return QoSProfile(reliability=_RELIABILITY[qos.reliability],
                      durability=_DURABILITY[qos.durability],
                      history=_HISTORY[qos.history], depth=int(qos.depth))


@functools.cache
def message_class(msgtype: str) -> type:
    """The message class of ``package/msg/Type``."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def publisher(node: Node, topic: Topic, qos: Qos | None = None):
    """A publisher of ``topic`` with its QoS (or ``qos``)."""
    return node.create_publisher(message_class(topic.msgtype), topic.name,
                                 qos_profile(qos or topic.qos))


def subscription(node: Node, topic: Topic, callback: Callable, qos: Qos | None = None):
    """A subscription to ``topic`` with its QoS (or ``qos``)."""
    return node.create_subscription(message_class(topic.msgtype), topic.name, callback,
                                    qos_profile(qos or topic.qos))
