"""Fuzz at scale: thousands of random voltage commands over real DDS to the
device node in its own process (issue: "A fuzz test sends many thousands
of random commands over DDS and checks all of this"), in lockstep: the
device on sim_time, paused, advanced only by ~/step (tests/ros/conftest.py
:class:`Lockstep`), so every result is exact and the same on any machine.

The expected outcome of every command is computed here from the value sent,
with the documented policy written out (not by calling the node's code): not
a finite number, or more than ``reject_margin`` outside ``[v_min, v_max]``:
refused, the last good voltage stays; outside the limits but within the
margin: clamped to the nearest limit; otherwise applied as is. The node
counts a clamped command as accepted *and* clamped, so
``received = accepted + rejected``.

Delivery. Commands are RELIABLE but KEEP_LAST(``COMMAND_QOS.depth``), and so
is the device's ``applied_command``, one per command: so each round sends at
most ``depth`` commands in all, interleaved over both membranes, while the
device stands, and waits until the device has answered every one. None can
be lost: every answer (the value received, bit for bit; the volts applied;
accepted or refused; the simulation time) must equal the prediction, and
every counter and both held voltages after the rounds. Rounds draw from all
kinds, from the bad kinds only, near the rails only and valid only. Between
rounds the device steps a few samples, so the commands take effect at
many simulation times.

Then silence: ``command_timeout`` of simulation time after its last good
command each membrane falls back to the safe voltage, exactly then
(counted, warned once each), and the node keeps running. Throughout: every
reading of the 1 kHz grid from the first on, none NaN (REP 117: only an
invalid sample is NaN; out of range is +-Inf), the magnets within their
physical range (Gent locking, no contact), and every reading the one an
offline run of the same simulator here gives with the commands where the
device applied them; the node's warnings are throttled (far fewer lines
than bad commands, no error).

Reproduce a failure with ``MCDEA_FUZZ_SEED=<seed>`` (printed in messages).
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np
import pytest
from std_msgs.msg import Float64

from mcdea_ros.sim_node import STEP_CHUNK, WARN_THROTTLE
from mcdea_sim import scenes
from mcdea_sim.interface import COMMAND_QOS

from .reference import Offline, assert_float32_equal, device_scene

pytestmark = pytest.mark.ros

SEED = int(os.environ.get("MCDEA_FUZZ_SEED", "117"))
WHY = f"(MCDEA_FUZZ_SEED={SEED})"
NODE = "/mcdea_sim_node"
SCENE = scenes.load("paper_case_a")
SENSOR = SCENE.sensor
SIDES = ("I", "II")
MS = 1_000_000   # ns
RATE = 1000.0    # Hz, sensor_rate (the default)

# the node's limits, passed explicitly (they are its defaults)
V_MIN, V_MAX, MARGIN, SAFE = 0.0, 5000.0, 1000.0, 0.0
TIMEOUT = 2.0        # command_timeout, s of simulation time
DEPTH = COMMAND_QOS.depth
ROUNDS = 500         # rounds of 2..DEPTH/2 commands per membrane
STEP_TICKS = 4       # samples the device steps between rounds
#: the kinds each round draws from, in turn
ROUND_KINDS = (None, ("nan", "inf", "huge", "far"), ("near",), ("valid",))

REFUSED, CLAMPED, APPLIED = "refused", "clamped", "applied"


def expected(volts: float) -> tuple[str, float | None]:
    """The documented policy, from the value alone: (outcome, volts applied)."""
    if not math.isfinite(volts):
        return REFUSED, None
    if volts < V_MIN - MARGIN or volts > V_MAX + MARGIN:
        return REFUSED, None
    if volts < V_MIN:
        return CLAMPED, V_MIN
    if volts > V_MAX:
        return CLAMPED, V_MAX
    return APPLIED, volts


def _up(x: float) -> float:
    return float(np.nextafter(x, math.inf))


def _down(x: float) -> float:
    return float(np.nextafter(x, -math.inf))


#: what the generator aims at; the test classifies the values with `expected`
KINDS = ("nan", "inf", "huge", "far", "near", "valid")
WEIGHTS = np.array([0.10, 0.10, 0.10, 0.15, 0.25, 0.30])
BAD_KINDS = ("nan", "inf", "huge", "far")


def draw(rng: np.random.Generator, kind: str) -> float:
    """One random command of a kind: NaN (both signs), +-Inf, huge, beyond the
    margin (down to one ulp), within the margin (one ulp outside a rail up to
    the margin edge), valid (the rails and one ulp inside them included)."""
    def pick(options):
        return options[int(rng.integers(len(options)))]
    if kind == "nan":
        return pick([math.nan, -math.nan, math.copysign(math.nan, -1.0)])
    if kind == "inf":
        return pick([math.inf, -math.inf])
    if kind == "huge":
        return pick([1e300, -1e300, sys.float_info.max, -sys.float_info.max,
                     float(rng.uniform(1.0, 10.0)) * 10.0 ** int(rng.integers(9, 300)) * pick([1, -1])])
    if kind == "far":
        beyond = 10.0 ** rng.uniform(-6.0, 6.0)
        return pick([V_MAX + MARGIN + beyond, V_MIN - MARGIN - beyond,
                     _up(V_MAX + MARGIN), _down(V_MIN - MARGIN)])
    if kind == "near":
        inside = 10.0 ** rng.uniform(-9.0, math.log10(MARGIN))
        return pick([V_MAX + inside, V_MIN - inside, V_MAX + MARGIN, V_MIN - MARGIN,
                     _up(V_MAX), _down(V_MIN), float(rng.uniform(V_MAX, V_MAX + MARGIN)),
                     float(rng.uniform(V_MIN - MARGIN, V_MIN))])
    return pick([float(rng.uniform(V_MIN, V_MAX)), float(rng.uniform(V_MIN, V_MAX)), V_MIN, V_MAX,
                 -0.0, _down(V_MAX), _up(V_MIN), float(rng.uniform(V_MIN, V_MIN + 1.0))])


def random_kinds(rng: np.random.Generator, n: int, kinds=KINDS) -> list[str]:
    if kinds is KINDS:
        return [KINDS[i] for i in rng.choice(len(KINDS), size=n, p=WEIGHTS / WEIGHTS.sum())]
    return [kinds[i] for i in rng.integers(0, len(kinds), size=n)]


def locking_displacement(scene) -> float:
    """|d| (m) at which a membrane reaches the Gent locking stretch,
    I1 - 3 = J, with l1 = lp sqrt(d^2 + L^2) / L and l2 = lp (docs/model.md): the
    end of its physical range (the stress goes to infinity)."""
    dev, gent = scene.device, {e.name: e.params for e in scene.effects}["gent"]
    lp, span = dev.prestretch, dev.frame_radius - dev.magnet_radius
    c = gent.locking + 3.0 - lp**2   # x + 1 / (x lp^2) = c with x = l1^2
    x = (c + math.sqrt(c * c - 4.0 / lp**2)) / 2.0
    return span * math.sqrt(x / lp**2 - 1.0)


COUNTERS = ("commands_received", "commands_accepted", "commands_clamped", "commands_rejected",
            "command_timeouts", "loop_errors", "samples_published")


def counts(diag: dict[str, str]) -> dict[str, int]:
    return {k: int(diag[k]) for k in COUNTERS}


def held_voltages(diag: dict[str, str]) -> list[float]:
    return [float(diag.get(f"voltage_{s}", "nan")) for s in SIDES]


def same(a: float, b: float) -> bool:
    """Equal, or both NaN (a NaN is received as NaN, whatever its sign)."""
    return (math.isnan(a) and math.isnan(b)) or a == b


def offline_replay(events):
    """The device's run offline, as the node makes it: each command applied
    where the simulator stands (as the device answered it), each step to
    ``max(asked, t) + n period`` in the node's chunks, after the command
    timeouts due by then (the node's rule: the safe voltage from the due
    time). The simulator and the timeouts it applied ``[(side, t)]``."""
    offline = Offline(device_scene())
    sim = offline.sim
    asked, last, held, timeouts = 0.0, [None, None], [None, None], []
    for event in events:
        if event[0] == "command":
            _, side, volts, stamp = event
            assert abs(sim.t - stamp) < 2e-9, (sim.t, stamp)   # where the device applied it
            offline.parts.append(sim.set_command(side, volts, at_time=sim.t))
            last[side], held[side] = sim.t, volts
            continue
        target = max(asked, sim.t) + event[1] * 1e-3
        for side in (0, 1):
            if held[side] is None or held[side] == SAFE:
                continue
            due = last[side] + TIMEOUT
            if target >= due:
                at = max(due, sim.t)
                offline.parts.append(sim.set_command(side, SAFE, at_time=at))
                last[side], held[side] = at, SAFE
                timeouts.append((side, at))
        while sim.t < target:
            before = sim.t
            offline.advance(min(target, before + STEP_CHUNK))
            if sim.t <= before:
                break
        asked = target
    return offline, timeouts


def test_fuzz_thousands_of_commands_over_dds(nodes, probe, lockstep):
    rng = np.random.default_rng(SEED)
    lockstep.start({"command_timeout": TIMEOUT, "v_min": V_MIN, "v_max": V_MAX,
                    "reject_margin": MARGIN, "safe_voltage": SAFE})
    log_path = nodes.procs[-1][2]
    wall0 = time.monotonic()
    base = counts(lockstep.diagnostics())
    predicted = {REFUSED: 0, CLAMPED: 0, APPLIED: 0}
    held = [0.0, 0.0]   # both membranes start at 0 V
    events, sent, stood = [], 0, 0   # stood: samples stepped so far
    last_good = [None, None]   # simulation time of each membrane's last accepted command
    msg = Float64()

    for r in range(ROUNDS):
        kinds = ROUND_KINDS[r % len(ROUND_KINDS)]
        queues = []
        for _ in SIDES:
            n = int(rng.integers(2, DEPTH // 2 + 1))
            values = [draw(rng, k) for k in random_kinds(rng, n, kinds or KINDS)]
            if kinds is None and all(expected(v)[0] == REFUSED for v in values):
                values[int(rng.integers(len(values)))] = draw(rng, "valid")
            queues.append(values)
        order = [int(side) for side in rng.permutation([s for s, q in enumerate(queues) for _ in q])]
        start = len(lockstep.applied)
        batch = []
        for side in order:   # interleaved, back to back, the device standing
            msg.data = float(queues[side].pop(0))
            batch.append((side, msg.data))
            lockstep.commands[side].publish(msg)
        sent += len(batch)
        answered = start + len(batch)
        lockstep.wait(lambda n=answered: len(lockstep.applied) >= n,
                      f"round {r}: the answers of {len(batch)} commands {WHY}")
        answers = lockstep.applied[start:]
        assert len(answers) == len(batch), f"round {r} {WHY}: {answers}"
        for side in (0, 1):   # in order per membrane (one topic each)
            mine = [v for s_, v in batch if s_ == side]
            theirs = [a for a in answers if int(a[0]) == side]
            assert len(theirs) == len(mine), f"round {r} {WHY}: side {side} {theirs}"
            for volts, (_, stamp, received, applied, accepted) in zip(mine, theirs, strict=True):
                outcome, want = expected(volts)
                predicted[outcome] += 1
                what = f"round {r} {WHY}: {volts!r} V on side {side}: {received, applied, accepted}"
                assert same(received, volts), what
                # where the device stands: on or just before the last step's target
                # (its adaptive integrator's last point), the offline run checks it
                assert stood - 1 < (stamp - lockstep.ORIGIN_NS * 1e-9) * 1e3 <= stood + 1e-6, what
                if outcome == REFUSED:
                    assert accepted == 0.0, what
                else:
                    assert accepted == 1.0 and applied == want, what
                    held[side] = want
                    last_good[side] = stamp
                    events.append(("command", side, want, stamp - lockstep.ORIGIN_NS * 1e-9))
        lockstep.step(STEP_TICKS)
        events.append(("step", STEP_TICKS))
        stood += STEP_TICKS
        assert len(lockstep.applied) == start + len(batch), \
            f"round {r} {WHY}: a command timeout during the fuzz: {lockstep.applied[start + len(batch):]}"
    # a last good command on each membrane (not the safe voltage): both time out
    for side in (0, 1):
        volts = 1234.5 + 111.0 * side
        _, stamp, received, applied, accepted = lockstep.command(side, volts)
        assert (received, applied, accepted) == (volts, volts, 1.0)
        sent, predicted[APPLIED], held[side], last_good[side] = sent + 1, predicted[APPLIED] + 1, volts, stamp
        events.append(("command", side, volts, stamp - lockstep.ORIGIN_NS * 1e-9))
    # a status counting the two commands sent after the last step (one from
    # before them may still arrive first): waited for, then every counter exact
    lockstep.diagnostics()
    lockstep.wait(lambda: int(lockstep.probe.diag_of(lockstep.node)["commands_received"])
                  - base["commands_received"] >= sent, "a status with the last two commands")
    d = {k: v - base[k] for k, v in counts(lockstep.probe.diag_of(lockstep.node)).items()}
    got = (d["commands_received"], d["commands_rejected"], d["commands_clamped"], d["commands_accepted"])
    want = (sent, predicted[REFUSED], predicted[CLAMPED], predicted[CLAMPED] + predicted[APPLIED])
    assert got == want, f"{WHY}: (received, rejected, clamped, accepted) {got} != {want}"
    assert d["command_timeouts"] == 0, d
    assert held_voltages(lockstep.diagnostics()) == held, f"{WHY}: held {held}"

    # ---- silence: the command timeout, exactly TIMEOUT after the last good command
    start = len(lockstep.applied)
    for _ in range(round(TIMEOUT / 0.1) + 10):
        lockstep.step(100)
        events.append(("step", 100))
    timeouts = lockstep.applied[start:]
    want_timeouts = [(side, last_good[side] + TIMEOUT) for side in (0, 1)]
    assert len(timeouts) == 2, (timeouts, want_timeouts)
    for (side, at), (a_side, stamp, _, applied, accepted) in zip(
            want_timeouts, sorted(timeouts), strict=True):
        assert (int(a_side), applied, accepted) == (side, SAFE, 1.0)
        assert stamp == pytest.approx(at, abs=2e-9), (stamp, at)
    final = lockstep.diagnostics()
    assert held_voltages(final) == [SAFE, SAFE]
    d = {k: v - base[k] for k, v in counts(final).items()}
    assert d["command_timeouts"] == len(want_timeouts) and d["commands_received"] == sent, d
    assert d["commands_accepted"] + d["commands_rejected"] == d["commands_received"], d
    assert d["loop_errors"] == 0 and final["fault_I"] == "False" and final["fault_II"] == "False", final
    assert final["_level"] == 0, final["_message"]
    wall = time.monotonic() - wall0
    assert nodes.stop(lockstep.proc) == 0, nodes.logs()

    # ---- readings: every sample, never NaN, the magnets in their range, exact
    offline, replayed = offline_replay(events)
    origin_s = lockstep.ORIGIN_NS * 1e-9
    assert [(s_, round(t + origin_s, 6)) for s_, t in replayed] == \
        [(s_, round(t, 6)) for s_, t in want_timeouts]
    t_ref, d_I, d_II = offline.displacements()
    d_lock = locking_displacement(SCENE)
    sign = (-1.0, 1.0)   # documented: range_I = standoff - d_I, range_II = standoff + d_II
    for side, name in enumerate(SIDES):
        stamps, ranges = lockstep.arrays(side)
        what = f"laser_{name} {WHY}"
        assert not np.any(np.isnan(ranges)), f"{what}: a NaN reading while the device is valid"
        np.testing.assert_array_equal(stamps, stamps[0] + MS * np.arange(len(stamps)), err_msg=what)
        np.testing.assert_array_equal(stamps, lockstep.ORIGIN_NS + np.rint(t_ref * 1e9).astype(np.int64),
                                      err_msg=what)
        assert_float32_equal(ranges, SENSOR.standoff + sign[side] * (d_I, d_II)[side])
        finite = np.isfinite(ranges)
        assert np.all((ranges[finite] >= SENSOR.min_range) & (ranges[finite] <= SENSOR.max_range)), what
        d_side = (ranges[finite] - SENSOR.standoff) * sign[side]
        assert np.all(np.abs(d_side) < d_lock), \
            f"{what}: displacement {d_side.min()} .. {d_side.max()} m, beyond Gent locking at {d_lock} m"
    assert np.all(SCENE.device.gap + d_I - d_II > 0), "the magnets touched or passed"
    assert len(t_ref) == lockstep.published

    # ---- logging throttled ----------------------------------------------------
    warnings = [line for line in log_path.read_text().splitlines() if "[WARN]" in line or "[ERROR]" in line]
    refused = [line for line in warnings if "refused" in line]
    clamped = [line for line in warnings if "clamped to" in line]
    timeout_lines = [line for line in warnings if "no command for" in line]
    bad = d["commands_rejected"] + d["commands_clamped"]
    per_site = wall / WARN_THROTTLE + 2   # one line per throttle period and call site
    assert bad > 1000
    assert refused and clamped and len(timeout_lines) == len(want_timeouts), "\n".join(warnings)
    assert len(refused) <= per_site and len(clamped) <= per_site, "\n".join(warnings)
    assert len(warnings) < 100 + wall, f"{len(warnings)} warning lines for {bad} bad commands"
    assert not [line for line in warnings if "[ERROR]" in line], "\n".join(warnings)
    print(f"\nfuzz seed {SEED}: {sent} commands in {ROUNDS} rounds, {wall:.1f} s; node {d}; "
          f"predicted {predicted}; {len(t_ref)} readings per laser equal to the offline run; "
          f"timeouts at {want_timeouts}; {len(warnings)} warning lines for {bad} bad commands")
