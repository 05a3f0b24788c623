"""The digital twin over a recording, faster than real time (``mcdea-sim twin``).

The recording is read as ``mcdea-sim fit`` reads it
(:func:`mcdea_sim.studies.fit.read_measurements`: any rosbag2 MCAP; ours is
re-driven with its scene and the float64 times of its applied commands, a
foreign one needs ``--scene`` and starts at rest at 0 V). The members of
ours get exactly what the device applied and when (held voltages at their
effect times, waveform segments as the device ran them); a foreign bag's
commands are requested ones, at their log times. The twin
(:class:`mcdea_sim.studies.twin.Twin`) then goes through it window by window, as
the node does live: the commands of each window, then its readings.

Readings of our recordings are noise-free (the recorder writes what the
simulator computed); the twin adds white noise of ``--noise`` (default: the
recorded scene's ``sensor.noise_std``) so it sees what the node published.
When the recording knows the true parameters (ours: the recorded scene and
its ``/mcdea/parameter_change`` messages), they are reported beside the
estimates, and in the Rerun view.

The command line is :mod:`mcdea_sim.commands.twin`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np

from ..changes import ParameterChange, Schedule, current_value
from ..params import ConfigError, check_number
from ..signals import Constant
from . import defaults
from .twin import ERROR, LEVEL_NAMES, OK, Twin, TwinSettings, parse_keys

#: readings are taken at most at this rate by default, Hz (a 40 kHz recording
#: is decimated to it: the twin needs the motion, not every sample)
DEFAULT_RATE = defaults.TWIN_RATE
#: the ranges of ``noise`` and ``rate`` (the command line's --noise and --rate)
NOISE_RANGE = {"unit": "m", "doc": "white noise added to the readings", "low": 0.0,
               "high": defaults.TWIN_NOISE_MAX, "low_open": False, "high_open": False}
RATE_RANGE = {"unit": "Hz", "doc": "readings used per laser at most",
              "low": defaults.TWIN_RATE_RANGE[0], "high": defaults.TWIN_RATE_RANGE[1],
              "low_open": False, "high_open": False}


@dataclasses.dataclass
class TwinRun:
    """The twin over a recording: every update's estimates (arrays over updates)."""
    keys: list[str]
    t: np.ndarray                  # (K,) update times, s
    mean: np.ndarray               # (K, P)
    std: np.ndarray                # (K, P)
    ratio: np.ndarray              # (K,) innovations over the window / their bound
    nis: np.ndarray                # (K,)
    dof: np.ndarray                # (K,)
    level: np.ndarray              # (K,) OK 0, WARN 1, ERROR 2
    predicted: list[np.ndarray]    # per laser: (K, 3) t, mean, std of the last reading (NaN: none)
    measured: list[np.ndarray]     # per laser: (K, 2) t, value
    transitions: list[tuple[float, int, str]]   # (t, level, message) at every change of level
    counts: dict
    truth: np.ndarray | None       # (K, P) true values at the update times, when known
    true_changes: list[ParameterChange]
    start: dict[str, float]
    wall_s: float
    cpu_s: float
    duration_s: float
    settings: TwinSettings
    source: dict
    final_message: str

    @property
    def problems(self) -> list[tuple[str, str]]:
        """``(kind, message)`` of what makes the run no result (at most one;
        kinds of :data:`mcdea_sim.status.KINDS`): no reading assimilated, or
        a health other than OK at the last update (the estimates are then not
        those of a device that matches its model)."""
        last = len(self.t) - 1
        level = int(self.level[last])
        if self.counts.get("readings_used", 0) == 0:
            c = self.counts
            nonfinite = c.get("readings_nan", 0) + self.source.get("skipped", {}).get(
                "nonfinite_readings", 0)
            message = (f"no reading could be assimilated: of {c.get('readings_received', 0)} "
                       f"received, {c.get('readings_out_of_range', 0)} out of the sensor's range, "
                       f"{nonfinite} not finite, {c.get('readings_late', 0)} late; nothing was "
                       "estimated")
            return [("nothing_assimilated", message)]
        if level == OK:
            return []
        kind = "health_error" if level == ERROR else "health_warn"
        message = (f"the twin ended in {LEVEL_NAMES[level]} at t = {self.t[last]:.3f} s: "
                   f"{self.final_message}")
        return [(kind, message)]

    def as_dict(self) -> dict:
        last = len(self.t) - 1
        estimates = {}
        for i, key in enumerate(self.keys):
            entry = {"start": self.start[key], "mean": float(self.mean[last, i]),
                     "std": float(self.std[last, i])}
            if self.truth is not None:
                true = float(self.truth[last, i])
                entry |= {"true": true, "relative_error": float(self.mean[last, i] / true - 1.0),
                          "within_2_std": bool(abs(self.mean[last, i] - true)
                                               <= 2.0 * self.std[last, i])}
            estimates[key] = entry
        return {"estimates": estimates, "t_end_s": float(self.t[last]), "updates": len(self.t),
                "level": LEVEL_NAMES[int(self.level[last])], "message": self.final_message,
                "transitions": [{"t": t, "level": LEVEL_NAMES[lv], "message": m}
                                for t, lv, m in self.transitions],
                "true_changes": [c.as_dict() for c in self.true_changes],
                "counts": self.counts, "duration_s": self.duration_s, "wall_s": self.wall_s,
                "cpu_s": self.cpu_s,
                "x_real_time": self.duration_s / self.wall_s if self.wall_s > 0 else math.inf,
                "settings": dataclasses.asdict(self.settings), **self.source}


