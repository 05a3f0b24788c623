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
