"""``mcdea_resonance_node``: the resonance tracker as a managed (lifecycle) node.

The control law is :class:`mcdea_sim.studies.control.ResonanceTracker`
(fed reading by reading through :class:`~mcdea_sim.studies.control.StreamTracker`);
this node only wires it to the device: it reads one laser
(``laser_<measure>/range``, converted to displacement with the scene's
sensor model), learns the device's simulation time from
``membrane_I/applied_state`` (as the drive node does), and publishes the
tracker's waveform commands on ``membrane_<side>/waveform`` for the
membranes the scene drives, each naming its ``start`` in simulation time
(``command_lead`` after the reading that ended the window, on the device's
sample grid). After each update it publishes the tracker's state on
``~/state`` (:data:`mcdea_sim.interface.RESONANCE_STATE_FIELDS`).

The readings (1 kHz) and the device's applied states are taken in bulk
every ``DRAIN_PERIOD`` of wall time, by a thread of their own, from
subscriptions of a second node no executor spins (the tap), serialized and
decoded here: rclpy's deserialisation and one callback per reading cost
about 0.4 core in real time, and an executor timer draining at 100 Hz
about 0.08 core. The applied states are taken first: a command that reached the
device after its start began later than the tracker assumed, and the
tracker moves its window to where the device started the segment
(:meth:`~mcdea_sim.studies.control.StreamTracker.applied`) before it reads
on.

``configure`` loads the scene and builds the tracker (a bad parameter fails
the transition with one line in the log); ``activate`` starts the drive at
the next reading; ``deactivate`` stops reading (the device keeps its last
setting); ``cleanup`` drops the tracker.
"""

from __future__ import annotations

import dataclasses
import functools
import struct
import threading

import numpy as np
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from sensor_msgs.msg import JointState, Range

from mcdea_sim import interface, scenes, waveforms
from mcdea_sim.params import ConfigError
from mcdea_sim.recording import cdr
from mcdea_sim.studies import control

from . import conversions as conv
from . import ros_interface as ri
from .node_main import run_node
from .parameters import declare as declare_parameter
from .parameters import items as parameter_items

#: the laser subscription of ``reliable_readings``: reliable, every reading kept
RELIABLE_READINGS = interface.Qos(reliability="reliable", history="keep_all", depth=0)
#: wall time between two takes of the waiting readings and applied states, s
#: (a window's commands wait up to this long after its last reading)
DRAIN_PERIOD = 0.005
#: readings a best-effort tap subscription keeps between takes (a stall of the
#: process is then not a loss)
READING_DEPTH = 1000
APPLIED_FIELD = {name: k for k, name in enumerate(waveforms.APPLIED_STATE_FIELDS)}


