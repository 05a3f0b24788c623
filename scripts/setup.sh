#!/usr/bin/env bash
# Set up everything from a fresh clone: a virtual environment in .venv with
# the core, the ROS 2 wheels from PyPI and the test tools. Idempotent.
# --bench: also the compiled peers of the accuracy benchmark (heyoka,
# numbalsoda; numbalsoda needs gfortran, installed with apt-get when missing).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check 'pip>=23' 'setuptools>=64,<80' wheel
# --use-pep517: without it pip falls back to `setup.py develop`, which puts the
# console scripts where setup.cfg sends them for ros2 run (.venv/lib/mcdea_ros)
# instead of .venv/bin
.venv/bin/python -m pip install --quiet --disable-pip-version-check --use-pep517 -e '.[ros,test,figures,campaign]'
if [ "${1:-}" = "--bench" ]; then
  .venv/bin/python -m pip install --quiet --disable-pip-version-check 'heyoka>=7'
  if ! command -v gfortran >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gfortran) >/dev/null \
      || echo "setup: could not install gfortran; numbalsoda rows will be absent" >&2
  fi
  if command -v gfortran >/dev/null 2>&1; then
    .venv/bin/python -m pip install --quiet --disable-pip-version-check 'numbalsoda>=0.3' \
      || echo "setup: numbalsoda did not build; its rows will be absent" >&2
  fi
fi
