"""The compiled peers of the accuracy benchmark, on exactly our equations.

- **heyoka** (Taylor's method, the system compiled with LLVM): the model's
  equations written as heyoka expressions from the model's own parameter
  values (MODEL.md's equations, term by term as our effects add them),
  one trajectory (``taylor_adaptive``) and SIMD batch mode
  (``taylor_adaptive_batch``); samples from its dense output
  (``propagate_grid``).
- **numbalsoda** (``dop853``: Hairer's DOP853 in C++; ``lsoda``): our
  compiled right-hand side called from a numba ``cfunc``.

Both are checked against our right-hand side at several states before
they are timed (:func:`check_heyoka`, :func:`check_numbalsoda`). They are
an optional extra (``pip install -e '.[bench]'``, which needs a Fortran
compiler for numbalsoda: ``bash scripts/setup.sh --bench`` installs it);
without them their rows are absent and the benchmark says so.

Both peers have one tolerance for the whole state. Each is run with the
state in SI units, as our model has it (``[d_I, d_II, v_I, v_II]``, m and
m/s), and with the velocities scaled as our error norm scales them
(``w = v / OMEGA_REF``, ``scaled=True``); the benchmark keeps whichever is
faster at each error. The samples are positions, which are not scaled, so
the error measure is the same as ours either way.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.metadata
import math
import os
import sys
import time

import numpy as np

from mcdea_sim.model import OMEGA_REF, Model
from mcdea_sim.signals import TWO_PI, Chirp, Constant, Cosine, Signal

#: effects whose terms the heyoka system has (others: no heyoka rows)
HEYOKA_EFFECTS = frozenset({"gent", "viscosity", "maxwell", "magnets", "gravity"})
#: states at which each peer's right-hand side is checked against ours
CHECK_STATES = 8
#: largest relative difference of a peer's derivative from ours
CHECK_RTOL = 1e-11


class Unsupported(RuntimeError):
    """The scene has something a peer's system does not model."""


