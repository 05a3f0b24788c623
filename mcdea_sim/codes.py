"""The ground floor: the numbers the compiled code and the Python around it
share, named in one place. It imports nothing from the package, so the
model (whose generated right-hand side returns these codes), the
integrators (whose loop fills the arrays laid out here) and everything
above can import it.

- Guard codes: the compiled right-hand side returns a status; a non-zero
  status means the state it was asked about is past a physical limit, and
  the integrator must not accept a step that reaches it. The same codes are
  the reason a step failed (``AdvanceResult.fail_reason``), with
  :data:`ERROR_ESTIMATE` for an adaptive step the error control could not
  make small enough.
- Event codes: post-step checks report latched faults and state changes
  worth reporting; the simulator adds its own (failed step, stability guard).
- Loop results: why a call of the compiled stepping loop returned
  (``AdvanceResult.status``).
- Controller verdicts: what a step-size controller's generated code tells
  the loop about a step it took (``integrators.control``).
- The layout of the arrays the compiled loop shares with the integrator and
  the controllers (indices of ``state`` and ``ctrl``, the loop's fixed
  numbers; ``integrators.kernels`` describes the arrays).
- :data:`SAMPLE_COLUMNS`: the fields of one output sample row, as the loop
  writes them.

Codes are small ints so compiled code can return them; :data:`NAMES` gives
the meaning of guard and event codes.
"""

from __future__ import annotations

OK = 0
#: radial stretch at or past the Gent locking stretch (I1 - 3 >= J)
GENT_LOCK = 1
#: magnet centre distance at or below zero
MAGNET_CONTACT = 2
#: a derivative or state is NaN or infinite
NONFINITE = 3
#: (fail reason only) the error estimate stayed above tolerance down to the
#: smallest step
ERROR_ESTIMATE = 5

# Event codes: base + side index (0 = I, 1 = II).
BREAKDOWN = 10      # field above the breakdown strength: field removed, latched
SLACK = 20          # membrane stress would be compressive: it carries none
TAUT = 30           # membrane back in tension
CONTACT = 40        # magnets touched (contact effect)
SEPARATED = 50      # magnets apart again
NEAR_LOCK = 60      # Gent locking margin below the scene's lock_warning

#: the integrator could not complete a step (last resort: state held)
STEP_FAILED = 90
#: a fixed explicit step is unstable or does not resolve the dynamics here:
#: it is split into substeps (see ``stability``)
STEP_REDUCED = 91
#: too stiff for substeps of an explicit method: switched to rosenbrock23
STIFF_SWITCH = 92

NAMES = {
    OK: "ok",
    GENT_LOCK: "gent_lock",
    MAGNET_CONTACT: "magnet_contact",
    NONFINITE: "nonfinite",
    ERROR_ESTIMATE: "error_estimate",
    BREAKDOWN: "breakdown",
    SLACK: "slack",
    TAUT: "taut",
    CONTACT: "contact",
    SEPARATED: "separated",
    NEAR_LOCK: "near_lock",
    STEP_FAILED: "step_failed",
    STEP_REDUCED: "step_reduced",
    STIFF_SWITCH: "stiff_switch",
}

SIDES = ("I", "II")

# Loop results: why a call of the compiled loop returned (``info[0]``).
#: reached the end time
DONE = 0
#: ``post`` reported an event after an accepted step (code in ``info[2]``)
EVENT = 1
#: a step could not be completed (reason in ``info[3]``, time in ``info[4]``)
FAILED = 2
#: the sample buffer is full
OUT_FULL = 3
#: took the number of steps asked for
MAX_STEPS = 4

# Controller verdicts on a step just taken (see ``integrators.control``).
#: accept the step (the controller has set the next step size)
ACCEPT = 0
#: reject it and try again (the controller has shrunk the step)
RETRY = 1
#: reject it and stop: the step cannot be made to succeed
GIVE_UP = 2

#: the codes the stepping loop and the controllers' generated code use, by name
LOOP_CODES = {"NONFINITE": NONFINITE, "ERROR_ESTIMATE": ERROR_ESTIMATE, "DONE": DONE,
              "EVENT": EVENT, "FAILED": FAILED, "OUT_FULL": OUT_FULL, "MAX_STEPS": MAX_STEPS,
              "ACCEPT": ACCEPT, "RETRY": RETRY, "GIVE_UP": GIVE_UP}


# The layout of the loop's arrays (see ``integrators.kernels``): indices of
# ``state`` and ``ctrl``, and the loop's fixed numbers.
# state indices
S_T, S_H, S_FSAL, S_STEPS, S_REJECTED, S_CALLS, S_SAMPLE_K, S_HCUR, S_ERR = range(9)
N_STATE = 9
# ctrl indices
C_RTOL, C_ATOL, C_SAFETY, C_FAC_MIN, C_FAC_MAX, C_H_MIN, C_H_MAX, C_H_FIXED, \
    C_ERR_ORDER, C_HAS_DENSE, C_MAX_STEPS, C_ORDER, C_ERR_SMALL = range(13)
N_CTRL = 13
#: fixed-step integration halves a failing step at most this many times
MAX_HALVINGS = 10
#: a step shorter than this fraction of the time is treated as no step (s)
TIME_EPS = 1e-12
#: rows of the ``work`` scratch array given to the loop (each of length n)
WORK_ROWS = 8

#: Fields of one output sample row.
SAMPLE_COLUMNS = ("t", "d_I", "d_II", "v_I", "v_II", "phi_I", "phi_II")


def event_name(code: int) -> tuple[str, str | None]:
    """(kind, side) of an event code; side is None for non-sided codes."""
    if code in (CONTACT, SEPARATED):  # the pair of magnets, not one side
        return NAMES[code], None
    if code >= 10 and code < 90:
        return NAMES[code - code % 10], SIDES[code % 10]
    return NAMES.get(code, f"code_{code}"), None
