"""mkdocs hooks: pages generated from the code at build time, so they cannot drift.

``reference/cli.md``: every ``mcdea-sim`` subcommand's ``--help``, from the
parser itself. ``reference/scene-fields.md``: every field a scene file can
set (device, sensor, run, integrator, each effect, each signal kind) with
its unit, default, allowed range and meaning, from the parameter
dataclasses the scene reader checks against.
"""

from __future__ import annotations

import argparse
import dataclasses

from mkdocs.structure.files import File, Files


def cli_reference() -> str:
    from mcdea_sim.commands import build_parser

    parser = build_parser()
    lines = ["# Command line reference", "",
             "Generated from the parser of `mcdea-sim` (`mcdea-sim COMMAND --help` prints the same).",
             "", "```text", parser.format_help().rstrip(), "```", ""]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                lines += [f"## `mcdea-sim {name}`", "", "```text", sub.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def field_table(params_class) -> list[str]:
    """A markdown table of a :class:`mcdea_sim.params.Params` dataclass's fields."""
    from mcdea_sim.params import _range_text

    rows = ["| field | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    for field in dataclasses.fields(params_class):
        meta = field.metadata
        if not meta:
            continue
        default = field.default if field.default is not dataclasses.MISSING else "(required)"
        if meta.get("choices"):
            allowed = "one of " + ", ".join(f"`{c}`" for c in meta["choices"])
        elif meta.get("low") is None and meta.get("high") is None:
            allowed = ""
        else:
            allowed = _range_text(meta)
        rows.append(f"| `{field.name}` | {_cell(meta.get('unit') or '')} | `{default!r}` | "
                    f"{_cell(allowed)} | {_cell(meta.get('doc', ''))} |")
    return rows


def scene_fields() -> str:
    from mcdea_sim import effects, signals
    from mcdea_sim.device import DeviceParams
    from mcdea_sim.integrators import IntegratorSpec
    from mcdea_sim.scenes import RunParams
    from mcdea_sim.sensor import LaserParams

    out = ["# Scene file reference", "",
           ("Every field a scene file can set, generated from the parameter classes the scene "
           "reader checks against: a value outside its range is refused with a message naming "
           "the field. Any field can also be set from the command line with "
           "`--set section.field=value` (for an effect, `effects.NAME.field`; for a drive, "
           "`drive.I.field`)."), ""]
    for title, cls in (("`device`", DeviceParams), ("`sensor`", LaserParams),
                       ("`run`", RunParams), ("`integrator`", IntegratorSpec)):
        out += [f"## {title}", "", *field_table(cls), ""]
    out += ["## `effects`", "",
            ("A scene lists the effects it simulates; only those are compiled. "
            "`NAME: {}` takes the defaults."), ""]
    for name, effect in effects.REGISTRY.items():
        out += [f"### `{name}`", "", _cell(getattr(effect, "summary", "") or ""), ""]
        table = field_table(effect.Params)
        out += (table if len(table) > 2 else ["No parameters."]) + [""]
    out += ["## `drive`", "",
            "`drive.I` and `drive.II`: one signal each, `{kind: KIND, ...}`, a voltage in V.", ""]
    for kind, cls in signals.SIGNALS.items():
        doc = (cls.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
        out += [f"### `{kind}`", "", _cell(doc), ""]
        table = field_table(cls)
        out += (table if len(table) > 2 else ["No fields."]) + [""]
    from mcdea_sim.changes import ENTRY_FIELDS, RAMP_FIELDS, RAMP_STEP
    out += ["## `changes`", "",
            (f"Parameter steps and ramps during the run ([the digital twin](../twin.md)): a list "
             f"of entries with fields {', '.join(f'`{f}`' for f in ENTRY_FIELDS)}: "
             "`{at: T, set: {KEY: VALUE}}` is a step at `T` s; `{at: T, ramp: {to: T1, set: "
             "{KEY: VALUE}, step: DT}}` moves KEY linearly from the value it holds at `T` to "
             f"VALUE at `T1`, in steps of `DT` s (default {RAMP_STEP:g} s; ramp fields "
             f"{', '.join(f'`{f}`' for f in RAMP_FIELDS)}). KEY is `device.FIELD` or "
             "`effects.EFFECT.FIELD` of the tables above (numeric fields of enabled effects; not "
             "options that choose code)."), ""]
    return "\n".join(out)


def on_files(files: Files, config) -> Files:
    files.append(File.generated(config, "reference/cli.md", content=cli_reference()))
    files.append(File.generated(config, "reference/scene-fields.md", content=scene_fields()))
    return files
