"""Runtime parameters and ensembles.

- a changed value (gap, viscosity, drive frequency, any effect parameter)
  builds no new compiled module: one compile per set of effects;
- each lane of an ensemble gives bit for bit the samples, events and
  counters of the same simulator run alone, with guards firing in some
  lanes and not others, and a lane whose step fails does not stop the
  others; lanes run on every thread. For ``taylor`` the lanes of a group
  advance in lockstep with their series computed on vectors: the same
  holds (lane counts that leave a group part full, lanes that stop early).
"""

from __future__ import annotations

import numpy as np
import pytest

from mcdea_sim import kernel_cache, scenes
from mcdea_sim.ensemble import Ensemble


def _lane_overrides(n: int) -> list[dict]:
    rng = np.random.default_rng(7)
    return [{"device.gap": float(rng.uniform(1.2e-3, 1.5e-3)),
             "effects.viscosity.eta": float(rng.uniform(300.0, 800.0)),
             "drive.freq": float(rng.uniform(20.0, 100.0))} for _ in range(n)]


def test_new_values_compile_nothing():
    base = scenes.load("paper_case_a")
    base.simulator().run(0.01)                  # the first: may compile or load
    before = dict(kernel_cache.compile_counts)
    for overrides in _lane_overrides(20):
        sim = scenes.with_overrides(base, overrides).simulator()
        sim.run(0.01)
        assert sim.model.parameter("gap") == overrides["device.gap"]
        assert sim.model.parameter("p_viscosity_eta") == overrides["effects.viscosity.eta"]
    assert kernel_cache.compile_counts == before


def test_a_parameter_changes_the_trajectory():
    """The value really reaches the compiled code (not a constant baked in)."""
    base = scenes.load("paper_case_a")
    a = base.simulator().run(0.2).column("d_I")
    b = scenes.with_overrides(base, {"device.gap": 1.2e-3}).simulator().run(0.2).column("d_I")
    assert np.max(np.abs(a - b)) > 1e-5


def _alone(scene, overrides, duration):
    sim = scenes.with_overrides(scene, overrides).simulator()
    return sim, sim.run(duration)


@pytest.mark.parametrize("method,lanes", [("dop853", 5), ("taylor", 9)])
@pytest.mark.parametrize("threads", [1, 2])
def test_lanes_equal_single_runs(method, lanes, threads):
    scene = scenes.with_overrides(scenes.load("paper_case_a"), {"integrator.method": method})
    overrides = _lane_overrides(lanes)
    ensemble = Ensemble.from_scene(scene, overrides, threads=threads)
    results = ensemble.run(0.3)
    for lane, over, got in zip(ensemble.lanes, overrides, results):
        sim, want = _alone(scene, over, 0.3)
        np.testing.assert_array_equal(got.data, want.data)
        assert lane.integrator.steps == sim.integrator.steps
        assert lane.integrator.rhs_calls == sim.integrator.rhs_calls


def test_guards_per_lane_and_a_failing_lane_does_not_stop_the_others():
    """Breakdown at 3 + 3 kV in some lanes, not at 1 kV; the collision scene's
    lane fails its step (held, NaN samples, restart) while the others go on."""
    breakdown = scenes.load("hard/breakdown")
    over = [{"drive.I.dc": 3000.0, "drive.I.ac": 3000.0}, {"drive.I.dc": 1000.0, "drive.I.ac": 1000.0},
            {"effects.breakdown.field": 200e6}, {}]
    ensemble = Ensemble.from_scene(breakdown, over)
    results = ensemble.run(0.5)
    kinds = [[e.kind for e in lane.events] for lane in ensemble.lanes]
    assert "breakdown" in kinds[0] and "breakdown" in kinds[3]
    assert "breakdown" not in kinds[1] and "breakdown" not in kinds[2]
    for lane, o, got in zip(ensemble.lanes, over, results):
        sim, want = _alone(breakdown, o, 0.5)
        np.testing.assert_array_equal(got.data, want.data)
        assert [(e.time, e.kind, e.side) for e in lane.events] == \
            [(e.time, e.kind, e.side) for e in sim.events]

    collide = scenes.load("hard/magnets_collide")
    # the knock's speed: 4 m/s collides, 1 m/s does not
    speeds = [{"initial.v_I": -4.0, "initial.v_II": 4.0}, {"initial.v_I": -1.0, "initial.v_II": 1.0}]
    if not isinstance(collide.initial, tuple):
        pytest.skip("hard/magnets_collide no longer starts from an explicit state")
    lanes = Ensemble.from_scene(collide, speeds)
    got = lanes.run(0.05)
    failed = [lane.failed_steps for lane in lanes.lanes]
    assert failed[0] >= 1 and failed[1] == 0
    assert not got[0].valid.all() and got[1].valid.all()
    assert np.isfinite(got[1].data).all()
    for o, g in zip(speeds, got):
        _, want = _alone(collide, o, 0.05)
        np.testing.assert_array_equal(g.data, want.data)


