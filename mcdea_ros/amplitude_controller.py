"""``mcdea_amplitude_controller``: a closed-loop example controller.

Holds the oscillation amplitude of one magnet at ``target_amplitude`` by
adjusting the AC amplitude of the drive ``dc + ac cos(2 pi freq t)`` of one
membrane. It reads only what a real controller would: the laser readings
(``laser_<side>/range``), converted to displacement through
:mod:`mcdea_ros.conversions` with the scene's sensor model; it writes only
voltage commands (``membrane_<drive>/voltage``).

Every ``window`` seconds it estimates the amplitude as half the
peak-to-peak displacement of the valid readings in the window and updates
``ac`` with an integral law ``ac += gain * (target - amplitude) * window``,
limited to ``[0, ac_max]`` (and ``ac <= dc`` so the voltage stays >= 0).
The estimate and ``ac`` are published on ``~/amplitude`` and ``~/ac``.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import Range
from std_msgs.msg import Float64

from mcdea_sim import interface, scenes
from mcdea_sim.interface import SIDES

from . import conversions as conv
from . import ros_interface as ri
from .node_main import run_node
from .parameters import declare as declare_parameter

TWO_PI = 2.0 * math.pi


@dataclasses.dataclass
class AmplitudeLoop:
    """The control law without ROS: integral action on the amplitude error.

    ``gain`` V/(m s), ``ac_max`` V; :meth:`update` takes the measured
    amplitude (m) and the time since the last update (s) and returns ``ac`` (V).
    """
    target: float
    gain: float
    ac_max: float
    ac: float = 0.0

    def update(self, amplitude: float, dt: float) -> float:
        if math.isfinite(amplitude):
            self.ac = min(max(self.ac + self.gain * (self.target - amplitude) * dt, 0.0), self.ac_max)
        return self.ac


def half_peak_to_peak(displacements: np.ndarray) -> float:
    """Half the peak-to-peak of the finite values (m); NaN when there are none."""
    d = np.asarray(displacements, dtype=float)
    d = d[np.isfinite(d)]
    if d.size < 2:
        return math.nan
    return 0.5 * float(d.max() - d.min())


class AmplitudeController(Node):
    """ROS wiring of :class:`AmplitudeLoop` (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("mcdea_amplitude_controller", **kwargs)

        declare = functools.partial(declare_parameter, self)

        scene = scenes.load(declare("scene", "paper_case_a", "scene whose sensor model converts readings"))
        self.sensor = scene.sensor
        measure = declare("measure", "I", "laser whose magnet amplitude is held: I or II",
                          choices=SIDES)
        drive = declare("drive", "I", "membrane driven: I or II", choices=SIDES)
        self.measure_side = SIDES.index(measure)
        target = declare("target_amplitude", 0.001, "amplitude to hold, m", 0.0, 0.01)
        self.freq = declare("freq", 63.0, "drive frequency, Hz", 0.0, 10000.0)
        self.dc = declare("dc", 1740.0, "DC voltage, V", 0.0, 10000.0)
        ac_max = declare("ac_max", 1740.0, "largest AC amplitude, V (also limited to dc)", 0.0, 10000.0)
        gain = declare("gain", 2.0e6, "integral gain, V per (m s)", 0.0, 1.0e12)
        self.window = declare("window", 0.1, "amplitude estimation window, s", 0.001, 100.0)
        rate = declare("rate", 1000.0, "command publish rate, Hz", 1.0, 100000.0)
        self.loop = AmplitudeLoop(target=target, gain=gain, ac_max=min(ac_max, self.dc))

        self.window_readings: list[float] = []
        self.t0_ns: int | None = None
        self.window_start = 0.0
        topic = interface.COMMANDS[SIDES.index(drive)]
        # the loop starts (its t = 0) once a device listens: a command published
        # before its publisher matched a subscription is lost (volatile), and on
        # a clock that stands still the tick would not come again
        self._waiting_for_device = False
        self.cmd_pub = self.create_publisher(
            Float64, topic.name, ri.qos_profile(topic.qos),
            event_callbacks=PublisherEventCallbacks(matched=self._on_matched))
        self.amp_pub = ri.publisher(self, interface.CONTROLLER_AMPLITUDE)
        self.ac_pub = ri.publisher(self, interface.CONTROLLER_AC)
        # REP 2003: a consumer of sensor data subscribes best effort
        ri.subscription(self, interface.READINGS[self.measure_side], self._on_range,
                        interface.READING_SUBSCRIPTION_QOS)
        self.cmd = Float64()
        self.timer = self.create_timer(1.0 / rate, self._tick)   # on the ROS clock
        self.get_logger().info(f"holding the amplitude of magnet {measure} at {target * 1e3:g} mm "
                               f"with {self.dc:g} V + ac cos(2 pi {self.freq:g} t) on membrane {drive}")

    def _on_range(self, msg: Range) -> None:
        self.window_readings.append(conv.range_msg_to_displacement(msg, self.measure_side, self.sensor))

    def _on_matched(self, info) -> None:
        if self._waiting_for_device and info.current_count > 0:
            self._tick()

    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0:
            return
        if self.t0_ns is None:
            self._waiting_for_device = self.cmd_pub.get_subscription_count() == 0
            if self._waiting_for_device:
                return
            self.t0_ns = now
        t = (now - self.t0_ns) * 1e-9
        if t - self.window_start >= self.window:
            amplitude = half_peak_to_peak(np.array(self.window_readings))
            self.window_readings = []
            ac = self.loop.update(amplitude, t - self.window_start)
            self.window_start = t
            self.amp_pub.publish(Float64(data=amplitude))
            self.ac_pub.publish(Float64(data=ac))
        self.cmd.data = self.dc + self.loop.ac * math.cos(TWO_PI * self.freq * t)
        self.cmd_pub.publish(self.cmd)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(AmplitudeController, args))


if __name__ == "__main__":
    main()
