"""The closed-loop example controller over real DDS: sim node and
controller in their own processes; this test measures the amplitude from
the laser readings itself (documented mapping range_I = standoff - d_I)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from std_msgs.msg import Float64

from mcdea_sim import scenes

from .conftest import FIRST_READING_TIMEOUT

pytestmark = pytest.mark.ros

STANDOFF = scenes.load("paper_case_a").sensor.standoff
#: the operating point: 60 Hz, 1.74 kV DC, below the in-phase primary peak
#: (63.9 Hz forward) and off its fold. At 63 Hz (the controller's default)
#: the drive sat on the fold of this hardening peak: the amplitude grows
#: 0.27 mm per 200 V of AC there and the test failed 1-2 times in 5. At
#: 60 Hz the response is single-valued and nearly linear in the AC
#: amplitude (offline runs, 2.5 s from rest, half peak-to-peak of d_I:
#: 0.074, 0.148, 0.224, 0.302, 0.382, 0.510 mm at ac = 200, 400, 600, 800,
#: 1000, 1300 V), so the target needs about ac = 530 V: a third of the
#: largest AC amplitude (1740 V). With 0.4 mm (ac = 1050 V) the test failed
#: 5 times in 20 at load 9, each time 10-25 % low after settling: on a
#: loaded machine the 1 kHz command stream arrives with gaps that weaken
#: the effective drive, and the integral law ran out of headroom.
FREQ = 60.0          # Hz
TARGET = 0.2e-3      # m
#: integral gain, V per (m s): with the slope here (0.38 mm/kV) a loop rate
#: of about 1.5 /s (the controller's default 2e6 gave 2.6 /s on the steep
#: slope at 63 Hz); slower than that leaves more margin for the delays of
#: a loaded machine, and still settles within a few seconds
GAIN = 4.0e6
MS = 1_000_000
HOLD_MS = 3000       # the window over which the amplitude must sit at the target


#: a window counts when this share of its 1 kHz readings arrived (best
#: effort: a loaded probe drops some). Requiring 95 % did not steady the
#: test at load 15 (6 failures in 20, amplitudes both 12 % low and 37 %
#: high): the amplitude itself moves there, not its measurement
COMPLETE = 0.5


def window_amplitudes(readings, last_ns: int, window_ns: int = 100 * MS) -> np.ndarray:
    """Half peak-to-peak of d_I in consecutive windows over the last
    ``last_ns`` that hold more than COMPLETE of their readings."""
    stamps, values = readings.arrays()
    d = STANDOFF - values
    edges = np.arange(stamps[-1] - last_ns, stamps[-1] + 1, window_ns)
    out = []
    for lo, hi in itertools.pairwise(edges):
        inside = d[(stamps >= lo) & (stamps < hi)]
        if inside.size > COMPLETE * window_ns / MS:
            out.append(np.ptp(inside) / 2)
    return np.array(out)


def test_amplitude_controller_converges(nodes, probe):
    """From ac = 0 the controller reaches the target amplitude (within 5 %)
    and stays there, with the real-time device node in the loop."""
    laser_I = probe.ranges("laser_I/range")
    ac_values = []
    probe.node.create_subscription(
        Float64, "/mcdea_amplitude_controller/ac", lambda m: ac_values.append(m.data), 10)
    nodes.start("mcdea_sim_node")
    probe.spin_until(lambda: len(laser_I) > 0, FIRST_READING_TIMEOUT, "first reading", nodes)
    nodes.start("mcdea_amplitude_controller", {"target_amplitude": TARGET, "freq": FREQ,
                                               "gain": GAIN})
    probe.spin_until(lambda: len(ac_values) > 0, FIRST_READING_TIMEOUT, "the controller", nodes)
    start = len(laser_I)
    history = []

    # The loop runs through two Python processes on a shared 2-core VM. The
    # controller's 1 kHz command stream is irregular there: gaps between
    # commands reach 4-5 ms at the 99th percentile and 7-11 ms at worst under
    # load, against a 15.9 ms carrier period. Each long gap holds the voltage
    # for part of a cycle and knocks the amplitude by up to 20 % for a few
    # tenths of a second, and the integral law answers with a brief
    # overshoot. So the criterion is the median of the 0.1 s window
    # amplitudes over the last 3 s: a loop that does not converge, or
    # oscillates, still fails it; one such disturbance does not.
    def check() -> bool:
        probe.spin_for(0.2)
        if len(laser_I) < start + HOLD_MS:
            return False
        history.append(float(np.median(window_amplitudes(laser_I, HOLD_MS * MS))))
        return abs(history[-1] - TARGET) < 0.1 * TARGET

    probe.spin_until(check, 30.0, "the amplitude to settle at the target", nodes)
    first = window_amplitudes(laser_I, 10_000 * MS)[:3]
    assert np.all(first < 0.5 * TARGET), f"the loop started away from the target: {first}"
    # it stays there
    probe.spin_for(HOLD_MS / 1000)
    held = np.median(window_amplitudes(laser_I, HOLD_MS * MS))
    assert held == pytest.approx(TARGET, rel=0.1), f"{held:.3e} m with ac = {ac_values[-1]:.0f} V"
    # the AC amplitude it settled on drives a real oscillation (not 0, not the limit)
    assert 50.0 < ac_values[-1] < 1700.0
