"""The device node's diagnostics level and message (mcdea_ros.diagnostics), without DDS."""

from __future__ import annotations

import functools
import types

import pytest

import mcdea_sim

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
    assert [(v.key, v.value) for v in status.values] == [("b", "1"), ("a", "2.5"), ("c", "True"),
                                                         ("version", mcdea_sim.__version__)]
    assert (status.name, status.hardware_id, status.level) == ("/n: simulator", "mcdea_sim:x",
                                                               DiagnosticStatus.OK)


def test_a_slip_is_a_warn_for_a_while_then_clears():
    """One slip: WARN in the diagnostics that first see it and for
    SLIP_WARN_HOLD s of wall time after, then OK again (the counters keep
    it); a second slip starts the hold again."""
    from mcdea_ros.sim_node import SLIP_WARN_HOLD, DeviceNode
    node = types.SimpleNamespace(pacer=types.SimpleNamespace(slips=0), _slips_seen=0,
                                 _slips_calm=0, _last_slip_wall=float("-inf"))
    recent = functools.partial(DeviceNode.recent_slips, node)
    assert recent(100.0) == 0
    node.pacer.slips = 1
    assert recent(101.0) == 1
    assert recent(101.0 + SLIP_WARN_HOLD - 0.1) == 1
    assert recent(101.0 + SLIP_WARN_HOLD) == 0
    node.pacer.slips = 3
    assert recent(200.0) == 2 and recent(200.0 + SLIP_WARN_HOLD + 1) == 0
    assert health(**{**CALM, "slips": 3, "slipped_time": 1.5, "recent_slips": 0})[0] == \
        DiagnosticStatus.OK
