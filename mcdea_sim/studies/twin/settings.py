"""How a twin filters (:class:`TwinSettings`) and the command line's lists of
parameters (``--params``, ``--walk``, ``--spread``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from ...integrators.lanes import default_threads
from ...keys import keyed_items
from ...params import ConfigError, Params, check_number, param
from .. import defaults

#: the members' integration methods a twin may choose (``TwinSettings.method``)
MEMBER_METHODS = ("auto", "taylor", "dop853", "scene")
#: the most threads a twin's ensemble may be given: the cores this process
#: may use (more threads only take turns on them)
MAX_THREADS = default_threads()


@dataclasses.dataclass(frozen=True)
class TwinSettings(Params):
    """How the twin filters (every field checked when built)."""
    section = "twin"
    members: int = param(32, "-", "ensemble members (lanes of one ensemble)", 2, 4096)
    update_period: float = param(0.05, "s", "time between filter updates", 1e-4, 1.0)
    # a parameter is estimated in log space within a factor 3 of its start
    # (log 3 = 1.1): a spread or a walk of more than 1 puts the members at
    # its bounds; a spread of 0 gives the analysis nothing to move it by
    spread: float = param(0.1, "-", "initial relative standard deviation of each parameter",
                          0.0, 1.0, low_open=True)
    walk: float = param(0.002, "1/sqrt(s)",
                        "relative random walk of each parameter, std per sqrt(s)", 0.0, 1.0)
    boost: float = param(20.0, "-", "factor on the random walk while the innovations exceed "
                                    "their bound", 1.0, 1e4)
    position_spread: float = param(2e-5, "m", "initial std of the magnet positions", 0.0, 0.01)
    velocity_spread: float = param(2e-3, "m/s", "initial std of the magnet velocities", 0.0, 10.0)
    velocity_noise: float = param(2e-3, "m/s/sqrt(s)",
                                  "random walk of the magnet velocities (model error)", 0.0, 10.0)
    noise_std: float = param(0.0, "m", "laser noise assumed (0: the scene's sensor.noise_std)",
                             0.0, defaults.TWIN_NOISE_MAX)
    inflation: float = param(1.0, "-", "multiplicative inflation of the prior covariance",
                             1.0, 10.0)
    alpha: float = param(1e-5, "-", "false-alarm probability of each chi-square bound",
                         0.0, 0.5, low_open=True)
    window: float = param(0.5, "s", "innovation statistics are summed over this long", 0.0, 100.0,
                          low_open=True)
    warn_after: float = param(0.25, "s", "innovations above their bound this long: WARN",
                              0.0, 1e4)
    clear_after: float = param(2.0, "s", "innovations within their bound and estimates steady "
                                         "this long: OK again", 0.0, 1e4)
    drift: float = param(0.05, "-", "an estimate this far (relative) from where it settled is a "
                                    "WARN (0: only the innovations)", 0.0, 10.0)
    start_grace: float = param(1.0, "s", "the health is not judged this long after the start "
                                         "(the filter converging)", 0.0, 1e4)
    silence_after: float = param(1.0, "s", "no readings for this long: WARN", 0.0, 1e4,
                                 low_open=True)
    seed: int = param(0, "-", "random seed of the ensemble", 0, 2**32 - 1)
    threads: int = param(1, "-", "threads of the ensemble's compiled loop (0: one per core; at "
                                 "most the cores this process may use)", 0, MAX_THREADS)
    join: bool = param(False, None, "start the members' state from the first readings (a "
                                    "device already moving) instead of the scene's initial state")
    dense_interval: float = param(0.005, "s", "a command this soon after the previous one is "
                                              "a sample of a stream (else a step)", 0.0, 10.0)
    model_error_std: float = param(0.0, "m", "model error added to the laser noise (commands "
                                             "timed by their arrival: DDS jitter)", 0.0, 0.01)
    method: str = param("auto", "", "the members' integration method (auto: taylor when every "
                                    "effect of the scene is smooth and the scene integrates with "
                                    "dop853, else the scene's; scene: the scene's own)",
                        choices=MEMBER_METHODS)
    rtol: float = param(1e-6, "-", "relative tolerance of the members' adaptive steps (0: the "
                                   "scene's)", 0.0, 1.0)
    atol: float = param(1e-9, "m", "absolute tolerance of the members' adaptive steps (0: the "
                                    "scene's)", 0.0, 1.0)
    wander_window: float = param(1.0, "s", "while the innovations exceed their bound, the "
                                           "reported std also covers how far the estimates "
                                           "wandered over this long (0: the ensemble's spread "
                                           "alone)", 0.0, 100.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.join, bool):
            raise ConfigError(f"twin.join = {self.join!r}: allowed values are true, false")
        for name in ("members", "seed", "threads"):
            value = getattr(self, name)
            if value != int(value):
                raise ConfigError(f"twin.{name} = {value!r}: expected a whole number")
            object.__setattr__(self, name, int(value))


def parse_keys(text: str | Sequence[str]) -> list[str]:
    """``KEY[,KEY...]`` -> keys (one line of error for none or a repeat)."""
    keys = [k.strip() for k in (text.split(",") if isinstance(text, str) else text)]
    keys = [k for k in keys if k]
    if not keys:
        raise ConfigError("--params: name at least one parameter, e.g. device.gap")
    if len(set(keys)) != len(keys):
        raise ConfigError(f"--params {','.join(keys)}: a parameter is named twice")
    return keys


def parse_per_key(items: Sequence[str] | None, keys: Sequence[str], what: str,
                  setting: str | None = None) -> dict[str, float]:
    """``KEY=VALUE`` items (``--walk``, ``--spread``) -> mapping, keys among ``keys``.

    Each value is bounded as the setting of that name is for every
    parameter (``setting``; default ``what`` without its dashes: ``--walk``
    as ``walk``): the error names the option, the key and the range.
    """
    name = setting or what.lstrip("-")
    meta = next(f.metadata for f in dataclasses.fields(TwinSettings) if f.name == name)
    out = {}
    for part, key, raw in keyed_items(items, keys, what, "KEY=VALUE"):
        try:
            value = float(raw)
        except ValueError:
            value = raw.strip()        # check_number names it as not a number
        out[key] = check_number(f"{what} {key}", value, meta)
    return out
