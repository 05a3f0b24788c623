"""Whether a result is a result: exit codes, problems, strict JSON.

Every command that computes something (``run``, ``sweep``, ``orbits``,
``campaign``, ``fit``, ``calibrate``, ``twin``) ends the same way: a
:class:`Status` gathers the problems found in its result (a fit that did
not converge, a branch that stopped early, points that failed, a guard that
fired, a twin that no longer matches its device); each problem is a
one-line warning on stderr, the JSON output carries them under ``"status"``
and the exit code says whether there were any (:data:`EXIT_CODES`, the table
in docs/cli.md). JSON is written by :func:`dumps`: strict (no ``NaN`` or
``Infinity``, which strict parsers refuse); a number that is not finite is
``null`` and its path is listed under ``"null_values"`` with the reason.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

#: the result is a result
EXIT_OK = 0
#: ``replay --compare``: the replay differs from the recording
EXIT_DIFFERENT = 1
#: refused (bad input, a budget, an output that cannot be written) or an
#: output that failed while being written: one line on stderr, nothing left
EXIT_REFUSED = 2
#: the command ran but its result is not (all) a result: the problems are
#: warnings on stderr and in the JSON's ``status``
EXIT_NOT_A_RESULT = 3
#: interrupted (Ctrl-C): what was finished is kept where the command says
EXIT_INTERRUPTED = 130
#: stdout was a pipe whose reader went away (``| head``): 128 + SIGPIPE, the
#: shell's code of a writer stopped by a closed pipe; nothing on stderr
EXIT_PIPE_CLOSED = 141

#: exit code -> meaning (docs/cli.md has this table)
EXIT_CODES = {
    EXIT_OK: "done: the result is a result",
    EXIT_DIFFERENT: "replay --compare: the replay differs from the recording",
    EXIT_REFUSED: "refused before the work (bad input, a budget, an output that cannot be "
                  "written) or an output that failed while written; one line on stderr",
    EXIT_NOT_A_RESULT: "done, but the result is not (all) a result; each problem a warning "
                       "line on stderr and in the JSON's status",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C)",
    EXIT_PIPE_CLOSED: "stdout's reader went away (a closed pipe, `| head`): 128 + SIGPIPE, "
                      "silently, as a shell reports it",
}

#: the kinds of problem, by command (docs/cli.md lists them)
KINDS = {
    "not_converged": "fit: the optimizer's own convergence test failed",
    "residual_too_large": "fit: the residual is above what the data allow (noise and "
                          "resolution where known, else a fraction of the signal)",
    "at_bound": "fit: a parameter ended at one of its bounds",
    "stderr_not_finite": "fit: a standard error is not finite (the parameters are not "
                         "determined by the data)",
    "peak_missing": "fit --target-peaks: a peak was not found in the fitted sweep",
    "no_start_orbit": "orbits: no periodic orbit found at --from",
    "branch_stopped": "orbits: a branch or curve stopped before the end of its range",
    "points_failed": "campaign: some points could not be computed",
    "not_measured": "calibrate: a target's measurement could not run (its row has the failure)",
    "not_locked": "control: the controller ended unlocked (the message says why: the phase "
                  "or amplitude off, settling, held at a frequency or AC limit, a drop)",
    "guard_fired": "run, sweep: a guard fired (near_lock, step_reduced, stiff_switch: the "
                   "model was held at a limit or the step asked for was not the one taken)",
    "step_failed": "run, sweep: a step failed (samples flagged invalid)",
    "not_finite": "run, sweep: samples or the final state are not finite",
    "health_warn": "twin: it ended in WARN (the device did not match its model at the end: "
                   "innovations above their bound, an estimate drifting, or no usable readings)",
    "health_error": "twin: it ended in ERROR (most members faulted, or the innovations stayed "
                    "above 100 times their bound: it lost the device)",
    "nothing_assimilated": "twin: no reading of the recording could be assimilated",
}


@dataclasses.dataclass(frozen=True)
class Problem:
    kind: str
    message: str

    def as_dict(self) -> dict:
        return {"kind": self.kind, "message": self.message}


@dataclasses.dataclass
class Status:
    """The problems of one command's result."""
    command: str
    problems: list[Problem] = dataclasses.field(default_factory=list)

    @classmethod
    def of(cls, command: str, problems) -> Status:
        """The status of ``command``'s result from its own ``(kind, message)``
        pairs (:attr:`mcdea_sim.studies.fit.FitResult.problems`,
        :attr:`mcdea_sim.studies.twin_offline.TwinRun.problems`)."""
        found = cls(command)
        for kind, message in problems:
            found.add(kind, message)
        return found

    def add(self, kind: str, message: str) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown problem kind {kind!r}")
        self.problems.append(Problem(kind, " ".join(message.split())))

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def exit_code(self) -> int:
        return EXIT_OK if self.ok else EXIT_NOT_A_RESULT

    def as_dict(self) -> dict:
        return {"ok": self.ok, "exit_code": self.exit_code,
                "problems": [p.as_dict() for p in self.problems]}

    def warn(self, stream=None) -> int:
        """Print each problem as one warning line; return the exit code."""
        stream = stream or sys.stderr
        for p in self.problems:
            print(f"mcdea-sim {self.command}: warning: {p.message}", file=stream)
        return self.exit_code


