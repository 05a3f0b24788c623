"""Parameter keys (mcdea_sim.keys): every key one part of the program
accepts, all accept, and every key one refuses, all refuse. The parts:
``--set`` (scenes.load), ``--each`` (Ensemble.from_scene), campaigns
(campaign.build), periodic orbits (ParameterSpace), fits
(fit.parameter_value/range) and the node's ``set`` parameter
(sim_node.load_scene); each reads back the value it was given."""

from __future__ import annotations

import pytest

from mcdea_ros import sim_node
from mcdea_sim import keys, scenes
from mcdea_sim.ensemble import Ensemble
from mcdea_sim.params import ConfigError
from mcdea_sim.studies import campaign, fit, orbits

#: shipped scenes with one common drive frequency (what periodic orbits need)
SCENES = ("paper_case_a", "paper_case_b", "paper_case_c")
#: keys that name no number of those scenes (drive.II.phase: case a's drive.II is constant)
BAD_KEYS = ("device.colour", "sensor.bogus", "effects.viscosity.nonsense", "bogus.x",
            "drive.III.freq", "drive.I.nonsense", "effects.viscosity", "effects.viscosity.eta.x")


def _nudged(parameter: keys.Parameter) -> float:
    """A value other than the scene's, inside the field's range."""
    new = parameter.value * 1.001 if parameter.value else 1e-3
    low, high = parameter.bounds()
    if not low <= new <= high:
        new = parameter.value * 0.999 if parameter.value else -1e-3
    assert low <= new <= high and new != parameter.value
    return new


def _node_scene(scene: scenes.Scene, key: str, value: float) -> scenes.Scene:
    p = {"set": f"{key}={value!r}", "use_scene_drive": True, "integrator": "", "step": 0.0,
         "noise_std": -1.0, "resolution": -1.0, "max_step": 0.0, "clock_mode": "free_run",
         "sensor_rate": 1000.0}
    return sim_node.load_scene(p, scene)


@pytest.mark.parametrize("name", SCENES)
def test_every_key_of_a_scene_is_read_and_set_alike_everywhere(name):
    scene = scenes.load(name)
    space = orbits.ParameterSpace(name)
    names = keys.parameter_keys(scene)
    assert "drive.freq" in names and "device.gap" in names and "sensor.noise_std" in names
    assert any(k.startswith("effects.") for k in names)
    for key in names:
        parameter = keys.lookup(scene, key)
        assert space.value(key) == parameter.value
        assert fit.parameter_value(scene, key) == parameter.value
        assert fit.parameter_range(scene, key) == parameter.bounds()
        new = _nudged(parameter)
        for changed in (scenes.load(name, {key: new}), scenes.with_overrides(scene, {key: new}),
                        space.scene_at({key: new}), _node_scene(scene, key, new)):
            assert keys.value(changed, key) == pytest.approx(new, rel=1e-15), key
            assert fit.parameter_value(changed, key) == keys.value(changed, key)
        campaign.build(name, {}, [campaign.Axis(key, (parameter.value, new))])
        assert len(Ensemble.from_scene(scene, [{key: new}], sample_period=0.0)) == 1


@pytest.mark.parametrize("key", BAD_KEYS + ("drive.II.phase",))
def test_a_key_one_refuses_all_refuse(key):
    name = "paper_case_a"
    scene = scenes.load(name)
    space = orbits.ParameterSpace(name)
    assert key not in keys.parameter_keys(scene)
    readers = [lambda: keys.lookup(scene, key), lambda: space.value(key),
               lambda: fit.parameter_value(scene, key), lambda: space.scene_at({key: 1.0})]
    writers = [lambda: scenes.load(name, {key: 1.0}), lambda: scenes.with_overrides(scene, {key: 1.0}),
               lambda: campaign.build(name, {}, [campaign.Axis(key, (1.0,))]),
               lambda: Ensemble.from_scene(scene, [{key: 1.0}]),
               lambda: _node_scene(scene, key, 1.0)]
    for call in readers + writers:
        # (during a continuation a value the scene refuses is an OrbitFailure)
        with pytest.raises((ConfigError, orbits.OrbitFailure)) as info:
            call()
        assert "\n" not in str(info.value)


