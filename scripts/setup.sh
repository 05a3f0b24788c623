#!/usr/bin/env bash
# Set up everything from a fresh clone: a virtual environment in .venv with
# the core, the ROS 2 wheels from PyPI and the test tools. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check 'pip>=23' 'setuptools>=64,<80' wheel
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e '.[ros,test,figures]'
