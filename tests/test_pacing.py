"""Real-time pacing (mcdea_sim.pacing) without DDS: a fake clock and sleep,
the tick schedule, late ticks, slips and the re-lock after a stall, checked
against numbers worked out by hand from the rules the node documents
(README, clock modes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcdea_sim import pacing
from mcdea_sim.pacing import Pacer, RateMeter, TickSchedule, run_paced


class FakeClock:
    """Monotonic seconds that move only when slept on or pushed."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += seconds


class FakeSim:
    """Steps of ``step`` s, a sample every ``sample_period``; ``advance``
    stops at the last whole step at or before the target (as exact=False),
    and costs ``cost`` wall seconds per simulated second on ``clock``."""

    def __init__(self, clock: FakeClock, step: float = 0.0005, sample_period: float = 0.001,
                 cost: float = 0.0) -> None:
        self.clock, self.step, self.sample_period, self.cost = clock, step, sample_period, cost
        self.t = 0.0
        self.calls: list[float] = []

    def advance(self, target: float) -> np.ndarray:
        self.calls.append(target)
        start = self.t
        n = math.floor((target - self.t) / self.step + 1e-9)
        self.t = self.t + max(n, 0) * self.step
        self.clock.t += (self.t - start) * self.cost
        k0 = math.floor(start / self.sample_period + 1e-9) + 1
        k1 = math.floor(self.t / self.sample_period + 1e-9)
        return np.arange(k0, k1 + 1) * self.sample_period


# ---- the tick schedule ----------------------------------------------------------------
def test_ticks_on_a_fixed_grid_whatever_a_tick_costs():
    clock = FakeClock(10.0)
    schedule = TickSchedule(0.001, clock, clock.sleep)
    wakes = []
    for k in range(5):
        schedule.wait()
        wakes.append(clock.t)
        clock.t += 0.0003 * (k % 3)   # the tick's own work: 0, 0.3, 0.6 ms
    np.testing.assert_allclose(wakes, 10.0 + 0.001 * np.arange(1, 6), rtol=0, atol=1e-12)


def test_a_stall_gives_one_late_tick_then_a_new_grid_not_a_burst():
    clock = FakeClock(0.0)
    schedule = TickSchedule(0.001, clock, clock.sleep)
    schedule.wait()                       # wakes at 1 ms
    clock.t += 0.5                        # stalled for 0.5 s
    n_sleeps = len(clock.sleeps)
    schedule.wait()                       # far past its time: runs at once ...
    assert len(clock.sleeps) == n_sleeps and clock.t == pytest.approx(0.501)
    schedule.wait()                       # ... and the next tick is one period later
    assert clock.t == pytest.approx(0.502, abs=1e-12)
    assert clock.sleeps[-1] == pytest.approx(0.001)


def test_a_tick_less_than_a_period_late_keeps_the_grid():
    clock = FakeClock(0.0)
    schedule = TickSchedule(0.001, clock, clock.sleep)
    schedule.wait()                       # 1 ms
    clock.t += 0.0015                     # 0.5 ms into the next-but-one period
    schedule.wait()                       # due at 2 ms: late by 0.5 ms, runs now, keeps the grid
    assert clock.t == pytest.approx(0.0025)
    schedule.wait()
    assert clock.t == pytest.approx(0.003, abs=1e-12)   # back on the grid


def test_period_zero_never_sleeps():
    clock = FakeClock()
    schedule = TickSchedule(0.0, clock, clock.sleep)
    for _ in range(3):
        schedule.wait()
    assert clock.sleeps == []


def test_tick_period_is_capped_at_the_max_tick_rate():
    assert pacing.tick_period(1000.0) == 0.001
    assert pacing.tick_period(40000.0) == 1.0 / 2000.0


# ---- late ticks and slips ---------------------------------------------------------------
def make_pacer(clock: FakeClock, **kw) -> Pacer:
    args = {"publish_period": 0.001, "sample_rate": 1000.0, "step_bound": 0.0, "max_lag": 0.5,
            "catchup_budget": 0.02, "clock": clock}
    args.update(kw)
    return Pacer(**args)


def test_a_tick_is_late_beyond_two_publish_periods_plus_a_step():
    pacer = make_pacer(FakeClock(), step_bound=0.00025)
    for backlog in (0.001, 0.002, 0.00224):        # not more than 2 periods + the step
        assert not pacer.tick(1.0, 1.0 + backlog).late
    assert pacer.tick(1.0, 1.0 + 0.00226).late
    assert (pacer.ticks, pacer.late_ticks, pacer.slips) == (4, 1, 0)
    assert pacer.max_backlog == pytest.approx(0.00226)


