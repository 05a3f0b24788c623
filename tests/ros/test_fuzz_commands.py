"""Fuzz at scale: many thousands of random voltage commands over real DDS to
the device node in its own process (issue: "A fuzz test sends many thousands
of random commands over DDS and checks all of this").

The expected outcome of every command is computed here from the value sent,
with the documented policy written out (not by calling the node's code): not
a finite number, or more than ``reject_margin`` outside ``[v_min, v_max]``:
refused, the last good voltage stays; outside the limits but within the
margin: clamped to the nearest limit; otherwise applied as is. The node
counts a clamped command as accepted *and* clamped, so
``received = accepted + rejected``.

Delivery. Commands are RELIABLE but KEEP_LAST(``COMMAND_QOS.depth``) on both
ends: a burst of more than ``depth`` commands on one topic, faster than the
node's executor takes them, loses the older ones inside DDS before the node
sees them. The newest always arrives, but when a flood overran the
transport DDS repairs it only at the writer's next heartbeat, seconds later
(the command timeout may fire meanwhile, which is then expected). So there
are two kinds of bursts:

* counted rounds: up to ``depth`` commands per membrane back to back (tens
  of kHz, far faster than the 1 kHz step rate), then wait until
  /diagnostics shows them all taken. At most ``depth`` commands per topic
  are ever in flight, so none can be lost: ``commands_received`` must equal
  the number sent and every counter and both held voltages must equal the
  prediction after every round;
* floods: thousands of commands as fast as Python publishes, most of them
  dropped by DDS. Each ends with a sentinel (a valid, distinct voltage) on
  each membrane, which arrives last. Like a controller that keeps sending
  its setpoint, the test sends both sentinels again every
  ``REPUBLISH`` s until the node has held each of them: a fresh sample goes
  out at once, where the repair of a lost one waits for the writer's next
  heartbeat (2-3 s when this machine is loaded). Sending again does not
  always help at once (once it took 14 sends over 1.8 s), and once, under
  the full suite and before the test sent again, a sentinel had not
  arrived after 13 s; so the test waits up to ``SENTINEL_WAIT``. Once both
  are held and the count has stood still for ``QUIET`` s the counts are
  final. A flood of one class (all refused, all clamped, all valid) must
  add exactly what the node received to that class, the sentinels received
  (2 up to the number sent) apart; a mixed flood bounds each class by what
  was sent of it.

Then silence: after ``command_timeout`` both membranes fall back to the safe
voltage (counted, warned once each) and the node keeps running. Throughout:
readings keep arriving at about 1 kHz with no gap in their stamps, none is
NaN (REP 117: only an invalid sample is NaN; out of range is +-Inf), the
magnets stay within their physical range (Gent locking, no contact), the
loop does not slip and its late ticks stay a small fraction (compared with
an idle stretch measured just before, as the machine is shared), and the
node's warnings are throttled (far fewer lines than bad commands, no error).

The readings are taken raw from a node outside the probe's executor and
decoded after the run: a Python callback per reading costs more CPU than
the device node itself, and that alone made ticks late.

Reproduce a failure with ``MCDEA_FUZZ_SEED=<seed>`` (printed in messages).
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Range
from std_msgs.msg import Float64

from mcdea_ros.sim_node import WARN_THROTTLE
from mcdea_sim import scenes
from mcdea_sim.interface import COMMAND_QOS

from .conftest import FIRST_READING_TIMEOUT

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
DIAG_PERIOD = 0.05   # s, the shortest the node allows
DEPTH = COMMAND_QOS.depth
ROUNDS = 300         # counted rounds of 5..DEPTH commands per membrane
FLOOD = 2000         # commands per flood (both membranes)
#: late ticks during the fuzz below this fraction, or (a busier machine) twice
#: the idle fraction measured just before plus 1 %
LATE_FRACTION = 0.05
IDLE = 2.0           # s without commands before the fuzz
MAX_STAMP_GAP = 0.05     # s between consecutive reading stamps
MAX_ARRIVAL_GAP = 0.5    # s between readings arriving (max_lag: beyond, the node slips)
REPUBLISH = 0.25     # s between sends of a flood's sentinels until the node holds them
QUIET = 0.5          # s without a new command counted before a flood's counts are final
SENTINEL_WAIT = 30.0  # s: a blocked writer has been seen to hold a flood's newest sample 13 s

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


class Readings:
    """Both lasers' readings as raw CDR with their DDS reception info, taken
    every 10 ms by a timer of the probe from a node outside its executor: a
    Python callback per reading (2 kHz) would cost the shared machine more
    than the device node itself. Decoded after the run."""

    def __init__(self, probe) -> None:
        self.node = rclpy.create_node("fuzz_readings", context=probe.context)
        qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST, depth=20000)
        self.subs = [self.node.create_subscription(Range, f"laser_{s}/range", lambda _: None, qos,
                                                   raw=True) for s in SIDES]
        self.raw: list[list[tuple[bytes, dict]]] = [[], []]
        self.timer = probe.node.create_timer(0.01, self.take)

    def take(self) -> None:
        for sub, out in zip(self.subs, self.raw, strict=True):
            with sub.handle:
                while (got := sub.handle.take_message(Range, True)) is not None:
                    out.append(got)

    def count(self, side: int) -> int:
        return len(self.raw[side])

    def decode(self, side: int):
        """stamps (ns), ranges (m), reception times (ns, system clock), sequence numbers."""
        msgs = [deserialize_message(data, Range) for data, _ in self.raw[side]]
        stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs],
                          dtype=np.int64)
        ranges = np.array([m.range for m in msgs], dtype=float)
        received = np.array([info["received_timestamp"] for _, info in self.raw[side]], dtype=np.int64)
        seq = np.array([info["publication_sequence_number"] for _, info in self.raw[side]], dtype=np.int64)
        return stamps, ranges, received, seq


@pytest.fixture
def readings(probe):
    r = Readings(probe)
    yield r
    r.timer.cancel()
    r.node.destroy_node()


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
            "command_timeouts", "ticks", "late_ticks", "slips", "loop_errors", "samples_published",
            "steps")


def counts(diag: dict[str, str]) -> dict[str, int]:
    return {k: int(diag[k]) for k in COUNTERS}


def minus(a: dict[str, int], b: dict[str, int]) -> dict[str, int]:
    return {k: a[k] - b[k] for k in COUNTERS}


def held_voltages(diag: dict[str, str]) -> list[float]:
    return [float(diag.get(f"voltage_{s}", "nan")) for s in SIDES]


def await_sentinels(probe, nodes, diag, publish, sentinels, what: str) -> tuple[int, float, float]:
    """Wait until the node has held each membrane's sentinel, sending both
    again every :data:`REPUBLISH` s until it has, then until the command
    count has stood still for :data:`QUIET` s. Returns the number of sends
    after the first, and when (monotonic) the last was sent and both were held."""
    seen = [False, False]
    resent = 0
    last_send = time.monotonic()
    next_send = last_send + REPUBLISH

    def held_both() -> bool:
        nonlocal resent, last_send, next_send
        held = held_voltages(diag())
        for side in (0, 1):
            seen[side] = seen[side] or held[side] == sentinels[side]
        if not all(seen) and time.monotonic() >= next_send:
            for side in (0, 1):
                publish(side, sentinels[side])
            resent += 2
            last_send = time.monotonic()
            next_send = last_send + REPUBLISH
        return all(seen)

    probe.spin_until(held_both, SENTINEL_WAIT, what, nodes)
    t_held = time.monotonic()
    last = [diag().get("commands_received"), t_held]

    def quiet() -> bool:
        now = diag().get("commands_received")
        if now != last[0]:
            last[:] = [now, time.monotonic()]
        return time.monotonic() - last[1] >= QUIET

    probe.spin_until(quiet, 15.0, f"{what}: the command count to stand still", nodes)
    return resent, last_send, t_held


def test_fuzz_thousands_of_commands_over_dds(nodes, probe, readings):
    rng = np.random.default_rng(SEED)
    pubs = [probe.voltage_publisher(f"membrane_{s}/voltage") for s in SIDES]   # COMMAND_QOS
    sim = nodes.start("mcdea_sim_node", {
        "command_timeout": TIMEOUT, "diagnostics_period": DIAG_PERIOD, "sensor_rate": RATE,
        "v_min": V_MIN, "v_max": V_MAX, "reject_margin": MARGIN, "safe_voltage": SAFE})
    log_path = nodes.procs[-1][2]
    diag = lambda: probe.diag_of(NODE) or {}
    probe.spin_until(lambda: readings.count(0) and readings.count(1), FIRST_READING_TIMEOUT,
                     "first readings", nodes)
    probe.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), 10.0,
                     "command discovery", nodes)
    probe.spin_until(lambda: "ticks" in diag(), 10.0, "diagnostics", nodes)
    probe.spin_for(0.3)

    # late ticks without commands, the same machine load: the yardstick
    idle = counts(diag())
    probe.spin_for(IDLE)
    marks = {"start": counts(diag())}
    base = marks["start"]
    idle = minus(base, idle)
    idle_fraction = idle["late_ticks"] / max(idle["ticks"], 1)
    sim_t0, wall0, stamp0 = float(diag()["sim_time"]), time.monotonic(), time.time_ns()
    msg = Float64()
    predicted = {REFUSED: 0, CLAMPED: 0, APPLIED: 0}
    held = [0.0, 0.0]   # both membranes start at 0 V
    sent = 0

    def publish(side: int, volts: float) -> None:
        msg.data = float(volts)
        pubs[side].publish(msg)

    # ---- counted rounds: nothing can be lost, every counter predicted --------
    for r in range(ROUNDS):
        queues = []
        for _ in SIDES:
            values = [draw(rng, k) for k in random_kinds(rng, int(rng.integers(5, DEPTH + 1)))]
            if all(expected(v)[0] == REFUSED for v in values):
                # a good command per membrane and round: no timeout during the fuzz
                values[int(rng.integers(len(values)))] = draw(rng, "valid")
            queues.append(values)
        batch = []
        for side in rng.permutation([s for s, q in enumerate(queues) for _ in q]):  # interleaved
            volts = queues[side].pop(0)
            batch.append((int(side), volts))
            publish(side, volts)
            outcome, applied = expected(volts)
            predicted[outcome] += 1
            if applied is not None:
                held[side] = applied
        sent += len(batch)
        total = str(base["commands_received"] + sent)
        probe.spin_until(lambda total=total: diag().get("commands_received") == total, 10.0,
                         f"round {r}: all {sent} commands counted {WHY}", nodes)
        d = minus(counts(diag()), base)
        got = (d["commands_rejected"], d["commands_clamped"], d["commands_accepted"])
        want = (predicted[REFUSED], predicted[CLAMPED], predicted[CLAMPED] + predicted[APPLIED])
        assert got == want, f"round {r} {WHY}: (rejected, clamped, accepted) {got} != {want}; {batch}"
        assert d["command_timeouts"] == 0, f"round {r} {WHY}: a command timeout during the fuzz"
        assert held_voltages(diag()) == held, f"round {r} {WHY}: held {held_voltages(diag())} != {held}; {batch}"
    marks["rounds"] = counts(diag())
    rounds_sent, rounds_wall = sent, time.monotonic() - wall0

    # ---- floods: as fast as possible; DDS keeps the newest DEPTH per topic ----
    floods, flood_timeouts = [], 0
    sentinel = 1234.5   # + 111 V each: valid, never drawn (uniform floats), never held before
    for kinds in 2 * (BAD_KINDS, ("near",), ("valid",), KINDS):
        before = counts(diag())
        sides = rng.integers(0, 2, size=FLOOD)
        values = [draw(rng, k) for k in random_kinds(rng, FLOOD, kinds)]
        classes = [expected(v)[0] for v in values]
        t_flood = time.monotonic()
        for side, volts in zip(sides, values, strict=True):
            publish(int(side), volts)
        sentinels = []
        for side in (0, 1):
            sentinel += 111.0
            sentinels.append(sentinel)
            publish(side, sentinel)
        t_flood_end = time.monotonic()
        resent, t_sent, t_held = await_sentinels(probe, nodes, diag, publish, sentinels,
                                                 f"the sentinels of flood {kinds} {WHY}")
        t_settle = t_held - t_flood_end
        sent += FLOOD + 2 + resent
        d = minus(counts(diag()), before)
        n = d["commands_received"]
        n_class = {c: classes.count(c) for c in (REFUSED, CLAMPED, APPLIED)}
        floods.append((kinds, n, round(t_flood_end - t_flood, 3), round(t_settle, 3), resent))
        what = (f"flood {kinds} {WHY}: {d}, sent {n_class} + 2 sentinels + {resent} again, "
                f"settled in {t_settle:.3f} s")
        # the sentinels are sent again until they are held, so normally no
        # timeout; should the transport stay blocked longer, each membrane
        # times out at most once before its sentinel arrives
        if t_settle < TIMEOUT - 0.2:
            assert d["command_timeouts"] == 0, what
        assert d["command_timeouts"] <= 2, what
        flood_timeouts += d["command_timeouts"]
        assert 2 <= n <= FLOOD + 2 + resent, what
        assert d["commands_accepted"] + d["commands_rejected"] == n, what
        if len(n_class) - list(n_class.values()).count(0) == 1:   # one class: all received are in it
            only = classes[0]
            # the sentinels (valid) are the only accepted and unclamped commands
            # besides the flood's own valid ones
            if only == REFUSED:
                sentinels_received = d["commands_accepted"]
                assert d["commands_clamped"] == 0, what
                # refused: at most the flood (the sentinels are valid), against what was sent
                assert d["commands_rejected"] <= FLOOD, what
                assert 2 <= sentinels_received <= 2 + resent, what
            elif only == CLAMPED:
                sentinels_received = n - d["commands_clamped"]
                assert d["commands_rejected"] == 0 and d["commands_accepted"] == n, what
                assert 2 <= sentinels_received <= 2 + resent, what
            else:   # the sentinels are indistinguishable from the valid flood
                assert d["commands_rejected"] == 0 and d["commands_clamped"] == 0, what
                assert d["commands_accepted"] == n, what
        else:
            assert d["commands_rejected"] <= n_class[REFUSED], what
            assert d["commands_clamped"] <= n_class[CLAMPED], what
            assert d["commands_accepted"] - d["commands_clamped"] <= n_class[APPLIED] + 2 + resent, what
    marks["floods"] = counts(diag())

    # ---- silence: after the command timeout both membranes at the safe voltage
    t_last = t_sent   # the last commands (sentinels) were sent then, applied later
    probe.spin_until(lambda: int(diag()["command_timeouts"]) - marks["floods"]["command_timeouts"] >= 2,
                     TIMEOUT + 5.0, f"the command timeout on both membranes {WHY}", nodes)
    t_timeout = time.monotonic() - t_last
    assert TIMEOUT <= t_timeout <= TIMEOUT + t_settle + 1.5, f"timeout after {t_timeout:.3f} s of silence"
    assert held_voltages(diag()) == [SAFE, SAFE]
    n_at_timeout = [readings.count(0), readings.count(1)]
    probe.spin_for(1.0)   # the node keeps running after the timeout
    final = diag()
    marks["end"] = counts(final)
    wall, stamp1 = time.monotonic() - wall0, time.time_ns()
    assert nodes.stop(sim) == 0, nodes.logs()
    readings.take()
    d = minus(marks["end"], base)

    # ---- every command accounted for ------------------------------------------
    assert d["commands_received"] == rounds_sent + sum(f[1] for f in floods), d
    assert d["commands_accepted"] + d["commands_rejected"] == d["commands_received"], d
    # once per membrane in the silence, none in the rounds
    assert d["command_timeouts"] == 2 + flood_timeouts, f"{d} {WHY}"
    assert d["loop_errors"] == 0 and final["fault_I"] == "False" and final["fault_II"] == "False", final
    assert final["_level"] == 0, final["_message"]

    # ---- the loop kept stepping in real time ----------------------------------
    sim_elapsed = float(final["sim_time"]) - sim_t0
    assert sim_elapsed == pytest.approx(wall, abs=0.1 + 0.05 * wall), (sim_elapsed, wall)
    assert d["steps"] > 0 and d["samples_published"] >= 0.9 * RATE * sim_elapsed, d
    assert d["slips"] == 0, d
    assert d["ticks"] >= 0.5 * RATE * wall, d
    late = {phase: minus(marks[phase], marks[prev]) for prev, phase in
            (("start", "rounds"), ("rounds", "floods"), ("floods", "end"))}
    late = {"idle": f"{idle['late_ticks']}/{idle['ticks']}",
            **{phase: f"{c['late_ticks']}/{c['ticks']}" for phase, c in late.items()}}
    late_fraction = d["late_ticks"] / d["ticks"]
    assert late_fraction < max(LATE_FRACTION, 2.0 * idle_fraction + 0.01), f"late ticks {late}"

    # ---- readings: kept arriving, never NaN, the magnets in their range -------
    d_lock = locking_displacement(SCENE)
    sign = (-1.0, 1.0)   # documented: range_I = standoff - d_I, range_II = standoff + d_II
    report, displacement = {}, []
    for side, name in enumerate(SIDES):
        stamps, ranges, received, seq = readings.decode(side)
        what = f"laser_{name} {WHY}"
        assert not np.any(np.isnan(ranges)), f"{what}: a NaN reading while the device is valid"
        finite = np.isfinite(ranges)
        assert np.all((ranges[finite] >= SENSOR.min_range) & (ranges[finite] <= SENSOR.max_range)), what
        d_side = (ranges[finite] - SENSOR.standoff) * sign[side]
        assert np.all(np.abs(d_side) < d_lock), \
            f"{what}: displacement {d_side.min()} .. {d_side.max()} m, beyond Gent locking at {d_lock} m"
        assert np.all(stamps % MS == 0) and np.all(np.diff(stamps) > 0), f"{what}: stamps"
        fuzz = (stamps >= stamp0) & (stamps <= stamp1)
        gaps = np.diff(stamps[fuzz]) * 1e-9
        assert gaps.max() <= MAX_STAMP_GAP, f"{what}: a gap of {gaps.max():.3f} s in the stamps"
        assert stamps[fuzz][0] <= stamp0 + 50 * MS and stamps[fuzz][-1] >= stamp1 - 500 * MS, what
        arrival = np.diff(received[received >= stamp0]) * 1e-9
        assert arrival.max() < MAX_ARRIVAL_GAP, f"{what}: no reading for {arrival.max():.3f} s"
        assert fuzz.sum() >= 0.8 * RATE * wall, f"{what}: {fuzz.sum()} readings in {wall:.1f} s"
        assert len(stamps) - n_at_timeout[side] >= 0.7 * RATE * 1.0, f"{what}: after the timeout"
        displacement.append(dict(zip(stamps[finite], d_side, strict=True)))
        report[f"laser_{name}"] = {
            "n": int(fuzz.sum()), "lost": int(np.sum(np.diff(seq) - 1)), "inf": int(np.sum(~finite)),
            "d_mm": (round(float(d_side.min()) * 1e3, 3), round(float(d_side.max()) * 1e3, 3)),
            "max_stamp_gap_ms": round(float(gaps.max()) * 1e3, 1),
            "max_arrival_gap_ms": round(float(arrival.max()) * 1e3, 1)}
    common = sorted(set(displacement[0]) & set(displacement[1]))
    distance = SCENE.device.gap + np.array([displacement[0][t] - displacement[1][t] for t in common])
    assert len(common) > 0.8 * RATE * wall and np.all(distance > 0), "the magnets touched or passed"
    report["min_distance_mm"] = round(float(distance.min()) * 1e3, 3)

    # ---- logging throttled ----------------------------------------------------
    warnings = [line for line in log_path.read_text().splitlines() if "[WARN]" in line or "[ERROR]" in line]
    refused = [line for line in warnings if "refused" in line]
    clamped = [line for line in warnings if "clamped to" in line]
    timeouts = [line for line in warnings if "no command for" in line]
    bad = d["commands_rejected"] + d["commands_clamped"]
    per_site = wall / WARN_THROTTLE + 2   # one line per throttle period and call site
    assert bad > 2000
    assert refused and clamped and len(timeouts) == 2 + flood_timeouts, "\n".join(warnings)
    assert len(refused) <= per_site and len(clamped) <= per_site, "\n".join(warnings)
    assert len(warnings) < 100, f"{len(warnings)} warning lines for {bad} bad commands"
    assert not [line for line in warnings if "[ERROR]" in line], "\n".join(warnings)

    events = {k: v for k, v in final.items() if k.startswith("event_")}
    print(f"\nfuzz seed {SEED}: {sent} commands sent in {wall:.1f} s: {rounds_sent} in {ROUNDS} counted "
          f"rounds ({rounds_wall:.1f} s), {len(floods)} floods of {FLOOD + 2} (received, publish s, "
          f"settle s, sentinels sent again) {[f[1:] for f in floods]}, {flood_timeouts} timeouts in floods; node {d}; late ticks {late} ({late_fraction:.1%}), max_backlog_ms "
          f"{final['max_backlog_ms']}; events {events}; "
          f"readings {report}; timeout after {t_timeout:.3f} s; "
          f"{len(warnings)} warning lines ({len(refused)} refused, {len(clamped)} clamped, "
          f"{len(timeouts)} timeout) for {bad} bad commands")
