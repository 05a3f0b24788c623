"""The environment check of scripts/setup.sh: the installed versions against the lock."""

from __future__ import annotations

import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "lock.txt"
CHECK = ROOT / "scripts" / "check_lock.py"


def check(lock: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CHECK), str(lock)], check=False,
                          capture_output=True, text=True)


def test_this_environment_is_the_lock():
    result = check(LOCK)
    assert result.returncode == 0, result.stderr


def test_a_version_other_than_the_pin_is_named(tmp_path):
    numpy = metadata.version("numpy")
    text = LOCK.read_text()
    assert f"\nnumpy=={numpy}\n" in text
    lock = tmp_path / "lock.txt"
    lock.write_text(text.replace(f"\nnumpy=={numpy}\n", "\nnumpy==1.0.0\n"))
    result = check(lock)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        f"setup: numpy {numpy} is installed, {lock} pins 1.0.0"]


def test_a_package_the_lock_does_not_name_is_named(tmp_path):
    lock = tmp_path / "lock.txt"
    lock.write_text(re.sub(r"(?m)^pyyaml==.*\n", "", LOCK.read_text()))
    result = check(lock)
    assert result.returncode == 1
    assert re.fullmatch(r"setup: pyyaml \S+ is installed but not pinned in .*", result.stderr.strip())


def test_a_ros_wheels_own_metadata_is_part_of_the_wheel():
    # ros-rclpy installs rclpy's egg-info too; it must not count as a second,
    # unpinned installation (and the wheel itself must be pinned)
    assert metadata.version("rclpy") == metadata.version("ros-rclpy")
    assert f"\nros-rclpy=={metadata.version('ros-rclpy')}\n" in LOCK.read_text()
