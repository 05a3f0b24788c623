"""The resonance tracker node over real DDS, in lockstep with the device.

The device node (sim_time, paused, advanced by ``~/step``) and
``mcdea_resonance_node`` (managed: configured and activated by this test)
run in their own processes. An offline run here of the same device (held
at 0 V until commanded, its step capped as the node caps it) fed reading by
reading to the core's :class:`~mcdea_sim.studies.control.StreamTracker`
says when the node will answer: the test steps the device to each reading
that ends a window, waits for the node's commands and for the device to
have them (their start lies ahead, so the device applies each where it
says), and goes on. So the loop is the same on any machine: every command
the node sends and every state it reports is the offline one, and it locks
on the in-phase resonance of case (a) from 60 Hz.
"""

from __future__ import annotations

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from std_msgs.msg import Float64MultiArray

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim import interface, scenes
from mcdea_sim.studies import control

from .conftest import FIRST_READING_TIMEOUT
from .reference import device_scene

pytestmark = pytest.mark.ros

NODE = "/mcdea_resonance_node"
START_HZ = 60.0
SETPOINT = 1.0e-3
START_TIME = 0.1       # s of simulation time: the drive starts here
LEAD = 0.005           # s: a window's commands start this long after its last reading
DURATION = 2.6         # s of simulation time after the start
MS = 1e-3


def offline_reference():
    """The loop offline: the device's simulator advanced reading by reading
    (1 ms), each reading as the node gets it (a float32 range, converted
    back), the stream tracker's commands applied at their start. Returns
    the events ``(reading time, start, commands, state)`` in order."""
    device = device_scene()
    standoff = device.sensor.standoff
    scene = scenes.load("paper_case_a", {"drive.freq": START_HZ})
    stream = control.StreamTracker(control.tracker_for_scene(
        scene, control.TrackerParams(setpoint=SETPOINT)), LEAD, MS)
    sim = device.simulator(sample_period=MS)
    events = []
    pending: list = []
    t_end = START_TIME + DURATION
    k = 0
    while k * MS < t_end:
        k += 1
        samples = sim.advance(k * MS) if sim.t < k * MS else None
        for t, d in (zip(samples.t, samples.column("d_I"), strict=True) if samples else ()):
            pending.append((float(t), standoff - float(np.float32(standoff - d))))
        while pending:
            t, x = pending.pop(0)
            if not stream.started:
                if t >= START_TIME - LEAD - 1e-12:
                    start, commands = stream.start(START_TIME - LEAD)
                    events.append((t, start, commands, None))
                    for side, command in commands:
                        before, _ = sim.set_waveform(side, command, at_time=start)
                        pending.extend((float(tt), standoff - float(np.float32(standoff - dd)))
                                       for tt, dd in zip(before.t, before.column("d_I"),
                                                         strict=True))
                continue
            out = stream.reading(t, x)
            if out is None:
                continue
            state, start, commands = out
            events.append((t, start, commands, state))
            for side, command in commands:
                before, _ = sim.set_waveform(side, command, at_time=start)
                pending.extend((float(tt), standoff - float(np.float32(standoff - dd)))
                               for tt, dd in zip(before.t, before.column("d_I"), strict=True))
    return events


def transition(probe, nodes, transition_id: int) -> bool:
    request = ChangeState.Request(transition=Transition(id=transition_id))
    return probe.call(ChangeState, f"{NODE}/change_state", request,
                      timeout=FIRST_READING_TIMEOUT, procs=nodes).success


def test_the_node_tracks_as_the_offline_loop_does(nodes, probe, lockstep):
    events = offline_reference()
    sent: list[dict] = []
    probe.node.create_subscription(
        Float64MultiArray, "/membrane_I/waveform",
        lambda m: sent.append(dict(zip(m.layout.dim[0].label.split(","), m.data))),
        qos_profile(interface.COMMAND_QOS))
    states: list[dict] = []
    probe.node.create_subscription(
        Float64MultiArray, f"{NODE}/state",
        lambda m: states.append(dict(zip(m.layout.dim[0].label.split(","), m.data))), 100)
    lockstep.start()
    nodes.start("mcdea_resonance_node", {"scene": "paper_case_a", "set": [f"drive.freq={START_HZ}"],
                                         "setpoint": SETPOINT, "command_lead": LEAD,
                                         "start_time": START_TIME, "reliable_readings": True})
    assert transition(probe, nodes, Transition.TRANSITION_CONFIGURE)
    assert transition(probe, nodes, Transition.TRANSITION_ACTIVATE)
    probe.spin_until(lambda: probe.node.count_publishers("/membrane_I/waveform") >= 1
                     and probe.node.count_publishers(f"{NODE}/state") >= 1
                     and probe.node.count_subscribers("/laser_I/range") >= 2,
                     FIRST_READING_TIMEOUT, "the node's endpoints", nodes)
    # the node learns the device's time base from its applied state (transient local)
    probe.spin_until(lambda: "the device's time base" in nodes.logs(), FIRST_READING_TIMEOUT,
                     "the node to learn the device's time base", nodes)
    # the device's subscription must have matched the node's waveform publisher
    # before its first command (volatile: lost otherwise; a lost one times out
    # below, on the device's count); no event tells the test, so this margin
    probe.spin_for(2.0)

    now = 0

    def step_past(t: float) -> None:
        """Step until the reading at ``t`` is out (the device ends a step at
        its last whole integration step before the target: a tick more)."""
        nonlocal now
        want = lockstep.ORIGIN_NS + round(t * 1e9)
        ticks = round(t / MS) - now
        while not lockstep.readings[0] or lockstep.readings[0][-1][0] < want:
            lockstep.step(max(ticks, 1))
            now += max(ticks, 1)
            ticks = 1

    for number, (t, start, commands, _) in enumerate(events, 1):
        step_past(t)
        lockstep.wait(lambda number=number: len(sent) >= number,
                      f"the node's command {number} after the reading at {t:.3f} s")
        lockstep.wait(lambda number=number: int((lockstep.probe.diag_of(lockstep.node) or {})
                                                .get("waveforms_received", 0)) >= number,
                      f"the device to receive command {number}")
    step_past(START_TIME + DURATION)
    diag = lockstep.diagnostics()
    assert int(diag["waveforms_late"]) == 0 and int(diag["waveforms_refused"]) == 0, diag
    assert int(diag["waveforms_applied"]) >= len(events), diag

    # every command as the offline loop gives it, starting where it says
    assert len(sent) == len(events), (len(sent), len(events))
    for got, (_, start, commands, _) in zip(sent, events, strict=True):
        want = dict(zip(*commands[0][1].fields()))
        assert got["start"] == pytest.approx(start, abs=1e-12)
        for key in ("dc", "phase"):
            assert got[key] == want[key], key
        for key in ("amplitude", "frequency"):
            assert got[key] == pytest.approx(want[key], rel=1e-6), key
    probe.spin_until(lambda: len(states) >= len(events) - 1, 30.0, "the node's states", nodes)
    want_states = [e[3] for e in events[1:]]
    for got, want in zip(states, want_states, strict=True):
        assert got["time"] == pytest.approx(want.time, abs=1e-12)
        assert got["frequency"] == pytest.approx(want.frequency, rel=1e-6)
        assert got["locked"] == float(want.locked)
    # the behaviour: locked at the end, on the set-point
    assert states[-1]["locked"] == 1.0
    assert abs(states[-1]["amplitude"] / SETPOINT - 1.0) <= 0.01
    first_lock = next(s["time"] for s in states if s["locked"] == 1.0)
    assert first_lock - START_TIME <= 2.5
