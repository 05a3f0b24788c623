"""Layout of the input array ``u`` of the compiled right-hand side: one
block per side (the drive signal's kind code, its parameters, the field's
enabled flag and the effects' latched flags), then the model's parameters.
Here, with no import, so that both the signals (:mod:`mcdea_sim.signals`)
and their compiled evaluation (:mod:`mcdea_sim.ground_kernels`) read it.
"""

from __future__ import annotations

import math

# Layout of one side's block in the input array u.
N_PARAMS = 10
U_KIND = 0
U_PARAMS = 1
U_ENABLED = U_PARAMS + N_PARAMS      # 1.0: field applied; 0.0: removed (breakdown)
U_FLAGS = U_ENABLED + 1              # first latched flag of effects
N_FLAGS = 4
U_SIDE = U_FLAGS + N_FLAGS           # size of one side's block
U_PARAMETERS = 2 * U_SIDE            # first model parameter (device and effects)

CONSTANT, COSINE, CHIRP, STEP, RAMP, PIECEWISE, WAVEFORM = range(7)
TWO_PI = 2.0 * math.pi
