"""Work-precision benchmark: what accuracy costs in time, with scipy beside it.

For each integrator and step size or tolerance, one scene is run for
:data:`DURATION` simulated seconds and compared with a reference solution:

- trajectory error: largest ``|d - d_ref|`` of both magnets over the samples
  of the run (grid ``SAMPLE_PERIOD``), m;
- peak error: the drive frequency of the largest resonance peak of a short
  chirp sweep (``SWEEP``) against the same sweep of the reference, Hz;
- cost: wall time of the run per simulated second, median of
  :data:`REPEATS` runs (the first, compiling run is not counted), and the
  real-time factor (simulated seconds per wall second).

The reference is scipy's ``DOP853`` (an implementation independent of ours)
at ``rtol = 1e-13``; the same solve at ``1e-12`` shows it has converged: the
two agree to ``reference_agreement_m``, far below the smallest error in the
table. The scipy rows call the scene's compiled right-hand side from a
Python function (returning NaN where a guard trips, so scipy rejects the
step): the baseline a user would otherwise write, with our fast right-hand
side. Everything runs in one process, on the same machine, in the same run.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp

from . import analysis, experiments, scenes
from .scenes import Scene
from .signals import Chirp
from .simulator import Simulator

#: simulated time of each trajectory run, s (the transient after switching on
#: the drive plus several drive periods)
DURATION = 1.0
#: sample grid of the runs, s (errors are measured on it; 1 kHz as the node)
SAMPLE_PERIOD = 1e-3
#: timed repeats of each run (the median is reported)
REPEATS = 5
#: sweep for the peak error: from, to (Hz), rate (Hz/s), across the primary
#: in-phase resonance of case (a)
SWEEP = (55.0, 70.0, 10.0)
#: envelope window of the sweep's peak detection, s
SWEEP_WINDOW = 0.05
#: reference tolerances (the first is the reference, the second its check)
REFERENCE_RTOLS = (1e-13, 1e-12)
#: absolute tolerance as a multiple of the relative one, m (positions; velocities
#: scaled by Model.state_scale): the ratio of the scenes' own atol / rtol
ATOL_PER_RTOL = 1e-2
#: error at which the goal is stated, m
TARGET_ERROR = 1e-9

#: our settings: (method, "h" fixed step s | "rtol" adaptive tolerance, values)
OUR_SETTINGS: tuple[tuple[str, str, tuple[float, ...]], ...] = (
    ("rk4", "h", (4e-4, 2e-4, 1e-4, 5e-5, 2.5e-5)),
    ("dopri5", "rtol", (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)),
    ("dop853", "h", (4e-3, 2e-3, 1e-3, 5e-4)),
    ("dop853", "rtol", (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12)),
    ("rosenbrock23", "rtol", (1e-3, 1e-4, 1e-5)),
)
SCIPY_SETTINGS: tuple[tuple[str, tuple[float, ...]], ...] = (
    ("RK45", (1e-6, 1e-8, 1e-10)),
    ("DOP853", (1e-7, 1e-9, 1e-11)),
    ("LSODA", (1e-6, 1e-8, 1e-10)),
    ("Radau", (1e-5, 1e-7)),
)
#: --quick: a short run, fewer settings, no sweep for scipy (CI smoke run)
QUICK = {
    "duration": 0.2, "repeats": 5,
    "ours": (("rk4", "h", (2e-4, 1e-4, 5e-5)), ("dop853", "h", (2e-3, 1e-3)),
             ("dop853", "rtol", (1e-7, 1e-9, 1e-11))),
    "scipy": (("DOP853", (1e-7, 1e-9)),),
    "reference_rtols": (1e-12, 1e-11),
}

#: effect sets for the cost-by-scene table, each adding one effect to the last
#: (the drive of the benchmark scene is kept)
EFFECT_CHAIN: tuple[tuple[str, dict], ...] = (
    ("gent + magnets", {"gent": {}, "magnets": {}}),
    ("+ viscosity", {"viscosity": {}}),
    ("+ maxwell (case a)", {"maxwell": {}}),
    ("+ gravity", {"gravity": {}}),
    ("+ tension_only", {"tension_only": {}}),
    ("+ breakdown", {"breakdown": {}}),
    ("+ amplifier", {"amplifier": {}}),
)


@dataclasses.dataclass
class Row:
    method: str
    setting: str
    error_m: float
    wall_s_per_sim_s: float
    realtime_factor: float
    peak_hz_error: float | None = None
    steps: int = 0
    rhs_calls: int = 0
    kind: str = "ours"

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def scene_with(scene: Scene, integrator: dict | None = None, effects: dict | None = None,
               drive: Sequence | None = None) -> Scene:
    """``scene`` with another integrator block, effect set or drive."""
    data = dict(scene.source)
    if integrator is not None:
        data["integrator"] = integrator
    if effects is not None:
        data["effects"] = effects
    new = scenes.from_mapping(data)
    if drive is not None:
        new = dataclasses.replace(new, drive=tuple(drive))
    return new


def integrator_block(method: str, kind: str, value: float) -> dict:
    if kind == "h":
        return {"method": method, "adaptive": False, "step": value}
    return {"method": method, "adaptive": True, "rtol": value, "atol": ATOL_PER_RTOL * value,
            "max_step": 0.01}


def _median_time(run: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


# ---- our integrators -----------------------------------------------------------
def our_run(scene: Scene, y0: np.ndarray, duration: float) -> tuple[np.ndarray, Simulator]:
    """One run through the public stepping API; returns (t, d_I, d_II) rows."""
    sim = Simulator(scene.model(), scene.integrator, scene.drive,
                    sample_period=SAMPLE_PERIOD, y0=y0)
    samples = sim.advance(duration, exact=True)
    return samples.data[:, 0:3], sim


def our_row(scene: Scene, y0: np.ndarray, duration: float, reference: np.ndarray,
            method: str, kind: str, value: float, repeats: int) -> Row:
    configured = scene_with(scene, integrator_block(method, kind, value))
    data, sim = our_run(configured, y0, duration)          # compiles (not timed)
    wall = _median_time(lambda: our_run(configured, y0, duration), repeats)
    setting = f"h={value:g}" if kind == "h" else f"rtol={value:g}"
    return Row(method, setting, trajectory_error(data, reference), wall / duration,
               duration / wall, steps=sim.integrator.steps, rhs_calls=sim.integrator.rhs_calls)


def trajectory_error(data: np.ndarray, reference: np.ndarray) -> float:
    """Largest |d - d_ref| of both magnets on common sample times, m (inf if
    the run did not produce them all or left finite values)."""
    if data.shape[0] != reference.shape[0] or not np.allclose(data[:, 0], reference[:, 0]):
        return math.inf
    err = np.abs(data[:, 1:3] - reference[:, 1:3])
    return float(np.max(err)) if np.isfinite(err).all() else math.inf


# ---- scipy ---------------------------------------------------------------------------
def scipy_rhs(scene: Scene, drive: Sequence | None = None) -> Callable:
    """The scene's compiled right-hand side as a scipy ``fun(t, y)``; NaN
    where a guard trips (scipy then rejects the step)."""
    model = scene.model()
    inputs = model.make_inputs(list(drive if drive is not None else scene.drive))
    rhs = model.rhs
    n = model.n_states

    def fun(t, y):
        dy = np.empty(n)
        if rhs(t, y, inputs, dy) != 0:
            dy[:] = np.nan
        return dy
    return fun


def scipy_solve(scene: Scene, y0: np.ndarray, duration: float, method: str, rtol: float,
                drive: Sequence | None = None, sample_period: float = SAMPLE_PERIOD):
    """solve_ivp on the sample grid ``k * sample_period`` up to ``duration``."""
    model = scene.model()
    t_eval = sample_grid(duration, sample_period)
    sol = solve_ivp(scipy_rhs(scene, drive), (0.0, duration), y0, method=method, rtol=rtol,
                    atol=ATOL_PER_RTOL * rtol * model.state_scale, t_eval=t_eval)
    if sol.status != 0 or sol.y.shape[1] != len(t_eval):
        return np.full((len(t_eval), 3), np.nan), sol
    return np.column_stack([sol.t, sol.y[0], sol.y[1]]), sol


def sample_grid(duration: float, period: float) -> np.ndarray:
    n = math.floor(duration / period + 1e-9)
    return np.arange(1, n + 1) * period


def scipy_row(scene: Scene, y0: np.ndarray, duration: float, reference: np.ndarray,
              method: str, rtol: float, repeats: int) -> Row:
    data, sol = scipy_solve(scene, y0, duration, method, rtol)
    wall = _median_time(lambda: scipy_solve(scene, y0, duration, method, rtol), repeats)
    return Row(f"scipy-{method}", f"rtol={rtol:g}", trajectory_error(data, reference),
               wall / duration, duration / wall, steps=len(sol.t), rhs_calls=int(sol.nfev),
               kind="scipy")


# ---- sweep peak ------------------------------------------------------------------
def sweep_drive(scene: Scene) -> tuple[tuple, float]:
    f_from, f_to, rate = SWEEP
    duration = abs(f_to - f_from) / rate
    drive = tuple(experiments.sweep_signal(s, f_from, f_to, duration) for s in scene.drive)
    return drive, duration


def largest_peak_hz(data: np.ndarray, drive: Sequence) -> float:
    """Drive frequency (Hz) of the largest resonance peak of a sweep run."""
    chirp = next(s for s in drive if isinstance(s, Chirp))
    t = data[:, 0]
    peaks = analysis.find_peaks(t, data[:, 1], data[:, 2], chirp.frequency(t),
                                window_s=SWEEP_WINDOW)
    if not peaks or not np.isfinite(data).all():
        return math.nan
    return max(peaks, key=lambda p: p.amplitude_m).drive_hz


def our_sweep_peak(scene: Scene, y0: np.ndarray, method: str, kind: str, value: float) -> float:
    drive, duration = sweep_drive(scene)
    configured = scene_with(scene, integrator_block(method, kind, value), drive=drive)
    sim = Simulator(configured.model(), configured.integrator, drive,
                    sample_period=SWEEP_SAMPLE_PERIOD, y0=y0)
    samples = sim.advance(duration, exact=True)
    return largest_peak_hz(samples.data[:, 0:3], drive)


#: sample grid of the sweep, s (resolves the 2x superharmonic of the drive)
SWEEP_SAMPLE_PERIOD = 5e-4


def scipy_sweep_peak(scene: Scene, y0: np.ndarray, method: str, rtol: float) -> float:
    drive, duration = sweep_drive(scene)
    data, _ = scipy_solve(scene, y0, duration, method, rtol, drive=drive,
                          sample_period=SWEEP_SAMPLE_PERIOD)
    return largest_peak_hz(data, drive)


# ---- cost by scene -------------------------------------------------------------------
def scene_cost(scene: Scene, y0_for: Callable[[Scene], np.ndarray], duration: float,
               repeats: int) -> float:
    """Wall seconds per simulated second of ``scene`` with its integrator."""
    y0 = y0_for(scene)
    our_run(scene, y0, min(duration, 0.01))      # compile
    return _median_time(lambda: our_run(scene, y0, duration), repeats) / duration


def cost_by_scene(base: Scene, integrator: dict, duration: float, repeats: int,
                  shipped: Sequence[str], chain: Sequence[tuple[str, dict]] = EFFECT_CHAIN
                  ) -> list[dict]:
    """Cost of ``base`` with the effects of ``chain`` added one by one, then
    of the ``shipped`` scenes, all with ``integrator``."""
    rows = []
    effects: dict = {}
    if chain:
        for label, added in chain:
            effects = {**effects, **added}
            scene = scene_with(base, integrator, effects=effects)
            cost = scene_cost(scene, lambda s: s.initial_state(s.model()), duration, repeats)
            rows.append({"scene": f"{base.name}: {label}", "effects": list(scene.effect_names()),
                         "wall_s_per_sim_s": cost, "realtime_factor": 1.0 / cost,
                         "n_states": scene.model().n_states})
    for name in shipped:
        scene = scene_with(scenes.load(name), integrator)
        cost = scene_cost(scene, lambda s: s.initial_state(s.model()), duration, repeats)
        rows.append({"scene": name, "effects": list(scene.effect_names()),
                     "wall_s_per_sim_s": cost, "realtime_factor": 1.0 / cost,
                     "n_states": scene.model().n_states})
    return rows


# ---- the whole benchmark ---------------------------------------------------------------
def accuracy(scene_name: str = "paper_case_a", quick: bool = False,
             progress: Callable[[str], None] | None = None,
             default_integrator: dict | None = None) -> dict:
    """Run the benchmark; returns a JSON-ready dict (see the module docstring)."""
    say = progress or (lambda text: None)
    duration = QUICK["duration"] if quick else DURATION
    repeats = QUICK["repeats"] if quick else REPEATS
    ours = QUICK["ours"] if quick else OUR_SETTINGS
    theirs = QUICK["scipy"] if quick else SCIPY_SETTINGS
    ref_rtols = QUICK["reference_rtols"] if quick else REFERENCE_RTOLS
    scene = scenes.load(scene_name)
    model = scene.model()
    y0 = scene.initial_state(model)
    started = time.perf_counter()

    say(f"reference: scipy DOP853 rtol {ref_rtols[0]:g} and {ref_rtols[1]:g}")
    reference, ref_sol = scipy_solve(scene, y0, duration, "DOP853", ref_rtols[0])
    check, _ = scipy_solve(scene, y0, duration, "DOP853", ref_rtols[1])
    agreement = trajectory_error(check, reference)

    rows: list[Row] = []
    for method, kind, values in ours:
        for value in values:
            say(f"{method} {kind}={value:g}")
            rows.append(our_row(scene, y0, duration, reference, method, kind, value, repeats))
    for method, tolerances in theirs:
        for rtol in tolerances:
            say(f"scipy {method} rtol={rtol:g}")
            rows.append(scipy_row(scene, y0, duration, reference, method, rtol, repeats))

    sweep: dict = {"from_hz": SWEEP[0], "to_hz": SWEEP[1], "rate_hz_per_s": SWEEP[2]}
    has_ac = any(getattr(s, "ac", 0.0) > 0 for s in scene.drive) or any(
        isinstance(s, Chirp) for s in scene.drive)
    if has_ac:
        say("sweep reference")
        sweep_y0 = y0
        ref_peak = scipy_sweep_peak(scene, sweep_y0, "DOP853", ref_rtols[1])
        sweep["reference_peak_hz"] = ref_peak
        for row, (method, kind, value) in zip(rows, _flat_settings(ours)):
            row.peak_hz_error = abs(our_sweep_peak(scene, sweep_y0, method, kind, value) - ref_peak)
        if not quick:
            for row, (method, rtol) in zip(rows[len(_flat_settings(ours)):],
                                           [(m, r) for m, rs in theirs for r in rs]):
                say(f"sweep scipy {method} rtol={rtol:g}")
                row.peak_hz_error = abs(scipy_sweep_peak(scene, sweep_y0, method, rtol) - ref_peak)

    default = dict(default_integrator or scene.source.get("integrator") or {"method": "rk4"})
    say("cost by scene")
    by_scene = cost_by_scene(scene, default, duration, repeats,
                             () if quick else tuple(scenes.shipped_scenes()),
                             chain=EFFECT_CHAIN[:3] if quick else EFFECT_CHAIN)
    return {
        "scene": scene.name,
        "duration_s": duration,
        "sample_period_s": SAMPLE_PERIOD,
        "repeats": repeats,
        "reference": {"method": "scipy DOP853", "rtol": ref_rtols[0], "check_rtol": ref_rtols[1],
                      "atol_per_rtol_m": ATOL_PER_RTOL, "rhs_calls": int(ref_sol.nfev),
                      "reference_agreement_m": agreement},
        "rows": [r.as_dict() for r in rows],
        "summary": summarise(rows, agreement),
        "sweep": sweep,
        "cost_by_scene": by_scene,
        "default_integrator": default,
        "wall_s": time.perf_counter() - started,
    }


def _flat_settings(ours) -> list[tuple[str, str, float]]:
    return [(m, k, v) for m, k, vs in ours for v in vs]


def summarise(rows: Sequence[Row], agreement: float) -> dict:
    """Fastest of ours and of scipy at or below :data:`TARGET_ERROR`."""
    def fastest(kind):
        ok = [r for r in rows if r.kind == kind and r.error_m <= TARGET_ERROR]
        return min(ok, key=lambda r: r.wall_s_per_sim_s) if ok else None
    best, base = fastest("ours"), fastest("scipy")
    out: dict = {"target_error_m": TARGET_ERROR, "smallest_error_m":
                 min((r.error_m for r in rows), default=math.nan),
                 "reference_agreement_m": agreement}
    if best:
        out["ours"] = {"method": best.method, "setting": best.setting, "error_m": best.error_m,
                       "realtime_factor": best.realtime_factor}
    if base:
        out["scipy"] = {"method": base.method, "setting": base.setting, "error_m": base.error_m,
                        "realtime_factor": base.realtime_factor}
    if best and base:
        out["speedup_vs_scipy"] = base.wall_s_per_sim_s / best.wall_s_per_sim_s
    return out


# ---- output ---------------------------------------------------------------------------
def format_table(result: dict) -> str:
    ref = result["reference"]
    lines = [(f"work-precision on {result['scene']}: {result['duration_s']:g} s simulated, "
              f"samples every {result['sample_period_s'] * 1e3:g} ms, median of "
              f"{result['repeats']} runs"),
             (f"reference: {ref['method']} rtol {ref['rtol']:g}; it agrees with rtol "
              f"{ref['check_rtol']:g} to {ref['reference_agreement_m']:.2g} m"),
             "",
             (f"{'method':>18} {'setting':>11} {'error m':>9} {'peak Hz err':>11} "
              f"{'us/sim s':>10} {'x realtime':>10} {'steps':>7} {'rhs calls':>9}")]
    for r in result["rows"]:
        peak = "" if r["peak_hz_error"] is None else f"{r['peak_hz_error']:.2g}"
        lines.append(f"{r['method']:>18} {r['setting']:>11} {r['error_m']:9.2g} {peak:>11} "
                     f"{r['wall_s_per_sim_s'] * 1e6:10.0f} {r['realtime_factor']:10.0f} "
                     f"{r['steps']:7d} {r['rhs_calls']:9d}")
    s = result["summary"]
    lines.append("")
    if "ours" in s:
        lines.append(f"at <= {s['target_error_m']:g} m: ours {s['ours']['method']} "
                     f"{s['ours']['setting']} {s['ours']['realtime_factor']:.0f}x real time")
    if "scipy" in s:
        lines.append(f"                 scipy {s['scipy']['method']} {s['scipy']['setting']} "
                     f"{s['scipy']['realtime_factor']:.1f}x real time")
    if "speedup_vs_scipy" in s:
        lines.append(f"                 speed-up {s['speedup_vs_scipy']:.0f}x")
    lines += ["", f"cost per simulated second by scene ({_label(result['default_integrator'])}):",
              f"{'scene':>40} {'states':>6} {'us/sim s':>10} {'x realtime':>10}"]
    for r in result["cost_by_scene"]:
        lines.append(f"{r['scene']:>40} {r['n_states']:6d} {r['wall_s_per_sim_s'] * 1e6:10.0f} "
                     f"{r['realtime_factor']:10.0f}")
    lines.append(f"\nbenchmark wall time {result['wall_s']:.1f} s")
    return "\n".join(lines)


def _label(block: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in block.items())


def plot(result: dict, path: str) -> None:
    """Work-precision diagram: error against wall time per simulated second."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5))
    groups: dict[str, list[dict]] = {}
    for r in result["rows"]:
        key = r["method"] + (" fixed" if r["setting"].startswith("h=") else "")
        groups.setdefault(key, []).append(r)
    for key, rows in groups.items():
        rows = [r for r in rows if math.isfinite(r["error_m"])]
        if not rows:
            continue
        style = "--" if key.startswith("scipy") else "-"
        ax.loglog([r["wall_s_per_sim_s"] for r in rows],
                  [max(r["error_m"], 1e-16) for r in rows], style, marker="o", label=key)
    ax.axhline(TARGET_ERROR, color="grey", lw=0.8)
    ax.axvline(1e-3, color="grey", lw=0.8, ls=":")
    ax.text(1.05e-3, ax.get_ylim()[1] / 3, "1000x real time", color="grey", fontsize=8)
    agreement = result["reference"]["reference_agreement_m"]
    ax.axhspan(1e-17, max(agreement, 1e-17), color="grey", alpha=0.15)
    ax.set_xlabel("wall time per simulated second, s")
    ax.set_ylabel("trajectory error max |d - d_ref|, m")
    ax.set_title(f"work-precision, {result['scene']} ({result['duration_s']:g} s simulated)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
