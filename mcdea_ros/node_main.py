"""The one ``main`` every executable of the package shares: init, build the
node, spin, clean shutdown on Ctrl-C / SIGTERM / external shutdown, and a
clear one-line error with exit code 2 when the configuration is invalid."""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from mcdea_sim.params import ConfigError

#: exit code of a node refused at start because a parameter or scene is invalid
EXIT_CONFIG = 2


def declare(node: Node, name: str, default, description: str, low: float | None = None,
            high: float | None = None):
    """Declare a read-only parameter with its description (and a
    floating-point range from ``low`` to ``high``); returns its value."""
    desc = ParameterDescriptor(description=description, read_only=True)
    if low is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return node.declare_parameter(name, default, desc).value


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Create the node with ``factory`` and spin it until shutdown; returns the exit code."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ParameterException, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = EXIT_CONFIG
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
