#!/usr/bin/env bash
# Set up from a fresh clone and run the device node on its default scene
# (paper case a, real time). Ctrl-C stops it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
exec .venv/bin/mcdea_sim_node "$@"
