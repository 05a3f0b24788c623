"""What the device node reports about itself and its graph, over real DDS
with the node in its own process, in lockstep (sim_time: the test is the
clock, so nothing here depends on the machine's speed): publishers of the
wrong type on the topics it subscribes, and where a ``~/step`` ended."""

from __future__ import annotations

import pytest
import rclpy
from std_msgs.msg import Float64, String

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim.interface import COMMAND_QOS

from .conftest import LOCKSTEP_PARAMS

pytestmark = pytest.mark.ros

MS = 1_000_000


def _log_lines(lockstep, words: str) -> list[str]:
    _, _, log = lockstep.nodes.procs[-1]
    return [line for line in log.read_text().splitlines() if words in line]


def test_wrong_type_publishers_on_the_command_topics_are_reported(lockstep, ros_domain):
    """std_msgs/String on ``membrane_I/voltage`` and Float64 on
    ``membrane_II/waveform``: their messages never reach the device (other
    types), which said nothing. Now, as another publisher on its laser
    topics: a WARN line when the set changes, WARN diagnostics and
    ``wrong_type_publishers`` while it lasts, an info line when they go."""
    probe = lockstep.probe
    lockstep.start()
    node = lockstep.node
    calm = probe.diag_of(node)
    assert calm["wrong_type_publishers"] == "0" and calm["_level"] == 0, calm
    # another participant (one cannot hold two types on a topic: the probe
    # publishes Float64 commands on membrane_I/voltage)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    other = rclpy.create_node("wrong_types", context=ctx)
    qos = qos_profile(COMMAND_QOS)
    try:
        other.create_publisher(String, "membrane_I/voltage", qos)
        other.create_publisher(Float64, "membrane_II/waveform", qos)
        _reported_while_they_last(lockstep, node)
    finally:
        other.destroy_node()
        rclpy.try_shutdown(context=ctx)
    lockstep.wait(lambda: (probe.diag_of(node) or {}).get("wrong_type_publishers") == "0",
                  "the wrong-type publishers gone from the diagnostics")
    assert probe.diag_of(node)["_level"] == 0
    lockstep.wait(lambda: _log_lines(lockstep, "no publisher of the wrong type"), "the all-clear")
    # a right-type publisher (the test's own voltage publishers) was never reported
    assert not _log_lines(lockstep, "test_probe")


def _reported_while_they_last(lockstep, node: str) -> None:
    probe = lockstep.probe

    def reported() -> bool:
        diag = probe.diag_of(node) or {}
        return diag.get("wrong_type_publishers") == "2"
    lockstep.wait(reported, "the wrong-type publishers in the diagnostics")
    diag = probe.diag_of(node)
    assert diag["_level"] == 1, diag                                   # WARN
    assert "wrong type" in diag["_message"], diag["_message"]
    assert "/membrane_I/voltage" in diag["_message"] and "/membrane_II/waveform" in diag["_message"]
    # (discovery may give an endpoint before its node's name: warned again once it is named)
    lockstep.wait(lambda: len(_log_lines(lockstep, "/wrong_types (")) >= 2, "the warnings")
    voltage = _log_lines(lockstep, "wrong type on /membrane_I/voltage")[-1]
    waveform = _log_lines(lockstep, "wrong type on /membrane_II/waveform")[-1]
    assert voltage.startswith("[WARN]") and waveform.startswith("[WARN]"), (voltage, waveform)
    assert "/wrong_types (std_msgs/msg/String)" in voltage and "std_msgs/msg/Float64 there" in voltage
    assert "/wrong_types (std_msgs/msg/Float64)" in waveform
    assert "std_msgs/msg/Float64MultiArray there" in waveform


def test_the_step_answer_says_where_the_simulation_ended(lockstep):
    """``~/step`` answered the target time asked for, not where the
    simulation ended (the last whole integrator step at or before it, 0.19
    ms short in the probe of issue 39): the answer's ``t`` is at or after
    the last reading's stamp and less than a publish period past it; the
    target is in the answer too, on the publish grid."""
    assert LOCKSTEP_PARAMS["clock_mode"] == "sim_time"
    lockstep.start()
    origin = lockstep.ORIGIN_NS
    asked = 0.0
    for ticks in (7, 40, 113):
        asked += ticks * 1e-3
        assert lockstep.step(ticks) == pytest.approx(asked, abs=1e-9)
        last = lockstep.readings[0][-1][0] - origin              # ns of simulation time
        ended = round(lockstep.ended * 1e9)                       # the answer's t (to 1 us)
        assert last - 500 <= ended < last + MS, (ticks, last, ended)
        assert ended <= round(asked * 1e9), (ticks, ended, asked)
