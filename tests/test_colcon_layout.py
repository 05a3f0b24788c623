"""``colcon build`` of a copy of the package in a temporary workspace puts the
executables where ``ros2 run`` looks (``lib/mcdea_ros``) and package.xml,
scenes, config, launch files and the URDF under ``share/mcdea_ros``; the built ``mcdea_sim_node``
starts with its defaults, publishes readings and exits cleanly on SIGINT."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
PACKAGE_ITEMS = ("package.xml", "setup.py", "setup.cfg", "resource", "mcdea_sim", "mcdea_ros",
                 "scenes", "config", "launch", "urdf")
EXECUTABLES = ("mcdea_sim_node", "mcdea_drive_node", "mcdea_amplitude_controller")
#: executables that share another's parameter file
MORE_EXECUTABLES = ("mcdea_sim_lifecycle_node", "mcdea_replay_node")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    if shutil.which("colcon", path=str(VENV_BIN)) is None:
        pytest.skip("colcon is not installed in the venv (test extra)")
    ws = tmp_path_factory.mktemp("colcon_ws")
    src = ws / "src" / "mcdea_ros"
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for item in PACKAGE_ITEMS:
        path = REPO / item
        if path.is_dir():
            shutil.copytree(path, src / item, ignore=ignore)
        else:
            shutil.copy2(path, src / item)
    cmd = [str(VENV_BIN / "colcon"), "--log-base", str(ws / "log"), "build",
           "--base-paths", str(ws / "src"), "--build-base", str(ws / "build"),
           "--install-base", str(ws / "install")]
    result = subprocess.run(cmd, check=False, cwd=ws, capture_output=True, text=True, timeout=300,
                            env=os.environ.copy())
    assert result.returncode == 0, result.stdout + result.stderr
    return ws / "install" / "mcdea_ros"


def test_layout(built):
    lib = built / "lib" / "mcdea_ros"
    for name in EXECUTABLES + MORE_EXECUTABLES:
        exe = lib / name
        assert exe.is_file(), f"{exe} missing; lib/mcdea_ros has {sorted(os.listdir(lib))}"
        assert os.access(exe, os.X_OK)
    share = built / "share" / "mcdea_ros"
    assert (share / "package.xml").read_text() == (REPO / "package.xml").read_text()
    shipped = {p.name for p in (REPO / "scenes").glob("*.yaml")}
    assert shipped and shipped <= {p.name for p in (share / "scenes").glob("*.yaml")}
    configs = {p.name for p in (REPO / "config").glob("*.yaml")}
    assert {f"{name}.yaml" for name in EXECUTABLES} <= configs
    assert configs <= {p.name for p in (share / "config").glob("*.yaml")}
    assert (built / "share" / "ament_index" / "resource_index" / "packages" / "mcdea_ros").is_file()
    # the launch files, as `ros2 launch mcdea_ros NAME` finds them, and the URDF
    launch_files = {p.name for p in (REPO / "launch").glob("*.launch.py")}
    assert launch_files and launch_files <= {p.name for p in (share / "launch").iterdir()}
    assert (share / "urdf" / "mcdea.urdf").read_text() == (REPO / "urdf" / "mcdea.urdf").read_text()


def _built_env(built: Path, tmp_path: Path) -> dict:
    """What ``. install/setup.sh`` sets for this package (the venv stays the
    ament prefix of rclpy itself)."""
    env = os.environ.copy()
    site = next((built / "lib").glob("python3*/site-packages"))
    env["PYTHONPATH"] = f"{site}{os.pathsep}{env.get('PYTHONPATH', '')}".rstrip(os.pathsep)
    env["AMENT_PREFIX_PATH"] = f"{built}{os.pathsep}{VENV_BIN.parent}"
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    return env


def test_built_node_runs(built, tmp_path):
    env = _built_env(built, tmp_path)
    probe = ("import mcdea_ros, mcdea_sim.scenes as s; print(mcdea_ros.__file__); "
             "print(s.scenes_dir())")
    where = subprocess.run([str(VENV_BIN / "python"), "-c", probe], check=False,
                           env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    module_file, scenes_dir = where.stdout.split()
    assert Path(module_file).is_relative_to(built), "the built copy is the one imported"
    assert Path(scenes_dir).is_relative_to(built / "share" / "mcdea_ros")

    # a subscriber process reading one laser message from the built node
    listener = (
        "import rclpy, sys\n"
        "from rclpy.qos import qos_profile_sensor_data\n"
        "from sensor_msgs.msg import Range\n"
        "rclpy.init(); n = rclpy.create_node('listener'); got = []\n"
        "n.create_subscription(Range, 'laser_I/range', got.append, qos_profile_sensor_data)\n"
        "while not got: rclpy.spin_once(n, timeout_sec=0.1)\n"
        "print('range', got[0].range, flush=True)\n")
    node = subprocess.Popen([str(built / "lib" / "mcdea_ros" / "mcdea_sim_node")], env=env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        heard = subprocess.run([str(VENV_BIN / "python"), "-c", listener], check=False, env=env, cwd=tmp_path,
                               capture_output=True, text=True, timeout=120)
        assert heard.returncode == 0 and "range 0.0" in heard.stdout, heard.stdout + heard.stderr
        time.sleep(0.2)
        node.send_signal(signal.SIGINT)
        out, _ = node.communicate(timeout=15)
    finally:
        if node.poll() is None:
            node.kill()
            node.wait()
    assert node.returncode == 0, out
    assert "ready" in out
