"""The device node's diagnostics level and message (mcdea_ros.diagnostics), without DDS."""

from __future__ import annotations

import types

import pytest

pytest.importorskip("diagnostic_msgs")
from diagnostic_msgs.msg import DiagnosticStatus

from mcdea_ros.diagnostics import device_status, health

pytestmark = pytest.mark.ros

CALM = {"slips": 0, "slipped_time": 0.0, "other_publishers": {}, "faults": (False, False),
        "started": True, "recorder": None}


def test_running_warn_and_error_in_their_order():
    assert health(**CALM) == (DiagnosticStatus.OK, "running")
    level, message = health(**{**CALM, "slips": 2, "slipped_time": 3.25})
    assert level == DiagnosticStatus.WARN and "2 in all, 3.250 s skipped" in message
    # slips long past (none recent): the level clears, the counters keep them
    assert health(**{**CALM, "slips": 2, "slipped_time": 3.25, "recent_slips": 0}) == (
        DiagnosticStatus.OK, "running")
    assert health(**{**CALM, "halted": "paused"}) == (DiagnosticStatus.OK, "paused")
    assert health(**{**CALM, "started": False, "halted": "inactive"}) == (DiagnosticStatus.OK,
                                                                          "inactive")
    two = {"laser_I/range": ["/a/mcdea_sim_node", "/b/mcdea_sim_node"]}
    level, message = health(**{**CALM, "slips": 2, "other_publishers": two})
    assert level == DiagnosticStatus.WARN and "laser_I/range (2 publishers)" in message
    level, message = health(**{**CALM, "other_publishers": two, "faults": (False, True)})
    assert (level, message) == (DiagnosticStatus.ERROR, "breakdown fault latched")
    assert health(**{**CALM, "started": False}) == (DiagnosticStatus.WARN, "waiting for /clock")
    failed = types.SimpleNamespace(error=OSError(28, "full"), dropped_samples=1234,
                                   stats=lambda: {"write_error": "No space left on device"})
    level, message = health(**{**CALM, "started": False, "recorder": failed})
    assert level == DiagnosticStatus.ERROR
    assert message == "recording failed (No space left on device): 1234 samples not recorded"


def test_values_are_strings_in_their_order():
    status = device_status("/n: simulator", "mcdea_sim:x", DiagnosticStatus.OK, "running",
                           {"b": 1, "a": 2.5, "c": True})
    assert [(v.key, v.value) for v in status.values] == [("b", "1"), ("a", "2.5"), ("c", "True")]
    assert (status.name, status.hardware_id, status.level) == ("/n: simulator", "mcdea_sim:x",
                                                               DiagnosticStatus.OK)
