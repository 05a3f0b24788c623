"""The MCDEA model: a right-hand side assembled from the enabled effects.

:class:`Model` takes the device geometry and the list of effects a scene
enables, generates the source of the right-hand side (only the enabled
effects appear in it) and compiles it with numba. The generated source is
kept in :attr:`Model.source` so what is simulated can be read.

State vector: ``[d_I, d_II, v_I, v_II, <extra states of effects>]``.
"""

from __future__ import annotations

import ast
import functools
import math
from collections.abc import Sequence

import numpy as np

from . import codes, kernel_cache
from .codes import SAMPLE_COLUMNS  # noqa: F401 (the fields of a sample row, named here too)
from .device import DeviceParams, Side
from .effects import Effect
from .signals import (
    N_FLAGS,
    U_PARAMETERS,
    U_SIDE,
    Constant,
    Signal,
    make_input_array,
)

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


#: shared names of the generated code (see ``effects.base``), by side
SHARED_SIDE_NAMES = ("cmd", "phi", "d", "v", "r", "l1_", "l2_", "l1dot", "H", "E", "sig", "f",
                     "m", "L", "Lsq", "lp", "Href", "fa", "r2_", "ir2_", "l1sq", "l2sq", "l3sq",
                     "strain_rate", "Esq")
SHARED_NAMES = frozenset({"t", "y", "u", "dy", "s", "fm", "gap", "event", "math", "abs", "min",
                          "max", "U_SIDE"}
                         | {f"{n}{k}" for n in SHARED_SIDE_NAMES for k in (0, 1)}
                         | {name.upper() for name in codes.NAMES.values()})
#: what each slot may write (besides the effect's own locals), for side k
SLOT_OUTPUTS = {"voltage": ("phi{k}",), "stress": ("sig{k}",), "stress_limit": ("sig{k}",),
                "force": ("f{k}",), "pair": ("f0", "f1", "fm"), "post_step": ("event",)}
#: arrays a slot may write into
SLOT_ARRAYS = {"voltage": ("dy",), "post_step": ("u",)}


def device_parameters(sides: Sequence[Side], gap: float) -> dict[str, float]:
    """Generated names and values of the device's own parameters (see
    ``SHARED_SIDE_NAMES``): per side annulus width ``L``, its square, the
    prestretch, the thickness ``H0``, the mass and the force factor 2 pi a;
    and the constants that let the right-hand side go without a square root
    and with two divisions a side (``_side_lines``): ``l1^2 = cl1{k} r^2``,
    ``(l1 l2)^-2 = cl3{k} / r^2``, ``E^2 = cE{k} phi^2 l1^2``, the force
    ``f = -cf{k} sig d / r^2`` and the inverse mass ``im{k}``."""
    values = {"gap": gap}
    for k, side in enumerate(sides):
        L, lp, h0 = side.annulus_width, side.prestretch, side.thickness
        values |= {f"L{k}": L, f"Lsq{k}": L ** 2, f"lp{k}": lp, f"Href{k}": h0,
                   f"m{k}": side.mass, f"fa{k}": side.force_area_factor,
                   f"cl1{k}": lp ** 2 / L ** 2, f"cl3{k}": L ** 2 / lp ** 4,
                   f"l2sq{k}": lp ** 2, f"cE{k}": lp ** 2 / h0 ** 2,
                   f"cf{k}": side.force_area_factor * h0 * L / lp ** 2, f"im{k}": 1.0 / side.mass}
    return values


def parameter_values(device: DeviceParams, effects: Sequence[Effect],
                     sides: Sequence[Side] | None = None) -> dict[str, float]:
    """Generated names and values (SI) of every parameter the code of
    ``effects`` on ``device`` reads from ``u``, in their order there (see
    :attr:`Model.parameter_names`); ``sides``: the sides as the effects
    adjust them (default: derived here). No code is generated: a new value
    of the same effects is this and nothing else."""
    effects = sorted(effects, key=lambda e: (e.priority, e.name))
    if sides is None:
        sides = [Side.from_device(device), Side.from_device(device)]
        for effect in effects:
            sides = effect.adjust_sides(sides)
    values = device_parameters(sides, device.gap)
    for effect in effects:
        for name, value in effect.parameters(sides).items():
            if isinstance(value, tuple):
                values |= {effect.p(name, k): float(value[k]) for k in (0, 1)}
            else:
                values[effect.p(name)] = float(value)
    return values


