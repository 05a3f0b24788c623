"""Guard codes: physical limits the right-hand side detects, and events.

The compiled right-hand side returns a status; a non-zero status means the
state it was asked about is past a physical limit, and the integrator must
not accept a step that reaches it. Post-step checks return event codes
(latched faults and state changes worth reporting). Codes are small ints so
compiled code can return them; :data:`NAMES` gives their meaning.
"""

from __future__ import annotations

OK = 0
#: radial stretch at or past the Gent locking stretch (I1 - 3 >= J)
GENT_LOCK = 1
#: magnet centre distance at or below zero
MAGNET_CONTACT = 2
#: a derivative or state is NaN or infinite
NONFINITE = 3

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


def event_name(code: int) -> tuple[str, str | None]:
    """(kind, side) of an event code; side is None for non-sided codes."""
    if code in (CONTACT, SEPARATED):  # the pair of magnets, not one side
        return NAMES[code], None
    if code >= 10 and code < 90:
        return NAMES[code - code % 10], SIDES[code % 10]
    return NAMES.get(code, f"code_{code}"), None
