"""Devices that change during a run: the ``changes`` block of a scene, the
simulator's exact cuts, the recorded ``/mcdea/parameter_change`` channel.

References: a run cut in two by hand (a simulator to the change time, a new
simulator with the new value from that state), the recording read back by
the ``mcap`` library with ``mcap_ros2``'s decoder, and the replay compared
bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mcdea_sim import scenes
from mcdea_sim.changes import ParameterSlots, Schedule, with_values
from mcdea_sim.model import parameter_values
from mcdea_sim.params import ConfigError
from mcdea_sim.simulator import Samples, Simulator

STEP = [{"at": 0.2, "set": {"effects.viscosity.eta": 450.0}}]
RAMP = [{"at": 0.1, "ramp": {"to": 0.15, "set": {"device.gap": 1.5e-3}, "step": 0.01}}]


@pytest.mark.parametrize("changes, words", [
    ([{"at": 1, "set": {"device.gapp": 1e-3}}], ["changes[0].set.device.gapp", "device.gap",
                                                 "effects.viscosity.eta"]),
    ([{"at": 1, "set": {"effects.contact.stiffness": 1e7}}], ["does not enable", "contact"]),
    ([{"at": 1, "set": {"device.gap": -1.0}}], ["changes[0]", "device.gap", "(0, 1] m"]),
    ([{"at": -1, "set": {"device.gap": 1e-3}}], ["changes[0].at", "[0, inf) s"]),
    ([{"at": 1, "ramp": {"to": 0.5, "set": {"device.gap": 1e-3}}}], ["changes[0].ramp.to",
                                                                      "after at"]),
    ([{"at": 1, "ramp": {"to": 3, "set": {"device.gap": 1e-3}}},
      {"at": 2, "set": {"device.gap": 1.1e-3}}], ["changes[1]", "changes[0] ramps it"]),
    ([{"at": 1, "sett": {"device.gap": 1e-3}}], ["changes[0].sett", "allowed: at, set, ramp"]),
    ([{"at": 1, "set": {"effects.gent.lock_warning": 0.1}}], ["chooses other compiled code"]),
    ([{"at": 1, "set": {"device.magnet_radius": 0.02}}], ["frame_radius", "magnet_radius"]),
    ([{"at": 1, "set": {"sensor.noise_std": 1e-6}}], ["only device.FIELD and effects.EFFECT.FIELD"]),
    ({"at": 1}, ["expected a list"]),
    ([{"at": 1, "set": {"device.gap": "abc"}}], ["changes[0].set.device.gap", "expected a number"]),
    ([{"at": 1, "ramp": {"to": 2, "set": {"device.gap": 1e-3}, "step": 0}}], ["ramp.step"]),
])
def test_a_bad_change_names_the_field_and_what_is_allowed(changes, words):
    with pytest.raises(ConfigError) as info:
        scenes.load("paper_case_a", {"changes": changes})
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message


def test_a_step_is_the_run_cut_in_two_by_hand():
    """The reference: a simulator up to the change time, then a simulator
    built with the new value, started from that state (no schedule)."""
    scene = scenes.load("paper_case_a", {"changes": STEP})
    sim = scene.simulator(1e-3)
    got = sim.advance(0.5, exact=True)
    assert [(c.time, c.key, c.value) for c in sim.parameter_changes] == [
        (0.2, "effects.viscosity.eta", 450.0)]
    plain = scenes.load("paper_case_a")
    first = plain.simulator(1e-3)
    before = first.advance(0.2, exact=True)
    after_scene = scenes.with_overrides(plain, {"effects.viscosity.eta": 450.0})
    second = Simulator(after_scene.model(), after_scene.integrator, after_scene.drive,
                       sample_period=1e-3, y0=first.y, t0=0.2)
    after = second.advance(0.5, exact=True)
    want = Samples.concat([before, after])
    assert np.array_equal(got.t, want.t)
    np.testing.assert_allclose(got.data[:, 1:3], want.data[:, 1:3], rtol=0, atol=2e-9)
    # the change is real: without it the magnets move differently after 0.2 s
    unchanged = plain.simulator(1e-3).advance(0.5, exact=True)
    assert np.max(np.abs(unchanged.data[:, 1] - got.data[:, 1])) > 1e-5


def test_a_ramp_moves_in_equal_steps_to_its_target():
    scene = scenes.load("paper_case_a", {"changes": RAMP})
    sim = scene.simulator(1e-3)
    sim.advance(0.3)
    changes = [(round(c.time, 12), c.value) for c in sim.parameter_changes]
    g0 = scenes.load("paper_case_a").device.gap     # the value the ramp starts from
    want = [(round(0.1 + 0.01 * j, 12), g0 + (1.5e-3 - g0) * j / 5) for j in range(1, 6)]
    assert len(changes) == 5
    for (t, v), (t_want, v_want) in zip(changes, want):
        assert t == pytest.approx(t_want, abs=1e-12)
        assert v == pytest.approx(v_want, rel=1e-12)
    assert sim.parameter_block()[sim.model.parameter_names.index("gap")] == pytest.approx(1.5e-3)


def test_changes_cut_the_same_steps_however_the_run_is_split():
    scene = scenes.load("paper_case_a", {"changes": STEP + RAMP})
    whole = scene.simulator(1e-3).advance(0.4)
    sim = scene.simulator(1e-3)
    parts = [sim.advance(t) for t in np.arange(0.0137, 0.4, 0.0137)] + [sim.advance(0.4)]
    split = Samples.concat(parts)
    assert np.array_equal(whole.data, split.data)


def test_an_ensemble_lane_with_changes_is_the_simulator_alone():
    from mcdea_sim.ensemble import Ensemble
    scene = scenes.load("paper_case_a", {"changes": STEP})
    alone = scene.simulator(1e-3).advance(0.3, exact=True)
    lanes = Ensemble([scene.simulator(1e-3), scenes.load("paper_case_a").simulator(1e-3)]).advance(
        0.3, exact=True)
    assert np.array_equal(lanes[0].data, alone.data)
    assert not np.array_equal(lanes[1].data, alone.data)


@pytest.mark.parametrize("keys", [["device.gap", "effects.viscosity.eta"], ["device.mass"],
                                  ["device.magnet_radius"], ["device.mass", "effects.gravity.g"]])
def test_parameter_slots_write_what_the_model_would_compute(keys):
    """The fast path (affine slots) and the exact one give the parameter
    block a model built at those values has."""
    scene = scenes.load("paper_case_a", {"effects.gravity": {}})
    slots = ParameterSlots(scene.device, scene.effects, keys)
    rng = np.random.default_rng(0)
    rows = slots.base * (1.0 + 0.1 * rng.standard_normal((4, len(keys))))
    got = slots.slot_values(rows)
    for row, values in zip(rows, got):
        device, effects = with_values(scene.device, scene.effects, dict(zip(keys, row)))
        want = np.array(list(parameter_values(device, effects).values()))[slots.index]
        np.testing.assert_allclose(values, want, rtol=1e-12)
    if keys == ["device.magnet_radius"]:
        assert not slots.fast        # L^2 is not affine in the radius
    if keys == ["device.gap", "effects.viscosity.eta"]:
        assert slots.fast


def test_schedule_times_and_values():
    scene = scenes.load("paper_case_a", {"changes": STEP + RAMP})
    schedule = Schedule(scene.changes)
    times, t = [], -1.0
    while (t := schedule.next_time(t)) is not None:
        times.append(t)
    np.testing.assert_allclose(times, [0.11, 0.12, 0.13, 0.14, 0.15, 0.2], atol=1e-12)
    assert schedule.values_at(0.05) == {}
    assert schedule.values_at(0.3) == {"device.gap": 1.5e-3, "effects.viscosity.eta": 450.0}


def test_the_recording_says_what_changed_and_replays_bit_for_bit(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from mcdea_sim.recording import Recorder, compare, read, record_run
    scene = scenes.load("paper_case_a", {"changes": STEP + RAMP})
    sim = scene.simulator(1e-3)
    path = tmp_path / "changes.mcap"
    with Recorder(path, scene, sim) as recorder:
        record_run(sim, 0.4, recorder, commands=[(0.05, 0, 1000.0)])
    with open(path, "rb") as f:
        messages = [(m.log_time, msg.layout.dim[0].label, list(msg.data)) for _, _, m, msg in
                    make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                        topics=["/mcdea/parameter_change"])]
    want = [(c.time, c.key, c.value) for c in sim.parameter_changes]
    assert len(messages) == len(want) == 6
    for (log_time, label, data), (t, key, value) in zip(messages, want):
        assert label == key and data == [t, value] and log_time == round(t * 1e9)
    recording = read(path)
    assert [(c.time, c.key, c.value) for c in recording.parameter_changes] == want
    assert compare(recording, {}).identical


def test_a_recording_without_changes_has_no_change_channel(tmp_path):
    from mcdea_sim.recording import Recorder, read, record_run
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(1e-3)
    with Recorder(tmp_path / "plain.mcap", scene, sim) as recorder:
        record_run(sim, 0.05, recorder)
    assert "/mcdea/parameter_change" not in read(tmp_path / "plain.mcap").topics


def test_set_signal_keeps_changed_parameters():
    from mcdea_sim.signals import Constant
    scene = scenes.load("paper_case_a", {"changes": STEP})
    sim = scene.simulator(1e-3)
    sim.advance(0.25)
    eta = sim.model.parameter_names.index("p_viscosity_eta")
    assert sim.parameter_block()[eta] == 450.0
    sim.set_signal(0, Constant(value=100.0))
    assert sim.parameter_block()[eta] == 450.0


def test_changes_survive_with_overrides_and_the_source():
    scene = scenes.load("paper_case_a", {"changes": STEP})
    moved = scenes.with_overrides(scene, {"device.gap": 1.3e-3})
    assert moved.changes == scene.changes
    assert dataclasses.replace(scene.changes[0]).as_dict() == STEP[0]
