"""Defaults of the studies that the command line shows in its help, here
with no import so that building the parser (every command's, at start-up)
does not import the studies themselves; each study names them too.
"""

from __future__ import annotations

#: calibrate: evaluations (calls with a new point) allowed per refined start
CALIBRATE_MAX_EVALUATIONS = 30
#: calibrate: starts refined by least squares after the screening
CALIBRATE_REFINE = 2
#: calibrate: worker processes (0: this process)
CALIBRATE_WORKERS = 2
#: twin: readings are taken at most at this rate by default, Hz (a 40 kHz
#: recording is decimated to it: the twin needs the motion, not every sample)
TWIN_RATE = 1000.0
#: twin --rate: the range of readings used per laser, Hz (below 1 Hz the twin
#: sees less than a reading a second of a device that rings at tens of Hz; a
#: rate above the recording's takes every reading)
TWIN_RATE_RANGE = (1.0, 1e6)
#: twin --noise and its noise_std setting: the largest laser noise, m (the
#: noise added to the readings is the noise the twin assumes; 1 cm is a third
#: of the magnets' distance from the lasers)
TWIN_NOISE_MAX = 0.01
