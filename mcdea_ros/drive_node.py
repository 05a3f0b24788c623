"""``mcdea_drive_node``: drives both membranes with a scene's drive, as a lab's function generator does.

The drive signals come from a scene file (``scene``, default
``paper_case_a``: 1.74 kV + 1.74 kV cos(2 pi 63 t) on membrane I, 0 V on
membrane II; ``paper_case_c``: both membranes with a phase shift;
``paper_case_d``: two frequencies; ``paper_case_b``: fixed mean square
voltage), with optional dotted overrides (``set:=["drive.I.freq=40"]``, as the
device node's ``set``; ``overrides`` is its deprecated alias)
and an optional linear sweep (``sweep_rate`` > 0 turns every AC drive into a
chirp from ``sweep_from`` to ``sweep_to``).

``mode:=waveforms`` (default): each membrane's drive becomes the function
generator settings of :func:`mcdea_sim.waveforms.schedule` (a cosine is one
setting, a sweep a chirp, a step or a ramp two), published on
``membrane_I/waveform`` and ``membrane_II/waveform``
(``std_msgs/Float64MultiArray``, labelled fields). The node reads when the
device's simulation started from its ``membrane_I/applied_state`` and names
the start of every setting in simulation time: the drive starts on both
membranes at once, ``start_lead`` s after the node sees the device, on the
1 ms grid, and each later setting at its exact time (sent ``start_lead``
ahead). The device applies them exactly, so the run equals the offline run
of the scene started at that time. The current setting is sent again
every ``refresh_period`` s (the device's ``command_timeout`` sees the drive
alive; a repeated setting changes nothing).

``mode:=samples``: the drive evaluated at the node's ROS clock time since
its first tick and published as ``std_msgs/Float64`` samples on
``membrane_I/voltage`` and ``membrane_II/voltage`` at ``rate``; the device
applies each when it arrives.

With ``use_sim_time:=true`` the node follows ``/clock``. After ``duration``
(if > 0) it commands ``end_voltage`` on both membranes and stops.
"""

from __future__ import annotations

import functools
import math

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from mcdea_sim import interface, scenes, waveforms
from mcdea_sim.params import ConfigError
from mcdea_sim.studies import experiments

from . import conversions as conv
from . import ros_interface as ri
from .node_main import run_node
from .parameters import declare as declare_parameter
from .parameters import items as parameter_items

MODES = ("waveforms", "samples")
#: the grid the drive's start is put on, s (every internal rate that is a multiple of 1 kHz has it)
START_GRID = 1e-3
#: how often the waveform mode looks at its schedule, s
WAVEFORM_TICK = 0.1
#: a device time (s) beyond this on this node's clock means the two clocks differ
MAX_PLAUSIBLE_TIME = 1.0e7


