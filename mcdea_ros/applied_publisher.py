"""The device node's applied commands on DDS (``applied_command``), for a twin.

A command sink of ``mcdea_sim_node`` (its ``command_sinks``): every command
the node took, as it was applied, one ``std_msgs/Float64MultiArray`` each,
``layout.dim[0].label`` = ``side,stamp_s,volts_received,volts_applied,accepted``
(:data:`mcdea_sim.interface.DEVICE_APPLIED_FIELDS`): the membrane (0 = I),
the ROS time at which the simulator changed the voltage (s, float64: the
time base of the readings' stamps), the volts received and applied, and 1/0.
A twin that reads it knows when the device changed each voltage, which the
command topics cannot tell it (a command carries no stamp, and the device
applies it when its executor gets to it).

Published only while someone subscribes (looked up at most every
:data:`LOOK_EVERY` s: a twin that starts gets the commands from the next
lookup on), so a device nobody twins pays nothing but that lookup.
"""

from __future__ import annotations

import math
import time

from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from mcdea_sim import interface

from . import ros_interface as ri

#: how often the subscriber count is looked up, s (wall)
LOOK_EVERY = 0.5


class AppliedPublisher:
    """``sink(side, sim_time, volts_received, volts_applied, accepted)`` of a
    device node (``publisher``: the node's own, e.g. a lifecycle one; default
    a plain publisher of :data:`mcdea_sim.interface.DEVICE_APPLIED`)."""

    def __init__(self, node, publisher=None) -> None:
        self.node = node
        self.pub = publisher if publisher is not None else ri.publisher(node, interface.DEVICE_APPLIED)
        self.msg = Float64MultiArray()
        fields = interface.DEVICE_APPLIED_FIELDS
        self.msg.layout.dim = [MultiArrayDimension(label=",".join(fields), size=len(fields),
                                                   stride=len(fields))]
        self._listened = False
        self._looked = -math.inf

    def __call__(self, side: int, sim_time: float, received: float, applied, accepted: bool) -> None:
        now = time.monotonic()
        # not at every command: at a 1 kHz stream on both membranes the lookups
        # alone cost the device node's executor readings in time
        if now - self._looked > LOOK_EVERY:
            self._listened = self.pub.get_subscription_count() > 0
            self._looked = now
        origin = self.node.pacer.origin_ns
        if not self._listened or origin is None:
            return
        stamp = (origin + round(sim_time * 1e9)) * 1e-9
        self.msg.data = [float(side), stamp, float(received),
                         math.nan if applied is None else float(applied), 1.0 if accepted else 0.0]
        self.pub.publish(self.msg)
