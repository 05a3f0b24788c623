"""Lockstep record and replay: re-drive the simulator from a recording.

:func:`record_run` is the offline recording (``mcdea-sim run --record``):
the scene's drive, plus optional voltage commands at given sim times, with
every sample recorded. :func:`resimulate` rebuilds the simulator from the
recording's metadata (scene, integrator, sensor, sample period, initial
state) and applies every accepted ``/mcdea/applied_command`` at its float64
sim time with :meth:`Simulator.set_command`, exactly as the recording side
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
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import yaml

from .. import scenes
from ..sensor import displacement_to_range
from ..simulator import Samples, Simulator
from . import cdr
from .bag import RecordingError
from .reader import Recording, scene_info

#: the replay extends its end this far past the last recorded sample at a time, s
EXTEND_STEP = 0.01
MAX_EXTENSIONS = 10_000


def record_run(sim: Simulator, duration: float, recorder, commands=(), progress=None,
               chunks: int = 50) -> Samples:
    """Run ``sim`` for ``duration`` s, feeding every sample and command to ``recorder``.

    ``commands``: ``(sim_time_s, side, volts)`` tuples, applied with
    :meth:`Simulator.set_command` at their times. The run advances without
    ``exact`` (so replay needs no other cut than the commands) and ends at
    the last whole step before ``sim.t + duration``.
    """
    start = sim.t
    t_end = start + duration
    pending = sorted(commands, key=lambda c: c[0])
    parts = []
    for i in range(1, chunks + 1):
        target = start + duration * i / chunks
        while pending and pending[0][0] <= target:
            at, side, volts = pending.pop(0)
            s = sim.set_command(int(side), float(volts), at_time=float(at))
            recorder.on_samples(s)
            recorder.on_command(int(side), float(at), float(volts), float(volts), True)
            parts.append(s)
        s = sim.advance(min(target, t_end), exact=False)
        recorder.on_samples(s)
        parts.append(s)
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
        raise RecordingError(f"{recording.mcap_path}: scene metadata is not valid YAML ({exc})") from exc
    for key, value in (overrides or {}).items():
        scenes.apply_override(data, key, value)
    return scenes.from_mapping(data)


def resimulate(recording: Recording, overrides: dict | None = None):
    """Re-simulate a recording; ``(scene, simulator, samples)``. The samples
    cover every recorded sample time."""
    info = scene_info(recording)
    scene = replay_scene(recording, overrides)
    model = scene.model()
    period = float(info["sample_period_s"])
    t0 = float(info.get("initial_time_s", "0.0"))
    only_integrator = all(k.startswith("integrator.") for k in (overrides or {}))
    y0 = np.array(yaml.safe_load(info["initial_state"]), dtype=float)
    if not only_integrator or y0.shape != (model.n_states,):
        y0 = scene.initial_state(model)
    sim = Simulator(model, scene.integrator, scene.drive, sample_period=period, y0=y0, t0=t0)
    parts = []
    rows = recording.applied
    for row in rows[np.argsort(rows[:, 1], kind="stable")] if len(rows) else []:
        side, at, _, applied, accepted = row
        if accepted:
            parts.append(sim.set_command(int(side), float(applied), at_time=float(at)))
    ends = [r[0][-1] for r in recording.readings if len(r[0])]
    t_last = max(ends) / 1e9 if ends else sim.t
    target = max(sim.t, t_last) + period
    for _ in range(MAX_EXTENSIONS):
        parts.append(sim.advance(target, exact=False))
        if period <= 0 or _last_time(parts) >= t_last - 0.5 * period:
            break
        target += max(EXTEND_STEP, period)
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

    @property
    def identical(self) -> bool:
        return sum(self.different) == 0 and sum(self.missing) == 0 and sum(self.compared) > 0

    @property
    def max_difference_m(self) -> float:
        if sum(self.finiteness_mismatch):
            return math.inf
        return max(self.max_abs_diff_m)

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["identical"] = self.identical
        out["max_difference_m"] = self.max_difference_m
        return out


def compare(recording: Recording, overrides: dict | None = None) -> Comparison:
    """Re-simulate ``recording`` and compare the readings sample by sample."""
    scene, _, samples = resimulate(recording, overrides)
    ns = cdr.seconds_to_ns(samples.t)
    result = Comparison(scene.integrator.label(), recording.info.get("integrator", ""),
                        int(recording.applied[:, 4].sum()) if len(recording.applied) else 0,
                        [0, 0], [0, 0], [0, 0], [0.0, 0.0], [0, 0], None)
    first = math.inf
    for side in (0, 1):
        rec_ns, rec_val = recording.readings[side]
        if not len(rec_ns):
            continue
        d = samples.data[:, 1 + side]
        replayed = displacement_to_range(d, side, scene.sensor, samples.valid).astype(np.float32)
        order = np.argsort(ns, kind="stable")
        pos = np.searchsorted(ns[order], rec_ns)
        pos = np.minimum(pos, len(ns) - 1) if len(ns) else pos
        found = (ns[order][pos] == rec_ns) if len(ns) else np.zeros(len(rec_ns), bool)
        result.missing[side] = int((~found).sum())
        rec = rec_val[found].astype(np.float32)
        rep = replayed[order][pos[found]]
        result.compared[side] = int(found.sum())
        differ = rec.view(np.uint32) != rep.view(np.uint32)
        both_nan = np.isnan(rec) & np.isnan(rep)
        differ &= ~both_nan
        result.different[side] = int(differ.sum())
        finite = np.isfinite(rec) & np.isfinite(rep)
        mismatch = differ & ~finite
        result.finiteness_mismatch[side] = int(mismatch.sum())
        if finite.any():
            result.max_abs_diff_m[side] = float(np.max(np.abs(rec[finite].astype(float)
                                                              - rep[finite].astype(float))))
        if differ.any():
            first = min(first, rec_ns[found][differ][0] / 1e9)
    result.first_difference_s = None if first == math.inf else float(first)
    return result


def command_schedule(recording: Recording) -> list[tuple[int, int, float]]:
    """Commands as received, in time order: ``(log_time_ns, side, volts)``
    (what ``mcdea_replay_node`` publishes)."""
    out = []
    for side in (0, 1):
        times, volts = recording.commands[side]
        out += [(int(t), side, float(v)) for t, v in zip(times, volts)]
    out.sort(key=lambda c: c[0])
    return out
