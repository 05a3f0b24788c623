"""The twin's error bars are honest: over a set of devices (gap 0.9-1.6 mm,
viscosity 200-900 Pa s, mass within 10 %, laser noise 0-5 um, a waveform
and a 1 kHz stream of held samples) the truth lies within two reported
standard deviations on at least 90 % of the updates once settled.

Reference: the devices' true values (each simulated with them); everything
in simulated time, seeded: the same numbers on every machine."""

from __future__ import annotations

import numpy as np
import pytest

from mcdea_sim.studies.twin import Twin, TwinSettings
from mcdea_sim.studies.twin.coverage import (
    DEVICES,
    DRIVES,
    coverage_run,
    device_readings,
    device_scene,
    drive_commands,
)


def check(run):
    assert np.all(run.coverage() >= 0.9), (run.device, run.drive, run.coverage())
    error = np.abs(run.final_error)
    assert error[0] < 0.01 and error[1] < 0.05, (run.device, run.drive, run.final_error)
    assert run.ok_share >= 0.9, (run.device, run.drive, run.ok_share)


@pytest.mark.parametrize("device, drive", [(DEVICES[0], "waveform"), (DEVICES[-1], "stream")])
def test_the_truth_is_within_two_std_on_the_extremes_of_the_set(device, drive):
    """The closest gap under a waveform, the widest under a stream."""
    check(coverage_run(device, drive, duration=8.0))


@pytest.mark.slow
@pytest.mark.parametrize("drive", DRIVES)
@pytest.mark.parametrize("device", DEVICES, ids=lambda d: d.describe().replace(" ", ""))
def test_the_truth_is_within_two_std_over_the_whole_set(device, drive):
    check(coverage_run(device, drive))


def test_windows_whose_times_are_sums_of_floats_keep_the_commands_on_time():
    """Update times accumulated (``t + period``, as a live twin's come) are
    ulps from the commands' times where they are meant to be equal: a
    command an ulp after a window's start is applied at it, not a step of
    the members later (which took the coverage of the shipped device under
    a 1 kHz stream from 99 % to 59 %)."""
    device = DEVICES[2]
    scene = device_scene(device, "steady")
    commands = drive_commands(scene, "stream", 6.0)
    t, readings = device_readings(scene, commands, 6.0, seed=0)
    truth = np.array([device.gap, device.eta])
    start = {"device.gap": device.gap * 1.1, "effects.viscosity.eta": device.eta * 0.9}
    twin = Twin(scene, ["device.gap", "effects.viscosity.eta"], TwinSettings(seed=0),
                start=start, sample_period=1e-3)
    fed, covered = 0, []
    while twin.t + 0.05 <= 6.0 + 1e-9:
        t_end = twin.t + 0.05
        while fed < len(commands) and commands[fed][0] <= t_end:
            twin.add_command(*commands[fed], exact=True)
            fed += 1
        lo, hi = np.searchsorted(t, [twin.t, t_end], side="right")
        for side in (0, 1):
            twin.add_readings(t[lo:hi], side, readings[side][lo:hi])
        u = twin.update(t_end)
        if u.t > 3.0:
            covered.append(np.abs(u.mean - truth) <= 2 * u.std)
    assert np.all(np.mean(covered, axis=0) >= 0.9), np.mean(covered, axis=0)
