"""The MCDEA model: a right-hand side assembled from the enabled effects.

:class:`Model` takes the device geometry and the list of effects a scene
enables, generates the source of the right-hand side (only the enabled
effects appear in it) and compiles it with numba. The generated source is
kept in :attr:`Model.source` so what is simulated can be read.

State vector: ``[d_I, d_II, v_I, v_II, <extra states of effects>]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit
from scipy import optimize

from . import guards
from .device import DeviceParams, Side
from .effects import Effect
from .signals import N_FLAGS, U_SIDE, Constant, Signal, make_input_array, signal_value

#: Reference angular frequency used to weigh velocities against positions in
#: error norms: an error of 1 m/s counts as one of 1/OMEGA_REF m. (~100 Hz,
#: the top of the device's resonances.)
OMEGA_REF = 2.0 * math.pi * 100.0
#: Weight of voltage-like extra states: 1 V of error counts as 1 um.
VOLT_SCALE = 1e6
#: Largest residual acceleration of an accepted static equilibrium, m/s^2.
EQUILIBRIUM_TOLERANCE = 1e-7
#: Voltage steps when following the equilibrium from zero voltage.
EQUILIBRIUM_CONTINUATION_STEPS = 8
#: Fields of one output sample row.
SAMPLE_COLUMNS = ("t", "d_I", "d_II", "v_I", "v_II", "phi_I", "phi_II")


class Model:
    """Right-hand side of one device with a chosen set of effects.

    Parameters
    ----------
    device:
        Geometry, mass and flat-state gap.
    effects:
        Enabled effects; only these are compiled into the right-hand side.
    """

    def __init__(self, device: DeviceParams, effects: Sequence[Effect]) -> None:
        self.device = device
        self.effects = sorted(effects, key=lambda e: (e.priority, e.name))
        sides = [Side.from_device(device), Side.from_device(device)]
        for effect in self.effects:
            sides = effect.adjust_sides(sides)
        self.sides: tuple[Side, Side] = (sides[0], sides[1])

        n_states = 4
        names = ["d_I", "d_II", "v_I", "v_II"]
        flag = 0
        for effect in self.effects:
            if effect.extra_states_per_side:
                effect.state_offset = n_states
                for suffix in ("I", "II"):
                    names += [f"{n}_{suffix}" for n in effect.extra_state_names]
                n_states += 2 * effect.extra_states_per_side
            if effect.flags_per_side:
                effect.flag_slot = flag
                flag += effect.flags_per_side
        if flag > N_FLAGS:
            raise ValueError(f"effects need {flag} flags per side, only {N_FLAGS} available")
        self.n_states = n_states
        self.state_names = tuple(names)
        self.state_scale = np.ones(n_states)
        self.state_scale[2:4] = OMEGA_REF
        self.state_scale[4:] = VOLT_SCALE
        self.source = self._generate()
        namespace: dict = {"math": math, "signal_value": signal_value, "U_SIDE": U_SIDE}
        namespace.update({name.upper(): code for code, name in guards.NAMES.items()})
        for effect in self.effects:
            namespace.update(effect.kernels())
        # our own generated source (effects' templates filled with validated numbers)
        exec(compile(self.source, f"<mcdea model {self.effect_names}>", "exec"), namespace)  # noqa: S102
        self.rhs = njit(error_model="numpy")(namespace["rhs"])
        self.post = njit(namespace["post"])
        self.voltages = njit(namespace["voltages"])

    @property
    def effect_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.effects)

    def effect(self, name: str) -> Effect | None:
        return next((e for e in self.effects if e.name == name), None)

    # ---- code generation -------------------------------------------------
    def _side_lines(self, k: int, through: str) -> list[str]:
        side = self.sides[k]
        L, lp = side.annulus_width, side.prestretch
        lines = [
            f"d{k} = y[{k}]",
            f"v{k} = y[{2 + k}]",
            f"r{k} = math.sqrt(d{k} * d{k} + {L * L!r})",
            f"l1_{k} = {lp!r} * r{k} / {L!r}",
            f"l2_{k} = {lp!r}",
            f"H{k} = {side.thickness!r} / (l1_{k} * l2_{k})",
            f"l1dot{k} = {lp!r} * d{k} * v{k} / ({L!r} * r{k})",
            f"cmd{k} = signal_value(t, u, {k})",
            f"phi{k} = cmd{k}",
        ]
        for effect in self.effects:
            lines += effect.voltage(k, side)
        if through == "voltage":
            return lines
        lines += [f"E{k} = phi{k} / H{k}", f"sig{k} = 0.0"]
        for effect in self.effects:
            lines += effect.stress(k, side)
        for effect in self.effects:
            lines += effect.stress_limit(k, side)
        lines.append(f"f{k} = -{side.force_area_factor!r} * H{k} * sig{k} * d{k} / r{k}")
        for effect in self.effects:
            lines += effect.force(k, side)
        return lines

    def _generate(self) -> str:
        def body(lines: list[str]) -> str:
            return "".join(f"    {line}\n" for line in lines)

        mechanics = self._side_lines(0, "force") + self._side_lines(1, "force")
        pair = [f"s = {self.device.gap!r} + d0 - d1", "fm = 0.0"]
        for effect in self.effects:
            pair += effect.pair()
        rates = ["dy[0] = v0", "dy[1] = v1",
                 f"dy[2] = f0 / {self.sides[0].mass!r}",
                 f"dy[3] = f1 / {self.sides[1].mass!r}",
                 f"for i in range({self.n_states}):",
                 "    if not math.isfinite(dy[i]):",
                 "        return NONFINITE",
                 "return OK"]
        checks: list[str] = []
        for k in (0, 1):
            for effect in self.effects:
                lines = effect.post_step(k, self.sides[k])
                if lines:
                    # one event per call: the simulator calls post again until
                    # it returns OK, so two events in one step are both reported
                    checks += lines + ["if event != OK:", "    return event"]
        # No effect checks anything after a step: do not recompute the forces.
        post = mechanics + pair + ["event = OK"] + checks + ["return event"] if checks else ["return OK"]
        volt = self._side_lines(0, "voltage") + self._side_lines(1, "voltage")
        volt += ["out[0] = phi0", "out[1] = phi1"]
        return (
            "def rhs(t, y, u, dy):\n" + body(mechanics + pair + rates) + "\n"
            "def post(t, y, u, dy):\n" + body(post) + "\n"
            "def voltages(t, y, u, dy, out):\n" + body(volt))

    # ---- inputs and states ------------------------------------------------
    def make_inputs(self, signals: Sequence[Signal] = (Constant(), Constant())) -> np.ndarray:
        """Input array ``u`` for the two drive signals (see ``signals``)."""
        return make_input_array(signals)

    def derivative(self, t: float, y: np.ndarray, inputs) -> tuple[np.ndarray, int]:
        """``(dy/dt, guard status)`` at one state (for analysis and tests)."""
        dy = np.zeros(self.n_states)
        status = self.rhs(t, np.asarray(y, dtype=float), inputs, dy)
        return dy, int(status)

    def initial_state(self, d: Sequence[float], v: Sequence[float] = (0.0, 0.0),
                      commands: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
        y = np.zeros(self.n_states)
        y[0:2] = d
        y[2:4] = v
        for effect in self.effects:
            if effect.extra_states_per_side:
                for k in (0, 1):
                    extra = effect.initial_extra_state(k, commands[k])
                    y[effect.state_offset + k] = extra[0]
        return y

    def equilibrium(self, voltages: Sequence[float] = (0.0, 0.0),
                    guess: Sequence[float] | None = None) -> np.ndarray:
        """Static rest state under constant voltages (the default: none).

        Solves zero acceleration for the two magnet positions with a hybrid
        Powell root find. Without a ``guess`` it starts from the symmetric
        no-voltage deflection (found by bracketing) and follows the solution
        as the voltages are raised in steps.
        """
        voltages = [float(v) for v in voltages]
        if guess is not None:
            return self._solve_static(voltages, np.asarray(guess, dtype=float))
        d = np.asarray(self._symmetric_guess(self.make_inputs()), dtype=float)
        steps = 1 if not any(voltages) else EQUILIBRIUM_CONTINUATION_STEPS
        for i in range(1, steps + 1):
            partial = [v * i / steps for v in voltages] if any(voltages) else voltages
            d = self._solve_static(partial, d)[0:2]
        return self.initial_state(d, commands=voltages)

    def _solve_static(self, voltages: list[float], guess: np.ndarray) -> np.ndarray:
        inputs = self.make_inputs([Constant(value=v) for v in voltages])

        def accelerations(d):
            y = self.initial_state(d, commands=voltages)
            dy, status = self.derivative(0.0, y, inputs)
            if status != guards.OK:
                return np.full(2, 1e6)
            return dy[2:4]

        sol = optimize.root(accelerations, guess, method="hybr", options={"xtol": 1e-13})
        residual = float(np.max(np.abs(accelerations(sol.x))))
        if residual > EQUILIBRIUM_TOLERANCE:
            raise RuntimeError(f"no static equilibrium found for voltages {tuple(voltages)} "
                               f"(residual acceleration {residual:.3g} m/s^2): {sol.message}")
        return self.initial_state(sol.x, commands=voltages)

    def _symmetric_guess(self, inputs) -> tuple[float, float]:
        def net(d):
            y = self.initial_state((d, -d))
            dy, status = self.derivative(0.0, y, inputs)
            return dy[2] if status == guards.OK else -1e9
        grid = np.linspace(1e-6, 0.9 * self.sides[0].annulus_width * 3, 400)
        values = [net(d) for d in grid]
        for a, b, fa, fb in zip(grid, grid[1:], values, values[1:]):
            if fa > 0 >= fb:
                d = optimize.brentq(net, a, b, xtol=1e-15)
                return d, -d
        return grid[0], -grid[0]

    def linear_modes(self, state: np.ndarray | None = None, voltages: Sequence[float] = (0.0, 0.0)
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Undamped linear mode frequencies (Hz, ascending) and mode shapes
        (columns, in ``d_I, d_II``) about a static state.

        The stiffness is the derivative of the static accelerations with respect
        to the two positions, by Richardson-extrapolated central differences.
        """
        inputs = self.make_inputs([Constant(value=float(v)) for v in voltages])
        if state is None:
            state = self.equilibrium(voltages)

        def acc(d):
            y = np.array(state, dtype=float)
            y[0:2] = d
            y[2:4] = 0.0
            return self.derivative(0.0, y, inputs)[0][2:4]

        base = np.asarray(state[0:2], dtype=float)
        stiffness = np.zeros((2, 2))
        for j in range(2):
            def central(h, j=j):
                step = np.zeros(2)
                step[j] = h
                return (acc(base + step) - acc(base - step)) / (2 * h)
            h = 1e-6
            stiffness[:, j] = -(4 * central(h / 2) - central(h)) / 3
        values, vectors = np.linalg.eig(stiffness)
        order = np.argsort(values.real)
        omega = np.sqrt(np.maximum(values.real[order], 0.0))
        return omega / (2 * math.pi), vectors[:, order].real


def mode_kind(shape: np.ndarray) -> str:
    """``in-phase`` when both magnets move the same way, else ``antiphase``."""
    return "in-phase" if shape[0] * shape[1] > 0 else "antiphase"
