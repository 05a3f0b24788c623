"""``mcdea_sim_lifecycle_node``: the device node as a managed (lifecycle) node.

The same device as ``mcdea_sim_node`` (:class:`~mcdea_ros.sim_node.DeviceNode`:
topics, parameters, services, clock modes), started by lifecycle
transitions instead of at once (ros2/demos ``lifecycle``; the transitions
arrive on ``~/change_state`` from a launch system or a manager):

``configure``
    checks the parameters and the scene, compiles the kernels, creates the
    publishers, subscriptions, services and the recording; a refused
    parameter fails the transition with one line in the log and leaves
    the node unconfigured;
``activate``
    simulation time runs and readings are published (the first time from
    the clock's now; after a deactivate re-locked to the clock);
``deactivate``
    simulation time stands still and nothing is published but
    ``/diagnostics`` ("inactive"); state, held voltages, counters and the
    recording are kept;
``cleanup`` / ``shutdown``
    stop the loop, close the recording and the live view, destroy what
    configure made (cleanup returns to unconfigured).

Readings, applied voltages and ``/clock`` go through lifecycle publishers
(nothing is sent while inactive); ``/diagnostics`` is a plain publisher, so
a manager sees the node's state between configure and cleanup.
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from mcdea_sim.params import ConfigError

from .node_main import run_node
from .sim_node import DeviceNode


class ManagedSimNode(DeviceNode, LifecycleNode):
    """The device node, managed (see the module docstring)."""

    MANAGED_PUBLISHERS = True

    def __init__(self, **kwargs) -> None:
        LifecycleNode.__init__(self, "mcdea_sim_node", **kwargs)
        self._init_device()
        try:
            self.declare_device_parameters()
        except BaseException:
            self.destroy_node()
            raise
        self.get_logger().info("unconfigured: waiting for the configure transition")

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.configure_device()
        except (ConfigError, ValueError) as exc:
            self.release_device()
            self.get_logger().error(f"configure refused: {' '.join(str(exc).split())}")
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:  # noqa: BLE001 - rclpy would swallow it without a word
            self.release_device()
            self.get_logger().error(f"configure failed: {type(exc).__name__}: {exc}")
            return TransitionCallbackReturn.ERROR
        self.get_logger().info("configured (inactive)")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)   # the lifecycle publishers
        self.activate_device()
        self.get_logger().info("active")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.deactivate_device()
        self.get_logger().info(f"inactive at t = {self.sim.t:.6f} s")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release_device()
        self.get_logger().info("cleaned up (unconfigured)")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release_device()
        self.get_logger().info("shut down (finalized)")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release_device()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        """Stop the loop, close the recording and the live view (idempotent)."""
        self.release_device()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(ManagedSimNode, args))


if __name__ == "__main__":
    main()
