"""Every registered effect: it builds, leaves a static equilibrium, and the
force it adds has the physical sign."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from reference import PUBLISHED, membrane_force

from mcdea_sim import codes as guards
from mcdea_sim import effects
from mcdea_sim.device import DeviceParams
from mcdea_sim.effects.base import Effect
from mcdea_sim.model import Model
from mcdea_sim.signals import Constant

BASE = ("gent", "magnets")


def model_with(*names, **params) -> Model:
    chosen = dict.fromkeys(BASE + names)
    return Model(DeviceParams(), [effects.create(n, params.get(n, {})) for n in chosen])


def accel(model, y, volts=(0.0, 0.0)):
    u = model.make_inputs([Constant(value=volts[0]), Constant(value=volts[1])])
    full = model.initial_state(y[:2], y[2:4], volts)
    dy, status = model.derivative(0.0, full, u)
    assert status == guards.OK
    return dy


@pytest.mark.parametrize("name", sorted(effects.REGISTRY))
def test_every_effect_builds_and_has_a_static_equilibrium(name):
    """Each effect added to elasticity + magnets: the model compiles, a rest
    state exists and is static (zero velocity and acceleration there)."""
    model = model_with(name)
    rest = model.equilibrium()
    u = model.make_inputs()
    dy, status = model.derivative(0.0, rest, u)
    assert status == guards.OK
    assert np.all(np.isfinite(dy))
    np.testing.assert_allclose(dy[:4], 0.0, atol=1e-6)
    # only enabled effects are compiled: adding one changes the generated code
    # (asymmetry at its defaults changes no constant)
    if name not in BASE + ("asymmetry",):
        assert model.source != model_with().source


def test_gent_restores_towards_the_plane():
    model = Model(DeviceParams(), [effects.create("gent", {})])
    for d in (1e-4, 1e-3, 3e-3):
        dy = accel(model, np.array([d, -d, 0.0, 0.0]))
        assert dy[2] < 0 < dy[3]
    dy = accel(model, np.zeros(4))
    assert dy[2] == 0.0 and dy[3] == 0.0


def test_neo_hookean_is_gent_without_locking():
    gent = Model(DeviceParams(), [effects.create("gent", {"locking": 1e6})])
    neo = Model(DeviceParams(), [effects.create("gent", {"law": "neo_hookean"})])
    y = np.array([2e-3, -1e-3, 0.0, 0.0])
    np.testing.assert_allclose(accel(gent, y), accel(neo, y), rtol=1e-5)


def test_gent_locking_is_a_guard():
    model = Model(DeviceParams(), [effects.create("gent", {"locking": 0.5})])
    u = model.make_inputs()
    _, status = model.derivative(0.0, np.array([6e-3, 0.0, 0.0, 0.0]), u)
    assert status == guards.GENT_LOCK


def test_gent_limit_margin_is_zero_where_the_locking_guard_fires():
    """The locking margin an effect reports for a failed step is the closed
    form 1 - (I1 - 3)/J, and it crosses zero where the compiled right-hand
    side starts refusing the state (found by bisection of its guard)."""
    device = DeviceParams()
    J, L, lp = 0.5, device.frame_radius - device.magnet_radius, device.prestretch
    model = Model(device, [effects.create("gent", {"locking": J})])
    gent, u = model.effect("gent"), model.make_inputs()
    d = 2e-3
    l1 = lp * np.hypot(d, L) / L
    closed_form = 1 - (l1**2 + lp**2 + 1 / (l1 * lp) ** 2 - 3) / J
    y = np.array([d, 0.0, 0.0, 0.0])
    assert gent.limit_margins(0, model.sides[0], y) == pytest.approx({"locking_margin": closed_form})
    low, high = 0.0, 6e-3     # rhs accepts, refuses
    for _ in range(60):
        mid = 0.5 * (low + high)
        ok = model.derivative(0.0, np.array([mid, 0.0, 0.0, 0.0]), u)[1] == guards.OK
        low, high = (mid, high) if ok else (low, mid)
    margin = gent.limit_margins(0, model.sides[0], np.array([low, 0.0, 0.0, 0.0]))
    assert margin["locking_margin"] == pytest.approx(0.0, abs=1e-9)
    neo = Model(DeviceParams(), [effects.create("gent", {"law": "neo_hookean"})])
    assert neo.effect("gent").limit_margins(0, neo.sides[0], y) == {}


def test_viscosity_opposes_motion():
    model = model_with("viscosity")
    y = np.array([2e-3, -2e-3, 0.0, 0.0])
    still = accel(model, y)
    moving = accel(model, y + np.array([0, 0, 0.3, -0.3]))
    assert moving[2] < still[2] and moving[3] > still[3]


def test_maxwell_relaxes_the_membrane():
    """Voltage lowers the membrane tension: the repulsion pushes the magnets further."""
    model = model_with("maxwell")
    y = np.array([2e-3, -2e-3, 0.0, 0.0])
    assert accel(model, y, (3000.0, 3000.0))[2] > accel(model, y)[2]
    rest0 = model.equilibrium()
    rest_v = model.equilibrium((3000.0, 0.0))
    assert rest_v[0] > rest0[0]


def test_magnets_push_apart_equal_and_opposite():
    model = Model(DeviceParams(), [effects.create("magnets", {})])
    dy = accel(model, np.array([1e-3, -1e-3, 0.0, 0.0]))
    assert dy[2] > 0 and dy[3] == pytest.approx(-dy[2])
    s = DeviceParams().gap + 2e-3
    assert dy[2] * PUBLISHED["m"] == pytest.approx(PUBLISHED["k"] * s ** -PUBLISHED["z"], rel=1e-12)


def test_gravity_pulls_down():
    model = model_with("gravity")
    y = np.array([2e-3, -2e-3, 0.0, 0.0])
    diff = accel(model, y) - accel(model_with(), y)
    np.testing.assert_allclose(diff[2:4], [-9.81, -9.81], rtol=1e-12)


def test_tension_only_carries_no_compression():
    """A field whose Maxwell stress exceeds the elastic stress: with tension_only
    the membrane exerts no force; without it, it would push the magnet away."""
    volts = (12000.0, 0.0)
    y = np.array([1e-3, -2e-3, 0.0, 0.0])
    expected_push = membrane_force(1e-3, 0.0, volts[0], PUBLISHED, viscous=False)
    assert expected_push > 0  # compressive stress pushes outwards
    slack = model_with("maxwell", "tension_only")
    plain = model_with("maxwell")
    s = DeviceParams().gap + y[0] - y[1]
    fmag = PUBLISHED["k"] * s ** -PUBLISHED["z"]
    assert accel(plain, y, volts)[2] * PUBLISHED["m"] == pytest.approx(expected_push + fmag, rel=1e-9)
    assert accel(slack, y, volts)[2] * PUBLISHED["m"] == pytest.approx(fmag, rel=1e-12)


def test_asymmetry_scales_side_two():
    model = model_with("asymmetry", asymmetry={"mass_factor": 2.0})
    y = np.array([2e-3, -2e-3, 0.0, 0.0])
    sym = accel(model_with(), y)
    dy = accel(model, y)
    assert dy[2] == pytest.approx(sym[2])
    assert dy[3] == pytest.approx(sym[3] / 2.0)


def test_amplifier_lags_and_rails():
    model = model_with("amplifier", amplifier={"time_constant": 1e-3, "v_max": 4000.0})
    u = model.make_inputs([Constant(value=6000.0), Constant(value=1000.0)])
    y = model.initial_state((2e-3, -2e-3), commands=(0.0, 0.0))
    dy, status = model.derivative(0.0, y, u)
    assert status == guards.OK
    i = model.state_names.index("amp_I")
    # lag towards the railed command 4000 V from 0 V with tau 1 ms; slew limit 1e8 V/s
    assert dy[i] == pytest.approx(4000.0 / 1e-3)
    assert dy[i + 1] == pytest.approx(1000.0 / 1e-3)


@pytest.mark.parametrize("name", sorted(effects.REGISTRY))
def test_every_effect_builds_alone_with_its_values_as_data(name):
    """An effect on its own (no other effect's locals to lean on) generates,
    passes the slot contract and evaluates; every value it declares is in
    the parameter block, not in the code: other values give the same source."""
    effect = effects.create(name, {})
    model = Model(DeviceParams(), [effect])
    dy, status = model.derivative(0.0, model.initial_state((1e-3, -1e-3)), model.make_inputs())
    assert status == guards.OK and np.all(np.isfinite(dy))
    declared = effect.parameters(model.sides)
    for key, value in declared.items():
        names = [effect.p(key, k) for k in (0, 1)] if isinstance(value, tuple) else [effect.p(key)]
        for generated in names:
            assert generated in model.parameter_names
            assert generated in model.source
    # every number of the effect's block changed by 10 %: the same code
    fields = {f: v for f, v in dataclasses.asdict(effect.params).items()
              if isinstance(v, float) and v != 0.0}
    changed = effects.create(name, {f: v * 1.1 for f, v in fields.items()})
    other = Model(DeviceParams(gap=1.2e-3, mass=2e-3), [changed])
    assert other.source == model.source
    if fields:
        assert not np.array_equal(other.parameter_values, model.parameter_values)


class _Leaky(Effect):
    """An effect that breaks the contract in the slot given by ``mode``."""
    name = "leaky"

    def __init__(self, mode: str):
        super().__init__(None)
        self.mode = mode

    def stress(self, k, side):
        if self.mode == "reads another effect's local":
            return [f"sig{k} += gent_margin_{k}"]
        if self.mode == "writes a force in the stress slot":
            return [f"f{k} = 0.0"]
        if self.mode == "writes the state derivative outside its slot":
            return ["dy[0] = 0.0"]
        if self.mode == "reads an undeclared name":
            return [f"sig{k} += mystery * 2.0"]
        return [f"{self.local('x', k)} = {self.p('c')} * l1_{k}", f"sig{k} += {self.local('x', k)}"]

    def parameters(self, sides):
        return {"c": 1.0}


@pytest.mark.parametrize("mode", ["reads another effect's local", "writes a force in the stress slot",
                                  "writes the state derivative outside its slot",
                                  "reads an undeclared name"])
def test_the_slot_contract_refuses_undeclared_names(mode):
    with pytest.raises(ValueError, match="leaky"):
        Model(DeviceParams(), [effects.create("gent", {}), _Leaky(mode)])


def test_the_slot_contract_admits_own_locals_and_parameters():
    model = Model(DeviceParams(), [effects.create("gent", {}), _Leaky("well behaved")])
    assert "p_leaky_c" in model.parameter_names