def versions() -> dict[str, str | None]:
    """Installed version of each peer, None when it is not installed."""
    out = {}
    for name in ("heyoka", "numbalsoda"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


# ---- heyoka ------------------------------------------------------------------------
def _drive_expression(hy, signal: Signal):
    t = hy.time
    if isinstance(signal, Constant):
        return hy.expression(float(signal.value))
    if isinstance(signal, Cosine):
        return signal.dc + signal.ac * hy.cos(TWO_PI * signal.freq * t + signal.phase)
    if isinstance(signal, Chirp) and signal.start == 0.0:
        # valid for 0 <= t <= duration (the benchmark's sweeps stay inside)
        rate = (signal.f_end - signal.f_start) / signal.duration
        phase = TWO_PI * (signal.f_start * t + 0.5 * rate * t * t)
        return signal.dc + signal.ac * hy.cos(phase + signal.phase)
    raise Unsupported(f"heyoka system: drive {type(signal).__name__} not written out")


def heyoka_system(model: Model, signals, scaled: bool = True) -> tuple[list, list]:
    """``(variables, [(var, rhs), ...])`` of the model in heyoka expressions;
    ``scaled``: velocities as ``w = v / OMEGA_REF``, else in m/s."""
    import heyoka as hy
    names = set(model.effect_names)
    if not names <= HEYOKA_EFFECTS or model.n_states != 4:
        raise Unsupported(f"heyoka system: effects {sorted(names - HEYOKA_EFFECTS)} not written out")
    gent = model.effect("gent")
    if gent is not None and gent.params.law != "gent":
        raise Unsupported("heyoka system: only the Gent law is written out")
    par = model.parameter
    d = hy.make_vars("d_I", "d_II")
    w = hy.make_vars("w_I", "w_II") if scaled else hy.make_vars("v_I", "v_II")
    speed = OMEGA_REF if scaled else 1.0
    forces = []
    for k in (0, 1):
        L, lp, href = par(f"L{k}"), par(f"lp{k}"), par(f"Href{k}")
        v = speed * w[k] if scaled else w[k]
        r = hy.sqrt(d[k] * d[k] + L * L)
        l1 = lp * r / L
        l2 = lp
        thickness = href / (l1 * l2)
        sig = hy.expression(0.0)
        if gent is not None:
            inv = 1.0 / (l1 * l1 * l2 * l2)
            i1 = l1 * l1 + l2 * l2 + inv
            margin = 1.0 - (i1 - 3.0) / par("p_gent_locking")
            sig = sig + par("p_gent_mu") * (l1 * l1 - inv) / margin
        if "maxwell" in names:
            field = _drive_expression(hy, signals[k]) / thickness
            sig = sig - par("p_maxwell_eps") * field * field
        if "viscosity" in names:
            l1dot = lp * d[k] * v / (L * r)
            sig = sig + par("p_viscosity_eta") * l1dot / l1
        force = -par(f"fa{k}") * thickness * sig * d[k] / r
        if "gravity" in names:
            force = force - par(f"p_gravity_weight_{k}")
        forces.append(force)
    if "magnets" in names:
        s = model.parameter("gap") + d[0] - d[1]
        repulsion = par("p_magnets_k") * s ** par("p_magnets_minus_z")
        forces = [forces[0] + repulsion, forces[1] - repulsion]
    if scaled:
        system = [(d[0], OMEGA_REF * w[0]), (d[1], OMEGA_REF * w[1]),
                  (w[0], forces[0] / (par("m0") * OMEGA_REF)),
                  (w[1], forces[1] / (par("m1") * OMEGA_REF))]
    else:
        system = [(d[0], w[0]), (d[1], w[1]), (w[0], forces[0] / par("m0")),
                  (w[1], forces[1] / par("m1"))]
    return [d[0], d[1], w[0], w[1]], system


def to_heyoka_state(y: np.ndarray, scaled: bool = True) -> np.ndarray:
    """A state of ours as the peers' state (velocities scaled or not)."""
    factor = OMEGA_REF if scaled else 1.0
    return np.array([y[0], y[1], y[2] / factor, y[3] / factor])


def velocity_factor(scaled: bool) -> float:
    """The peers' velocity state times this is m/s."""
    return OMEGA_REF if scaled else 1.0


def check_heyoka(model: Model, signals, rng: np.random.Generator, y0: np.ndarray) -> float:
    """Largest relative difference of heyoka's compiled system (both state
    scalings) from our right-hand side over :data:`CHECK_STATES` states near
    ``y0`` (raises ``AssertionError`` above :data:`CHECK_RTOL`)."""
    import heyoka as hy
    u = model.make_inputs(list(signals))
    worst = 0.0
    for scaled in (True, False):
        variables, system = heyoka_system(model, signals, scaled)
        func = hy.cfunc([rhs for _, rhs in system], variables)
        factor = velocity_factor(scaled)
        for _ in range(CHECK_STATES):
            y = np.array(y0, dtype=float) + rng.normal(0.0, 1.0, 4) * np.array([3e-4, 3e-4, 0.3, 0.3])
            t = float(rng.uniform(0.0, 1.0))
            ours, status = model.derivative(t, y, u)
            assert status == 0
            theirs = np.asarray(func(to_heyoka_state(y, scaled), time=t), dtype=float)
            theirs = np.array([theirs[0], theirs[1], theirs[2] * factor, theirs[3] * factor])
            rel = np.abs(theirs - ours) / np.maximum(np.abs(ours), 1e-300)
            worst = max(worst, float(np.max(rel)))
    assert worst <= CHECK_RTOL, f"heyoka system differs from our rhs by {worst:.3g} (relative)"
    return worst


@dataclasses.dataclass(frozen=True)
class HeyokaSetting:
    """One configuration of heyoka: tolerance, batch size, state scaling and
    its options (``compact_mode``: the system compiled as loops over
    functions, for large systems; ``high_accuracy``: compensated sums and
    more careful evaluation of the series)."""
    tol: float
    batch: int = 1
    scaled: bool = False
    compact_mode: bool = False
    high_accuracy: bool = False

    def label(self) -> str:
        options = ["scaled" if self.scaled else "SI"]
        options += ["compact"] if self.compact_mode else []
        options += ["high_acc"] if self.high_accuracy else []
        return f"tol={self.tol:g} {' '.join(options)}"


def heyoka_integrator(model: Model, signals, y0: np.ndarray, tol: float, batch: int = 1,
                      setting: HeyokaSetting | None = None):
    """A heyoka integrator of the model from ``y0`` (built and JIT-compiled:
    the set-up cost); ``setting`` (default: velocities scaled, no options)."""
    import heyoka as hy
    setting = setting or HeyokaSetting(tol, batch, scaled=True)
    _, system = heyoka_system(model, signals, setting.scaled)
    state = to_heyoka_state(y0, setting.scaled)
    options = {"tol": setting.tol, "compact_mode": setting.compact_mode,
               "high_accuracy": setting.high_accuracy}
    if setting.batch == 1:
        return hy.taylor_adaptive(system, state, **options)
    return hy.taylor_adaptive_batch(system, np.repeat(state[:, None], setting.batch, axis=1),
                                    **options)


def heyoka_run(ta, y0: np.ndarray, grid: np.ndarray, batch: int = 1, scaled: bool = True
               ) -> tuple[np.ndarray, int]:
    """Reset ``ta`` to ``y0`` at t = 0 and propagate over ``grid``; returns the
    ``(t, d_I, d_II)`` rows (of the first trajectory in batch mode) and the steps taken."""
    state = to_heyoka_state(y0, scaled)
    if batch == 1:
        ta.time = 0.0
        ta.state[:] = state
        first = grid[0]
        if first > 0.0:
            ta.propagate_until(first)
        outcome, _, _, steps, _, out = ta.propagate_grid(grid)
        if str(outcome) != "taylor_outcome.time_limit":
            raise RuntimeError(f"heyoka stopped: {outcome}")
        return np.column_stack([grid, out[:, 0], out[:, 1]]), int(steps)
    ta.set_time(np.zeros(batch))
    ta.state[:] = np.repeat(state[:, None], batch, axis=1)
    if grid[0] > 0.0:
        ta.propagate_until(np.full(batch, grid[0]))
    _, out = ta.propagate_grid(np.repeat(grid[:, None], batch, axis=1))
    steps = int(sum(r[3] for r in ta.propagate_res)) if hasattr(ta, "propagate_res") else 0
    return np.column_stack([grid, out[:, 0, 0], out[:, 1, 0]]), steps


# ---- numbalsoda ----------------------------------------------------------------------
#: cfuncs by the model's generated source and the state scaling
_CFUNCS: dict[tuple, object] = {}


def numbalsoda_function(model: Model, scaled: bool = True):
    """A numba ``cfunc`` ``(t, y, dy, u)`` calling our compiled right-hand
    side (NaN where a guard trips); its address is what numbalsoda takes.
    ``scaled``: the state as heyoka's scaled one (velocities / OMEGA_REF)."""
    from numba import carray, cfunc
    from numbalsoda import lsoda_sig

    from mcdea_sim.integrators import METHODS, kernels
    key = (model.source, scaled)
    if key in _CFUNCS:
        return _CFUNCS[key]
    rhs = kernels.build(model, METHODS["dop853"]).rhs
    n = model.n_states
    width = model.make_inputs().shape[0]
    omega = velocity_factor(scaled)

    @cfunc(lsoda_sig)
    def function(t, w_ptr, dw_ptr, u_ptr):
        # the state as the peers': velocities divided by omega (1 in SI)
        w = carray(w_ptr, (n,))
        dw = carray(dw_ptr, (n,))
        u = carray(u_ptr, (width,))
        y = np.empty(n)
        dy = np.empty(n)
        for i in range(n):
            y[i] = w[i]
        y[2] = w[2] * omega
        y[3] = w[3] * omega
        if rhs(t, y, u, dy) != 0:
            for i in range(n):
                dw[i] = math.nan
        else:
            for i in range(n):
                dw[i] = dy[i]
            dw[2] = dy[2] / omega
            dw[3] = dy[3] / omega
    _CFUNCS[key] = function
    return function


def check_numbalsoda(model: Model, signals, rng: np.random.Generator, y0: np.ndarray) -> float:
    """Our rhs through the cfunc (both scalings) equals our rhs (the same compiled code)."""
    import ctypes
    u = model.make_inputs(list(signals))
    worst = 0.0
    for scaled in (True, False):
        call = numbalsoda_function(model, scaled).ctypes
        for _ in range(CHECK_STATES):
            y = np.array(y0, dtype=float) + rng.normal(0.0, 1.0, 4) * np.array([3e-4, 3e-4, 0.3, 0.3])
            t = float(rng.uniform(0.0, 1.0))
            dy = np.zeros(model.n_states)
            w = to_heyoka_state(y, scaled)
            call(t, w.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                 dy.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                 u.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
            dy[2:4] *= velocity_factor(scaled)
            ours, _ = model.derivative(t, y, u)
            worst = max(worst, float(np.max(np.abs(dy - ours) / np.maximum(np.abs(ours), 1e-300))))
    assert worst <= CHECK_RTOL, f"numbalsoda's call of our rhs differs by {worst:.3g}"
    return worst


def numbalsoda_run(model: Model, signals, y0: np.ndarray, grid: np.ndarray, method: str,
                   rtol: float, atol_per_rtol: float, scaled: bool = True
                   ) -> tuple[np.ndarray, int]:
    """numbalsoda ``dop853`` or ``lsoda`` from ``y0`` at t = 0 over ``[0] + grid``;
    ``(t, d_I, d_II)`` rows on ``grid`` and the right-hand side calls (-1: not reported)."""
    import numbalsoda
    function = numbalsoda_function(model, scaled)
    u = model.make_inputs(list(signals))
    t_eval = np.concatenate([[0.0], grid])
    atol = atol_per_rtol * rtol
    solver = numbalsoda.dop853 if method == "dop853" else numbalsoda.lsoda
    # mxstep: steps between two output times (its default, 10 000, is too few
    # for the 120 s sweep's first interval at tight tolerances)
    with _stdout_to_stderr():       # its Fortran-style messages would mix into --json
        out, ok = solver(function.address, to_heyoka_state(y0, scaled), t_eval, data=u,
                         rtol=rtol, atol=atol, mxstep=MXSTEP)
    if not ok:
        return np.full((len(grid), 3), np.nan), -1
    return np.column_stack([grid, out[1:, 0], out[1:, 1]]), -1


#: numbalsoda's step limit between output times
MXSTEP = 10**8


@contextlib.contextmanager
def _stdout_to_stderr():
    """File descriptor 1 sent to 2 for the duration (C code printing)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def timed(run, repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``run``, s."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return float(np.median(times))
