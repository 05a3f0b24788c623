"""Check that the environment holds exactly the versions of requirements/lock.txt.

Run by scripts/setup.sh with the environment's own Python (argument: the
lock file, default requirements/lock.txt). Exit 0 when every
installed distribution is pinned in the lock at the installed version (the
package itself excepted; a pinned package may be absent, as the optional
peers are when they could not be installed); otherwise one
line per difference on stderr and exit 1, so a set-up cannot hide an
unpinned upgrade or a package installed by hand.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

#: this project's own distribution (installed editable from the checkout)
OWN = "mcdea-ros"


def canonical(name: str) -> str:
    """PEP 503 normalised name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: Path) -> dict[str, str]:
    pins = {}
    for line in path.read_text().splitlines():
        match = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)", line)
        if match:
            pins[canonical(match.group(1))] = match.group(2)
    return pins


def main(argv: list[str]) -> int:
    lock = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parents[1] / "requirements" / "lock.txt"
    pins = read_lock(lock)
    distributions = list(metadata.distributions())
    # A ROS wheel (ros-rclpy) also installs its package's own egg-info
    # (rclpy-9.1.2-py3.11.egg-info), listed in the wheel's RECORD: that is part
    # of the pinned wheel, not a second installation.
    carried = {Path(str(file)).parts[0] for dist in distributions for file in dist.files or ()
               if str(file).split("/")[0].endswith(".egg-info")
               and Path(str(dist._path)).name != str(file).split("/")[0]}  # _path: the metadata directory
    installed = {canonical(dist.metadata["Name"]): dist.version for dist in distributions
                 if Path(str(dist._path)).name not in carried}
    problems = []
    for name, version in sorted(installed.items()):
        if name == OWN:
            continue
        if name not in pins:
            problems.append(f"{name} {version} is installed but not pinned in {lock}")
        elif pins[name] != version:
            problems.append(f"{name} {version} is installed, {lock} pins {pins[name]}")
    for problem in problems:
        print(f"setup: {problem}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