def test_origin_is_aligned_up_to_the_sample_grid_in_realtime():
    clock = FakeClock(50.0)
    pacer = make_pacer(clock, sample_rate=40_000.0)       # 25 us sample period
    pacer.start(1_700_000_000_000_010_000, align=True)     # 10 us past a multiple of 25 us
    assert pacer.origin_ns == 1_700_000_000_000_025_000
    assert pacer.wall0 == pytest.approx(50.0 + 15e-6, abs=1e-9)
    pacer = make_pacer(clock)
    pacer.start(123_456_789, align=False)                  # sim_time: the first /clock as it is
    assert pacer.origin_ns == 123_456_789 and pacer.wall0 == 50.0


def test_a_stall_slips_a_whole_number_of_sample_periods_and_relocks_the_stamps():
    clock = FakeClock(0.0)
    pacer = make_pacer(clock)
    pacer.start(5_000_000_000, align=True)       # on the 1 ms grid already
    sim_t = 1.0
    clock.t = 1.0
    assert pacer.stamp_lag(5_000_000_000 + 1_000_000_000, sim_t) == 0.0
    clock.t = 4.0004                             # stalled: 3.0004 s due
    tick = pacer.tick(sim_t, pacer.wall_target())
    # skip = (backlog - one publish period), down to whole 1 ms periods: 2.999 s
    assert tick.backlog == pytest.approx(3.0004)
    assert tick.skipped == pytest.approx(2.999, abs=1e-12)
    assert tick.target == pytest.approx(1.0014)
    assert tick.late and (pacer.slips, pacer.late_ticks) == (1, 1)
    assert pacer.slipped_time == pytest.approx(2.999, abs=1e-12)
    assert pacer.origin_ns == 5_000_000_000 + 2_999_000_000          # re-locked
    # once caught up to the target, the newest stamp is on the clock again, not 3 s behind
    now_ns = 5_000_000_000 + 4_000_400_000
    assert pacer.stamp_lag(now_ns, sim_t) == pytest.approx(0.0014, abs=1e-9)   # before the advance
    assert abs(pacer.stamp_lag(now_ns, tick.target)) < 1e-9
    assert pacer.wall_target() == pytest.approx(tick.target)          # the wall target follows
    # without re-lock (free run) the origin stays
    free = make_pacer(clock)
    free.start(0, align=False)
    free.tick(0.0, 1.0, relock=False)
    assert free.origin_ns == 0 and free.slips == 1


def test_resume_after_a_pause_relocks_without_a_slip():
    """Paused 2.5003 s at sim time 1.0: the lock moves by 2.500 s (whole
    1 ms periods), so the wall target is the simulation time again (up to
    the remainder) and the stamps are on the clock; nothing counts as a slip."""
    clock = FakeClock(10.0)
    pacer = make_pacer(clock)
    pacer.start(7_000_000_000, align=True)
    clock.t = 11.0                                   # 1 s of simulation, then paused
    clock.t = 13.5003                                # resumed
    skipped = pacer.resume(1.0, pacer.wall_target())
    assert skipped == pytest.approx(2.5, abs=1e-12)
    assert pacer.wall_target() == pytest.approx(1.0003, abs=1e-9)
    assert pacer.origin_ns == 7_000_000_000 + 2_500_000_000
    assert pacer.stamp_lag(7_000_000_000 + 3_500_300_000, 1.0003) == pytest.approx(0.0, abs=1e-9)
    assert (pacer.slips, pacer.slipped_time) == (0, 0.0)
    # free run at 4x: the clock is the simulation's own, its origin stays; the
    # wall lock moves by the skip over the factor
    free = make_pacer(clock)
    free.start(0, align=False)
    clock.t += 1.0                                   # asks for 4 s of simulation
    assert free.resume(2.0, free.wall_target(4.0), factor=4.0, relock=False) == pytest.approx(2.0)
    assert free.origin_ns == 0 and free.wall_target(4.0) == pytest.approx(2.0, abs=1e-9)
    # sim_time: not paced by the wall clock (factor 0), the origin follows the external clock
    ext = make_pacer(clock)
    ext.start(1_000_000_000, align=False)
    wall0 = ext.wall0
    assert ext.resume(0.5, 3.0, factor=0.0) == pytest.approx(2.5)
    assert ext.origin_ns == 3_500_000_000 and ext.wall0 == wall0
    # asked for less than it has: nothing moves
    assert ext.resume(1.0, 0.9, factor=0.0) == 0.0 and ext.origin_ns == 3_500_000_000