class DriveNode(Node):
    """Open-loop drive of both membranes from a scene's drive signals."""

    def __init__(self, **kwargs) -> None:
        super().__init__("mcdea_drive_node", **kwargs)

        declare = functools.partial(declare_parameter, self)

        scene_name = declare("scene", "paper_case_a", "scene whose drive section is published")
        overrides = parameter_items(declare(
            "set", [""], "scene fields to override, one KEY=VALUE an item (as the device node's "
            "set; e.g. [drive.I.freq=40.0]; alias: one string joined by ';')"))
        deprecated = parameter_items(declare("overrides", [""], "deprecated alias of set"))
        if deprecated and overrides:
            raise ConfigError("parameters overrides and set both given: overrides is a deprecated "
                              "alias of set; give set only")
        if deprecated:
            self.get_logger().warning("parameter overrides is deprecated: use set (the same "
                                      "KEY=VALUE items)")
            overrides = deprecated
        self.mode = declare("mode", "waveforms", "waveforms: function generator settings, applied "
                            "exactly by the device; samples: voltage samples at rate",
                            choices=MODES)
        rate = declare("rate", 1000.0, "samples mode: command publish rate, Hz", 1.0, 100000.0)
        self.duration = declare("duration", 0.0, "stop after this long (s of ROS time); 0: never",
                                0.0, 1.0e7)
        self.end_voltage = declare("end_voltage", 0.0, "voltage commanded at the end, V",
                                   -10000.0, 10000.0)
        sweep_from = declare("sweep_from", 0.0, "sweep start frequency, Hz", 0.0, 1.0e5)
        sweep_to = declare("sweep_to", 120.0, "sweep end frequency, Hz", 0.0, 1.0e5)
        sweep_rate = declare("sweep_rate", 0.0, "sweep rate, Hz/s (0: no sweep)", 0.0, 1.0e5)
        self.start_lead = declare("start_lead", 0.2, "waveforms mode: the drive starts this long "
                                  "after the node sees the device, and each setting is sent this "
                                  "long before its start, s of simulation time", 0.001, 60.0)
        self.refresh_period = declare("refresh_period", 0.25, "waveforms mode: the current setting "
                                      "is sent again this often, s (below the device's "
                                      "command_timeout)", 0.01, 3600.0)

        scene = scenes.load(scene_name, dict(scenes.parse_override(item) for item in overrides))
        self.signals = list(scene.drive)
        if sweep_rate > 0:
            if sweep_from == sweep_to:
                raise ConfigError(f"sweep_from = sweep_to = {sweep_from!r}: a sweep needs two "
                                  "different frequencies")
            duration = abs(sweep_to - sweep_from) / sweep_rate
            self.signals = [experiments.sweep_signal(s, sweep_from, sweep_to, duration)
                            for s in self.signals]
        self.done = False
        if self.mode == "samples":
            self.pubs = [ri.publisher(self, topic) for topic in interface.COMMANDS]
            self.msgs = [ri.message_class(topic.msgtype)() for topic in interface.COMMANDS]
            self.t0_ns: int | None = None
            self.timer = self.create_timer(1.0 / rate, self._tick)   # on the ROS clock
            how = f"samples at {rate:g} Hz"
        else:
            self._setup_waveforms()
            how = "waveform commands"
        self.get_logger().info(
            f"drive from scene {scene.name!r}: I = {self.signals[0]}, II = {self.signals[1]}, "
            f"as {how}")

    # ---- samples ----------------------------------------------------------------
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

    # ---- waveforms --------------------------------------------------------------
    def _setup_waveforms(self) -> None:
        #: per membrane: (time from the drive's start, s; command) in time order
        self.schedules = [waveforms.schedule(signal) for signal in self.signals]
        if self.duration > 0:
            end = waveforms.WaveformCommand(dc=self.end_voltage)
            self.schedules = [[(t, c) for t, c in sched if t < self.duration]
                              + [(self.duration, end)] for sched in self.schedules]
        self.wave_pubs = [ri.publisher(self, topic) for topic in interface.WAVEFORMS]
        #: ROS time (ns) of the device's simulation time 0 (from its applied state)
        self.origin_ns: int | None = None
        #: the drive's start, s of the device's simulation time
        self.start: float | None = None
        self.sent = [0, 0]                 # settings sent per membrane
        self.last_msgs: list[Float64MultiArray | None] = [None, None]
        self.last_refresh_ns = 0
        self.state_sub = ri.subscription(self, interface.APPLIED_STATES[0], self._on_state)
        self.timer = self.create_timer(WAVEFORM_TICK, self._waveform_tick)
        self._waiting_logged = False
        self._clock_warned = False

    def _on_state(self, msg) -> None:
        if self.origin_ns is None:
            time_s = msg.position[waveforms.APPLIED_STATE_FIELDS.index("time")]
            self.origin_ns = conv.stamp_to_ns(msg.header.stamp) - conv.seconds_to_ns(time_s)

    def _waveform_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0 or self.done:
            return
        if self.origin_ns is None:
            if not self._waiting_logged:
                self._waiting_logged = True
                self.get_logger().info(f"waiting for the device ({self.state_sub.topic_name})")
            return
        sim_now = (now - self.origin_ns) * 1e-9
        if self.start is None and not 0.0 <= sim_now <= MAX_PLAUSIBLE_TIME:
            if not self._clock_warned:
                self._clock_warned = True
                self.get_logger().error(
                    f"the device's simulation time would be {sim_now:.6g} s on this node's clock: "
                    "the two are on different clocks (a device on /clock needs this node with "
                    "use_sim_time:=true, a device on the wall clock without it); not starting")
            return
        if self.start is None:
            self.start = math.ceil((sim_now + self.start_lead) / START_GRID) * START_GRID
            self.get_logger().info(f"the drive starts at t = {self.start:.3f} s of the device's "
                                   "simulation time")
        for side in (0, 1):
            sched = self.schedules[side]
            while self.sent[side] < len(sched) and (
                    self.start + sched[self.sent[side]][0] <= sim_now + self.start_lead):
                offset, command = sched[self.sent[side]]
                self._send(side, command, self.start + offset)
                self.sent[side] += 1
        if now - self.last_refresh_ns >= self.refresh_period * 1e9:
            self.last_refresh_ns = now
            for side in (0, 1):
                if self.last_msgs[side] is not None:
                    self.wave_pubs[side].publish(self.last_msgs[side])
        if self.duration > 0 and sim_now >= self.start + self.duration and all(
                n == len(s) for n, s in zip(self.sent, self.schedules, strict=True)):
            self.done = True
            self.get_logger().info(f"drive finished after {self.duration:g} s; "
                                   f"{self.end_voltage:g} V")

    def _send(self, side: int, command: waveforms.WaveformCommand, start: float) -> None:
        msg = conv.waveform_msg(command, start)
        self.wave_pubs[side].publish(msg)
        self.last_msgs[side] = msg


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(DriveNode, args))


if __name__ == "__main__":
    main()
