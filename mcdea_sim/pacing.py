"""Real-time pacing: simulation time locked to a clock, without ROS.

The device node (``mcdea_ros/sim_node.py``), the recording benchmark and
the tests pace a :class:`~mcdea_sim.simulator.Simulator` with these pieces:

* :class:`TickSchedule`: when the loop wakes. Ticks on a fixed grid of
  ``period`` (no drift from the time a tick takes); after oversleeping by
  more than a period it starts a new grid at now, so a stall gives one
  late tick that catches up, not a burst of ticks.
* :class:`Pacer`: what a tick does. The clock asks for a simulation time
  (the *target*); the backlog ``target - sim.t`` is measured, a tick with
  more than :data:`LATE_PERIODS` publish periods due (plus one integrator
  step) is late, and behind by more than ``max_lag`` the simulation skips
  ahead by a whole number of sample periods (a *slip*) and re-locks: the
  stamp origin moves by the skip, so stamps ``origin + t`` are on the clock
  again and the skipped span is a gap in them. The catch-up advances in
  chunks within a wall-time budget per tick; the next tick goes on.
* :class:`RateMeter`: simulated seconds per wall second since the last look.
* :func:`run_paced`: the whole loop on the wall clock for a set time, with
  a sink for every sample (the benchmark's and the tests' loop).

Every clock and sleep is injected (``clock``: monotonic seconds, ``sleep``),
so the tests drive it with a fake clock and assert the schedule exactly.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import errno
import math
import os
import time
from collections.abc import Callable

#: ticks never run faster than this (ticking faster only burns CPU); each
#: tick publishes every sample that is due
MAX_TICK_RATE = 2000.0  # Hz
#: a tick is late (a missed deadline) when it runs more than one publish
#: period after its scheduled time, i.e. more than two periods of simulated
#: time are due (one since the last tick plus one missed); smaller jitter is
#: not counted but shows in max_backlog
LATE_PERIODS = 2.0
#: free run as fast as possible: wall time spent advancing per tick, s, and
#: the pause between ticks that lets commands in
FREE_RUN_BUDGET = 0.02
FREE_RUN_YIELD = 0.0005
#: waiting for an external clock (sim_time before the first /clock): the
#: loop looks again after this long, s (ticking at the sensor rate while
#: waiting cost a quarter of a core)
CLOCK_WAIT_POLL = 0.05
#: catch-up chunks are max_lag / CATCHUP_CHUNKS of simulated time (at least a publish period)
CATCHUP_CHUNKS = 10.0

Clock = Callable[[], float]
Sleep = Callable[[float], None]


def tick_period(publish_rate: float) -> float:
    """Wall seconds between ticks for readings at ``publish_rate`` Hz."""
    return 1.0 / min(publish_rate, MAX_TICK_RATE)


class TickSchedule:
    """When the pacing loop wakes (see the module docstring).

    ``period`` 0 never sleeps (as fast as possible)."""

    def __init__(self, period: float, clock: Clock = time.monotonic,
                 sleep: Sleep = time.sleep) -> None:
        self.period = float(period)
        self.clock = clock
        self.sleep = sleep
        self.next_wake = clock()

    def wait(self) -> None:
        """Sleep until the next tick of the grid (at once when it is past)."""
        if self.period <= 0:
            return
        self.next_wake += self.period
        delay = self.next_wake - self.clock()
        if delay > 0:
            self.sleep(delay)
        elif delay < -self.period:
            self.next_wake = self.clock()   # overslept: the tick catches up, no burst of ticks

    def restart(self) -> None:
        """A new grid from now (after waiting for something else)."""
        self.next_wake = self.clock()


@dataclasses.dataclass(frozen=True)
class Tick:
    """What :meth:`Pacer.tick` decided: advance to ``target`` (s); the
    ``backlog`` found (s); ``skipped`` simulated seconds (0: no slip);
    whether the tick was ``late``."""
    target: float
    backlog: float
    skipped: float
    late: bool


class Pacer:
    """Simulation time locked to a clock (see the module docstring).

    Parameters
    ----------
    publish_period:
        Time between published readings, s.
    sample_rate:
        The simulator's sample rate, Hz: a slip skips a whole number of
        sample periods, so stamps stay on the sample grid.
    step_bound:
        The largest integrator step, s (a non-exact advance stops up to a
        step short of its target: not late).
    max_lag:
        Behind by more than this (s), skip ahead instead of drifting.
    catchup_budget:
        Wall time one tick may spend advancing, s.
    clock:
        Monotonic wall clock, s.
    """

    def __init__(self, *, publish_period: float, sample_rate: float, step_bound: float = 0.0,
                 max_lag: float = 0.5, catchup_budget: float = 0.02,
                 clock: Clock = time.monotonic) -> None:
        self.publish_period = float(publish_period)
        self.sample_period_ns = round(1e9 / sample_rate)
        self.step_bound = float(step_bound)
        self.max_lag = float(max_lag)
        self.catchup_budget = float(catchup_budget)
        self.clock = clock
        self.origin_ns: int | None = None   # clock time (ns) of simulation time 0
        self.wall0 = 0.0                    # monotonic wall time of simulation time 0, s
        self.ticks = 0
        self.late_ticks = 0
        self.slips = 0
        self.slipped_time = 0.0             # s skipped by slips
        self.max_backlog = 0.0              # s

    def start(self, origin_ns: int, align: bool) -> None:
        """Simulation time 0 is clock time ``origin_ns``. With ``align`` (the
        wall clock) the origin moves up to the next whole sample period, so
        stamps fall on the grid of that clock."""
        self.wall0 = self.clock()
        if align:
            period_ns = self.sample_period_ns
            aligned = -(-int(origin_ns) // period_ns) * period_ns
            self.wall0 += (aligned - origin_ns) * 1e-9
            origin_ns = aligned
        self.origin_ns = int(origin_ns)

    def wall_target(self, factor: float = 1.0) -> float:
        """The simulation time the wall clock asks for, s: time since the
        start times ``factor``, less what slips skipped."""
        return (self.clock() - self.wall0) * factor - self.slipped_time

    def tick(self, sim_t: float, target: float, relock: bool = True) -> Tick:
        """Count a tick at simulation time ``sim_t`` asked to reach ``target``
        (s); skip ahead when behind by more than ``max_lag``, moving the
        origin by the skip when ``relock`` (and an origin is set)."""
        self.ticks += 1
        backlog = target - sim_t
        self.max_backlog = max(self.max_backlog, backlog)
        late = backlog > LATE_PERIODS * self.publish_period + self.step_bound
        if late:
            self.late_ticks += 1
        skip = 0.0
        if backlog > self.max_lag:
            period_ns = self.sample_period_ns
            skip_ns = int((backlog - self.publish_period) * 1e9) // period_ns * period_ns
            skip = skip_ns * 1e-9
            self.slips += 1
            self.slipped_time += skip
            if relock and self.origin_ns is not None:
                # simulation time t is stamped origin + t: moving the origin by
                # the skip puts the stamps on the clock again
                self.origin_ns += skip_ns
            target -= skip
        return Tick(target, backlog, skip, late)

    def resume(self, sim_t: float, target: float, factor: float = 1.0,
               relock: bool = True) -> float:
        """After a pause: the clock asks for ``target`` (s) while the
        simulation stands at ``sim_t``; move the lock by the time in between
        (a whole number of sample periods) so the clock asks for ``sim_t``
        again. Not a slip: the simulation skips nothing. The wall clock's
        start moves by the skip over ``factor`` (simulated per wall second;
        0: not paced by the wall clock); with ``relock`` the origin moves by
        the skip, so stamps ``origin + t`` are on the clock again and the
        pause is a gap in them (without: free run, whose clock is the
        simulation's own, goes on from where it stood). Returns the skip, s."""
        period_ns = self.sample_period_ns
        skip_ns = max(0, int((target - sim_t) * 1e9) // period_ns * period_ns)
        if factor > 0:
            self.wall0 += skip_ns * 1e-9 / factor
        if relock and self.origin_ns is not None:
            self.origin_ns += skip_ns
        return skip_ns * 1e-9

    def catch_up(self, sim, target: float, emit: Callable) -> None:
        """Advance ``sim`` towards ``target`` in chunks of ``max_lag`` /
        :data:`CATCHUP_CHUNKS` (at least a publish period), passing each
        chunk's samples to ``emit``; stop after ``catchup_budget`` of wall
        time (the next tick goes on)."""
        deadline = self.clock() + self.catchup_budget
        chunk = max(self.max_lag / CATCHUP_CHUNKS, self.publish_period)
        while sim.t < target:
            before = sim.t
            emit(sim.advance(min(target, before + chunk)))
            if sim.t <= before or self.clock() > deadline:
                break

    def command_time(self, sim_t: float, target: float | None) -> float:
        """Where a command arriving now takes effect, s: at the time the
        clock asks for, but never before ``sim_t`` nor more than
        ``max_lag`` ahead of it (None: at ``sim_t``)."""
        if target is None:
            return sim_t
        return min(max(target, sim_t), sim_t + self.max_lag)

    def stamp_lag(self, now_ns: int, sim_t: float) -> float:
        """How far the newest stamp (``origin + sim_t``) is behind clock
        time ``now_ns``, s (0 before the start)."""
        if self.origin_ns is None:
            return 0.0
        return (now_ns - self.origin_ns) * 1e-9 - sim_t

    def counts(self) -> dict[str, int]:
        return {"ticks": self.ticks, "late_ticks": self.late_ticks, "slips": self.slips}


class RateMeter:
    """Simulated seconds per wall second since the last :meth:`rate`."""

    def __init__(self, sim_t: float, clock: Clock = time.monotonic) -> None:
        self.clock = clock
        self.last = (clock(), sim_t)

    def restart(self, wall: float, sim_t: float) -> None:
        self.last = (wall, sim_t)

    def rate(self, sim_t: float) -> float:
        now = self.clock()
        last_wall, last_sim = self.last
        rate = (sim_t - last_sim) / (now - last_wall) if now > last_wall else 0.0
        self.last = (now, sim_t)
        return rate


@dataclasses.dataclass
class PacedRun:
    """What :func:`run_paced` measured (the pacer holds the tick counts)."""
    pacer: Pacer
    samples: int = 0
    worst_lag: float = 0.0    # s the simulation was behind the wall clock after a tick


def run_paced(sim, seconds: float, sink: Callable | None = None, *, publish_period: float,
              step_bound: float = 0.0, max_lag: float = math.inf, catchup_budget: float = math.inf,
              stop: Callable[[], bool] | None = None, clock: Clock = time.monotonic,
              sleep: Sleep = time.sleep) -> PacedRun:
    """Run ``sim`` locked to the wall clock for ``seconds`` of wall time
    (``inf``: until ``stop()`` is true), ticking at the rate of
    ``publish_period`` (at most :data:`MAX_TICK_RATE`) as the node does in
    realtime; every sample goes to ``sink``. By default nothing is skipped
    and a tick catches up all the way (a recording must hold every sample);
    ``max_lag`` and ``catchup_budget`` as the node's."""
    pacer = Pacer(publish_period=publish_period, sample_rate=1.0 / sim.sample_period,
                  step_bound=step_bound, max_lag=max_lag, catchup_budget=catchup_budget,
                  clock=clock)
    run = PacedRun(pacer)

    def emit(samples) -> None:
        run.samples += len(samples)
        if sink is not None:
            sink(samples)

    pacer.start(0, align=False)
    schedule = TickSchedule(tick_period(1.0 / publish_period), clock, sleep)
    while stop is None or not stop():
        schedule.wait()
        if clock() - pacer.wall0 >= seconds:
            break
        tick = pacer.tick(sim.t, pacer.wall_target())
        pacer.catch_up(sim, tick.target, emit)
        run.worst_lag = max(run.worst_lag, pacer.wall_target() - sim.t)
    return run


#: mlockall flags (Linux, <sys/mman.h>): the pages mapped now and those mapped later
MCL_CURRENT, MCL_FUTURE = 1, 2


def use_realtime_scheduling(priority: int) -> str | None:
    """Run the calling thread under ``SCHED_FIFO`` at ``priority`` (1-99)
    and lock the process's memory (``mlockall``), as ros2_control's
    ``thread_priority`` does; None when both took, else why not (one line:
    a user without the right, a system without them). The caller goes on
    either way, unprivileged."""
    if not hasattr(os, "sched_setscheduler"):
        return "this system has no SCHED_FIFO (os.sched_setscheduler)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return (f"SCHED_FIFO priority {priority} refused: no permission (run as a user with "
                "CAP_SYS_NICE or an rtprio limit, e.g. in /etc/security/limits.conf)")
    except OSError as exc:
        return f"SCHED_FIFO priority {priority} refused: {exc.strerror}"
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        code = ctypes.get_errno()
        return (f"SCHED_FIFO priority {priority} on; memory not locked: "
                f"{os.strerror(code)} ({errno.errorcode.get(code, code)}; raise the memlock limit)")
    return None