class ResonanceNode(LifecycleNode):
    """ROS wiring of the resonance tracker (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("mcdea_resonance_node", **kwargs)
        declare = functools.partial(declare_parameter, self)
        self.scene_name = declare("scene", "paper_case_a", "scene whose drive (DC, start "
                                  "frequency and AC amplitude, driven membranes) and sensor "
                                  "model the tracker uses")
        self.overrides = parameter_items(declare("set", [""], "scene fields to override, one "
                                                 "KEY=VALUE an item (as the device node's set)"))
        self.mode = declare("mode", "in_phase", "mode tracked: in_phase or anti_phase",
                            choices=tuple(control.MODES))
        self.measure = declare("measure", "I", "laser read: I or II", choices=interface.SIDES)
        self.setpoint = declare("setpoint", 1.0e-3, "amplitude to hold, half peak-to-peak, m",
                                1e-9, 0.05)
        self.f_max = declare("f_max", 0.0, "highest drive frequency, Hz, never passed (a known "
                             "fold; 0: none)", 0.0, 1.0e5)
        self.command_lead = declare("command_lead", 0.005, "a window's commands start this long "
                                    "after the reading that ends it, s of simulation time",
                                    0.0, 10.0)
        self.grid = declare("grid", 0.001, "the device's sample period, s: commands start on "
                            "its grid", 1e-6, 1.0)
        self.start_time = declare("start_time", 0.0, "the drive starts at this simulation "
                                  "time, s (0: at the first reading once active, "
                                  "command_lead after it)", 0.0, 1.0e7)
        self.reliable_readings = declare("reliable_readings", False, "subscribe to the laser "
                                         "reliable (a lockstep device that publishes reliable) "
                                         "instead of best effort")
        self.stream: control.StreamTracker | None = None
        self.tap: Node | None = None
        self.drainer: threading.Thread | None = None
        self.stop_draining = threading.Event()
        self.origin_ns: int | None = None
        self.active = False
        self.get_logger().info("unconfigured: waiting for the configure transition")

    # ---- lifecycle ---------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            scene = scenes.load(self.scene_name, dict(scenes.parse_override(item)
                                                      for item in self.overrides))
            extra = {"f_max": self.f_max} if self.f_max > 0 else {}
            params = control.TrackerParams(setpoint=self.setpoint, mode=self.mode,
                                           measure=self.measure, **extra)
            tracker = control.tracker_for_scene(scene, params)
            self.stream = control.StreamTracker(tracker, self.command_lead, self.grid)
        except (ConfigError, ValueError) as exc:
            self.get_logger().error(f"configure refused: {' '.join(str(exc).split())}")
            return TransitionCallbackReturn.FAILURE
        self.sensor = scene.sensor
        self.side = interface.SIDES.index(self.measure)
        self.origin_ns: int | None = None
        self.wave_pubs = {side: ri.publisher(self, interface.WAVEFORMS[side], lifecycle=True)
                          for side in tracker.drive.sides}
        self.state_pub = ri.publisher(self, interface.RESONANCE_STATE, lifecycle=True)
        self.tap = Node(f"{self.get_name()}_tap", namespace=self.get_namespace(),
                        context=self.context, use_global_arguments=False,
                        start_parameter_services=False, enable_rosout=False)
        reading_qos = (RELIABLE_READINGS if self.reliable_readings else dataclasses.replace(
            interface.READING_SUBSCRIPTION_QOS, depth=READING_DEPTH))
        reference = interface.APPLIED_STATES[tracker.reference]
        self.state_sub = self.tap.create_subscription(
            JointState, reference.name, _taken_by_the_drain, ri.qos_profile(reference.qos),
            raw=True)
        self.reading_sub = self.tap.create_subscription(
            Range, interface.READINGS[self.side].name, _taken_by_the_drain,
            ri.qos_profile(reading_qos), raw=True)
        self.stop_draining.clear()
        self.drainer = threading.Thread(target=self._drain_loop, name="resonance_drain",
                                        daemon=True)
        self.drainer.start()
        self.get_logger().info(f"configured: the {self.mode.replace('_', '-')} resonance of magnet "
                               f"{self.measure} at {self.setpoint * 1e3:g} mm, from "
                               f"{tracker.frequency:g} Hz")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)     # the lifecycle publishers
        self.active = True
        self.get_logger().info("active: the drive starts at the next reading")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.get_logger().info("inactive: readings are not used (the device keeps its setting)")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().info("cleaned up (unconfigured)")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _stop_draining(self) -> None:
        self.stop_draining.set()
        if self.drainer is not None:
            self.drainer.join(timeout=5.0)
        if self.tap is not None:
            self.tap.destroy_node()
        self.drainer = self.tap = None

    def destroy_node(self) -> None:
        self._stop_draining()
        super().destroy_node()

    def _release(self) -> None:
        self.active = False
        self._stop_draining()
        for pub in [*getattr(self, "wave_pubs", {}).values(),
                    *([self.state_pub] if getattr(self, "state_pub", None) else [])]:
            self.destroy_lifecycle_publisher(pub)
        self.wave_pubs, self.state_pub, self.stream = {}, None, None

    # ---- the loop ------------------------------------------------------------------
    def _drain_loop(self) -> None:
        while not self.stop_draining.wait(DRAIN_PERIOD):
            self._drain()

    def _drain(self) -> None:
        """Take the applied states, then the readings, waiting in the tap."""
        if self.tap is None:
            return
        for data in ri.take_all(self.state_sub, JointState):
            try:
                stamp, _, position = cdr.unpack_joint_state(data)
            except (struct.error, ValueError, UnicodeDecodeError):
                continue
            self._on_applied_state(stamp, position)
        rows = []
        for data in ri.take_all(self.reading_sub, Range):
            try:
                stamp, _, reading = cdr.unpack_range(data)
            except (struct.error, ValueError, UnicodeDecodeError):
                continue
            rows.append((stamp, reading))
        if rows and self.active and self.stream is not None and self.origin_ns is not None:
            stamps = np.array([r[0] for r in rows], dtype=np.int64)
            x = conv.ranges_to_displacement(np.array([r[1] for r in rows]), self.side,
                                            self.sensor)
            for t, d in zip(((stamps - self.origin_ns) * 1e-9).tolist(), x.tolist(),
                            strict=True):
                self._on_reading(t, d)

    def _on_applied_state(self, stamp_ns: int, position: tuple[float, ...]) -> None:
        time_s = position[APPLIED_FIELD["time"]]
        if self.origin_ns is None:
            self.origin_ns = stamp_ns - conv.seconds_to_ns(time_s)
            self.get_logger().info(f"the device's time base: simulation time 0 at stamp "
                                   f"{self.origin_ns} ns")
        if position[APPLIED_FIELD["waveform"]] == 1.0 and self.stream is not None:
            self.stream.applied(time_s, position[APPLIED_FIELD["frequency"]],
                                position[APPLIED_FIELD["phase"]])

    def _on_reading(self, t: float, x: float) -> None:
        if not self.stream.started:
            if t < self.start_time - self.command_lead - 1e-9:   # (ns stamps as float s)
                return
            start, commands = self.stream.start(max(t, self.start_time - self.command_lead))
            self._send(start, commands)
            self.get_logger().info(f"the drive starts at t = {start:.3f} s of the device's "
                                   "simulation time")
            return
        out = self.stream.reading(t, x)
        if out is None:
            return
        state, start, commands = out
        self._send(start, commands)
        values = [getattr(state, f) if f != "locked" else float(state.locked)
                  for f in interface.RESONANCE_STATE_FIELDS]
        self.state_pub.publish(conv.labelled_array(interface.RESONANCE_STATE_FIELDS, values))
        if not state.locked and state.why_not.startswith("dropped"):
            self.get_logger().warning(state.why_not)

    def _send(self, start: float, commands) -> None:
        for side, command in commands:
            self.wave_pubs[side].publish(conv.waveform_msg(command, start))


def _taken_by_the_drain(data) -> None:
    """The tap's subscriptions' callback, never called: no executor spins the
    tap; :meth:`ResonanceNode._drain` takes their messages (rclpy needs a callback)."""


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(ResonanceNode, args))


if __name__ == "__main__":
    main()
