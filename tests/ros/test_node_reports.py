"""What the device node reports about itself and its graph, over real DDS
with the node in its own process, in lockstep (sim_time: the test is the
clock, so nothing here depends on the machine's speed): publishers of the
wrong type on the topics it subscribes, and where a ``~/step`` ended."""

from __future__ import annotations

import pytest

from .conftest import LOCKSTEP_PARAMS

pytestmark = pytest.mark.ros

MS = 1_000_000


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