def test_a_key_set_that_enables_an_effect_is_then_a_key_of_the_scene_for_all():
    """``--set effects.amplifier.time_constant=...`` enables the effect: the key is then
    one of the scene's, read alike by every part."""
    scene = scenes.load("paper_case_a", {"effects.amplifier.time_constant": 2e-4})
    assert "effects.amplifier.time_constant" in keys.parameter_keys(scene)
    space = orbits.ParameterSpace("paper_case_a", {"effects.amplifier.time_constant": 2e-4})
    for read in (keys.value(scene, "effects.amplifier.time_constant"), space.value("effects.amplifier.time_constant"),
                 fit.parameter_value(scene, "effects.amplifier.time_constant")):
        assert read == 2e-4


def test_drive_freq_moves_the_same_membranes_everywhere():
    """The one rule: drive.freq moves every membrane whose signal has a freq
    above 0, here also one whose AC part is 0, for --set as for orbits."""
    fixed = {"drive.I.ac": 0.0}
    by_set = scenes.load("paper_case_c", {**fixed, "drive.freq": 70.0})
    by_orbits = orbits.ParameterSpace("paper_case_c", fixed).scene_at({"drive.freq": 70.0})
    for scene in (by_set, by_orbits):
        assert [s.freq for s in scene.drive] == [70.0, 70.0]
        assert keys.driven_sides(scene.drive) == [0, 1]
    # a scene with no membrane driven at a frequency: drive.freq names nothing, for all
    free = scenes.load("free_oscillation")
    for call in (lambda: keys.lookup(free, "drive.freq"), lambda: fit.parameter_value(free, "drive.freq"),
                 lambda: scenes.load("free_oscillation", {"drive.freq": 50.0}),
                 lambda: orbits.ParameterSpace("free_oscillation")):
        with pytest.raises(ConfigError):
            call()


# ---- per-parameter options: --walk/--spread (twin), --bounds (fit, calibrate), --start

def _parsers():
    from mcdea_sim.commands import calibrate as calibrate_command
    from mcdea_sim.studies.twin.settings import parse_per_key
    known = ["device.gap", "effects.viscosity.eta"]
    return {
        "twin --walk": lambda text: parse_per_key([text], known, "--walk"),
        "fit --bounds": lambda text: fit.parse_bounds([text], known, [1.35e-3, 420.0]),
        "calibrate --start": lambda text: calibrate_command._start(text, known),
    }


@pytest.mark.parametrize("option", ["twin --walk", "fit --bounds", "calibrate --start"])
@pytest.mark.parametrize("text", ["device.colour=1", "=1", "device.gap", "bogus=2,device.gap=1"])
def test_a_per_parameter_option_refuses_a_key_it_does_not_estimate(option, text):
    with pytest.raises(ConfigError, match="with KEY one of .*device.gap, effects.viscosity.eta"):
        _parsers()[option](text)


def test_per_parameter_options_read_every_key_they_are_given():
    parse = _parsers()
    assert parse["twin --walk"]("device.gap=0.1, effects.viscosity.eta=0.2") == \
        {"device.gap": 0.1, "effects.viscosity.eta": 0.2}
    assert parse["calibrate --start"]("device.gap=1.2e-3,effects.viscosity.eta=400") == \
        {"device.gap": 1.2e-3, "effects.viscosity.eta": 400.0}
    low, high = parse["fit --bounds"]("device.gap=1e-3:2e-3,effects.viscosity.eta=100:900")
    assert list(low) == [1e-3, 100.0] and list(high) == [2e-3, 900.0]
    with pytest.raises(ConfigError, match="two numbers"):
        parse["fit --bounds"]("device.gap=1e-3")
    with pytest.raises(ConfigError, match="not a number"):
        parse["calibrate --start"]("device.gap=wide")