#: events of effects a scene enables (the physics it asked for, not a guard):
#: they are listed in the JSON's guard_events but are no problem
EFFECT_EVENTS = frozenset({"breakdown", "slack", "taut", "contact", "separated"})


def guard_status(status: Status, events, failed_steps: int, finite: bool,
                 what: str = "the run") -> Status:
    """Add the problems of a run or sweep: guard events (events with
    ``.kind``, effects' events left out), failed steps, values not finite."""
    counts: dict[str, int] = {}
    for e in events:
        counts[e.kind] = counts.get(e.kind, 0) + 1
    guards = {k: v for k, v in counts.items() if k != "step_failed" and k not in EFFECT_EVENTS}
    if guards:
        status.add("guard_fired", f"{what}: guard events " + ", ".join(
            f"{k} x{v}" for k, v in sorted(guards.items())) + " (see guard_events in --json)")
    failed = max(int(failed_steps), counts.get("step_failed", 0))
    if failed:
        status.add("step_failed", f"{what}: {failed} failed steps (samples flagged invalid)")
    if not finite:
        status.add("not_finite", f"{what}: samples or the final state are not finite")
    return status


# ---- strict JSON ---------------------------------------------------------------------
def _strict(value: Any, path: str, nulls: dict[str, str], reasons: Mapping[str, str]) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if math.isfinite(x):
            return x
        nulls[path] = reasons.get(path) or ("not a number" if math.isnan(x) else
                                            ("+infinity" if x > 0 else "-infinity"))
        return None
    if isinstance(value, complex):
        return [_strict(value.real, f"{path}.real", nulls, reasons),
                _strict(value.imag, f"{path}.imag", nulls, reasons)]
    if isinstance(value, Mapping):
        return {str(k): _strict(v, f"{path}.{k}" if path else str(k), nulls, reasons)
                for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        items = value.tolist() if isinstance(value, np.ndarray) else value
        return [_strict(v, f"{path}[{i}]", nulls, reasons) for i, v in enumerate(items)]
    if value is None or isinstance(value, str):
        return value
    return str(value)


def strict(obj: Any, reasons: Mapping[str, str] | None = None) -> Any:
    """``obj`` with every non-finite number replaced by None; a mapping at
    the top gets ``"null_values"``: path -> why it is null (``reasons`` by
    path, else "not a number" / "+infinity" / "-infinity")."""
    nulls: dict[str, str] = {}
    out = _strict(obj, "", nulls, reasons or {})
    if isinstance(out, dict) and nulls:
        out["null_values"] = nulls
    return out


def dumps(obj: Any, reasons: Mapping[str, str] | None = None, indent: int | None = 2) -> str:
    """Strict JSON text of ``obj`` (see :func:`strict`); ``allow_nan=False``
    makes sure no ``NaN`` gets through."""
    return json.dumps(strict(obj, reasons), indent=indent, allow_nan=False)


__all__ = ["EXIT_CODES", "EXIT_DIFFERENT", "EXIT_INTERRUPTED", "EXIT_NOT_A_RESULT", "EXIT_OK",
           "EXIT_PIPE_CLOSED", "EXIT_REFUSED", "KINDS", "Problem", "Status", "dumps", "guard_status", "strict"]
