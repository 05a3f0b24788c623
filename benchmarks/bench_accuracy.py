"""Work-precision benchmark: what accuracy costs in time, with scipy beside it.

For each integrator and step size or tolerance, one scene is run for
:data:`DURATION` simulated seconds and compared with a reference solution:

- trajectory error: largest ``|d - d_ref|`` of both magnets over the samples
  of the run (grid ``SAMPLE_PERIOD``), m;
- peak error: the drive frequency of the largest resonance peak of a short
  chirp sweep (``SWEEP``) against the same sweep of the reference, Hz;
- cost: wall time of the run per simulated second, median of
  :data:`REPEATS` runs (the first, compiling run is not counted; for ours
  the one-off making of the simulator, ``setup_s``, is timed apart, as a
  long run would see it), and the real-time factor (simulated seconds per
  wall second). scipy's rows time the whole ``solve_ivp`` call.

The reference is scipy's ``DOP853`` (an implementation independent of ours)
at ``rtol = 1e-13``; the same solve at ``1e-12`` shows it has converged: the
two agree to ``reference_agreement_m``, far below the smallest error in the
table. The scipy rows call the scene's compiled right-hand side from a
Python function (returning NaN where a guard trips, so scipy rejects the
step): the baseline a user would otherwise write, with our fast right-hand
side. Everything runs in one process, on the same machine, in the same run.

Run: ``.venv/bin/python benchmarks/bench_accuracy.py [--scene S] [--json]
[--plot OUT.png] [--quick]``, or ``mcdea-sim bench accuracy ...`` from the
source checkout (the CLI's hook runs this file). The compiled peers are in
``accuracy_peers.py`` beside it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from mcdea_sim import analysis, scenes, status
from mcdea_sim.integrators import IntegratorSpec
from mcdea_sim.params import ConfigError
from mcdea_sim.scenes import Scene
from mcdea_sim.signals import Chirp
from mcdea_sim.simulator import Simulator
from mcdea_sim.studies import experiments

sys.path.insert(0, str(Path(__file__).resolve().parent))
import accuracy_peers  # beside this file, not in the package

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

def decades(high: float, low: float, per_decade: int) -> tuple[float, ...]:
    """Tolerances from ``high`` down to ``low``, ``per_decade`` to a decade
    (1, 0.56, 0.32, 0.18 ... for 4), rounded to three digits."""
    first, last = round(-math.log10(high) * per_decade), round(-math.log10(low) * per_decade)
    return tuple(float(f"{10.0 ** (-i / per_decade):.3g}") for i in range(first, last + 1))


#: our settings: (method, "h" fixed step s | "rtol" adaptive tolerance, values,
#: stability guard of fixed steps on[, taylor's series order]). Fixed steps
#: run as users get them (Simulator's stability guard on) and, for a few,
#: without the guard to show the integrator alone; the adaptive methods
#: sweep the tolerance as the peers do.
OUR_SETTINGS: tuple[tuple, ...] = (
    ("rk4", "h", (4e-4, 2e-4, 1e-4, 5e-5), True),
    ("rk4", "h", (2e-4, 1e-4, 5e-5), False),
    ("dopri5", "rtol", (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11), True),
    ("dop853", "h", (4e-3, 2e-3, 1e-3), True),
    ("dop853", "h", (3e-3, 2e-3, 1e-3, 5e-4), False),
    ("dop853", "rtol", decades(1e-6, 1e-12, 3), True),
    ("taylor", "rtol", decades(1e-3, 1e-12, 3), True),
    ("taylor", "rtol", decades(1e-4, 1e-9, 3), True, 10),
    ("taylor", "rtol", decades(1e-4, 1e-9, 3), True, 12),
    ("taylor", "rtol", decades(1e-5, 1e-10, 2), True, 14),
    ("taylor", "rtol", decades(1e-5, 1e-10, 2), True, 16),
    ("rosenbrock23", "rtol", (1e-3, 1e-4, 1e-5), True),
)
SCIPY_SETTINGS: tuple[tuple[str, tuple[float, ...]], ...] = (
    ("RK45", (1e-6, 1e-7, 1e-8, 1e-9)),
    ("DOP853", decades(1e-6, 1e-11, 1)),
    ("LSODA", decades(1e-6, 1e-10, 1)),
    ("Radau", (1e-5, 1e-6)),
)
#: --quick: a short run, fewer settings, no sweep for scipy (CI smoke run)
QUICK = {
    "duration": 0.2, "repeats": 5,
    "ours": (("rk4", "h", (2e-4, 1e-4, 5e-5), True), ("dop853", "h", (2e-3, 1e-3), False),
             ("dop853", "rtol", (1e-7, 1e-9, 1e-11), True),
             ("taylor", "rtol", (1e-5, 1e-7, 1e-9), True)),
    "scipy": (("DOP853", (1e-7, 1e-9)), ("LSODA", (1e-7, 1e-9))),
    "reference_rtols": (1e-12, 1e-11),
    "heyoka": ((1e-9,), ((1e-9,), (1e-5,)), ((4, (1e-9,)),)),
    "numbalsoda": (("dop853", (1e-9,)),),
    "ensemble_lanes": (4,), "ensemble": (("dop853", (1e-9,)), ("taylor", (1e-7,))),
}
#: heyoka, each setting with the state in SI units and with velocities scaled
#: (``accuracy_peers.HeyokaSetting``): (tolerances of one trajectory with the
#: default options; (tolerances of compact_mode, of high_accuracy); per batch
#: size of its SIMD batch mode, its tolerances). Its order is
#: ceil(-ln(tol) / 2 + 1): 4 tolerances a decade meet every order.
HEYOKA_SETTINGS = (decades(1e-3, 1e-14, 4), (decades(1e-3, 1e-12, 1), decades(1e-3, 1e-12, 1)),
                   ((2, decades(1e-3, 1e-12, 2)), (4, decades(1e-3, 1e-12, 2)),
                    (8, decades(1e-3, 1e-12, 2))))
#: the batch size the CLI's older readers expect a row of (and the tests)
HEYOKA_BATCH = 4
#: numbalsoda: (method, relative tolerances), each with the state in SI units and scaled
NUMBALSODA_SETTINGS: tuple[tuple[str, tuple[float, ...]], ...] = (
    ("dop853", decades(1e-3, 1e-12, 2)),
    ("lsoda", decades(1e-3, 1e-11, 2)),
)
#: our ensembles: trajectories per call, and (method, relative tolerances[, order])
ENSEMBLE_LANES = (4, 8, 32)
ENSEMBLE_SETTINGS: tuple[tuple, ...] = (("dop853", (1e-8, 1e-9)),
                                        ("taylor", decades(1e-5, 1e-8, 3)),
                                        ("taylor", decades(1e-5, 1e-8, 3), 10),
                                        ("taylor", decades(1e-5, 1e-8, 3), 12))
#: set to hide the peers (as if not installed): the benchmark's own test of that case
NO_PEERS_ENV = "MCDEA_BENCH_NO_PEERS"
#: the long sweep of the second error measure: case (a) 0 -> 120 Hz at 1 Hz/s
LONG_SWEEP = (0.0, 120.0, 1.0)
#: reference of the long sweep (scipy DOP853) and its check (our dop853)
LONG_SWEEP_REFERENCE_RTOL = 1e-12
LONG_SWEEP_CHECK_RTOL = 1e-13
#: scipy methods too slow for the 120 s sweep in a benchmark run (minutes each)
LONG_SWEEP_SKIP = ("scipy-RK45", "scipy-Radau")
#: a peer's row runs the 120 s sweep only on its front and at most this error, m
LONG_SWEEP_MAX_ERROR = 1e-6
#: the default integrator: IntegratorSpec's defaults, the one default block (the
#: shipped scenes carry none), chosen from this table: see README "Accuracy and cost"
DEFAULT_INTEGRATOR = {name: getattr(IntegratorSpec(), name)
                      for name in ("method", "rtol", "atol", "max_step")}
#: simulated time of the fixed-step runs of the cost-by-scene table, s
SCENE_DURATION_FIXED = 0.5
#: fixed-step integrator of the cost-by-scene table's second column: a constant
#: number of steps, so the difference between scenes is the effects alone
FIXED_REFERENCE_INTEGRATOR = {"method": "rk4", "step": 1e-4}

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
    #: "h" (fixed step, s) or "rtol" (adaptive), and its value
    setting_kind: str = ""
    setting_value: float = 0.0
    #: the Simulator's stability guard of fixed steps was on
    stability_guard: bool = True
    #: one-off time to make the simulator (ours), the integrator (heyoka: JIT
    #: compile) or nothing (scipy) before stepping, s (not in wall_s_per_sim_s)
    setup_s: float = 0.0
    #: trajectories per call (1: one trajectory; ensembles and heyoka's batch
    #: mode: the cost is per trajectory)
    batch: int = 1
    #: cores the call may use
    cores: int = 1
    #: a row of another library (heyoka, numbalsoda, scipy)
    peer: bool = False
    #: error over the case-(a) sweep (0 -> 120 Hz at 1 Hz/s, 120 s), m; None: not run
    sweep_error_m: float | None = None
    #: series order asked of taylor (0: from the tolerance)
    order: int = 0
    #: a peer's configuration (heyoka: accuracy_peers.HeyokaSetting as a mapping;
    #: numbalsoda: {"scaled": ...})
    options: dict | None = None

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


def integrator_block(method: str, kind: str, value: float, order: int = 0) -> dict:
    extra = {"order": order} if order else {}
    if kind == "h":
        return {"method": method, "adaptive": False, "step": value, **extra}
    return {"method": method, "adaptive": True, "rtol": value, "atol": ATOL_PER_RTOL * value,
            "max_step": 0.01, **extra}


def _median_time(run: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``run``, s."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


# ---- our integrators -----------------------------------------------------------
def our_simulator(scene: Scene, y0: np.ndarray, guard: bool = True) -> Simulator:
    """A simulator of ``scene`` from ``y0`` sampling every :data:`SAMPLE_PERIOD`."""
    return Simulator(scene.model(), scene.integrator, scene.drive,
                     sample_period=SAMPLE_PERIOD, y0=y0, stability_guard=guard)


def our_run(scene: Scene, y0: np.ndarray, duration: float, guard: bool = True
            ) -> tuple[np.ndarray, Simulator]:
    """One run through the public stepping API; returns (t, d_I, d_II) rows."""
    sim = our_simulator(scene, y0, guard)
    samples = sim.advance(duration, exact=True)
    return samples.data[:, 0:3], sim


def our_stepping_time(scene: Scene, y0: np.ndarray, duration: float, guard: bool,
                      repeats: int) -> tuple[float, float]:
    """(median wall time of ``advance(duration)``, median time to make the
    simulator), s. Making one (the kernel is already compiled and cached:
    arrays, signal tables, the equilibrium check) is a one-off cost of a run,
    not a cost per simulated second, so it is timed apart."""
    stepping, setup = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        sim = our_simulator(scene, y0, guard)
        made = time.perf_counter()
        sim.advance(duration, exact=True)
        stepping.append(time.perf_counter() - made)
        setup.append(made - start)
    return statistics.median(stepping), statistics.median(setup)


def our_row(scene: Scene, y0: np.ndarray, duration: float, reference: np.ndarray,
            method: str, kind: str, value: float, guard: bool, repeats: int,
            order: int = 0) -> Row:
    configured = scene_with(scene, integrator_block(method, kind, value, order))
    data, sim = our_run(configured, y0, duration, guard)          # compiles (not timed)
    wall, setup = our_stepping_time(configured, y0, duration, guard, repeats)
    setting = f"h={value:g}" if kind == "h" else f"rtol={value:g}"
    if order:
        setting += f" order={order}"
    if kind == "h" and not guard:
        setting += " unguarded"
    return Row(method, setting, trajectory_error(data, reference), wall / duration,
               duration / wall, steps=sim.integrator.steps, rhs_calls=sim.integrator.rhs_calls,
               setting_kind=kind, setting_value=value, stability_guard=guard, setup_s=setup,
               order=order)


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


def scipy_steps(scene: Scene, y0: np.ndarray, duration: float, method: str, rtol: float) -> int:
    """Accepted steps of solve_ivp's solver (its ``t`` holds output points
    when ``t_eval`` is given, so they are counted by stepping the solver)."""
    from scipy.integrate import DOP853, LSODA, RK45, Radau
    solver_class = {"RK45": RK45, "DOP853": DOP853, "LSODA": LSODA, "Radau": Radau}[method]
    model = scene.model()
    solver = solver_class(scipy_rhs(scene), 0.0, np.array(y0, dtype=float), duration, rtol=rtol,
                          atol=ATOL_PER_RTOL * rtol * model.state_scale)
    steps = 0
    while solver.status == "running":
        solver.step()
        steps += 1
    return steps


def scipy_row(scene: Scene, y0: np.ndarray, duration: float, reference: np.ndarray,
              method: str, rtol: float, repeats: int) -> Row:
    data, sol = scipy_solve(scene, y0, duration, method, rtol)
    # what there is to make before solve_ivp steps: the right-hand side function
    setup = _median_time(lambda: scipy_rhs(scene), repeats)
    wall = _median_time(lambda: scipy_solve(scene, y0, duration, method, rtol), repeats) - setup
    return Row(f"scipy-{method}", f"rtol={rtol:g}", trajectory_error(data, reference),
               wall / duration, duration / wall,
               steps=scipy_steps(scene, y0, duration, method, rtol), rhs_calls=int(sol.nfev),
               kind="scipy", setting_kind="rtol", setting_value=rtol, peer=True, setup_s=setup)


# ---- the compiled peers and our ensembles ------------------------------------------------
def heyoka_settings(tolerances: Sequence[float], option_tols: Sequence[Sequence[float]],
                    batches: Sequence[tuple[int, Sequence[float]]]
                    ) -> list[accuracy_peers.HeyokaSetting]:
    """Every heyoka configuration the benchmark runs, each with both state
    scalings (see :data:`HEYOKA_SETTINGS`)."""
    Setting = accuracy_peers.HeyokaSetting
    out = []
    for scaled in (False, True):
        out += [Setting(tol, 1, scaled) for tol in tolerances]
        out += [Setting(tol, 1, scaled, compact_mode=True) for tol in option_tols[0]]
        out += [Setting(tol, 1, scaled, high_accuracy=True) for tol in option_tols[1]]
        for batch, tols in batches:
            out += [Setting(tol, batch, scaled) for tol in tols]
    return out


def heyoka_row(model, scene: Scene, y0: np.ndarray, grid: np.ndarray, duration: float,
               reference: np.ndarray, setting, repeats: int) -> Row:
    """One heyoka configuration: built twice (the first compiles; heyoka keeps
    compiled code in memory, so the second build is the set-up a long run
    sees), then timed (per trajectory in batch mode)."""
    accuracy_peers.heyoka_integrator(model, scene.drive, y0, setting.tol, setting=setting)
    start = time.perf_counter()
    ta = accuracy_peers.heyoka_integrator(model, scene.drive, y0, setting.tol, setting=setting)
    setup = time.perf_counter() - start
    batch = setting.batch
    data, steps = accuracy_peers.heyoka_run(ta, y0, grid, batch, setting.scaled)
    wall = _median_time(lambda: accuracy_peers.heyoka_run(ta, y0, grid, batch, setting.scaled),
                        repeats) / batch
    return Row("heyoka" + ("-batch" if batch > 1 else ""), setting.label(),
               trajectory_error(data, reference), wall / duration, duration / wall, steps=steps,
               kind="peer", setting_kind="tol", setting_value=setting.tol,
               setup_s=setup / batch, batch=batch, peer=True,
               options=dataclasses.asdict(setting))


def peer_rows(scene: Scene, y0: np.ndarray, duration: float, reference: np.ndarray,
              repeats: int, heyoka: tuple,
              numbalsoda_settings: Sequence[tuple[str, Sequence[float]]],
              say: Callable[[str], None]) -> tuple[list[Row], list[str]]:
    """heyoka and numbalsoda rows (see ``accuracy_peers``) and notes on what ran.
    ``heyoka``: as :data:`HEYOKA_SETTINGS`."""
    import os
    rows: list[Row] = []
    notes: list[str] = []
    versions = accuracy_peers.versions()
    if os.environ.get(NO_PEERS_ENV):
        versions = dict.fromkeys(versions)
    model = scene.model()
    grid = sample_grid(duration, SAMPLE_PERIOD)
    rng = np.random.default_rng(0)
    if versions["heyoka"] is None:
        notes.append("heyoka not installed (bash scripts/setup.sh --bench): no heyoka rows")
    else:
        try:
            worst = accuracy_peers.check_heyoka(model, scene.drive, rng, y0)
        except accuracy_peers.Unsupported as exc:
            notes.append(f"{exc}: no heyoka rows")
        else:
            notes.append(f"heyoka {versions['heyoka']}: its system equals our right-hand side to "
                         f"{worst:.1g} (relative) at {accuracy_peers.CHECK_STATES} states, in SI "
                         "units and with velocities scaled by 1/OMEGA_REF; swept: tolerance, "
                         "state scaling, compact_mode, high_accuracy, batch size")
            for setting in heyoka_settings(*heyoka):
                say(f"heyoka batch {setting.batch} {setting.label()}")
                rows.append(heyoka_row(model, scene, y0, grid, duration, reference, setting,
                                       repeats))
    if versions["numbalsoda"] is None:
        notes.append("numbalsoda not installed (bash scripts/setup.sh --bench): no numbalsoda rows")
    else:
        worst = accuracy_peers.check_numbalsoda(model, scene.drive, rng, y0)
        notes.append(f"numbalsoda {versions['numbalsoda']}: calls our compiled right-hand side "
                     f"(equal to {worst:.1g} at {accuracy_peers.CHECK_STATES} states), state in "
                     "SI units and scaled")
        for method, tolerances in numbalsoda_settings:
            for scaled in (False, True):
                for rtol in tolerances:
                    label = f"rtol={rtol:g} {'scaled' if scaled else 'SI'}"
                    say(f"numbalsoda {method} {label}")

                    def run(method=method, rtol=rtol, scaled=scaled):
                        return accuracy_peers.numbalsoda_run(model, scene.drive, y0, grid, method,
                                                             rtol, ATOL_PER_RTOL, scaled)
                    data, _ = run()
                    start = time.perf_counter()
                    accuracy_peers.numbalsoda_function(model, scaled)
                    model.make_inputs(list(scene.drive))
                    setup = time.perf_counter() - start
                    wall = _median_time(run, repeats)
                    rows.append(Row(f"numbalsoda-{method}", label,
                                    trajectory_error(data, reference), wall / duration,
                                    duration / wall, kind="peer", setting_kind="rtol",
                                    setting_value=rtol, setup_s=setup, peer=True,
                                    options={"scaled": scaled}))
    return rows, notes


def ensemble_rows(scene: Scene, y0: np.ndarray, duration: float, reference: np.ndarray,
                  repeats: int, lanes_list: Sequence[int], settings: Sequence[tuple],
                  say: Callable[[str], None]) -> list[Row]:
    """Our ensembles: ``lanes`` copies of the benchmark trajectory in one call,
    on one core and on all; wall time and set-up per trajectory.
    ``settings``: (method, relative tolerances[, order])."""
    from mcdea_sim.ensemble import Ensemble
    from mcdea_sim.integrators.lanes import default_threads
    rows = []
    all_cores = default_threads()
    cases = [(method, rtol, order[0] if order else 0)
             for method, rtols, *order in settings for rtol in rtols]
    for method, rtol, order in cases:
        configured = scene_with(scene, integrator_block(method, "rtol", rtol, order))
        setting = f"rtol={rtol:g}" + (f" order={order}" if order else "")
        for lanes in lanes_list:
            for cores in sorted({1, all_cores}):
                say(f"ensemble {method} {setting} lanes={lanes} cores={cores}")

                def make(cores=cores, lanes=lanes, configured=configured):
                    return Ensemble([our_simulator(configured, y0) for _ in range(lanes)],
                                    threads=cores)
                ensemble = make()
                results = ensemble.advance(duration, exact=True)       # compiles (not timed)
                error = max(trajectory_error(r.data[:, 0:3], reference) for r in results)
                stepping, setup = [], []
                for _ in range(repeats):
                    start = time.perf_counter()
                    ensemble = make()
                    made = time.perf_counter()
                    ensemble.advance(duration, exact=True)
                    stepping.append(time.perf_counter() - made)
                    setup.append(made - start)
                wall = statistics.median(stepping) / lanes
                lane = ensemble.lanes[0].integrator
                rows.append(Row(f"{method}-ensemble", setting, error, wall / duration,
                                duration / wall, steps=lane.steps, rhs_calls=lane.rhs_calls,
                                setting_kind="rtol", setting_value=rtol,
                                setup_s=statistics.median(setup) / lanes, batch=lanes,
                                cores=cores, order=order))
    return rows


# ---- the 120 s sweep ------------------------------------------------------------------
def long_sweep_errors(scene: Scene, y0: np.ndarray, rows: Sequence[Row],
                      say: Callable[[str], None]) -> dict:
    """Each single-trajectory row's error over the case-(a) sweep (LONG_SWEEP),
    against scipy DOP853 at :data:`LONG_SWEEP_REFERENCE_RTOL`, checked by our
    dop853 at :data:`LONG_SWEEP_CHECK_RTOL`. Sets ``row.sweep_error_m``."""
    f_from, f_to, rate = LONG_SWEEP
    duration = abs(f_to - f_from) / rate
    drive = tuple(experiments.sweep_signal(s, f_from, f_to, duration) for s in scene.drive)
    swept = dataclasses.replace(scene, drive=drive)
    say("long sweep reference")
    reference, _ = scipy_solve(swept, y0, duration, "DOP853", LONG_SWEEP_REFERENCE_RTOL,
                               drive=drive)
    check = scene_with(swept, integrator_block("dop853", "rtol", LONG_SWEEP_CHECK_RTOL), drive=drive)
    agreement = trajectory_error(our_run(check, y0, duration)[0], reference)
    grid = sample_grid(duration, SAMPLE_PERIOD)
    model = scene.model()
    # the peers' rows on their fronts (the others are slower at the same error)
    fronts = {id(r) for r in pareto_rows([r for r in rows if r.peer])}
    for row in rows:
        if row.batch != 1 or row.method in LONG_SWEEP_SKIP:
            continue
        if row.peer and (id(row) not in fronts or not row.error_m <= LONG_SWEEP_MAX_ERROR):
            continue
        say(f"long sweep {row.method} {row.setting}")
        if row.kind == "ours":
            configured = scene_with(swept, integrator_block(row.method, row.setting_kind,
                                                            row.setting_value, row.order),
                                    drive=drive)
            data, _ = our_run(configured, y0, duration, row.stability_guard)
        elif row.method.startswith("scipy-"):
            data, _ = scipy_solve(swept, y0, duration, row.method.removeprefix("scipy-"),
                                  row.setting_value, drive=drive)
        elif row.method == "heyoka":
            setting = accuracy_peers.HeyokaSetting(**row.options)
            ta = accuracy_peers.heyoka_integrator(model, drive, y0, setting.tol, setting=setting)
            data, _ = accuracy_peers.heyoka_run(ta, y0, grid, 1, setting.scaled)
        else:
            data, _ = accuracy_peers.numbalsoda_run(model, drive, y0, grid,
                                                    row.method.removeprefix("numbalsoda-"),
                                                    row.setting_value, ATOL_PER_RTOL,
                                                    row.options["scaled"])
        row.sweep_error_m = trajectory_error(data, reference)
    say("long sweep default integrator")
    default = scene_with(swept, DEFAULT_INTEGRATOR, drive=drive)
    default_error = trajectory_error(our_run(default, y0, duration)[0], reference)
    return {"from_hz": f_from, "to_hz": f_to, "rate_hz_per_s": rate, "duration_s": duration,
            "default_integrator_error_m": default_error,
            "reference": f"scipy DOP853 rtol {LONG_SWEEP_REFERENCE_RTOL:g}",
            "check": f"dop853 rtol {LONG_SWEEP_CHECK_RTOL:g}", "reference_agreement_m": agreement,
            "skipped": list(LONG_SWEEP_SKIP)}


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


def our_sweep_peak(scene: Scene, y0: np.ndarray, method: str, kind: str, value: float,
                   guard: bool = True, order: int = 0) -> float:
    drive, duration = sweep_drive(scene)
    configured = scene_with(scene, integrator_block(method, kind, value, order), drive=drive)
    sim = Simulator(configured.model(), configured.integrator, drive,
                    sample_period=SWEEP_SAMPLE_PERIOD, y0=y0, stability_guard=guard)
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
def scene_cost(scene: Scene, duration: float, repeats: int, guard: bool = True
               ) -> tuple[float, int]:
    """(wall seconds per simulated second, rhs calls per simulated second) of
    ``scene`` with its own integrator."""
    y0 = scene.initial_state(scene.model())
    _, sim = our_run(scene, y0, duration, guard)      # compiles (not timed); counts the calls
    wall, _ = our_stepping_time(scene, y0, duration, guard, repeats)
    return wall / duration, int(sim.integrator.rhs_calls / duration)


#: right-hand side calls per timing of :func:`rhs_cost_ns`
RHS_CALLS = 200_000


def rhs_cost_ns(scene: Scene, repeats: int) -> float:
    """Median wall time of one call of the scene's compiled right-hand side,
    ns: a compiled loop of :data:`RHS_CALLS` calls at the scene's initial
    state (moved a little each call, so nothing is hoisted), no integrator
    around it. This isolates what the enabled effects cost per evaluation."""
    import numba

    from mcdea_sim.integrators import METHODS, kernels
    model = scene.model()
    # the right-hand side as the integrators call it: compiled with the
    # scene's kernel module (signals inlined), not Model.rhs
    rhs = kernels.build(model, METHODS["rk4"]).rhs
    y = np.array(scene.initial_state(model), dtype=float)
    u = model.make_inputs(scene.drive)
    dy = np.zeros_like(y)

    @numba.njit
    def loop(n, y, u, dy):
        total = 0.0
        y0 = y[0]
        for i in range(n):
            y[0] = y0 + 1e-9 * (i & 7)
            rhs(1e-6 * i, y, u, dy)
            total += dy[2]
        y[0] = y0
        return total

    loop(10, y, u, dy)                       # compile
    return 1e9 * _median_time(lambda: loop(RHS_CALLS, y, u, dy), repeats) / RHS_CALLS


def cost_by_scene(base: Scene, duration: float, repeats: int, shipped: Sequence[str],
                  chain: Sequence[tuple[str, dict]] = EFFECT_CHAIN) -> list[dict]:
    """Cost of ``base`` with the effects of ``chain`` added one by one, then of
    the ``shipped`` scenes: with :data:`DEFAULT_INTEGRATOR` (wall time per
    simulated second and per right-hand-side call) and with
    :data:`FIXED_REFERENCE_INTEGRATOR` without the stability guard (the same
    steps in every scene, so only the effects differ), and the bare cost of
    one right-hand side call (:func:`rhs_cost_ns`)."""
    cases = []
    effects: dict = {}
    for label, added in chain:
        effects = {**effects, **added}
        cases.append((f"{base.name}: {label}", base, effects))
    for name in shipped:
        cases.append((name, scenes.load(name), None))
    rows = []
    for label, scene, effects in cases:
        default = scene_with(scene, DEFAULT_INTEGRATOR, effects=effects)
        fixed = scene_with(scene, FIXED_REFERENCE_INTEGRATOR, effects=effects)
        cost, calls = scene_cost(default, duration, repeats)
        fixed_cost, _ = scene_cost(fixed, SCENE_DURATION_FIXED, repeats, guard=False)
        rhs_ns = rhs_cost_ns(default, repeats)
        rows.append({"scene": label, "effects": list(default.effect_names()), "rhs_ns": rhs_ns,
                     "n_states": default.model().n_states,
                     "wall_s_per_sim_s": cost, "realtime_factor": 1.0 / cost,
                     "rhs_calls_per_sim_s": calls, "ns_per_rhs_call": 1e9 * cost / max(calls, 1),
                     "fixed_rk4_wall_s_per_sim_s": fixed_cost})
    return rows


def shipped_top_level() -> tuple[str, ...]:
    """Shipped scenes outside ``hard/`` (those are failure cases, not workloads)."""
    return tuple(name for name in scenes.shipped_scenes() if "/" not in name)


# ---- the whole benchmark ---------------------------------------------------------------
def accuracy(scene_name: str = "paper_case_a", quick: bool = False,
             progress: Callable[[str], None] | None = None) -> dict:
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
    if not np.isfinite(reference).all():
        # every error would be inf: a table that measures nothing
        stopped = (f"stopped at t = {ref_sol.t[-1]:.6g} s" if len(ref_sol.t)
                   else "stopped before its first sample")
        raise ConfigError(f"--scene {scene_name}: the reference solve (scipy DOP853 rtol "
                          f"{ref_rtols[0]:g}) {stopped} in a run of {duration:g} s ({ref_sol.message}); "
                          "the benchmark needs a scene whose solution runs to the end (a hard "
                          "scene that trips a guard has none to compare with)")
    check, _ = scipy_solve(scene, y0, duration, "DOP853", ref_rtols[1])
    agreement = trajectory_error(check, reference)

    rows: list[Row] = []
    for method, kind, values, guard, *order in ours:
        for value in values:
            say(f"{method} {kind}={value:g} {order}")
            rows.append(our_row(scene, y0, duration, reference, method, kind, value, guard,
                                repeats, order[0] if order else 0))
    n_ours = len(rows)
    rows += ensemble_rows(scene, y0, duration, reference, repeats,
                          QUICK["ensemble_lanes"] if quick else ENSEMBLE_LANES,
                          QUICK["ensemble"] if quick else ENSEMBLE_SETTINGS, say)
    peers, notes = peer_rows(scene, y0, duration, reference, repeats,
                             QUICK["heyoka"] if quick else HEYOKA_SETTINGS,
                             QUICK["numbalsoda"] if quick else NUMBALSODA_SETTINGS, say)
    rows += peers
    for method, tolerances in theirs:
        for rtol in tolerances:
            say(f"scipy {method} rtol={rtol:g}")
            rows.append(scipy_row(scene, y0, duration, reference, method, rtol, repeats))

    sweep: dict = {"from_hz": SWEEP[0], "to_hz": SWEEP[1], "rate_hz_per_s": SWEEP[2],
                   "reference": f"scipy DOP853 rtol {ref_rtols[1]:g}"}
    if any(isinstance(s, Chirp) for s in sweep_drive(scene)[0]):
        say("sweep reference")
        ref_peak = scipy_sweep_peak(scene, y0, "DOP853", ref_rtols[1])
        sweep["reference_peak_hz"] = ref_peak
        for row in rows[:n_ours]:
            say(f"sweep {row.method} {row.setting}")
            peak = our_sweep_peak(scene, y0, row.method, row.setting_kind, row.setting_value,
                                  row.stability_guard, row.order)
            row.peak_hz_error = abs(peak - ref_peak)
        if not quick:
            for row in [r for r in rows if r.kind == "scipy"]:
                say(f"sweep {row.method} {row.setting}")
                peak = scipy_sweep_peak(scene, y0, row.method.removeprefix("scipy-"),
                                        row.setting_value)
                row.peak_hz_error = abs(peak - ref_peak)

    say("default integrator")
    default = scene_with(scene, DEFAULT_INTEGRATOR)
    data, sim = our_run(default, y0, duration)
    wall, _ = our_stepping_time(default, y0, duration, True, repeats)
    default_check = {"error_m": trajectory_error(data, reference), "realtime_factor": duration / wall,
                     "steps": sim.integrator.steps}
    long_sweep = None if quick else long_sweep_errors(scene, y0, rows, say)
    say("where the time goes")
    summary = summarise(rows, agreement)
    summary["time_budget"] = time_budget(scene, rows, summary, duration, repeats)
    say("cost by scene")
    by_scene = cost_by_scene(scene, duration, repeats, () if quick else shipped_top_level(),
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
        "summary": summary,
        "sweep": sweep,
        "long_sweep": long_sweep,
        "peer_notes": notes,
        "cores": _cores(),
        "cost_by_scene": by_scene,
        "default_integrator": DEFAULT_INTEGRATOR,
        "default_integrator_check": default_check,
        "fixed_reference_integrator": FIXED_REFERENCE_INTEGRATOR,
        "wall_s": time.perf_counter() - started,
    }


def time_budget(scene: Scene, rows: Sequence[Row], summary: dict, duration: float,
                repeats: int) -> dict:
    """Where the fastest single trajectory of ours at the target spends its
    time. Runge-Kutta: right-hand side calls (counted, times the bare cost
    of one call in a compiled loop), of which the dense output's (3 per
    dop853 step with a sample in it: nearly every step at 1 kHz), and the
    rest (stage sums, error norm, step control, dense evaluation, writing
    samples). taylor: its steps, each one order 0 at the step's end (the
    right-hand side with its pow and the drive's sine and cosine) and the
    series to its order (both timed bare in a compiled loop), and the rest
    (the step size from the series: two logs and an exp; summing the series;
    dense output and the samples, one cos each for the voltage; the loop)."""
    best = summary.get("ours")
    if best is None:
        return {}
    row = next(r for r in rows if r.kind == "ours" and r.batch == 1
               and r.method == best["method"] and r.setting == best["setting"])
    per_sim_s = row.wall_s_per_sim_s
    steps = row.steps / duration
    if row.method == "taylor":
        order = row.order or taylor_order_of(row.setting_value)
        point_ns, series_ns = taylor_cost_ns(scene, order, repeats)
        return {"method": row.method, "setting": row.setting, "steps_per_sim_s": steps,
                "order": order, "point_ns": point_ns, "series_ns": series_ns,
                "point_share": steps * point_ns * 1e-9 / per_sim_s,
                "series_share": steps * series_ns * 1e-9 / per_sim_s,
                "other_share": 1.0 - steps * (point_ns + series_ns) * 1e-9 / per_sim_s}
    bare_ns = rhs_cost_ns(scene, repeats)
    calls = row.rhs_calls / duration
    rhs_s = calls * bare_ns * 1e-9
    dense_calls = 3.0 * steps if row.method == "dop853" else 0.0
    return {"method": row.method, "setting": row.setting, "steps_per_sim_s": steps,
            "rhs_calls_per_sim_s": calls, "bare_rhs_ns": bare_ns,
            "rhs_share": rhs_s / per_sim_s,
            "dense_output_rhs_share": dense_calls * bare_ns * 1e-9 / per_sim_s,
            "other_share": 1.0 - rhs_s / per_sim_s}


def taylor_order_of(rtol: float) -> int:
    from mcdea_sim.integrators.methods import taylor
    return taylor.order_for(rtol)


#: calls per timing of taylor_cost_ns
TAYLOR_CALLS = 20_000


def taylor_cost_ns(scene: Scene, order: int, repeats: int) -> tuple[float, float]:
    """(order 0 at a point, the series from it to ``order``), ns each: the
    scene's compiled taylor functions in a compiled loop at its initial
    state (moved a little each call)."""
    import numba

    from mcdea_sim.integrators import METHODS, Adaptive, Integrator
    model = scene.model()
    y = np.array(scene.initial_state(model), dtype=float)
    u = model.make_inputs(scene.drive)
    integ = Integrator(model, METHODS["taylor"], Adaptive(rtol=1e-8, atol=1e-10, max_step=1e-2),
                       0.0, y)
    point = integ.kernels.taylor_order0
    series = integ.kernels.taylor_series_ir
    K = integ.workspace[0]

    @numba.njit
    def points(n, y, u, K, order):
        total = 0.0
        y0 = y[0]
        for i in range(n):
            y[0] = y0 + 1e-9 * (i & 7)
            total += point(1e-6 * i, y, u, K, order)
        y[0] = y0
        return total

    @numba.njit
    def serieses(n, K, order):
        for _ in range(n):
            series(K, order)
        return K[0, order]

    points(10, y, u, K, order)
    serieses(10, K, order)
    point_ns = 1e9 * _median_time(lambda: points(TAYLOR_CALLS, y, u, K, order), repeats) / TAYLOR_CALLS
    series_ns = 1e9 * _median_time(lambda: serieses(TAYLOR_CALLS, K, order), repeats) / TAYLOR_CALLS
    return point_ns, series_ns


def family(row) -> tuple:
    """What a front is drawn over: a method (all its settings) at one batch
    size and core count (rows or their dicts)."""
    get = row.get if isinstance(row, dict) else lambda k: getattr(row, k)
    return (get("method"), get("batch"), get("cores"))


def pareto_rows(rows: Sequence) -> list:
    """Each family's best at each error: a row is kept when no faster row of
    its family has a smaller error (rows or their dicts)."""
    get = (lambda r, k: r[k]) if rows and isinstance(rows[0], dict) else getattr
    groups: dict[tuple, list] = {}
    for row in rows:
        if math.isfinite(get(row, "error_m")):
            groups.setdefault(family(row), []).append(row)
    kept = []
    for members in groups.values():
        best = math.inf
        for row in sorted(members, key=lambda r: (get(r, "wall_s_per_sim_s"), get(r, "error_m"))):
            if get(row, "error_m") < best:
                kept.append(row)
                best = get(row, "error_m")
    return kept


def _cores() -> int:
    from mcdea_sim.integrators.lanes import default_threads
    return default_threads()


def summarise(rows: Sequence[Row], agreement: float) -> dict:
    """Fastest row of each family at or below :data:`TARGET_ERROR` (per
    trajectory for batches), and the goals' ratios measured in this run."""
    def fastest(test):
        ok = [r for r in rows if test(r) and r.error_m <= TARGET_ERROR]
        return min(ok, key=lambda r: r.wall_s_per_sim_s) if ok else None

    families = {
        "ours": fastest(lambda r: r.kind == "ours" and r.batch == 1),
        "ours_ensemble": fastest(lambda r: r.kind == "ours" and r.batch > 1),
        "ours_ensemble_one_core": fastest(lambda r: r.kind == "ours" and r.batch > 1
                                          and r.cores == 1),
        "heyoka": fastest(lambda r: r.method == "heyoka"),
        # heyoka's batch mode runs on one core
        "heyoka_batch": fastest(lambda r: r.method == "heyoka-batch"),
        "numbalsoda": fastest(lambda r: r.method.startswith("numbalsoda")),
        "scipy": fastest(lambda r: r.method.startswith("scipy")),
    }
    out: dict = {"target_error_m": TARGET_ERROR, "smallest_error_m":
                 min((r.error_m for r in rows), default=math.nan),
                 "reference_agreement_m": agreement}
    for name, row in families.items():
        if row is not None:
            out[name] = {"method": row.method, "setting": row.setting, "error_m": row.error_m,
                         "realtime_factor": row.realtime_factor, "batch": row.batch,
                         "cores": row.cores, "sweep_error_m": row.sweep_error_m}
    best, base = families["ours"], families["scipy"]
    if best and base:
        out["speedup_vs_scipy"] = base.wall_s_per_sim_s / best.wall_s_per_sim_s
    if best and families["heyoka"]:
        out["ours_vs_heyoka"] = families["heyoka"].wall_s_per_sim_s / best.wall_s_per_sim_s
    for name in ("ours_ensemble", "ours_ensemble_one_core"):
        if families[name] and families["heyoka_batch"]:
            out[f"{name}_vs_heyoka_batch"] = (families["heyoka_batch"].wall_s_per_sim_s
                                              / families[name].wall_s_per_sim_s)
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
             (f"each method's best at each error (its front over all its settings; "
              f"{len(result['rows'])} rows in --json):"),
             (f"{'method':>18} {'setting':>24} {'batch':>5} {'cores':>5} {'error m':>9} "
              f"{'sweep err m':>11} {'peak Hz err':>11} {'us/sim s':>10} {'x realtime':>10} "
              f"{'setup ms':>8} {'steps':>7} {'rhs calls':>9}")]
    front = pareto_rows(result["rows"])
    order = {key: i for i, key in enumerate(dict.fromkeys(family(r) for r in result["rows"]))}
    front.sort(key=lambda r: (order[family(r)], r["wall_s_per_sim_s"]))
    for r in front:
        peak = "" if r["peak_hz_error"] is None else f"{r['peak_hz_error']:.2g}"
        swept = "" if r["sweep_error_m"] is None else f"{r['sweep_error_m']:.2g}"
        calls = f"{r['rhs_calls']:9d}" if r["rhs_calls"] > 0 else f"{'':>9}"
        steps = f"{r['steps']:7d}" if r["steps"] > 0 else f"{'':>7}"
        lines.append(f"{r['method']:>18} {r['setting']:>24} {r['batch']:5d} {r['cores']:5d} "
                     f"{r['error_m']:9.2g} {swept:>11} {peak:>11} "
                     f"{r['wall_s_per_sim_s'] * 1e6:10.0f} {r['realtime_factor']:10.0f} "
                     f"{r['setup_s'] * 1e3:8.2f} {steps} {calls}")
    lines.append("(batch rows: wall time and set-up per trajectory; setup: making the "
                 "simulator or integrator, timed apart)")
    for note in result.get("peer_notes", []):
        lines.append(f"note: {note}")
    check = result.get("default_integrator_check")
    if check:
        swept = (result.get("long_sweep") or {}).get("default_integrator_error_m")
        lines.append(f"default integrator ({_label(result['default_integrator'])}): error "
                     f"{check['error_m']:.2g} m over {result['duration_s']:g} s"
                     + (f", {swept:.2g} m over the sweep" if swept is not None else "")
                     + f", {check['realtime_factor']:.0f}x real time")
    if result.get("long_sweep"):
        ls = result["long_sweep"]
        lines.append(f"sweep err: {ls['from_hz']:g} -> {ls['to_hz']:g} Hz at "
                     f"{ls['rate_hz_per_s']:g} Hz/s ({ls['duration_s']:g} s) against "
                     f"{ls['reference']} (agrees with {ls['check']} to "
                     f"{ls['reference_agreement_m']:.2g} m); not run: {', '.join(ls['skipped'])}")
    s = result["summary"]
    lines.append("")
    lines.append(f"fastest at <= {s['target_error_m']:g} m (x real time, per trajectory):")
    for name in ("ours", "ours_ensemble", "ours_ensemble_one_core", "heyoka", "heyoka_batch",
                 "numbalsoda", "scipy"):
        if name in s:
            best = s[name]
            lines.append(f"  {name:24s} {best['method']} {best['setting']} batch {best['batch']} "
                         f"cores {best['cores']}: {best['realtime_factor']:.0f}x")
    for key, label in (("speedup_vs_scipy", "ours / scipy"), ("ours_vs_heyoka", "ours / heyoka"),
                       ("ours_ensemble_vs_heyoka_batch", "ours ensemble / heyoka batch"),
                       ("ours_ensemble_one_core_vs_heyoka_batch",
                        "ours ensemble on one core / heyoka batch")):
        if key in s:
            lines.append(f"  speed ratio {label}: {s[key]:.2f}")
    budget = s.get("time_budget")
    if budget and "series_ns" in budget:
        lines.append(f"  where ours ({budget['method']} {budget['setting']}) spends its time: "
                     f"{budget['steps_per_sim_s']:.0f} steps per simulated s of order "
                     f"{budget['order']}: order 0 at each step's end {budget['point_ns']:.0f} ns "
                     f"({100 * budget['point_share']:.0f} %), the series "
                     f"{budget['series_ns']:.0f} ns ({100 * budget['series_share']:.0f} %), "
                     f"the rest (step size, summing, samples, loop) "
                     f"{100 * budget['other_share']:.0f} %")
    elif budget:
        lines.append(f"  where ours ({budget['method']} {budget['setting']}) spends its time: "
                     f"{budget['steps_per_sim_s']:.0f} steps and {budget['rhs_calls_per_sim_s']:.0f}"
                     f" rhs calls per simulated s at {budget['bare_rhs_ns']:.0f} ns each: rhs "
                     f"{100 * budget['rhs_share']:.0f} % (dense output's extra calls "
                     f"{100 * budget['dense_output_rhs_share']:.0f} %), the rest "
                     f"{100 * budget['other_share']:.0f} %")
    lines += ["", (f"cost by scene: default {_label(result['default_integrator'])}; "
                   f"fixed {_label(result['fixed_reference_integrator'])} without the guard"),
              (f"{'scene':>40} {'states':>6} {'us/sim s':>9} {'x realtime':>10} "
               f"{'rhs/sim s':>9} {'ns/rhs':>7} {'fixed us/sim s':>14} {'bare rhs ns':>11}")]
    for r in result["cost_by_scene"]:
        lines.append(f"{r['scene']:>40} {r['n_states']:6d} {r['wall_s_per_sim_s'] * 1e6:9.0f} "
                     f"{r['realtime_factor']:10.0f} {r['rhs_calls_per_sim_s']:9d} "
                     f"{r['ns_per_rhs_call']:7.0f} {r['fixed_rk4_wall_s_per_sim_s'] * 1e6:14.0f} "
                     f"{r['rhs_ns']:11.1f}")
    lines.append(f"\nbenchmark wall time {result['wall_s']:.1f} s")
    return "\n".join(lines)


