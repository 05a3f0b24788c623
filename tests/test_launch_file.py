"""The launch files, checked without ROS's ``launch`` (not installable
from PyPI here): each parses, defines ``generate_launch_description``,
declares every launch argument it reads, and every executable, package and
parameter file it names exists and is installed by setup.py (setup.py run
with setuptools.setup captured, so its own globs say what is installed).
tests/test_colcon_layout.py checks the same names in a colcon build."""

from __future__ import annotations

import ast
import os
import runpy
import xml.etree.ElementTree as ET
from pathlib import Path
from unittest import mock

import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((REPO / "launch").glob("*.launch.py"))
PACKAGE = "mcdea_ros"


def installed() -> dict:
    """setup.py's data_files (directory -> files) and console scripts."""
    with mock.patch("setuptools.setup") as setup:
        cwd = os.getcwd()
        os.chdir(REPO)
        try:
            runpy.run_path(str(REPO / "setup.py"), run_name="__main__")
        finally:
            os.chdir(cwd)
    kwargs = setup.call_args.kwargs
    data = {directory: [Path(f).as_posix() for f in files] for directory, files in kwargs["data_files"]}
    scripts = {entry.split("=")[0].strip() for entry in kwargs["entry_points"]["console_scripts"]}
    return {"data": data, "scripts": scripts}


def calls(tree: ast.AST, name: str) -> list[ast.Call]:
    """Calls of ``name(...)`` (a bare name or an attribute)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            if (isinstance(func, ast.Name) and func.id == name) or (
                    isinstance(func, ast.Attribute) and func.attr == name):
                found.append(node)
    return found


def constant(tree: ast.Module, node: ast.AST):
    """A literal, or a module-level NAME = literal it refers to."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        for stmt in tree.body:
            if (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1
                    and isinstance(stmt.targets[0], ast.Name) and stmt.targets[0].id == node.id):
                return constant(tree, stmt.value)
    raise AssertionError(f"not a literal: {ast.dump(node)}")


def keyword(call: ast.Call, name: str):
    return next((k.value for k in call.keywords if k.arg == name), None)


def test_there_is_a_launch_file():
    assert [p.name for p in LAUNCH_FILES] == ["mcdea.launch.py"]


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_names_what_is_installed(path):
    source = path.read_text()
    tree = ast.parse(source, filename=str(path))
    compile(tree, str(path), "exec")
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    setup = installed()
    assert f"launch/{path.name}" in setup["data"][f"share/{PACKAGE}/launch"]

    # nodes: our executables are console scripts (colcon installs them under
    # lib/mcdea_ros); another package's must be a dependency in package.xml
    depends = {e.text for e in ET.parse(REPO / "package.xml").getroot()
               if e.tag in ("exec_depend", "depend")}
    nodes = calls(tree, "Node")
    assert len(nodes) >= 2
    executables = set()
    for node in nodes:
        package = constant(tree, keyword(node, "package"))
        executable = constant(tree, keyword(node, "executable"))
        if package == PACKAGE:
            assert executable in setup["scripts"], executable
            executables.add(executable)
        else:
            assert package in depends, f"{package} is not in package.xml"
    assert {"mcdea_sim_node", "mcdea_drive_node"} <= executables

    # parameter files: each exists in config/ and is installed under share/mcdea_ros/config
    yaml_files = {n.value for n in ast.walk(tree)
                  if isinstance(n, ast.Constant) and isinstance(n.value, str)
                  and n.value.endswith(".yaml")}
    assert {"mcdea_sim_node.yaml", "mcdea_drive_node.yaml"} <= yaml_files
    for name in yaml_files:
        assert (REPO / "config" / name).is_file(), name
        assert f"config/{name}" in setup["data"][f"share/{PACKAGE}/config"], name
    assert ast.unparse(calls(tree, "get_package_share_directory")[0].args[0]) == "PACKAGE"
    assert constant(tree, ast.Name(id="PACKAGE")) == PACKAGE

    # a parameter set in the launch file is one its node's parameter file lists
    import yaml
    for node in nodes:
        parameters = keyword(node, "parameters")
        files = [n.value for n in ast.walk(parameters)
                 if isinstance(n, ast.Constant) and str(n.value).endswith(".yaml")]
        listed = set()
        for name in files:
            listed |= set(yaml.safe_load((REPO / "config" / name).read_text())["/**"]
                          ["ros__parameters"])
        for mapping in (n for n in ast.walk(parameters) if isinstance(n, ast.Dict)):
            for key in mapping.keys:
                assert constant(tree, key) in listed | {"use_sim_time"}, constant(tree, key)

    # every launch argument read is declared
    declared = {constant(tree, c.args[0]) for c in calls(tree, "DeclareLaunchArgument")}
    used = {constant(tree, c.args[0]) for c in calls(tree, "LaunchConfiguration")}
    assert used <= declared, used - declared


def test_the_urdf_and_the_launch_files_are_installed():
    data = installed()["data"]
    assert "urdf/mcdea.urdf" in data[f"share/{PACKAGE}/urdf"]
    assert (REPO / "urdf" / "mcdea.urdf").is_file()
