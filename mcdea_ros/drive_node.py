"""``mcdea_drive_node``: publishes the voltage commands of a scene's drive.

The drive signals come from a scene file (``scene``, default
``paper_case_a``: 1.74 kV + 1.74 kV cos(2 pi 63 t) on membrane I, 0 V on
membrane II; ``paper_case_c``: both membranes with a phase shift;
``paper_case_d``: two frequencies; ``paper_case_b``: fixed mean square
voltage), with optional dotted overrides (``overrides:=["drive.I.freq=40"]``)
and an optional linear sweep (``sweep_rate`` > 0 turns every AC drive into a
chirp from ``sweep_from`` to ``sweep_to``). The signals are evaluated by
:mod:`mcdea_sim.signals` at the node's ROS clock time since its first tick,
so with ``use_sim_time:=true`` the drive follows ``/clock``.

Publishes ``membrane_I/voltage`` and ``membrane_II/voltage``
(``std_msgs/Float64``, V, reliable) at ``rate``. After ``duration`` (if > 0)
it publishes ``end_voltage`` once on both and stops publishing.
"""

from __future__ import annotations

import functools

from rclpy.node import Node

from mcdea_sim import interface, scenes
from mcdea_sim.params import ConfigError
from mcdea_sim.studies import experiments

from . import ros_interface as ri
from .node_main import run_node
from .parameters import declare as declare_parameter


class DriveNode(Node):
    """Open-loop drive of both membranes from a scene's drive signals."""

    def __init__(self, **kwargs) -> None:
        super().__init__("mcdea_drive_node", **kwargs)

        declare = functools.partial(declare_parameter, self)

        scene_name = declare("scene", "paper_case_a", "scene whose drive section is published")
        overrides = declare("overrides", [""], "dotted scene overrides, e.g. drive.I.freq=40")
        rate = declare("rate", 1000.0, "command publish rate, Hz", 1.0, 100000.0)
        self.duration = declare("duration", 0.0, "stop after this long (s of ROS time); 0: never",
                                0.0, 1.0e7)
        self.end_voltage = declare("end_voltage", 0.0, "voltage published once at the end, V",
                                   -10000.0, 10000.0)
        sweep_from = declare("sweep_from", 0.0, "sweep start frequency, Hz", 0.0, 1.0e5)
        sweep_to = declare("sweep_to", 120.0, "sweep end frequency, Hz", 0.0, 1.0e5)
        sweep_rate = declare("sweep_rate", 0.0, "sweep rate, Hz/s (0: no sweep)", 0.0, 1.0e5)

        items = [item for item in overrides if item]
        scene = scenes.load(scene_name, dict(scenes.parse_override(item) for item in items))
        self.signals = list(scene.drive)
        if sweep_rate > 0:
            if sweep_from == sweep_to:
                raise ConfigError(f"sweep_from = sweep_to = {sweep_from!r}: a sweep needs two "
                                  "different frequencies")
            duration = abs(sweep_to - sweep_from) / sweep_rate
            self.signals = [experiments.sweep_signal(s, sweep_from, sweep_to, duration)
                            for s in self.signals]
        self.pubs = [ri.publisher(self, topic) for topic in interface.COMMANDS]
        self.msgs = [ri.message_class(topic.msgtype)() for topic in interface.COMMANDS]
        self.t0_ns: int | None = None
        self.done = False
        self.timer = self.create_timer(1.0 / rate, self._tick)   # on the ROS clock
        self.get_logger().info(
            f"drive from scene {scene.name!r}: I = {self.signals[0]}, II = {self.signals[1]}, "
            f"at {rate:g} Hz")

    def voltages(self, t: float) -> tuple[float, float]:
        """Commanded voltages (V) at ``t`` seconds after the start."""
        return tuple(float(s.at(t)) for s in self.signals)

    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0:      # use_sim_time before the first /clock
            return
        if self.t0_ns is None:
            self.t0_ns = now
        t = (now - self.t0_ns) * 1e-9
        if self.done:
            return
        if self.duration > 0 and t >= self.duration:
            volts = (self.end_voltage, self.end_voltage)
            self.done = True
            self.get_logger().info(f"drive finished after {t:.3f} s; {self.end_voltage:g} V")
        else:
            volts = self.voltages(t)
        for side in (0, 1):
            self.msgs[side].data = volts[side]
            self.pubs[side].publish(self.msgs[side])


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(DriveNode, args))


if __name__ == "__main__":
    main()
