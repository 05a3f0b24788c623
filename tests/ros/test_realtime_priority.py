"""``realtime_priority``: the device's loop under SCHED_FIFO, or one warning
and the loop unprivileged; the diagnostics say which, and the process's
threads show it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from .conftest import FIRST_READING_TIMEOUT

pytestmark = pytest.mark.ros


def fifo_threads(pid: int) -> list[int]:
    """The priorities of a process's threads under SCHED_FIFO."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        tid = int(task.name)
        try:
            if os.sched_getscheduler(tid) == os.SCHED_FIFO:
                out.append(os.sched_getparam(tid).sched_priority)
        except (ProcessLookupError, PermissionError):
            continue
    return out


@pytest.mark.parametrize("priority", [0, 5])
def test_the_loop_runs_under_the_priority_asked_or_says_why_not(nodes, probe, priority):
    proc = nodes.start("mcdea_sim_node", {"clock_mode": "free_run", "real_time_factor": 1.0,
                                          "realtime_priority": priority,
                                          "diagnostics_period": 0.2})
    probe.spin_until(lambda: (probe.diag_of("/mcdea_sim_node") or {}).get("scheduling"),
                     FIRST_READING_TIMEOUT, "the device's diagnostics", nodes)
    scheduling = probe.diag_of("/mcdea_sim_node")["scheduling"]
    threads = fifo_threads(proc.pid)
    if priority == 0:
        assert scheduling == "off" and threads == []
    elif scheduling == f"SCHED_FIFO {priority}":
        assert threads == [priority]          # the loop thread alone
    else:                                     # refused: one warning, the loop unprivileged
        assert scheduling == "off" and threads == []
        assert "realtime_priority:" in nodes.logs()
    assert nodes.stop(proc) == 0