def check_contract(effect: Effect, slot: str, lines: list[str], k: int | None) -> None:
    """Raise ``ValueError`` if ``lines`` (``effect``'s code for ``slot``) read or
    write a name the effect has not declared (see ``effects.base``)."""
    if lines:
        _check_lines(effect.name, frozenset(effect.kernels()), slot, tuple(lines), k)


@functools.lru_cache(maxsize=4096)
def _check_lines(name: str, kernels: frozenset, slot: str, lines: tuple, k: int | None) -> None:
    text = "def _slot():\n" + "".join(f"    {line}\n" for line in lines)
    tree = ast.parse(text)
    own = (f"{name}_", f"p_{name}_")
    sides = (0, 1) if k is None else (k,)
    outputs = {o.format(k=j) for o in SLOT_OUTPUTS[slot] for j in sides}
    arrays = SLOT_ARRAYS.get(slot, ())
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id != "_slot":
            ident = node.id
            if isinstance(node.ctx, ast.Store):
                ok = ident in outputs or (ident.startswith(own[0]) and not ident.startswith("p_"))
            else:
                ok = ident in SHARED_NAMES or ident in kernels or ident.startswith(own)
            if not ok:
                what = "writes" if isinstance(node.ctx, ast.Store) else "reads"
                raise ValueError(f"effect {name!r} {what} {ident!r} in its {slot} slot: "
                                 "not one of the shared names, its own parameters or locals")
        elif isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Store):
            target = node.value.id if isinstance(node.value, ast.Name) else "?"
            if target not in arrays:
                raise ValueError(f"effect {name!r} writes into {target!r} in its {slot} slot"
                                 f" (allowed: {', '.join(arrays) or 'none'})")


