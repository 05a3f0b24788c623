"""mkdocs hooks: pages generated from the code at build time, so they cannot drift.

``reference/cli.md``: every ``mcdea-sim`` subcommand's ``--help``, from the
parser itself. ``reference/scene-fields.md``: every field a scene file can
set (device, sensor, run, integrator, each effect, each signal kind) with
its unit, default, allowed range and meaning, from the parameter
dataclasses the scene reader checks against. ``reference/ros-interface.md``:
every topic, service and recorded channel of the package, from the one
table the nodes create them from (``mcdea_sim/interface.py``), each
described by the ``#:`` comment above its entry. ``reference/node-parameters.md``:
every parameter of the device, drive and controller nodes, read from the
nodes themselves (created, not configured: nothing compiles). ``changelog.md``:
``CHANGELOG.md`` at the repository's root, as it is.
"""

from __future__ import annotations

import argparse
import dataclasses
import re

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


def _comments(module) -> dict[str, str]:
    """The ``#:`` comment block above each module-level assignment, by name."""
    import ast
    import inspect

    source = inspect.getsource(module)
    lines = source.splitlines()
    found = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
            i, text = node.lineno - 2, []
            while i >= 0 and lines[i].lstrip().startswith("#:"):
                text.insert(0, lines[i].lstrip()[2:].strip())
                i -= 1
            text = re.sub(r":\w+:`([^`]+)`", r"`\1`", " ".join(text)).replace("``", "`")
            found[node.targets[0].id] = text[:1].upper() + text[1:]
    return found


def _qos(qos) -> str:
    depth = "system default depth" if qos.history == "system_default" else f"{qos.history} {qos.depth}"
    return f"{qos.reliability}, {qos.durability}, {depth}".replace("_", " ")


def ros_interface() -> str:
    from mcdea_sim import interface

    notes = _comments(interface)
    out = ["# ROS interface reference", "",
           ("Generated from `mcdea_sim/interface.py`, the table every node of the package creates "
            "its publishers, subscriptions and services from, and the recorder its channels. "
            "Relative names resolve in the node's namespace (`-r __ns:=/left`), `~/` names under "
            "the node's name. [The device on ROS 2](../ros.md) explains how to use them."), "",
           "## Topics", "", "| topic | type | QoS | what |", "|---|---|---|---|"]
    for name, value in vars(interface).items():
        group = value if isinstance(value, tuple) else (value,)
        if name == "TOPICS" or not group or not all(isinstance(t, interface.Topic) for t in group):
            continue
        topics = ", ".join(f"`{t.name}`" for t in group)
        out.append(f"| {topics} | `{group[0].msgtype}` | {_qos(group[0].qos)} | "
                   f"{_cell(notes.get(name, ''))} |")
    out += ["", "## Services of the device node", "", "| service | type | what |", "|---|---|---|"]
    out += [f"| `{s.name}` | `{s.srvtype}` | {_cell(s.what)} |" for s in interface.SERVICES]
    out += ["", "## Recorded channels", "",
            _cell(notes.get("CHANNELS", "")), "",
            "| topic | schema | role | side |", "|---|---|---|---|"]
    out += [f"| `{c.topic}` | `{c.schema}` | {c.role} | "
            f"{'' if c.side is None else interface.SIDES[c.side]} |" for c in interface.CHANNELS]
    out += ["", "The data of an `applied_command` topic message, in order: "
            + ", ".join(f"`{f}`" for f in interface.DEVICE_APPLIED_FIELDS)
            + "; of a recorded `/mcdea/applied_command` message: "
            + ", ".join(f"`{f}`" for f in interface.APPLIED_FIELDS) + ".", ""]
    return "\n".join(out)


#: the nodes whose parameters the reference lists: built without compiling
#: anything (the managed device node declares its parameters unconfigured)
PARAMETER_NODES = (
    ("mcdea_sim_node", "mcdea_ros.lifecycle_node", "ManagedSimNode", "mcdea_sim_node.yaml"),
    ("mcdea_drive_node", "mcdea_ros.drive_node", "DriveNode", "mcdea_drive_node.yaml"),
    ("mcdea_amplitude_controller", "mcdea_ros.amplitude_controller", "AmplitudeController",
     "mcdea_amplitude_controller.yaml"),
    ("mcdea_resonance_node", "mcdea_ros.resonance_node", "ResonanceNode",
     "mcdea_resonance_node.yaml"),
)


