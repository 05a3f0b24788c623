"""Lockstep record and replay: re-drive the simulator from a recording.

:func:`record_run` is the offline recording (``mcdea-sim run --record``):
the scene's drive, plus optional voltage commands at given sim times, with
every sample recorded. :func:`resimulate` rebuilds the simulator from the
recording's metadata (scene, integrator, sensor, sample period, initial
state) and applies every change the membranes made at its float64 sim
time (the ``/mcdea/applied_state`` messages: samples held and waveform
segments, with :meth:`Simulator.apply_signal`; in a recording without them,
every accepted ``/mcdea/applied_command``), exactly as the recording side
did; :func:`compare` matches its readings with the recorded ones sample by
sample (by sim time in ns).

Why it is bit-identical: the integrator takes the same steps whatever the
split of a run into ``advance`` calls (without ``exact``), so only the
command times cut steps, and those are stored exactly. What breaks it:

* a different integrator, step or tolerance (``--set integrator.method=...``),
  or any other scene change: a real difference, reported;
* sensor noise: readings are recorded noise-free, so noise does not matter;
* real-time jitter does not break the *lockstep* replay (the commands are
  applied at the recorded sim times, whenever they arrived), but it does
  break re-driving a live node over DDS (``mcdea_replay_node`` or
  ``ros2 bag play``): there a command lands at the sim time of its arrival,
  which moves by the transport and scheduling jitter, so such a replay is
  close but not bit-identical;
* an exact landing the recording side made without a command (a node that
  calls ``advance(..., exact=True)`` on its own) is not in the file.

The replay itself must never step past a command before applying it: a
step that ends after a command's time would apply it late, at the end of
that step. A non-exact advance stops up to one integrator step short of
its target, and where that step is longer than the sample period (a
40 kHz recording with a 0.25 ms step bound) the replay has to go on past
the last recorded sample; it goes no further than the next command's time
(:class:`_Replay`).
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import yaml

from .. import scenes
from ..interface import AppliedField
from ..params import ConfigError
from ..sensor import displacement_to_range
from ..signals import Constant, Signal
from ..simulator import Samples, Simulator
from ..waveforms import WaveformCommand, applied_state, segment_from_state
from . import cdr
from .bag import RecordingError
from .reader import Recording, scene_info

#: the replay extends its end this far past the last recorded sample at a time, s
EXTEND_STEP = 0.01
MAX_EXTENSIONS = 10_000
#: replayed samples kept behind the recorded readings being compared, s of sim time
#: (readings out of time order by more than this count as not replayed)
KEEP_S = 1.0
#: the replay is advanced this far at a time, s of sim time (bounds its memory across gaps)
STEP_S = 0.5


def record_run(sim: Simulator, duration: float, recorder=None, commands=(), progress=None,
               chunks: int = 50) -> Samples:
    """Run ``sim`` for ``duration`` s, feeding every sample and command to
    ``recorder`` (None: none).

    ``commands``: ``(sim_time_s, side, volts or WaveformCommand)`` tuples,
    applied at their times (:meth:`Simulator.set_command`,
    :meth:`Simulator.set_waveform`). With a waveform among them every
    command's applied state is recorded too (the replay re-applies those).
    The run advances without ``exact`` (so replay needs no other cut than
    the commands) and ends at the last whole step before ``sim.t + duration``.
    """
    start = sim.t
    t_end = start + duration
    pending = sorted(commands, key=lambda c: c[0])
    states = any(isinstance(c[2], WaveformCommand) for c in pending)
    parts = []

    def out(samples: Samples) -> None:
        if recorder is not None:
            recorder.on_samples(samples)
        parts.append(samples)

    for i in range(1, chunks + 1):
        target = start + duration * i / chunks
        while pending and pending[0][0] <= target:
            at, side, command = pending.pop(0)
            if isinstance(command, WaveformCommand):
                samples, signal = sim.set_waveform(int(side), command, at_time=float(at))
                out(samples)
            else:
                out(sim.set_command(int(side), float(command), at_time=float(at)))
                signal = Constant(value=float(command))
                if recorder is not None:
                    recorder.on_command(int(side), float(at), float(command), float(command), True)
            if recorder is not None and states:
                recorder.on_applied_state(int(side), applied_state(signal, sim.t))
        out(sim.advance(min(target, t_end), exact=False))
        if progress is not None:
            progress(i / chunks)
    return Samples.concat(parts)


def replay_scene(recording: Recording, overrides: dict | None = None):
    """The recorded scene with the recorded integrator and sensor, then ``overrides``."""
    info = scene_info(recording)
    try:
        data = yaml.safe_load(info["scene_yaml"])
        data["integrator"] = yaml.safe_load(info["integrator_yaml"])
        if "sensor_yaml" in info:
            data["sensor"] = yaml.safe_load(info["sensor_yaml"])
    except (yaml.YAMLError, TypeError) as exc:
        raise _unreadable(recording, "its scene is not valid YAML", exc) from exc
    try:
        recorded = scenes.from_mapping(copy.deepcopy(data))
    except ConfigError as exc:
        raise _unreadable(recording, "its scene does not load", exc) from exc
    if not overrides:
        return recorded
    for key, value in overrides.items():
        scenes.apply_override(data, key, value)
    return scenes.from_mapping(data)


def _unreadable(recording: Recording, what: str, exc: BaseException) -> RecordingError:
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return RecordingError(f"{recording.mcap_path}: metadata 'mcdea_sim' is unreadable ({what}: "
                          f"{first})")


@dataclasses.dataclass(frozen=True)
class Change:
    """One change a membrane made: ``signal`` from ``time`` (s of sim time) on."""
    time: float
    side: int
    signal: Signal


def recorded_changes(recording: Recording) -> list[Change]:
    """Every change the recording side applied, in time order: its applied
    states (samples and waveform segments) or, in a recording without them,
    its accepted applied commands (held voltages)."""
    changes = []
    if len(recording.states):
        for row in recording.states:
            side, at = int(row[0]), float(row[2])
            if side in (0, 1) and math.isfinite(at):
                changes.append(Change(at, side, segment_from_state(row[1:])))
    else:
        for row in recording.applied:
            at, side = float(row[AppliedField.SIM_TIME_S]), int(row[AppliedField.SIDE])
            if row[AppliedField.ACCEPTED] != 0 and math.isfinite(at) and side in (0, 1):
                changes.append(Change(at, side, Constant(value=float(row[AppliedField.VOLTS_APPLIED]))))
    return sorted(changes, key=lambda c: c.time)   # stable: the recorded order at one time


def replay_simulator(recording: Recording, overrides: dict | None = None):
    """``(scene, simulator, changes)``: the simulator rebuilt from the
    recording at its initial state, and the changes to apply
    (:func:`recorded_changes`)."""
    info = scene_info(recording)
    scene = replay_scene(recording, overrides)
    try:
        model = scene.model()
        period = float(info["sample_period_s"])
        t0 = float(info.get("initial_time_s", "0.0"))
        y0 = np.array(yaml.safe_load(info["initial_state"]), dtype=float)
        if not (math.isfinite(period) and period >= 0 and math.isfinite(t0)):
            raise ValueError(f"sample period {period!r} s, initial time {t0!r} s")
    except (yaml.YAMLError, ValueError, TypeError) as exc:
        raise _unreadable(recording, "bad sample period, time or state", exc) from exc
    only_integrator = all(k.startswith("integrator.") for k in (overrides or {}))
    if not only_integrator or y0.shape != (model.n_states,) or not np.all(np.isfinite(y0)):
        y0 = scene.initial_state(model)
    sim = Simulator(model, scene.integrator, scene.drive, sample_period=period, y0=y0, t0=t0,
                    changes=scene.changes)
    try:
        changes = recorded_changes(recording)
    except ConfigError as exc:
        raise _unreadable(recording, "an applied state does not make a signal", exc) from exc
    return scene, sim, changes


class _Replay:
    """The replayed samples, produced on demand up to a sim time.

    The integrator never steps past a change that is not applied yet:
    every advance goes no further than the next change's time, and the
    change is applied there (an exact cut, as the recording side made it).
    A change whose time the simulator has already passed would take
    effect late (at ``sim.t``, not at its time) and the replay would
    differ from the recording; such changes are counted in :attr:`late`
    (none for a recording of ours: its change times never go back)."""

    def __init__(self, sim: Simulator, changes: list[Change]) -> None:
        self.sim = sim
        self.commands = changes
        self.next_command = 0
        self.last_t = -math.inf
        self.late = 0

    def next_time(self) -> float:
        """The time of the next change not applied yet, s (inf: none)."""
        if self.next_command < len(self.commands):
            return self.commands[self.next_command].time
        return math.inf

    def _apply_due(self, until: float, parts: list) -> None:
        """Apply every change at or before ``until`` (s), in time order."""
        sim = self.sim
        while self.next_time() <= until:
            change = self.commands[self.next_command]
            if change.time < sim.t:
                self.late += 1
            parts.append(sim.apply_signal(change.side, change.signal, at_time=change.time))
            self.next_command += 1

    def until(self, t_last: float) -> list[Samples]:
        """Samples from where the last call stopped until one at or past
        ``t_last`` - half a period (changes applied on the way)."""
        sim, parts = self.sim, []
        period = sim.sample_period
        goal = t_last - 0.5 * period
        target = max(sim.t, t_last) + period
        for _ in range(MAX_EXTENSIONS):
            # an advance never passes a pending change: apply those up to its target first
            self._apply_due(target, parts)
            if max(self.last_t, _last_time(parts)) >= goal:
                break
            parts.append(sim.advance(target, exact=False))
            if period <= 0 or _last_time(parts) >= goal:
                break
            # a step longer than the sample period stopped short of the goal: go further
            target += max(EXTEND_STEP, period)
        self.last_t = max(self.last_t, _last_time(parts))
        return parts


def resimulate(recording: Recording, overrides: dict | None = None):
    """Re-simulate a recording; ``(scene, simulator, samples)``. The samples
    cover every recorded sample time (all in memory: :func:`compare` streams)."""
    scene, sim, changes = replay_simulator(recording, overrides)
    ends = [span[1] for span in recording.reading_span if span[2]]
    t_last = max(ends) / 1e9 if ends else sim.t
    replay = _Replay(sim, changes)
    parts = replay.until(t_last)
    while replay.next_command < len(changes):
        parts += replay.until(replay.next_time())
    return scene, sim, Samples.concat(parts)


def _last_time(parts) -> float:
    for p in reversed(parts):
        if len(p):
            return float(p.t[-1])
    return -math.inf


@dataclasses.dataclass
class Comparison:
    """Replayed against recorded readings (per laser I, II)."""
    integrator: str
    recorded_integrator: str
    commands_applied: int
    compared: list[int]
    missing: list[int]              # recorded samples the replay did not produce
    different: list[int]            # samples whose float32 readings differ in any bit
    max_abs_diff_m: list[float]     # largest |recorded - replayed| among finite pairs, m
    finiteness_mismatch: list[int]  # one finite, the other not (or different REP 117 value)
    first_difference_s: float | None
    #: commands the replay reached after its simulator had passed their time (applied late)
    commands_late: int = 0

    @property
    def identical(self) -> bool:
        return (sum(self.different) == 0 and sum(self.missing) == 0 and sum(self.compared) > 0
                and self.commands_late == 0)

    @property
    def max_difference_m(self) -> float:
        if sum(self.finiteness_mismatch):
            return math.inf
        return max(self.max_abs_diff_m)

    def as_dict(self) -> dict:
        """Strict JSON values (no NaN or infinity): ``max_difference_m`` is
        ``null`` when a reading is finite on one side only, and
        ``max_difference_reason`` says so."""
        out = dataclasses.asdict(self)
        out["identical"] = self.identical
        mismatch = sum(self.finiteness_mismatch)
        out["max_difference_m"] = None if mismatch else self.max_difference_m
        if mismatch:
            out["max_difference_reason"] = (f"{mismatch} readings are finite in one of recording "
                                            "and replay and not in the other (out of range)")
        return out


def compare(recording: Recording, overrides: dict | None = None) -> Comparison:
    """Re-simulate ``recording`` and compare the readings sample by sample.

    Streams: the recorded readings a chunk at a time, the replay advanced
    as far as they reach (:data:`STEP_S` at a time) and kept for
    :data:`KEEP_S` behind them, so memory does not grow with the
    recording's length: about (``KEEP_S`` + ``STEP_S`` + one chunk's time
    span) x sample rate x 16 B, plus the chunk being read."""
    scene, sim, commands = replay_simulator(recording, overrides)
    result = Comparison(scene.integrator.label(), recording.info.get("integrator", ""),
                        len(commands), [0, 0], [0, 0], [0, 0], [0.0, 0.0], [0, 0], None)
    replay = _Replay(sim, commands)
    window_ns = np.zeros(0, np.int64)
    window = [np.zeros(0, np.float32), np.zeros(0, np.float32)]
    first = math.inf
    for side, rec_ns, rec_val in recording.iter_readings():
        horizon = int(rec_ns.min()) - int(KEEP_S * 1e9)     # replayed samples kept from here
        t_end = float(rec_ns.max()) / 1e9
        reached = max(replay.last_t, horizon / 1e9)
        while True:   # in steps, so a gap in the recording is replayed in bounded memory
            target = min(t_end, reached + STEP_S)
            reached = max(target, replay.last_t)
            parts = [p for p in replay.until(target) if len(p)]
            if parts:
                new = Samples.concat(parts)
                new_ns = cdr.seconds_to_ns(new.t)
                fresh = new_ns >= horizon
                window_ns = np.concatenate([window_ns, new_ns[fresh]])
                for k in (0, 1):
                    r = displacement_to_range(new.data[fresh, 1 + k], k, scene.sensor,
                                              new.valid[fresh])
                    window[k] = np.concatenate([window[k], r.astype(np.float32)])
            if target >= t_end:
                break
        order = np.argsort(window_ns, kind="stable")
        window_ns, window = window_ns[order], [w[order] for w in window]
        keep = window_ns >= horizon
        if not keep.all():
            window_ns, window = window_ns[keep], [w[keep] for w in window]
        first = min(first, _compare_block(result, side, rec_ns, rec_val, window_ns, window[side]))
    if not sum(result.compared) + sum(result.missing):
        raise RecordingError(f"{recording.mcap_path}: no laser readings to compare (topics: "
                             f"{', '.join(recording.topics) or 'none'})")
    result.first_difference_s = None if first == math.inf else float(first)
    result.commands_late = replay.late
    return result


def _compare_block(result: Comparison, side: int, rec_ns, rec_val, ns, replayed) -> float:
    """Add one block of recorded readings to ``result``; the time of its
    first difference, s (inf: none)."""
    pos = np.searchsorted(ns, rec_ns)
    pos = np.minimum(pos, len(ns) - 1) if len(ns) else pos
    found = (ns[pos] == rec_ns) if len(ns) else np.zeros(len(rec_ns), bool)
    result.missing[side] += int((~found).sum())
    rec = rec_val[found].astype(np.float32)
    rep = replayed[pos[found]]
    result.compared[side] += int(found.sum())
    differ = rec.view(np.uint32) != rep.view(np.uint32)
    differ &= ~(np.isnan(rec) & np.isnan(rep))
    result.different[side] += int(differ.sum())
    finite = np.isfinite(rec) & np.isfinite(rep)
    result.finiteness_mismatch[side] += int((differ & ~finite).sum())
    if finite.any():
        result.max_abs_diff_m[side] = max(result.max_abs_diff_m[side], float(np.max(np.abs(
            rec[finite].astype(float) - rep[finite].astype(float)))))
    if differ.any():
        return float(rec_ns[found][differ].min()) / 1e9
    return math.inf


def command_schedule(recording: Recording) -> list[tuple[int, int, object]]:
    """Commands as received, in time order: ``(sim_time_ns, side, command)``,
    the command volts (a sample) or ``(labels, values)`` (a waveform
    command as sent); what ``mcdea_replay_node`` publishes."""
    out: list[tuple[int, int, object]] = []
    for side in (0, 1):
        times, volts = recording.commands[side]
        out += [(int(t), side, float(v)) for t, v in zip(times, volts)]
        out += [(int(t), side, (labels, values)) for t, labels, values in recording.waveforms[side]]
    out.sort(key=lambda c: c[0])
    return out
