"""``mcdea_replay_node``: publish the voltage commands of a recording with their timing.

Reads a recording (``NAME.mcap`` or a bag directory, see
:mod:`mcdea_sim.recording`) and publishes each command as received on
``membrane_I/voltage`` / ``membrane_II/voltage`` (``std_msgs/Float64``) and
each waveform command on ``membrane_I/waveform`` / ``membrane_II/waveform``
(``std_msgs/Float64MultiArray``, its labels as sent: a setting that names
its ``start`` takes effect there again, exactly; relative names: a
namespace or remapping points them at a device) when the replay clock reaches the command's recorded sim time. With
``publish_clock`` it also publishes ``/clock`` = ``clock_origin`` + the
recorded sim time, every ``clock_period``, so a ``mcdea_sim_node`` with
``clock_mode:=sim_time`` (whose sim time 0 is the first ``/clock`` it sees)
is re-driven on the recorded time line. With ``wait_for_subscriber`` the
replay starts once something subscribes to ``membrane_I/voltage``, after
holding ``/clock`` at the origin for ``HOLD`` s. On a full
ROS install ``ros2 bag play`` does the same job; this node exists for pip
installs.

This is a re-drive over DDS, not the lockstep replay: the node receives each
command a little after its time (transport, scheduling), so the result is
close to the recording, not bit-identical; ``mcdea-sim replay --compare``
is the bit-identical check.
"""

from __future__ import annotations

import functools
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from mcdea_sim import interface
from mcdea_sim.params import ConfigError
from mcdea_sim.recording import command_schedule, read

from . import conversions as conv
from . import ros_interface as ri
from .node_main import run_node
from .parameters import declare as declare_parameter

#: the replay timer period (wall), s: commands go out at most this late
TICK = 0.001
#: wall time /clock is held at the origin before the replay starts, s
HOLD = 0.5


class ReplayNode(Node):
    """Publishes the recorded commands (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("mcdea_replay_node", **kwargs)
        declare = functools.partial(declare_parameter, self)
        bag = declare("bag", "", "the recording: NAME.mcap or a bag directory")
        self.rate = declare("rate", 1.0, "replay speed: recorded seconds per wall second",
                            0.001, 1000.0)
        self.publish_clock = declare("publish_clock", False,
                                     "also publish /clock with the recorded sim time")
        clock_period = declare("clock_period", 0.001,
                               "recorded sim time between /clock messages, s", 1e-5, 1.0)
        self.clock_origin_ns = conv.seconds_to_ns(declare(
            "clock_origin", 1.0, "/clock at recorded sim time 0, s", 0.0, 1.0e9))
        self.wait_for_subscriber = declare(
            "wait_for_subscriber", True,
            "start once membrane_I/voltage (and /clock, with publish_clock) has a subscriber")
        self.exit_when_done = declare("exit_when_done", True,
                                      "shut down after the last command (and the end of "
                                      "the recorded time)")
        if not bag:
            raise ConfigError("parameter bag: required (a .mcap file or a bag directory)")
        recording = read(bag)
        self.schedule = command_schedule(recording)
        ends = [span[1] for span in recording.reading_span if span[2]]
        self.end_ns = max(ends + [c[0] for c in self.schedule] + [0])
        self.clock_period_ns = max(1, conv.seconds_to_ns(clock_period))
        self.pubs = [ri.publisher(self, topic) for topic in interface.COMMANDS]
        self.wave_pubs = [ri.publisher(self, topic) for topic in interface.WAVEFORMS]
        self.clock_pub = ri.publisher(self, interface.CLOCK) if self.publish_clock else None
        self.clock_msg = ClockMsg()
        self.next_command = 0
        self.next_clock_ns = 0
        self.published = 0
        self.wall0 = None
        self.hold_until = None
        self.get_logger().info(f"{bag}: {len(self.schedule)} commands over "
                               f"{self.end_ns * 1e-9:.3f} s, replay at {self.rate:g}x"
                               f"{' with /clock' if self.publish_clock else ''}")
        self.timer = self.create_timer(TICK, self._tick,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _started(self) -> bool:
        """Wait for a subscriber (of the commands and, with publish_clock, of
        /clock: a node on sim_time starts at the first /clock it sees), then
        hold /clock at the origin for HOLD s."""
        if self.wall0 is not None:
            return True
        if self.hold_until is None:
            if self.wait_for_subscriber and (
                    self.pubs[0].get_subscription_count() == 0
                    or (self.clock_pub is not None and self.clock_pub.get_subscription_count() == 0)):
                return False
            self.hold_until = time.monotonic() + (HOLD if self.clock_pub is not None else 0.0)
        if self.clock_pub is not None:
            self._send_clock(0)
        if time.monotonic() >= self.hold_until:
            self.wall0 = time.monotonic()
        return self.wall0 is not None

    def _tick(self) -> None:
        if not self._started():
            return
        now_ns = int((time.monotonic() - self.wall0) * self.rate * 1e9)
        while self.next_command < len(self.schedule) and self.schedule[self.next_command][0] <= now_ns:
            stamp, side, command = self.schedule[self.next_command]
            if self.clock_pub is not None:   # the clock reaches the command's time first
                self._send_clock(stamp)
            if isinstance(command, tuple):   # a waveform command, as it was sent
                labels, values = command
                msg = Float64MultiArray()
                msg.layout.dim = [MultiArrayDimension(label=labels, size=len(values),
                                                      stride=len(values))]
                msg.data = list(values)
                self.wave_pubs[side].publish(msg)
            else:
                msg = Float64()
                msg.data = command
                self.pubs[side].publish(msg)
            self.next_command += 1
            self.published += 1
        if self.clock_pub is not None and now_ns >= self.next_clock_ns:
            self._send_clock(min(now_ns, self.end_ns))
            self.next_clock_ns = (now_ns // self.clock_period_ns + 1) * self.clock_period_ns
        if self.exit_when_done and self.next_command >= len(self.schedule) and now_ns > self.end_ns:
            self.get_logger().info(f"done: {self.published} commands published")
            self.timer.cancel()
            self.context.try_shutdown()

    def _send_clock(self, ns: int) -> None:
        conv.set_stamp(self.clock_msg.clock, self.clock_origin_ns + ns)
        self.clock_pub.publish(self.clock_msg)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(ReplayNode, args))


if __name__ == "__main__":
    main()