def _declared_parameters(module: str, cls: str, ctx) -> list[dict]:
    import importlib

    node = getattr(importlib.import_module(module), cls)(context=ctx)
    try:
        rows = []
        for name in node._parameters:
            if name in ("use_sim_time", "start_type_description_service"):
                continue
            d = node.describe_parameter(name)
            allowed = ""
            if d.floating_point_range:
                r = d.floating_point_range[0]
                allowed = f"{r.from_value:g} .. {r.to_value:g}"
            elif d.integer_range:
                r = d.integer_range[0]
                allowed = f"{r.from_value} .. {r.to_value}"
            if d.additional_constraints:
                allowed = d.additional_constraints
            rows.append({"name": name, "default": node.get_parameter(name).value,
                         "allowed": allowed, "live": not d.read_only,
                         "description": d.description.replace(" (set at start-up)", "")})
        return rows
    finally:
        node.destroy_node()


def node_parameters() -> str:
    """Every parameter each node declares, read from the nodes themselves."""
    import os
    import random

    out = ["# Node parameters reference", "",
           ("Generated from the nodes themselves when the site is built: each node is created "
            "(without compiling anything) and every parameter it declares is listed with its "
            "default, allowed values, whether it changes while the node runs (`ros2 param set`), "
            "and its description. The files in `config/` list the same parameters with the same "
            "defaults (`--ros-args --params-file config/NAME.yaml`). How to use them: "
            "[the device on ROS 2](../ros.md)."), ""]
    try:
        import rclpy
    except ImportError as exc:   # a docs build outside the ROS environment
        return "\n".join(out + [(f"Not generated here: rclpy cannot be imported ({exc}); build "
                                 "the site after `source scripts/env.sh`."), ""])
    ctx = rclpy.Context()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(args=[], context=ctx, domain_id=random.randint(101, 200))
    try:
        for executable, module, cls, yaml_name in PARAMETER_NODES:
            out += [f"## `{executable}`", "", f"Parameter file: `config/{yaml_name}`.", "",
                    "| parameter | default | allowed | live | description |",
                    "|---|---|---|---|---|"]
            for row in _declared_parameters(module, cls, ctx):
                out.append(f"| `{row['name']}` | `{row['default']!r}` | {_cell(row['allowed'])} | "
                           f"{'yes' if row['live'] else ''} | {_cell(row['description'])} |")
            out.append("")
    finally:
        rclpy.try_shutdown(context=ctx)
    return "\n".join(out)


def changelog(config) -> str:
    """``CHANGELOG.md`` at the repository's root, as the site's changelog page."""
    from pathlib import Path

    return (Path(config["config_file_path"]).parent / "CHANGELOG.md").read_text()


#: a Sphinx role in a docstring as mkdocstrings renders it (``:class:`X` `` becomes
#: ``:class:<code>X</code>``): the API pages show it as a link where the name is
#: documented on the site, as code where it is not
SPHINX_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|obj|exc|const):<code>(~?)([\w.]+)</code>")


def on_page_content(html: str, page, **kwargs) -> str:
    """On the API pages: Sphinx roles of the docstrings as cross-references."""
    module = re.search(r"^::: ([\w.]+)", page.markdown or "", re.MULTILINE)
    if module is None:
        return html

    def link(match: re.Match) -> str:
        short, name = match.group(1), match.group(2)
        shown = name.rsplit(".", 1)[-1] if short else name.lstrip(".")
        identifier = name if name.startswith("mcdea_sim") else f"{module.group(1)}.{name.lstrip('.')}"
        return f'<autoref identifier="{identifier}" optional><code>{shown}</code></autoref>'

    return SPHINX_ROLE.sub(link, html)


def on_files(files: Files, config) -> Files:
    files.append(File.generated(config, "reference/node-parameters.md", content=node_parameters()))
    files.append(File.generated(config, "reference/ros-interface.md", content=ros_interface()))
    files.append(File.generated(config, "reference/cli.md", content=cli_reference()))
    files.append(File.generated(config, "reference/scene-fields.md", content=scene_fields()))
    files.append(File.generated(config, "changelog.md", content=changelog(config)))
    return files
