"""The managed device node (mcdea_sim_lifecycle_node) driven through its
lifecycle over real DDS from this process, as a lifecycle manager does:
nothing is published before activate, deactivate stops the readings and
keeps the device's state, cleanup removes the endpoints, a refused
configure leaves it unconfigured with one line in the log."""

from __future__ import annotations

import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from std_msgs.msg import Float64

from mcdea_sim import scenes

from .conftest import FIRST_READING_TIMEOUT
from .reference import static_equilibrium
from .test_sim_node import d_from_range_I

pytestmark = pytest.mark.ros

SCENE = scenes.load("paper_case_a")
NODE = "/mcdea_sim_node"


def state_of(probe, nodes) -> int:
    return probe.query(GetState, f"{NODE}/get_state", GetState.Request(), procs=nodes).current_state.id


def transition(probe, nodes, transition_id: int) -> bool:
    request = ChangeState.Request(transition=Transition(id=transition_id))
    # configure compiles (seconds on a busy machine)
    return probe.call(ChangeState, f"{NODE}/change_state", request, timeout=FIRST_READING_TIMEOUT,
                      procs=nodes).success


def test_transitions_start_stop_and_release_the_device(nodes, probe):
    laser_I = probe.ranges("laser_I/range")
    applied = probe.applied_states("membrane_I/applied_state")
    cmd = probe.voltage_publisher("membrane_I/voltage")
    proc = nodes.start("mcdea_sim_lifecycle_node", {"command_timeout": 0.0,
                                                   "diagnostics_period": 0.2})
    assert state_of(probe, nodes) == State.PRIMARY_STATE_UNCONFIGURED
    assert probe.node.count_publishers("laser_I/range") == 0

    assert transition(probe, nodes, Transition.TRANSITION_CONFIGURE)
    assert state_of(probe, nodes) == State.PRIMARY_STATE_INACTIVE
    probe.spin_until(lambda: (probe.diag_of(NODE) or {}).get("state") == "inactive", 10.0,
                     "diagnostics while inactive", nodes)
    assert probe.node.count_publishers("laser_I/range") == 1
    probe.spin_for(0.5)
    assert len(laser_I) == 0, "nothing published before activate"

    assert transition(probe, nodes, Transition.TRANSITION_ACTIVATE)
    probe.spin_until(lambda: len(laser_I) >= 200, 20.0, "readings once active", nodes)
    probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0, "command discovery", nodes)
    cmd.publish(Float64(data=3000.0))
    # on the device's time (the applied state's stamp), not the wall clock
    # (the step response settles to 2 um in about 1.5 s: readings from 2 s on)
    settled = probe.wait_applied(applied, 3000.0, nodes) + 2_000_000_000
    probe.spin_until(lambda: laser_I.arrays()[0][-1] >= settled + 50_000_000, 60.0,
                     "readings 2 s after the command", nodes)
    d_3kv = static_equilibrium(SCENE, 3000.0, 0.0)[0]
    stamps, values = laser_I.arrays()
    assert (stamps >= settled).sum() >= 10   # best effort: most of the 50 come
    assert d_from_range_I(values[stamps >= settled]) == pytest.approx(d_3kv, abs=2e-6)

    assert transition(probe, nodes, Transition.TRANSITION_DEACTIVATE)
    probe.spin_for(0.3)
    n_inactive = len(laser_I)
    probe.spin_for(1.0)
    assert len(laser_I) == n_inactive, "no readings while inactive"
    probe.spin_until(lambda: probe.diag_of(NODE)["state"] == "inactive", 5.0, "inactive", nodes)
    t_inactive = probe.diag_of(NODE)["sim_time"]
    probe.spin_for(0.5)
    assert probe.diag_of(NODE)["sim_time"] == t_inactive, "simulation time stands still"

    assert transition(probe, nodes, Transition.TRANSITION_ACTIVATE)
    probe.spin_until(lambda: len(laser_I) >= n_inactive + 200, 20.0, "readings again", nodes)
    # the state was kept: still at the 3 kV equilibrium, the command counted once
    after = d_from_range_I(laser_I.arrays()[1][n_inactive:n_inactive + 50])
    assert after == pytest.approx(d_3kv, abs=2e-6)
    probe.spin_until(lambda: probe.diag_of(NODE)["state"] == "running", 5.0, "running", nodes)
    assert probe.diag_of(NODE)["commands_received"] == "1"
    assert float(probe.diag_of(NODE)["voltage_I"]) == 3000.0

    assert transition(probe, nodes, Transition.TRANSITION_DEACTIVATE)
    assert transition(probe, nodes, Transition.TRANSITION_CLEANUP)
    assert state_of(probe, nodes) == State.PRIMARY_STATE_UNCONFIGURED
    probe.spin_until(lambda: probe.node.count_publishers("laser_I/range") == 0, 10.0,
                     "the endpoints released", nodes)
    assert probe.node.count_subscribers("membrane_I/voltage") == 0
    # configured again from scratch: a new device at rest
    assert transition(probe, nodes, Transition.TRANSITION_CONFIGURE)
    assert transition(probe, nodes, Transition.TRANSITION_ACTIVATE)
    n = len(laser_I)
    probe.spin_until(lambda: len(laser_I) >= n + 100, 20.0, "readings of the new device", nodes)
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    assert d_from_range_I(laser_I.arrays()[1][n:]) == pytest.approx(d_rest, abs=2e-8)
    assert transition(probe, nodes, Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert state_of(probe, nodes) == State.PRIMARY_STATE_FINALIZED
    assert nodes.stop(proc) == 0, nodes.logs()


def test_a_refused_configure_stays_unconfigured_with_one_line(nodes, probe):
    """use_sim_time with free_run: configure fails, the node says why in one
    line and stays unconfigured (the manager can fix the launch and retry)."""
    nodes.start("mcdea_sim_lifecycle_node", {"clock_mode": "free_run", "use_sim_time": True})
    assert state_of(probe, nodes) == State.PRIMARY_STATE_UNCONFIGURED
    assert not transition(probe, nodes, Transition.TRANSITION_CONFIGURE)
    assert state_of(probe, nodes) == State.PRIMARY_STATE_UNCONFIGURED
    log = nodes.procs[-1][2].read_text()
    refused = [line for line in log.splitlines() if "configure refused" in line]
    assert len(refused) == 1 and "contradict" in refused[0], log
    assert "Traceback" not in log
