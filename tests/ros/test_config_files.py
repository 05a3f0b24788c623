"""The shipped parameter files (config/*.yaml) list exactly the parameters
each node declares, with the declared defaults, and the live ones are
exactly those the device node takes while it runs (read from the nodes
themselves: the managed device node declares its parameters without
compiling anything; the drive and controller nodes are cheap to build)."""

from __future__ import annotations

from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

pytestmark = pytest.mark.ros

CONFIG = Path(__file__).resolve().parents[2] / "config"


def node_classes():
    from mcdea_ros.amplitude_controller import AmplitudeController
    from mcdea_ros.drive_node import DriveNode
    from mcdea_ros.lifecycle_node import ManagedSimNode
    from mcdea_ros.resonance_node import ResonanceNode
    return {"mcdea_sim_node.yaml": ManagedSimNode, "mcdea_drive_node.yaml": DriveNode,
            "mcdea_amplitude_controller.yaml": AmplitudeController,
            "mcdea_resonance_node.yaml": ResonanceNode}


def declared(name: str, domain: int, args: list[str]) -> tuple[dict, set]:
    """The parameters a node declares (values, names of the live ones),
    started with ``args`` as a node process would be."""
    ctx = rclpy.Context()
    rclpy.init(args=args, context=ctx, domain_id=domain)
    try:
        node = node_classes()[name](context=ctx)
        try:
            names = [n for n in node._parameters
                     if n not in ("use_sim_time", "start_type_description_service")]
            return ({n: node.get_parameter(n).value for n in names},
                    {n for n in names if not node.describe_parameter(n).read_only})
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("name", ["mcdea_sim_node.yaml", "mcdea_drive_node.yaml",
                                  "mcdea_amplitude_controller.yaml", "mcdea_resonance_node.yaml"])
def test_parameter_file_lists_every_parameter_with_its_default(ros_domain, name):
    import yaml
    path = CONFIG / name
    listed = set(yaml.safe_load(path.read_text())["/**"]["ros__parameters"])
    defaults, live = declared(name, ros_domain, [])
    assert listed == set(defaults)
    # the file read by ROS itself (rcl's parser, as --params-file is): the same values
    from_file, _ = declared(name, ros_domain, ["--ros-args", "--params-file", str(path)])
    for key, value in defaults.items():
        assert from_file[key] == value and type(from_file[key]) is type(value), key
    if name == "mcdea_sim_node.yaml":
        from mcdea_ros.sim_node import LIVE_PARAMETERS
        assert live == set(LIVE_PARAMETERS)
        marked = {line.split(":")[0].strip() for line in path.read_text().splitlines()
                  if "(live)" in line and not line.lstrip().startswith("#")}
        assert marked == live
