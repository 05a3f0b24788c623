"""The interface table (:mod:`mcdea_sim.interface`) turned into rclpy objects.

:func:`qos_profile` makes a ``QoSProfile`` of a table :class:`~mcdea_sim.interface.Qos`,
:func:`message_class` the message class of a type name
(``std_msgs/msg/Float64``), and :func:`publisher` / :func:`subscription`
create a node's endpoint for a table :class:`~mcdea_sim.interface.Topic`;
:func:`service` a service of a table :class:`~mcdea_sim.interface.Service`.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mcdea_sim.interface import Qos, Service, Topic

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE,
               "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
_HISTORY = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL,
            "system_default": HistoryPolicy.SYSTEM_DEFAULT}


def qos_profile(qos: Qos) -> QoSProfile:
    """The rclpy profile of a table QoS."""
    return QoSProfile(reliability=_RELIABILITY[qos.reliability],
                      durability=_DURABILITY[qos.durability],
                      history=_HISTORY[qos.history], depth=int(qos.depth))


@functools.cache
def message_class(msgtype: str) -> type:
    """The message (or service) class of ``package/msg/Type`` (``package/srv/Type``)."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def publisher(node: Node, topic: Topic, qos: Qos | None = None, lifecycle: bool = False):
    """A publisher of ``topic`` with its QoS (or ``qos``); with ``lifecycle``
    a managed one of a lifecycle node (it publishes only while active)."""
    create = node.create_lifecycle_publisher if lifecycle else node.create_publisher
    return create(message_class(topic.msgtype), topic.name, qos_profile(qos or topic.qos))


def subscription(node: Node, topic: Topic, callback: Callable, qos: Qos | None = None):
    """A subscription to ``topic`` with its QoS (or ``qos``)."""
    return node.create_subscription(message_class(topic.msgtype), topic.name, callback,
                                    qos_profile(qos or topic.qos))


def take_all(sub, msg_type) -> list[bytes]:
    """Every serialized message waiting in ``sub`` (a raw subscription of a
    node no executor spins: a tap drained in bulk)."""
    messages = []
    try:
        with sub.handle:
            while (taken := sub.handle.take_message(msg_type, True)) is not None:
                messages.append(taken[0])
    except Exception:  # noqa: BLE001 - a destroyed handle at shutdown
        return []
    return messages


def service(node: Node, svc: Service, callback: Callable):
    """The service ``svc`` of ``node``, answered by ``callback(request, response)``."""
    return node.create_service(message_class(svc.srvtype), svc.name, callback)