def test_catch_up_in_chunks_within_the_budget():
    clock = FakeClock(0.0)
    pacer = make_pacer(clock, max_lag=0.5, catchup_budget=0.02)
    sim = FakeSim(clock, cost=0.09)       # 0.09 wall s per simulated s: 4.5 ms per 50 ms chunk
    emitted = []
    pacer.catch_up(sim, 0.4, emitted.append)
    # chunks of max_lag / 10 = 50 ms; the deadline (20 ms) passes in the fifth chunk
    np.testing.assert_allclose(sim.calls, [0.05, 0.1, 0.15, 0.2, 0.25])
    assert sim.t == pytest.approx(0.25)
    assert sum(len(e) for e in emitted) == 250
    pacer.catch_up(sim, 0.4, emitted.append)      # the next tick goes on from there
    assert sim.t == pytest.approx(0.4)


def test_catch_up_stops_when_the_simulator_cannot_move():
    clock = FakeClock(0.0)
    pacer = make_pacer(clock)
    sim = FakeSim(clock, step=0.001)
    pacer.catch_up(sim, 0.0105, lambda s: None)   # half a step short of the target
    assert sim.t == pytest.approx(0.010) and sim.calls == [0.0105, 0.0105]


def test_command_time_is_clamped_to_the_simulation_and_max_lag():
    pacer = make_pacer(FakeClock(), max_lag=0.5)
    assert pacer.command_time(2.0, None) == 2.0
    assert pacer.command_time(2.0, 1.9) == 2.0
    assert pacer.command_time(2.0, 2.1) == 2.1
    assert pacer.command_time(2.0, 9.0) == 2.5


def test_rate_meter():
    clock = FakeClock(0.0)
    meter = RateMeter(0.0, clock)
    clock.t = 2.0
    assert meter.rate(1.0) == pytest.approx(0.5)
    assert meter.rate(5.0) == 0.0          # no wall time since the last look
    clock.t = 3.0
    assert meter.rate(7.0) == pytest.approx(2.0)


# ---- the whole loop -----------------------------------------------------------------------
def test_run_paced_on_a_fake_clock_ticks_and_keeps_every_sample():
    clock = FakeClock(0.0)
    sim = FakeSim(clock, step=0.00025, sample_period=0.00025, cost=0.2)
    got = []
    run = run_paced(sim, 1.0, got.append, publish_period=0.001, clock=clock, sleep=clock.sleep)
    times = np.concatenate(got)
    # every sample once, in order, up to the last tick before 1 s of wall time
    np.testing.assert_allclose(times, np.arange(1, len(times) + 1) * 0.00025, rtol=0, atol=1e-12)
    assert run.samples == len(times) and 0.998 <= times[-1] <= 1.0
    assert run.pacer.ticks == 999 and run.pacer.slips == 0 and run.pacer.late_ticks == 0
    assert run.worst_lag < 0.001


def test_run_paced_after_a_stall_catches_up_without_losing_samples():
    clock = FakeClock(0.0)
    sim = FakeSim(clock, step=0.001, sample_period=0.001)
    got = []
    state = {"ticks": 0}

    def stop() -> bool:
        state["ticks"] += 1
        if state["ticks"] == 100:
            clock.t += 0.3        # a 0.3 s stall between two ticks
        return False

    run = run_paced(sim, 0.6, got.append, publish_period=0.001, stop=stop, clock=clock,
                    sleep=clock.sleep)
    times = np.concatenate(got)
    np.testing.assert_allclose(times, np.arange(1, len(times) + 1) * 0.001, rtol=0, atol=1e-12)
    assert run.pacer.slips == 0 and run.pacer.late_ticks == 1
    assert run.worst_lag < 0.002


REALTIME_PROBE = """
import json, os, sys
from mcdea_sim.pacing import use_realtime_scheduling
if len(sys.argv) > 1:
    os.setgid(65534); os.setuid(65534)        # nobody: no right to SCHED_FIFO
why = use_realtime_scheduling(7)
print(json.dumps([why, os.sched_getscheduler(0) == os.SCHED_FIFO, os.sched_getparam(0).sched_priority]))
"""


def _realtime_probe(*args: str) -> tuple:
    import json
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c", REALTIME_PROBE, *args], capture_output=True,
                         text=True, check=True, timeout=60)
    why, fifo, priority = json.loads(out.stdout)
    return why, fifo, priority


def test_realtime_scheduling_takes_or_says_why_not():
    """In a process of its own: SCHED_FIFO at the priority asked and the
    memory locked, or one line saying why not, with the policy unchanged."""
    why, fifo, priority = _realtime_probe()
    assert (why is None) == fifo
    assert priority == (7 if fifo else 0)
    assert why is None or "\n" not in why


def test_realtime_scheduling_without_the_right_is_one_line_and_changes_nothing():
    import os
    if os.geteuid() != 0:
        pytest.skip("needs root to drop to an unprivileged user")
    why, fifo, priority = _realtime_probe("drop")
    assert not fifo and priority == 0
    assert "no permission" in why and "\n" not in why
