"""The one way every node of the package declares its parameters.

With a description, a range (floating-point for a float default,
integer for an int default) and, for a string, the allowed values: a
value outside them is refused at start with a message naming the
parameter. Read-only unless ``live`` (a node that takes changes while it
runs says so, and checks them in its on-set-parameters callback; rclpy
refuses a change of a read-only one, naming it, and checks the ranges of
the others first).
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from mcdea_sim.params import ConfigError


def declare(node: Node, name: str, default, description: str, low=None, high=None,
            choices: tuple[str, ...] | None = None, live: bool = False):
    """Declare a parameter of ``node`` (read-only unless ``live``); returns its value."""
    desc = ParameterDescriptor(description=description + ("" if live else " (set at start-up)"),
                               read_only=not live)
    if low is not None and isinstance(default, float):
        desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high),
                                                        step=0.0)]
    elif low is not None and isinstance(default, int) and not isinstance(default, bool):
        desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    if choices:
        desc.additional_constraints = f"one of: {', '.join(choices)}"
    value = node.declare_parameter(name, default, desc).value
    if choices and value not in choices:
        raise ConfigError(f"parameter {name} = {value!r}: allowed values are {', '.join(choices)}")
    return value
