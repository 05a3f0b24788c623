"""``package.xml`` against the imports: every module the package imports
(``ast``: in functions too, nothing imported) that rosdep can resolve is an
``exec_depend``, and every ``exec_depend`` is imported; a module rosdep has
no key for is listed below with why. A rosdep install of a package.xml that
lacked ``threadpoolctl`` got a twin node that died on import."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [*(ROOT / "mcdea_sim").rglob("*.py"), *(ROOT / "mcdea_ros").rglob("*.py"),
           *(ROOT / "launch").glob("*.py")]

#: imported module -> its rosdep key (ROS packages are their own key)
ROSDEP_KEYS = {
    **{name: name for name in (
        "ament_index_python", "builtin_interfaces", "diagnostic_msgs", "launch", "launch_ros",
        "rcl_interfaces", "rclpy", "rosgraph_msgs", "sensor_msgs", "std_msgs", "std_srvs")},
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "numba": "python3-numba",
    "matplotlib": "python3-matplotlib",
    "mcap_ros2": "mcap-ros2-support",     # a pip key of rosdep (rosdistro's python.yaml)
    "mcap": "mcap-ros2-support",          # required by mcap-ros2-support
}
#: imported modules rosdep has no key for (rosdistro's python.yaml, 2026-08), and why
NO_ROSDEP_KEY = {
    "rerun": "rerun-sdk: pip only (setup.py install_requires)",
    "threadpoolctl": "pip only; the twin runs without it (mcdea_sim/studies/twin/filter.py)",
    "llvmlite": "numba's own (installed with python3-numba)",
    "dask": "the campaign extra, pip only", "distributed": "the campaign extra, pip only",
    "xarray": "the campaign extra, pip only", "zarr": "the campaign extra, pip only",
    "lz4": "others' lz4 MCAP chunks, pip only", "zstandard": "others' zstd MCAP chunks, pip only",
    "bench_accuracy": "benchmarks/ of the checkout (not shipped)",
}
#: exec_depends no import names: what they are for
USED_OTHERWISE = {
    "lifecycle_msgs": "rclpy.lifecycle (the managed device node)",
}
OWN = {"mcdea_sim", "mcdea_ros", "__future__"}


def imported() -> dict[str, set[str]]:
    """Top-level module -> the files importing it (the standard library and our own left out)."""
    found: dict[str, set[str]] = {}
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top not in OWN:
                    found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    # message and service types named in the interface table (imported by name)
    table = (ROOT / "mcdea_sim" / "interface.py").read_text(encoding="utf-8")
    for package in re.findall(r'"([a-z_]+)/(?:msg|srv)/[A-Za-z0-9]+"', table):
        found.setdefault(package, set()).add("mcdea_sim/interface.py")
    return found


def exec_depends() -> set[str]:
    return {e.text.strip() for e in ET.parse(ROOT / "package.xml").getroot().iter("exec_depend")}


def test_every_import_is_a_rosdep_key_of_package_xml_or_says_why_not():
    modules = imported()
    unknown = set(modules) - set(ROSDEP_KEYS) - set(NO_ROSDEP_KEY)
    assert not unknown, {m: sorted(modules[m]) for m in unknown}
    wanted = {ROSDEP_KEYS[m] for m in modules if m in ROSDEP_KEYS}
    declared = exec_depends()
    assert wanted - declared == set(), f"imported, not in package.xml: {wanted - declared}"
    assert declared - wanted - set(USED_OTHERWISE) == set(), declared - wanted


def test_the_twin_node_imports_without_threadpoolctl():
    """No rosdep key: a colcon install may lack it; the twin must still start."""
    code = ("import sys; sys.modules['threadpoolctl'] = None\n"
            "import mcdea_ros.twin_node, mcdea_sim.studies.twin.filter as f\n"
            "assert f.threadpoolctl is None\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