def test_taylor_lanes_with_guards_events_and_a_failing_lane():
    """taylor's lockstep groups: breakdown events in some lanes of a group and
    not others, a lane whose magnets collide (its step fails, it is held and
    restarted) beside lanes that go on, lanes ending at different times: each
    lane as alone, bit for bit."""
    breakdown = scenes.with_overrides(scenes.load("hard/breakdown"),
                                      {"integrator.method": "taylor", "integrator.adaptive": True})
    over = [{"drive.I.dc": 3000.0, "drive.I.ac": 3000.0}, {"drive.I.dc": 1000.0, "drive.I.ac": 1000.0},
            {"effects.breakdown.field": 200e6}, {}, {"drive.I.freq": 40.0},
            {"drive.I.dc": 2500.0, "drive.I.ac": 2800.0}]
    ensemble = Ensemble.from_scene(breakdown, over)
    ends = [0.3, 0.5, 0.41, 0.5, 0.2, 0.5]
    results = ensemble.advance(ends, exact=True)
    kinds = [[e.kind for e in lane.events] for lane in ensemble.lanes]
    assert "breakdown" in kinds[0] and "breakdown" not in kinds[1]
    for lane, o, end, got in zip(ensemble.lanes, over, ends, results):
        sim, want = _alone(breakdown, o, end)
        np.testing.assert_array_equal(got.data, want.data)
        assert [(e.time, e.kind, e.side) for e in lane.events] == \
            [(e.time, e.kind, e.side) for e in sim.events]
        assert lane.integrator.steps == sim.integrator.steps

    collide = scenes.with_overrides(scenes.load("hard/magnets_collide"),
                                    {"integrator.method": "taylor"})
    if not isinstance(collide.initial, tuple):
        pytest.skip("hard/magnets_collide no longer starts from an explicit state")
    speeds = [{"initial.v_I": -v, "initial.v_II": v} for v in (4.0, 1.0, 0.5, 3.0, 2.0)]
    lanes = Ensemble.from_scene(collide, speeds)
    got = lanes.run(0.05)
    failed = [lane.failed_steps for lane in lanes.lanes]
    assert failed[0] >= 1 and failed[1] == 0
    for o, g in zip(speeds, got):
        _, want = _alone(collide, o, 0.05)
        np.testing.assert_array_equal(g.data, want.data)


def test_fixed_step_lanes_with_the_stability_guard():
    """rk4 at 10 ms: the guard splits steps (step_reduced) per lane as alone."""
    scene = scenes.load("hard/step_too_large")
    over = [{}, {"integrator.step": 0.02}, {"effects.viscosity.eta": 100.0}]
    ensemble = Ensemble.from_scene(scene, over)
    results = ensemble.run(0.2)
    for lane, o, got in zip(ensemble.lanes, over, results):
        sim, want = _alone(scene, o, 0.2)
        np.testing.assert_array_equal(got.data, want.data)
        assert [e.kind for e in lane.events] == [e.kind for e in sim.events]
        assert "step_reduced" in [e.kind for e in lane.events]


def test_lanes_must_share_effects():
    with pytest.raises(ValueError, match="same effects"):
        Ensemble([scenes.load("paper_case_a").simulator(), scenes.load("minimal").simulator()])


def test_models_of_many_values_are_not_all_kept():
    """A campaign over many values keeps a bounded number of models alive."""
    base = scenes.load("paper_case_a")
    for i in range(scenes.MODEL_CACHE_SIZE + 20):
        scenes.with_overrides(base, {"device.gap": 1.2e-3 + 1e-7 * i}).model()
    assert len(scenes._MODEL_CACHE) <= scenes.MODEL_CACHE_SIZE
