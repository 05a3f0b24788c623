"""The one way every node of the package declares its parameters.

With a description, a range (floating-point for a float default,
integer for an int default) and, for a string, the allowed values: a
value outside them is refused at start with a message naming the
parameter. Read-only unless ``live`` (a node that takes changes while it
runs says so, and checks them in its on-set-parameters callback; rclpy
refuses a change of a read-only one, naming it, and checks the ranges of
the others first).

A float parameter takes an integer too: ``real_time_factor:=2`` (as
``ros2 launch`` and ``-p`` pass a number written without a point) and
``ros2 param set NODE real_time_factor 2`` arrive as INTEGER, which rclpy
refuses for a parameter declared DOUBLE (a type error that stopped the
node at start). The override is read as the float it means before the
parameter is declared, and a later integer set of it (a pre-set callback,
which rclpy runs before its type check) likewise; the type stays DOUBLE
and the range is checked on the float.
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from mcdea_sim.params import ConfigError

#: the attribute of a node holding the names of its float parameters
_FLOATS = "_mcdea_float_parameters"


def _as_float(parameter: Parameter) -> Parameter:
    if parameter.type_ == Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    return parameter


def _float_parameter(node: Node, name: str) -> None:
    """Let ``name`` (declared DOUBLE) take an integer, at start and when set."""
    overrides = getattr(node, "_parameter_overrides", None)   # rclpy's: the --ros-args values
    if isinstance(overrides, dict) and name in overrides:
        overrides[name] = _as_float(overrides[name])
    floats = getattr(node, _FLOATS, None)
    if floats is None:
        floats = set()
        setattr(node, _FLOATS, floats)
        node.add_pre_set_parameters_callback(
            lambda parameters: [_as_float(p) if p.name in floats else p for p in parameters])
    floats.add(name)


def declare(node: Node, name: str, default, description: str, low=None, high=None,
            choices: tuple[str, ...] | None = None, live: bool = False):
    """Declare a parameter of ``node`` (read-only unless ``live``); returns
    its value. A float parameter takes an integer as its float."""
    desc = ParameterDescriptor(description=description + ("" if live else " (set at start-up)"),
                               read_only=not live)
    if isinstance(default, float):
        _float_parameter(node, name)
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