def _decimate(t: np.ndarray, values: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Every k-th reading, so that they come at most at ``rate`` Hz (> 0)."""
    if len(t) < 3:
        return t, values
    interval = float(np.median(np.diff(t)))
    k = max(1, round(1.0 / (rate * interval))) if interval > 0 else 1
    return t[::k], values[::k]


def true_parameters(path, keys: Sequence[str]) -> tuple[list[float], list[ParameterChange]] | None:
    """The true start values of ``keys`` and the changes a recording of ours
    says it applied (``/mcdea/parameter_change``; for a recording without
    that channel, the recorded scene's schedule), or None (a foreign one)."""
    from ..recording import read
    from ..recording.replay import replay_scene
    recording = read(path)
    if recording.info is None or "scene_yaml" not in recording.info:
        return None
    scene = replay_scene(recording)
    try:
        base = [current_value(k, scene.device, scene.effects) for k in keys]
    except (StopIteration, AttributeError):
        return None
    changes = [c for c in recording.parameter_changes if c.key in keys]
    if not recording.parameter_changes and scene.changes:
        schedule = Schedule(scene.changes)
        t, end = -math.inf, recording.reading_span
        last = max(span[1] for span in end) / 1e9 if end else 0.0
        while (t := schedule.next_time(t)) is not None and t <= last:
            changes += [ParameterChange(t, k, v) for k, v in schedule.values_at(t).items()
                        if k in keys]
    return base, changes


def truth_at(times: np.ndarray, keys: Sequence[str], base: Sequence[float],
             changes: Sequence[ParameterChange]) -> np.ndarray:
    """True values ``(K, P)`` at ``times`` (each change holds from its time on)."""
    out = np.tile(np.asarray(base, dtype=float), (len(times), 1))
    for change in sorted(changes, key=lambda c: c.time):
        i = list(keys).index(change.key)
        out[times >= change.time, i] = change.value
    return out


def run(path, keys: Sequence[str], settings: TwinSettings | None = None, *,
        scene: str | None = None, overrides: dict | None = None, topics: dict | None = None,
        window: tuple[float, float] | None = None, noise: float | None = None,
        rate: float = DEFAULT_RATE, walk: dict | None = None, spread: dict | None = None,
        progress=None, say=None) -> TwinRun:
    """The twin over the recording ``path`` (see the module docstring);
    ``say`` is given the one line of what ``scene`` replaced in a recording
    of ours (the note of :func:`~mcdea_sim.studies.fit.read_measurements`)."""
    from .fit import FitError, read_measurements
    check_number("--rate", rate, RATE_RANGE)
    settings = settings or TwinSettings()
    keys = parse_keys(keys)
    overrides = dict(overrides or {})
    try:
        data = read_measurements(path, scene, overrides, topics, window)
    except FitError as exc:
        raise ConfigError(str(exc)) from None
    if data.note and say is not None:
        say(data.note)
    model_scene = data.scene
    for key in keys:   # one line naming the key before anything runs
        from ..changes import check_key
        check_key(key, model_scene.device, model_scene.effects, "--params")
    start = {k: current_value(k, model_scene.device, model_scene.effects) for k in keys}
    ours = data.source == "mcdea_sim"
    noise_option = "--noise"
    if noise is None:
        noise = data.scene.sensor.noise_std if ours else 0.0
        noise_option = "--noise (default: the recorded scene's sensor.noise_std)"
    check_number(noise_option, noise, NOISE_RANGE)
    rng = np.random.default_rng(settings.seed + 1)
    readings = []
    for side, (t, r) in enumerate(data.readings):
        t, r = _decimate(t, r, rate)
        if noise > 0:
            r = r + rng.normal(0.0, noise, size=r.shape)
        readings.append((t, r))
    intervals = [float(np.median(np.diff(t))) for t, _ in readings if len(t) > 2]
    period = min(intervals) if intervals else data.sample_period
    if noise > 0 and settings.noise_std == 0 and data.scene.sensor.noise_std != noise:
        settings = dataclasses.replace(settings, noise_std=noise)
    t0 = data.t0
    t_end = data.t_end
    twin = Twin(model_scene, keys, settings, walk=walk, spread=spread, sample_period=period, t0=t0)
    truth = true_parameters(path, keys) if ours else None
    commands = sorted(data.commands, key=lambda c: c[0])
    # ours: what the device applied and when (held voltages and waveform
    # segments), given to the members exactly; a foreign bag's commands are
    # requested ones, at their log times
    exact = ours
    n_updates = math.floor((t_end - t0) / settings.update_period + 1e-9)
    if n_updates < 1:
        raise ConfigError(f"{path}: {t_end - t0:.6g} s of readings; the twin needs at least one "
                          f"update period ({settings.update_period:g} s)")
    P = len(keys)
    out_t = np.zeros(n_updates)
    mean, std = np.zeros((n_updates, P)), np.zeros((n_updates, P))
    ratio, nis, dof, level = (np.zeros(n_updates), np.zeros(n_updates),
                              np.zeros(n_updates, np.int64), np.zeros(n_updates, np.int64))
    predicted = [np.full((n_updates, 3), np.nan) for _ in range(2)]
    measured = [np.full((n_updates, 2), np.nan) for _ in range(2)]
    transitions: list[tuple[float, int, str]] = []
    fed_until = t0
    next_command = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    update = None
    for k in range(n_updates):
        t_k = t0 + (k + 1) * settings.update_period
        for side, (t, r) in enumerate(readings):   # the window's readings, as they come live
            lo, hi = np.searchsorted(t, [fed_until, t_k], side="right")
            if hi > lo:
                twin.add_readings(t[lo:hi], side, r[lo:hi])
        fed_until = t_k
        while next_command < len(commands) and commands[next_command][0] <= t_k:
            at, side, volts = commands[next_command]
            if isinstance(volts, Constant):
                volts = volts.value
            twin.add_command(at, side, volts, exact=exact)
            next_command += 1
        update = twin.update(t_k)
        out_t[k] = update.t
        mean[k], std[k] = update.mean, update.std
        ratio[k], nis[k], dof[k], level[k] = (update.window_ratio, update.nis, update.dof,
                                              update.level)
        for side in (0, 1):
            if update.predicted[side] is not None:
                predicted[side][k] = update.predicted[side]
                measured[side][k] = update.measured[side]
        if not transitions or transitions[-1][1] != update.level:
            transitions.append((update.t, update.level, update.message))
        if progress is not None and k % 100 == 0:
            progress((k + 1) / n_updates)
    if progress is not None:
        progress(1.0)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    true_values, true_changes = None, []
    if truth is not None:
        base, true_changes = truth
        true_values = truth_at(out_t, keys, base, true_changes)
    source = {"recording": str(path), "source": data.source, "scene": model_scene.name,
              "laser_noise_m": twin.laser_noise, "model_error_m": settings.model_error_std,
              "time_base": data.time_base, "readings_period_s": period, "noise_added_m": noise,
              "skipped": data.skipped, "topics": data.topics, "members": settings.members}
    return TwinRun(keys, out_t, mean, std, ratio, nis, dof, level, predicted, measured,
                   transitions, dict(twin.counts), true_values, true_changes, start, wall, cpu,
                   float(out_t[-1] - t0), settings, source, update.message if update else "")


def format_report(result: TwinRun) -> str:
    """The twin's findings for a person."""
    from .twin import describe_value
    report = result.as_dict()
    lines = [(f"{report['recording']}: {report['source']} recording, scene {report['scene']}, "
             f"{report['duration_s']:.3f} s in {report['updates']} updates of "
             f"{result.settings.update_period:g} s, {result.settings.members} members, "
             f"{report['x_real_time']:.1f}x real time")]
    header = f"{'parameter':28s} {'start':>12s} {'estimate':>12s} {'std':>10s}"
    if result.truth is not None:
        header += f" {'true':>12s} {'error':>8s}  in 2 std"
    lines.append(header)
    for key, e in report["estimates"].items():
        row = f"{key:28s} {e['start']:12.6g} {e['mean']:12.6g} {e['std']:10.3g}"
        if "true" in e:
            row += (f" {e['true']:12.6g} {100 * e['relative_error']:+7.3f}%  "
                    f"{'yes' if e['within_2_std'] else 'NO'}")
        lines.append(row)
    for change in result.true_changes[:10]:
        lines.append(f"  recorded change at t = {change.time:.3f} s: {change.key} = "
                     f"{describe_value(change.key, change.value)}")
    if len(result.true_changes) > 10:
        lines.append(f"  ... {len(result.true_changes) - 10} more recorded changes")
    for t, lv, message in result.transitions:
        if lv != OK or t != result.t[0]:
            lines.append(f"  t = {t:9.3f} s  {LEVEL_NAMES[lv]:5s} {message}")
    c = result.counts
    lines.append(f"status {report['level']}: {report['message']}")
    skipped = result.source.get("skipped", {}).get("nonfinite_readings", 0)
    lines.append(f"readings {c['readings_received']} received, {c['readings_used']} used, "
                 f"{c['readings_late']} late, {c['readings_nan'] + skipped} not finite (NaN, "
                 f"+-Inf), {c['readings_out_of_range']} out of range, {c['readings_missing']} "
                 f"missing; commands {c['commands']}; member resets {c['member_resets']}; "
                 f"laser noise {result.source.get('laser_noise_m', 0.0) * 1e6:.3g} um")
    return "\n".join(lines)


__all__ = ["TwinRun", "format_report", "run", "true_parameters", "truth_at"]
