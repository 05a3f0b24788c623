"""The device node's ``/diagnostics`` status: its level, message and values.

:func:`health` decides the level and the one-line message from the node's
state (the worst condition wins, in this order: paused or inactive (OK),
recent slips, another publisher on our topics, a publisher of the wrong
type on a topic we subscribe, a latched fault, no
``/clock`` yet, a failed recording);
:func:`device_status` builds the ``diagnostic_msgs/DiagnosticStatus``.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from mcdea_sim import __version__


def health(*, slips: int, slipped_time: float, other_publishers: dict[str, list[str]],
           faults, started: bool, recorder=None, recent_slips: int | None = None,
           halted: str | None = None,
           wrong_types: dict[str, list[str]] | None = None) -> tuple[bytes, str]:
    """``(level, message)`` of the device node.

    ``slips``, ``slipped_time``: since the start; ``recent_slips``: how many
    of them are recent (see ``SimNode.diagnostics``; None: all of them):
    only recent slips are a WARN, so the level clears once the node keeps up
    again; ``other_publishers``: topic -> publisher names (ours included)
    where there is more than one; ``faults``: latched breakdown per
    membrane; ``started``: the simulation has a time origin (sim_time: a
    /clock came); ``recorder``: the :class:`mcdea_sim.recording.Recorder` or
    None; ``halted``: why simulation time stands still (``paused``,
    ``inactive``), or None; ``wrong_types``: topic we subscribe -> the
    publishers of another message type on it (their messages never arrive)."""
    level, message = DiagnosticStatus.OK, "running"
    if halted:
        message = halted
    recent = slips if recent_slips is None else recent_slips
    if recent:
        level, message = DiagnosticStatus.WARN, (
            f"cannot keep up with the clock: {recent} recent slips ({slips} in all, "
            f"{slipped_time:.3f} s skipped)")
    if other_publishers:
        level, message = DiagnosticStatus.WARN, (
            "another publisher on our topics: " + ", ".join(
                f"{topic} ({len(names)} publishers)" for topic, names in other_publishers.items()))
    if wrong_types:
        level, message = DiagnosticStatus.WARN, (
            "publishers of the wrong type on our topics: " + ", ".join(
                f"{topic} ({len(names)} publishers)" for topic, names in wrong_types.items()))
    if any(faults):
        level, message = DiagnosticStatus.ERROR, "breakdown fault latched"
    if not started and not halted:
        level, message = DiagnosticStatus.WARN, "waiting for /clock"
    if recorder is not None and recorder.error is not None:
        level, message = DiagnosticStatus.ERROR, (
            f"recording failed ({recorder.stats()['write_error']}): "
            f"{recorder.dropped_samples} samples not recorded")
    return level, message


def device_status(name: str, hardware_id: str, level: bytes, message: str,
                  values: dict) -> DiagnosticStatus:
    """A status with ``values`` as key/value strings, in their order, and the
    package's ``version`` last."""
    status = DiagnosticStatus()
    status.name = name
    status.hardware_id = hardware_id
    status.level, status.message = level, message
    status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    status.values.append(KeyValue(key="version", value=__version__))
    return status