class Model:
    """Right-hand side of one device with a chosen set of effects.

    The generated code depends only on the enabled effects (and the options
    that choose code); every number, of the device and of the effects, is
    read from the parameter block of the input array (``u``), so models of
    the same effects share one compiled module, whatever their values.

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
        scale = [1.0, 1.0, OMEGA_REF, OMEGA_REF]
        flag = 0
        for effect in self.effects:
            if effect.extra_states_per_side:
                effect.state_offset = n_states
                units = effect.extra_state_units or ("V",) * effect.extra_states_per_side
                for suffix in ("I", "II"):
                    names += [f"{n}_{suffix}" for n in effect.extra_state_names]
                    scale += [VOLT_SCALE if unit == "V" else 1.0 for unit in units]
                n_states += 2 * effect.extra_states_per_side
            if effect.flags_per_side:
                effect.flag_slot = flag
                flag += effect.flags_per_side
        if flag > N_FLAGS:
            raise ValueError(f"effects need {flag} flags per side, only {N_FLAGS} available")
        self.n_states = n_states
        self.state_names = tuple(names)
        self.state_scale = np.array(scale)
        values = parameter_values(device, self.effects, self.sides)
        #: generated names of the parameters, in their order in ``u``
        self.parameter_names: tuple[str, ...] = tuple(values)
        #: their values (SI units)
        self.parameter_values = np.array([values[n] for n in self.parameter_names], dtype=float)
        self.source = self._generate()
        #: names the generated source refers to besides builtins and ``math``
        from .ground_kernels import membrane_stretch, signal_value  # numba: only here
        self.namespace: dict = {"math": math, "signal_value": signal_value, "U_SIDE": U_SIDE,
                                "membrane_stretch": membrane_stretch}
        self.namespace.update({name.upper(): code for code, name in codes.NAMES.items()})
        for effect in self.effects:
            self.namespace.update(effect.kernels())
        compiled = kernel_cache.build(self._module_source, "model", self.namespace,
                                      memo_key=(self.source, self.n_states))
        self.rhs = compiled.rhs
        self.post = compiled.post
        self.voltages = compiled.voltages
        #: key of the compiled module (its text and what it imports)
        self._compiled_key = compiled.MCDEA_KEY

    @property
    def effect_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.effects)

    def effect(self, name: str) -> Effect | None:
        return next((e for e in self.effects if e.name == name), None)

    # ---- code generation -------------------------------------------------
    def _emit(self, effect: Effect, slot: str, k: int | None) -> list[str]:
        lines = getattr(effect, slot)() if k is None else getattr(effect, slot)(k, self.sides[k])
        check_contract(effect, slot, lines, k)
        return lines

    def _side_lines(self, k: int, through: str) -> list[str]:
        # The squares of the stretches, the field and the force's geometry
        # come from r^2 and 1 / r^2 (no square root, one division); r, l1,
        # H, E and l1dot are there for effects that read them (and are
        # compiled away where none does).
        lines = [
            f"d{k} = y[{k}]",
            f"v{k} = y[{2 + k}]",
            f"r2_{k} = d{k} * d{k} + Lsq{k}",
            f"ir2_{k} = 1.0 / r2_{k}",
            f"r{k}, l1_{k} = membrane_stretch(d{k}, L{k}, Lsq{k}, lp{k})",
            f"l2_{k} = lp{k}",
            f"l1sq{k} = cl1{k} * r2_{k}",
            f"l3sq{k} = cl3{k} * ir2_{k}",
            f"H{k} = Href{k} / (l1_{k} * l2_{k})",
            f"l1dot{k} = lp{k} * d{k} * v{k} / (L{k} * r{k})",
            f"dr2_{k} = d{k} * ir2_{k}",
            f"strain_rate{k} = v{k} * dr2_{k}",
            f"cmd{k} = signal_value(t, u, {k})",
            f"phi{k} = cmd{k}",
        ]
        for effect in self.effects:
            lines += self._emit(effect, "voltage", k)
        if through == "voltage":
            return lines
        lines += [f"E{k} = phi{k} / H{k}", f"Esq{k} = cE{k} * (phi{k} * phi{k}) * l1sq{k}",
                  f"sig{k} = 0.0"]
        for slot in ("stress", "stress_limit"):
            for effect in self.effects:
                lines += self._emit(effect, slot, k)
        # -2 pi a H sig d / r with H / r = H0 L / (lp^2 r^2)
        lines.append(f"f{k} = -cf{k} * sig{k} * dr2_{k}")
        for effect in self.effects:
            lines += self._emit(effect, "force", k)
        return lines

    def _generate(self) -> str:
        def body(lines: list[str]) -> str:
            return "".join(f"    {line}\n" for line in lines)

        loads = [f"{name} = u[{U_PARAMETERS + i}]" for i, name in enumerate(self.parameter_names)]
        mechanics = self._side_lines(0, "force") + self._side_lines(1, "force")
        pair = ["s = gap + d0 - d1", "fm = 0.0"]
        for effect in self.effects:
            pair += self._emit(effect, "pair", None)
        rates = ["dy[0] = v0", "dy[1] = v1",
                 "dy[2] = f0 * im0",
                 "dy[3] = f1 * im1",
                 f"for i in range({self.n_states}):",
                 "    if not math.isfinite(dy[i]):",
                 "        return NONFINITE",
                 "return OK"]
        checks: list[str] = []
        for k in (0, 1):
            for effect in self.effects:
                lines = self._emit(effect, "post_step", k)
                if lines:
                    # one event per call: the simulator calls post again until
                    # it returns OK, so two events in one step are both reported
                    checks += lines + ["if event != OK:", "    return event"]
        # No effect checks anything after a step: do not recompute the forces.
        post = (loads + mechanics + pair + ["event = OK"] + checks + ["return event"]
                if checks else ["return OK"])
        volt = loads + self._side_lines(0, "voltage") + self._side_lines(1, "voltage")
        volt += ["out[0] = phi0", "out[1] = phi1"]
        return (
            "def rhs(t, y, u, dy):\n" + body(loads + mechanics + pair + rates) + "\n"
            "def post(t, y, u, dy):\n" + body(post) + "\n"
            "def voltages(t, y, u, dy, out):\n" + body(volt))

    def _module_source(self, cache: bool) -> str:
        """Source of the compiled model alone (``rhs``, ``post``, ``voltages``)."""
        lines = ["# Generated by mcdea_sim.model (format 3): the compiled model of one set",
                 f"# of effects ({self.n_states} states).", "import math", "",
                 "from numba import njit", ""]
        lines += kernel_cache.jit_header(cache, inline_rhs=False)
        lines += [self.source, "rhs = jit_rhs(rhs)", "post = jit_loop(post)",
                  "voltages = jit_loop(voltages)", ""]
        return "\n".join(lines) + "\n"

    def parameter(self, name: str) -> float:
        """Value of one generated parameter (``gap``, ``p_viscosity_eta``, ...)."""
        return float(self.parameter_values[self.parameter_names.index(name)])

    # ---- inputs and states ------------------------------------------------
    def make_inputs(self, signals: Sequence[Signal] = (Constant(), Constant())) -> np.ndarray:
        """Input array ``u``: the two drive signals and this model's parameters
        (see ``signals``)."""
        return make_input_array(signals, self.parameter_values)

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
                    for index, value in enumerate(effect.initial_extra_state(k, commands[k])):
                        y[effect.state(k, index)] = value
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
        key = np.concatenate([self.parameter_values, voltages]).tobytes()
        cached = kernel_cache.load_result(self._compiled_key, "equilibrium", key)
        if cached is not None and cached.shape == (2,):
            return self.initial_state(cached, commands=voltages)
        d = np.asarray(self._symmetric_guess(self.make_inputs()), dtype=float)
        steps = 1 if not any(voltages) else EQUILIBRIUM_CONTINUATION_STEPS
        for i in range(1, steps + 1):
            partial = [v * i / steps for v in voltages] if any(voltages) else voltages
            d = self._solve_static(partial, d)[0:2]
        kernel_cache.store_result(self._compiled_key, "equilibrium", key, np.asarray(d, dtype=float))
        return self.initial_state(d, commands=voltages)

    def _solve_static(self, voltages: list[float], guess: np.ndarray) -> np.ndarray:
        inputs = self.make_inputs([Constant(value=v) for v in voltages])

        def accelerations(d):
            y = self.initial_state(d, commands=voltages)
            dy, status = self.derivative(0.0, y, inputs)
            if status != codes.OK:
                return np.full(2, 1e6)
            return dy[2:4]

        from scipy import (
            optimize,  # 0.8 s to import: only when an equilibrium is solved
        )

        sol = optimize.root(accelerations, guess, method="hybr", options={"xtol": 1e-13})
        residual = float(np.max(np.abs(accelerations(sol.x))))
        if residual > EQUILIBRIUM_TOLERANCE:
            raise RuntimeError(f"no static equilibrium found for voltages {tuple(voltages)} "
                               f"(residual acceleration {residual:.3g} m/s^2): "
                               f"{' '.join(str(sol.message).split())}")
        return self.initial_state(sol.x, commands=voltages)

    def _symmetric_guess(self, inputs) -> tuple[float, float]:
        def net(d):
            y = self.initial_state((d, -d))
            dy, status = self.derivative(0.0, y, inputs)
            return dy[2] if status == codes.OK else -1e9
        grid = np.linspace(1e-6, 0.9 * self.sides[0].annulus_width * 3, 400)
        values = [net(d) for d in grid]
        for a, b, fa, fb in zip(grid, grid[1:], values, values[1:]):
            if fa > 0 >= fb:
                from scipy import optimize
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
