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

A string-array parameter (a list default, as ``set``: scene overrides
``KEY=VALUE``, one an item) takes a string too, as its ``;``-joined
alias: ``set:="device.gap=1.3e-3;effects.viscosity.eta=400"`` (and ``ros2
param set NODE set "..."``) is read as the array of its items, the same
way; ``set:=[device.gap=1.3e-3, effects.viscosity.eta=400]`` is the array
itself, as ``ros2 launch`` passes a list. Empty items are no overrides
(``[""]`` is the default: ROS cannot declare an empty array's type).
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from mcdea_sim.params import ConfigError

#: the attribute of a node holding its parameters' conversions (name -> function)
_CONVERSIONS = "_mcdea_parameter_conversions"


def _as_float(parameter: Parameter) -> Parameter:
    if parameter.type_ == Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    return parameter


def _as_string_array(parameter: Parameter) -> Parameter:
    if parameter.type_ == Parameter.Type.STRING:
        return Parameter(parameter.name, Parameter.Type.STRING_ARRAY,
                         split_items(parameter.value) or [""])
    return parameter


def split_items(text: str) -> list[str]:
    """The items of a ``;``-joined string, stripped, empty ones dropped."""
    return [item.strip() for item in text.split(";") if item.strip()]


def items(value) -> list[str]:
    """The items of a string-array parameter's value (or of its ``;``-joined
    alias), stripped, empty ones dropped."""
    if isinstance(value, str):
        return split_items(value)
    return [item.strip() for item in value if item.strip()]


def _converted_parameter(node: Node, name: str, convert) -> None:
    """Let ``name`` take another type as ``convert`` reads it, at start and when set."""
    overrides = getattr(node, "_parameter_overrides", None)   # rclpy's: the --ros-args values
    if isinstance(overrides, dict) and name in overrides:
        overrides[name] = convert(overrides[name])
    conversions = getattr(node, _CONVERSIONS, None)
    if conversions is None:
        conversions = {}
        setattr(node, _CONVERSIONS, conversions)
        node.add_pre_set_parameters_callback(
            lambda parameters: [conversions[p.name](p) if p.name in conversions else p
                                for p in parameters])
    conversions[name] = convert


def declare(node: Node, name: str, default, description: str, low=None, high=None,
            choices: tuple[str, ...] | None = None, live: bool = False):
    """Declare a parameter of ``node`` (read-only unless ``live``); returns
    its value. A float parameter takes an integer as its float."""
    desc = ParameterDescriptor(description=description + ("" if live else " (set at start-up)"),
                               read_only=not live)
    if isinstance(default, float):
        _converted_parameter(node, name, _as_float)
    elif isinstance(default, list) and all(isinstance(v, str) for v in default):
        _converted_parameter(node, name, _as_string_array)
    if low is not None and isinstance(default, float):
        desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high),
                                                        step=0.0)]
    elif low is not None and isinstance(default, int) and not isinstance(default, bool):
        desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    if choices:
        desc.additional_constraints = f"one of: {', '.join(choices)}"
    elif isinstance(default, list) and all(isinstance(v, str) for v in default):
        desc.additional_constraints = "a list of strings, or one string joined by ';' (an alias)"
    value = node.declare_parameter(name, default, desc).value
    if choices and value not in choices:
        raise ConfigError(f"parameter {name} = {value!r}: allowed values are {', '.join(choices)}")
    return value