def _label(block: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in block.items())


def plot(result: dict, path: str) -> None:
    """Work-precision diagram: error against wall time per simulated second."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10.5, 6.0))
    groups: dict[str, list[dict]] = {}
    largest: dict[str, int] = {}
    for r in result["rows"]:
        if r["method"].endswith("-ensemble"):
            largest[r["method"]] = max(largest.get(r["method"], 0), r["batch"])
    for r in result["rows"]:
        key = r["method"]
        if r["setting_kind"] == "h":
            key += " fixed" + ("" if r["stability_guard"] else " unguarded")
        if r["method"].endswith("-ensemble"):
            if r["batch"] != largest[r["method"]]:
                continue            # the plot shows the largest ensemble; the table all
            key += f" {r['batch']} lanes, {r['cores']} core{'s' if r['cores'] > 1 else ''}"
        if r["method"] == "heyoka-batch":
            key += f" of {r['batch']}"
        groups.setdefault(key, []).append(r)
    colours = plt.get_cmap("tab20").colors
    for k, (key, rows) in enumerate(groups.items()):
        # each curve is the group's best at each error (its front over its settings)
        rows = sorted(pareto_rows(rows), key=lambda r: r["wall_s_per_sim_s"])
        if not rows:
            continue
        theirs = key.startswith(("scipy", "heyoka", "numbalsoda"))
        ax.loglog([r["wall_s_per_sim_s"] for r in rows],
                  [max(r["error_m"], 1e-16) for r in rows], "--" if theirs else "-",
                  marker="s" if theirs else "o", color=colours[(2 * k) % 20 + (k // 10) % 2],
                  label=key)
    ax.axhline(TARGET_ERROR, color="grey", lw=0.8)
    ax.text(ax.get_xlim()[1] / 1.1, TARGET_ERROR * 1.4, f"{TARGET_ERROR:g} m", color="grey",
            fontsize=8, ha="right")
    ax.axvline(1e-3, color="grey", lw=0.8, ls=":")
    ax.text(1.05e-3, ax.get_ylim()[1] / 3, "1000x real time", color="grey", fontsize=8)
    agreement = result["reference"]["reference_agreement_m"]
    ax.axhspan(1e-17, max(agreement, 1e-17), color="grey", alpha=0.15,
               label="reference agreement")
    ax.set_xlabel("wall time per simulated second (per trajectory for batches), s")
    ax.set_ylabel("trajectory error max |d - d_ref|, m")
    ax.set_title(f"work-precision, {result['scene']} ({result['duration_s']:g} s simulated; "
                 "each curve a method's best over its settings)")
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog, description="Error against a tight reference (trajectory, m; sweep peak, Hz) and "
                               "wall time per simulated second of every integrator and setting, "
                               "of our ensembles, the compiled peers and scipy solve_ivp, in one "
                               "run; then the cost per simulated second by scene.")
    parser.add_argument("--scene", default="paper_case_a",
                        help="scene to measure (default paper_case_a)")
    parser.add_argument("--json", action="store_true", help="print JSON {\"rows\": [...], ...}")
    parser.add_argument("--plot", metavar="OUT.png", help="write the work-precision diagram")
    parser.add_argument("--quick", action="store_true",
                        help="short run with few settings (CI smoke run)")
    return parser


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Run the benchmark from the command line (``mcdea-sim bench accuracy`` calls this)."""
    args = build_parser(prog).parse_args(argv)

    def say(text: str) -> None:
        if not args.json and sys.stderr.isatty():
            sys.stderr.write(f"\r{text:<60}")
            sys.stderr.flush()

    try:
        result = accuracy(args.scene, quick=args.quick, progress=say)
    except ConfigError as exc:
        print(f"{prog or Path(sys.argv[0]).name}: error: {exc}", file=sys.stderr)
        return 2
    if not args.json and sys.stderr.isatty():
        sys.stderr.write("\r" + " " * 60 + "\r")
    if args.plot:
        plot(result, args.plot)
    if args.json:
        print(status.dumps(result))   # strict JSON: a failed reference is null, not Infinity
    else:
        print(format_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
