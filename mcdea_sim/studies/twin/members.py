"""The members of a twin, the lanes of one ensemble: how they integrate
(:func:`members_integration`), a command table given to all of them at once
(:func:`share_signal`), and their guard events, failed steps and restarts
(:class:`MemberFaults`)."""

from __future__ import annotations

import collections
from collections.abc import Sequence

import numpy as np

from ... import codes, scenes
from ...params import ConfigError
from ...scenes import Scene
from ...signals import U_ENABLED, U_PARAMETERS, U_SIDE
from .settings import TwinSettings

#: guard events of members that mean the device failed (ERROR)
FAULT_EVENTS = ("breakdown", "step_failed", "gent_lock", "magnet_contact")
#: the series order of ``taylor`` members (unless the scene sets one): at the
#: members' tolerances fewer, longer steps than the order from rtol (8 at
#: 1e-6) for about the same cost each
TAYLOR_ORDER = 12


def taylor_capable(scene: Scene) -> bool:
    """Whether every effect of ``scene`` is a smooth function of the state
    (the ``taylor`` method has their series: not ``contact``,
    ``tension_only``, ``amplifier``)."""
    try:
        scenes.with_overrides(scene, {"integrator.method": "taylor"}).simulator(1e-3)
    except ConfigError:
        return False
    return True


def members_integration(scene: Scene, settings: TwinSettings) -> Scene:
    """``scene`` with the members' integration method of ``settings.method``:
    ``taylor``, ``dop853``, the scene's own (``scene``), or ``auto``:
    ``taylor`` when the scene integrates with adaptive ``dop853`` (the
    default) and all its effects are smooth, else the scene's own. A
    ``taylor`` the scene's effects do not allow is one line of error."""
    method, spec = settings.method, scene.integrator
    if method == "scene":
        return scene
    if method == "auto":
        if not (spec.method == "dop853" and spec.is_adaptive and taylor_capable(scene)):
            return scene
        method = "taylor"
    overrides: dict[str, object] = {}
    if method != spec.method or not spec.is_adaptive:
        overrides = {"integrator.method": method, "integrator.adaptive": True}
    if method == "taylor" and not spec.order:
        overrides["integrator.order"] = TAYLOR_ORDER
    if not overrides:
        return scene
    try:
        out = scenes.with_overrides(scene, overrides)
        if method == "taylor":
            out.simulator(1e-3)   # the effects' series, or the error naming what has none
    except ConfigError as exc:
        raise ConfigError(f"twin.method = {method!r}: {exc}") from None
    return out

def share_signal(lanes: Sequence, side: int, signal) -> None:
    """``lane.set_signal(side, signal)`` for every lane of one model: the
    signal encoded once (by the first lane) and its input array copied to
    the others, each keeping its own latched flags and parameter values as
    :meth:`~mcdea_sim.simulator.Simulator.set_signal` keeps them (encoding
    a command table per lane cost more than the members' integration at a
    1 kHz command stream)."""
    first = lanes[0]
    first.set_signal(side, signal)
    n = len(first.model.parameter_names)
    parameters = slice(U_PARAMETERS, U_PARAMETERS + n)
    for lane in lanes[1:]:
        if lane.model is not first.model or len(lane.inputs) < U_PARAMETERS + n:
            lane.set_signal(side, signal)
            continue
        lane.signals[side] = signal
        inputs = first.inputs.copy()
        for k in (0, 1):
            keep = slice(k * U_SIDE + U_ENABLED, (k + 1) * U_SIDE)
            inputs[keep] = lane.inputs[keep]
        inputs[parameters] = lane.inputs[parameters]
        lane.inputs = inputs
        lane.integrator.invalidate()


class MemberFaults:
    """The members' guard events (counted by name, :attr:`event_counts`),
    their failed steps, and the restart of members that failed.

    Parameters
    ----------
    model:
        The members' model (whether a fault can latch).
    members:
        How many members.
    """

    def __init__(self, model, members: int) -> None:
        self.members = members
        #: guard events of all members since the start, by name (``breakdown_I``, ...)
        self.event_counts: collections.Counter = collections.Counter()
        self._events_seen = [0] * members
        self._failed_total = 0
        #: only the breakdown effect latches a fault
        self._can_latch = model.effect("breakdown") is not None

    def failed_steps(self, lanes: Sequence) -> bool:
        """Whether a member's step failed since the last update (its samples
        are then invalid)."""
        failed = sum(lane.failed_steps for lane in lanes)
        new, self._failed_total = failed > self._failed_total, failed
        return new

    def events(self, lanes: Sequence) -> str | None:
        """Count the members' new guard events; the fault message when most
        members report a fault event or hold a latched breakdown."""
        n = self.members
        faulted: collections.Counter = collections.Counter()
        for i, lane in enumerate(lanes):
            for event in lane.events[self._events_seen[i]:]:
                name = event.kind if event.side is None else f"{event.kind}_{event.side}"
                self.event_counts[name] += 1
                if event.kind in FAULT_EVENTS:
                    faulted[name] += 1
            self._events_seen[i] = len(lane.events)
        if not self._can_latch:
            latched = [0, 0]
        else:
            faults = [lane.faults() for lane in lanes]
            latched = [sum(f[k] for f in faults) for k in (0, 1)]
        for k in (0, 1):
            if latched[k] > n // 2:
                return (f"breakdown of membrane {codes.SIDES[k]}: the field is removed in "
                        f"{latched[k]} of {n} members")
        worst = faulted.most_common(1)
        if worst and worst[0][1] > n // 2:
            return f"{worst[0][0]} in {worst[0][1]} of {n} members"
        return None

    def replace(self, lanes: Sequence, good: np.ndarray, X: np.ndarray, rng: np.random.Generator,
                counts: collections.Counter) -> None:
        """Members that failed (a failed step, readings they cannot predict)
        restart from good ones (their columns of ``X``: state and
        parameters), their latched faults cleared unless most members hold
        one; counted in ``counts["member_resets"]``."""
        bad = np.flatnonzero(~good)
        counts["member_resets"] += len(bad)
        if not good.any():
            return
        donors = rng.choice(np.flatnonzero(good), size=len(bad))
        X[:, bad] = X[:, donors]
        latched = sum(any(lane.faults()) for lane in lanes)
        if latched <= self.members // 2:
            for i in bad:
                lanes[i].clear_faults()
