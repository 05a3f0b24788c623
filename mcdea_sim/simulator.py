"""The stepping API: a simulated device that advances to a time.

:class:`Simulator` holds a model, an integrator and the two drive signals.
``advance(to_time)`` integrates with the inputs as they are and returns the
samples on the sample grid; ``set_command`` changes a membrane's voltage
exactly at the time given (zero-order hold), so a command stream replays
identically. Guard events (faults, limits, failed steps) are recorded with
their time and reason.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Generator, Sequence

import numpy as np

from . import codes
from .changes import Change, ParameterChange, ParameterSlots, Schedule
from .codes import SAMPLE_COLUMNS
from .integrators import (
    METHODS,
    Adaptive,
    Integrator,
    IntegratorSpec,
    stability,
)
from .model import Model
from .params import ConfigError
from .signals import (
    CONSTANT,
    N_FLAGS,
    U_ENABLED,
    U_FLAGS,
    U_KIND,
    U_PARAMETERS,
    U_PARAMS,
    U_SIDE,
    Constant,
    Cosine,
    Signal,
    Waveform,
)
from .waveforms import WaveformCommand, continue_segment

#: after a step the integrator cannot complete, the state is held and the
#: readings marked invalid until the end of the advance call, then the
#: device restarts from rest (MuJoCo's bad-acceleration reset).
RESET_AFTER_FAILURE = True


@dataclasses.dataclass(frozen=True)
class GuardEvent:
    time: float      # s
    kind: str        # codes.NAMES value
    side: str | None  # "I", "II" or None
    detail: str = ""

    def as_dict(self) -> dict:
        return {"time": self.time, "kind": self.kind, "side": self.side, "detail": self.detail}


@dataclasses.dataclass(frozen=True)
class KernelRequest:
    """One call of the compiled loop that an advance needs: integrate towards
    ``t_end`` (landing on it if ``exact``) with room for ``rows`` samples."""
    t_end: float
    exact: bool
    rows: int


@dataclasses.dataclass
class Samples:
    """Sample rows ``t, d_I, d_II, v_I, v_II, phi_I, phi_II`` (SI) and validity."""
    data: np.ndarray
    valid: np.ndarray

    @property
    def t(self) -> np.ndarray:
        return self.data[:, 0]

    def column(self, name: str) -> np.ndarray:
        return self.data[:, SAMPLE_COLUMNS.index(name)]

    def __len__(self) -> int:
        return self.data.shape[0]

    @staticmethod
    def concat(parts: Sequence[Samples]) -> Samples:
        if not parts:
            return Samples(np.zeros((0, len(SAMPLE_COLUMNS))), np.zeros(0, dtype=bool))
        return Samples(np.concatenate([p.data for p in parts]),
                       np.concatenate([p.valid for p in parts]))


class Simulator:
    """One simulated device.

    Parameters
    ----------
    model:
        The compiled model.
    integrator:
        Method and controller settings.
    signals:
        Drive signal of membrane I and II.
    sample_period:
        Sample grid spacing, s (samples at ``k * sample_period``); 0: none.
    y0:
        Initial state (default: the rest state).
    stability_guard:
        Check a fixed explicit step against the dynamics every
        ``stability.CHECK_INTERVAL`` s and split it into substeps, or switch to
        ``rosenbrock23`` when the scene is stiff (events ``step_reduced``,
        ``stiff_switch``); see :mod:`mcdea_sim.integrators.stability`.
    changes:
        Scheduled parameter changes (:mod:`mcdea_sim.changes`): the
        integration cuts exactly at each time a value changes and goes on
        with the new values (no compile); each is logged in
        :attr:`parameter_changes`.
    """

    def __init__(self, model: Model, integrator: IntegratorSpec,
                 signals: Sequence[Signal] = (Constant(), Constant()),
                 sample_period: float = 1e-3, y0: np.ndarray | None = None,
                 t0: float = 0.0, stability_guard: bool = True,
                 changes: Sequence[Change] = ()) -> None:
        self.model = model
        self.spec = integrator
        self.signals = list(signals)
        #: the waveform command behind each membrane's running segment (None:
        #: a held voltage or the scene's drive)
        self.waveform_commands: list[WaveformCommand | None] = [None, None]
        self.inputs = model.make_inputs(self.signals)
        self._rest: np.ndarray | None = None
        if y0 is None:
            y0 = self.rest_state()
        self.integrator = Integrator(model, integrator.method, integrator.controller(), t0, y0)
        self.integrator.set_sample_period(sample_period)
        self.events: list[GuardEvent] = []
        self.event_counts: dict[str, int] = {}
        self.failed_steps = 0
        self.resets = 0
        method = METHODS[integrator.method]
        self._guard_stability = (stability_guard and not integrator.is_adaptive
                                 and not method.stiff)
        self.substeps = 1
        self._next_check = -math.inf
        if self._guard_stability:
            self._check_stability()
        #: the parameter changes applied so far, in time order
        self.parameter_changes: list[ParameterChange] = []
        self.schedule = Schedule(changes) if changes else None
        self._schedule_slots = (ParameterSlots(model.device, model.effects, self.schedule.keys,
                                               "changes") if self.schedule else None)
        self._changes_until = -math.inf   # changes due up to this time are applied
        self._held_values: dict[str, float] = (
            dict(zip(self.schedule.keys, self._schedule_slots.base.tolist())) if self.schedule else {})

    # ---- state --------------------------------------------------------------
    @property
    def t(self) -> float:
        return self.integrator.t

    @property
    def y(self) -> np.ndarray:
        return self.integrator.y

    @property
    def sample_period(self) -> float:
        return self.integrator.sample_period

    def rest_state(self) -> np.ndarray:
        """Static equilibrium with no voltage (cached)."""
        if self._rest is None:
            self._rest = self.model.equilibrium((0.0, 0.0))
        return self._rest.copy()

    def faults(self) -> tuple[bool, bool]:
        """Latched breakdown fault of membrane I and II."""
        u = self.inputs
        return tuple(u[k * U_SIDE + U_ENABLED] == 0.0 for k in (0, 1))

    def clear_faults(self) -> None:
        u = self.inputs
        for k in (0, 1):
            u[k * U_SIDE + U_ENABLED] = 1.0
            u[k * U_SIDE + U_FLAGS:k * U_SIDE + U_FLAGS + N_FLAGS] = 0.0
        self.integrator.invalidate()

    # ---- inputs ---------------------------------------------------------------
    def set_signal(self, side: int, signal: Signal) -> None:
        """Replace membrane ``side``'s drive from the current time on
        (latched faults and flags are kept, and so are parameter values
        changed during the run)."""
        self.signals[side] = signal
        latched = self.inputs[:2 * U_SIDE].copy()
        n = len(self.model.parameter_names)
        parameters = self.inputs[U_PARAMETERS:U_PARAMETERS + n].copy()
        self.inputs = self.model.make_inputs(self.signals)
        for k in (0, 1):
            keep = slice(k * U_SIDE + U_ENABLED, (k + 1) * U_SIDE)
            self.inputs[keep] = latched[keep]
        self.inputs[U_PARAMETERS:U_PARAMETERS + n] = parameters
        self.integrator.invalidate()

    def parameter_block(self) -> np.ndarray:
        """The model's parameter values in use now (a copy; names:
        ``model.parameter_names``)."""
        n = len(self.model.parameter_names)
        return self.inputs[U_PARAMETERS:U_PARAMETERS + n].copy()

    def set_parameter_values(self, index: np.ndarray, values: np.ndarray) -> None:
        """Use ``values`` for the model parameters ``index`` (positions in
        ``model.parameter_names``) from the current time on; compiles
        nothing (:class:`mcdea_sim.changes.ParameterSlots` gives both for
        scene keys)."""
        self.inputs[U_PARAMETERS + np.asarray(index, dtype=np.int64)] = values
        self.integrator.invalidate()

    def set_command(self, side: int, volts: float, at_time: float | None = None) -> Samples:
        """Hold membrane ``side`` at ``volts`` from ``at_time`` (default: now).

        Integrates exactly to ``at_time`` first and returns the samples that
        produced; the change then happens at that time.
        """
        samples = Samples.concat([])
        if at_time is not None and at_time > self.t:
            samples = self.advance(at_time, exact=True)
        base = side * U_SIDE
        self.waveform_commands[side] = None
        if self.inputs[base + U_KIND] != CONSTANT:
            self.set_signal(side, Constant(value=float(volts)))
        else:
            # the hot path of real-time commands: only the held value changes
            self.inputs[base + U_PARAMS] = volts
            self.signals[side] = Constant(value=float(volts))
            self.integrator.invalidate()
        return samples

    def set_waveform(self, side: int, command: WaveformCommand, at_time: float | None = None,
                     max_frequency: float = math.inf) -> tuple[Samples, Waveform]:
        """Drive membrane ``side`` with a function generator's ``command``
        from ``at_time`` (default: now; a past time: now), continuing what
        it does there (:func:`mcdea_sim.waveforms.continue_segment`: the
        running phase, a ramp from the present levels). ``max_frequency``
        ends an upward sweep that names no end. Returns the samples up to
        the start and the segment applied."""
        samples = Samples.concat([])
        if at_time is not None and at_time > self.t:
            samples = self.advance(at_time, exact=True)
        previous = self.waveform_commands[side]
        offset = previous.phase if previous is not None else (
            self.signals[side].phase if isinstance(self.signals[side], Cosine) else 0.0)
        segment = continue_segment(self.signals[side], offset, command, self.t, max_frequency)
        self.apply_signal(side, segment)
        self.waveform_commands[side] = command
        return samples, segment

    def apply_signal(self, side: int, signal: Signal, at_time: float | None = None) -> Samples:
        """Membrane ``side`` takes ``signal`` from ``at_time`` (default: now):
        an exact cut there. A waveform segment also restarts the step-size
        control (its start is a corner of the voltage: a fresh first step,
        as an offline run starting with it takes), so a replay of the
        applied states takes the same steps."""
        samples = Samples.concat([])
        if at_time is not None and at_time > self.t:
            samples = self.advance(at_time, exact=True)
        if isinstance(signal, Constant):
            self.set_command(side, signal.value)
            return samples
        self.set_signal(side, signal)
        if isinstance(signal, Waveform):
            self.integrator.restart(self.t, self.y)
        return samples

    # ---- stepping -------------------------------------------------------------
    def advance(self, to_time: float, exact: bool = False) -> Samples:
        """Integrate towards ``to_time`` and return the samples passed.

        Without ``exact`` the integrator stops at its last whole step before
        ``to_time`` (steps do not depend on how a run is split into calls);
        with ``exact`` it lands on ``to_time``. ``self.t`` is then the end of
        the last step, which an adaptive step may leave before ``to_time``:
        a loop of ticks advances to ``k * dt``, not to ``self.t + dt`` (with
        ``dt`` shorter than a step, that never moves).
        """
        plan = self.advance_plan(to_time, exact)
        try:
            request = next(plan)
            while True:
                out = np.zeros((request.rows, len(SAMPLE_COLUMNS)))
                result = self.integrator.run_kernel(request.t_end, self.inputs, request.exact, out)
                request = plan.send((result, out))
        except StopIteration as done:
            return done.value

    def advance_plan(self, to_time: float, exact: bool = False
                     ) -> Generator[KernelRequest, tuple, Samples]:
        """:meth:`advance` as a generator: it yields each call of the compiled
        loop it needs (:class:`KernelRequest`), is sent back ``(result,
        out)``, and returns the samples. A caller that runs the calls of many
        simulators at once (:class:`mcdea_sim.ensemble.Ensemble`) gets exactly
        what each would do alone."""
        if not math.isfinite(to_time):
            # NaN compares false with every time: the stepping loop would never end
            raise ConfigError(f"advance to t = {to_time!r}: the time must be a finite number (s)")
        if self.schedule is None:
            return (yield from self._advance_guarded(to_time, exact))
        # a change is an exact cut at its time, whatever the split into calls
        parts: list[Samples] = []
        while True:
            due = self.schedule.next_time(self._changes_until)
            if due is None or due > to_time:
                break
            if due > self.t:
                parts.append((yield from self._advance_guarded(due, exact=True)))
            self._apply_changes(max(due, self.t))
        parts.append((yield from self._advance_guarded(to_time, exact)))
        return Samples.concat(parts)

    def _apply_changes(self, at: float) -> None:
        """Write the scheduled values due at ``at`` into the inputs and log
        the ones that changed."""
        values = self.schedule.values_at(at)
        self._changes_until = at
        slots = self._schedule_slots
        row = np.array([values.get(k, slots.base[i]) for i, k in enumerate(slots.keys)])
        new = slots.slot_values(row)[0]
        old = self.inputs[U_PARAMETERS + slots.index]
        if np.array_equal(new, old):
            return
        self.set_parameter_values(slots.index, new)
        for i, key in enumerate(slots.keys):
            if key in values and self._held_values.get(key) != row[i]:
                self._held_values[key] = float(row[i])
                self.parameter_changes.append(ParameterChange(at, key, float(row[i])))

    def _advance_guarded(self, to_time: float, exact: bool
                         ) -> Generator[KernelRequest, tuple, Samples]:
        """:meth:`advance_plan` between changes: the stability guard's
        checks, then the compiled calls."""
        if not self._guard_stability:
            return (yield from self._advance_part(to_time, exact))
        parts: list[Samples] = []
        interval = max(stability.CHECK_INTERVAL, 2.0 * self.spec.step)
        while self._guard_stability:
            if self.t >= self._next_check:
                self._check_stability()
                self._next_check = self.t + interval
            if self._next_check >= to_time:
                break
            # up to the last whole step before the check time (steps stay on the grid)
            parts.append((yield from self._advance_part(self._next_check, exact=False)))
            self._next_check = self.t
        parts.append((yield from self._advance_part(to_time, exact)))
        return Samples.concat(parts)

    def _check_stability(self) -> None:
        """Split the fixed step into more substeps where the dynamics need it
        (never fewer again), or switch a stiff scene to rosenbrock23."""
        drive_hz = max(float(np.max(s.frequency(np.array([self.t, self.t + 1.0]))))
                       for s in self.signals)
        needed, eigenvalues = stability.check(self.model, self.integrator.method, self.spec.step,
                                              self.t, self.y, self.inputs, drive_hz)
        fastest = max(eigenvalues, key=abs) if len(eigenvalues) else 0.0
        if needed > stability.MAX_SUBSTEPS:
            self._switch_to_implicit(f"{self.spec.method} step {self.spec.step:g} s would need "
                                     f"{needed} substeps (fastest eigenvalue {fastest:.4g} 1/s)")
        elif needed > self.substeps:
            self.substeps = needed
            h = self.spec.step / needed
            self.integrator.set_fixed_step(h)
            self._record(codes.STEP_REDUCED, self.t,
                         f"{self.spec.method} step {self.spec.step:g} s unstable or unresolved "
                         f"(fastest eigenvalue {fastest:.4g} 1/s, drive {drive_hz:g} Hz): "
                         f"{needed} substeps of {h:.4g} s")

    def _switch_to_implicit(self, why: str) -> None:
        old = self.integrator
        controller = Adaptive(rtol=self.spec.rtol, atol=self.spec.atol,
                              max_step=self.spec.step, first_step=min(self.spec.step, 1e-6))
        self.integrator = Integrator(self.model, "rosenbrock23", controller, old.t, old.y)
        self.integrator.continue_samples(old)
        self._guard_stability = False
        self._record(codes.STIFF_SWITCH, old.t, f"{why}: switched to rosenbrock23 "
                     f"rtol={self.spec.rtol:g} atol={self.spec.atol:g}")

    def _advance_part(self, to_time: float, exact: bool
                      ) -> Generator[KernelRequest, tuple, Samples]:
        parts: list[Samples] = []
        while True:
            result, out = yield KernelRequest(to_time, exact, self.integrator.sample_rows(to_time))
            if result.rows:
                data = out[:result.rows].copy()
                parts.append(Samples(data, np.isfinite(data).all(axis=1)))
            if result.status == codes.EVENT:
                self._record(result.event, self.t)
                self._drain_events()
                continue
            if result.status == codes.OUT_FULL:
                continue
            if result.status == codes.FAILED:
                parts.append(self._handle_failure(result, to_time))
            break
        return Samples.concat(parts)

    def run(self, duration: float) -> Samples:
        """Offline run for ``duration`` seconds from the current time."""
        return self.advance(self.t + duration, exact=True)

    def _drain_events(self) -> None:
        """The post-step check reports one event per call: ask again until
        none is left (two membranes breaking down in one step, say)."""
        scratch = np.zeros(self.model.n_states)
        for _ in range(8):
            code = int(self.model.post(self.t, self.y, self.inputs, scratch))
            if code == codes.OK:
                break
            self._record(code, self.t)
        self.integrator.invalidate()

    def _record(self, code: int, time: float, detail: str = "") -> None:
        kind, side = codes.event_name(code)
        self.events.append(GuardEvent(time, kind, side, detail))
        key = kind if side is None else f"{kind}_{side}"
        self.event_counts[key] = self.event_counts.get(key, 0) + 1

    def _handle_failure(self, result, to_time: float) -> Samples:
        """Last resort: report, hold the last valid state with invalid readings
        until ``to_time``, then restart from rest."""
        self.failed_steps += 1
        reason = codes.NAMES.get(result.fail_reason, f"code_{result.fail_reason}")
        where = ", ".join(f"{k} {v:.3g}" for k, v in stability.limit_margins(self.model, self.y).items())
        self._record(codes.STEP_FAILED, result.fail_time,
                     f"step could not be completed: {reason} at t={result.fail_time:.9g} s ({where})")
        held = self.y.copy()
        rows = [[t, *held[:4], math.nan, math.nan] for t in self.integrator.skip_samples(to_time)]
        data = np.array(rows, dtype=float).reshape(-1, len(SAMPLE_COLUMNS))
        restart = self.rest_state() if RESET_AFTER_FAILURE else held
        # the failed step left the step size tiny: start over as at the beginning
        self.integrator.restart(max(to_time, self.t), restart)
        self.resets += 1
        return Samples(data, np.zeros(len(rows), dtype=bool))
