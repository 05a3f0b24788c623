#!/usr/bin/env bash
# Set up from a fresh clone and show the device working: the device node on
# paper case (a) driven by the drive node (1.74 kV + 1.74 kV at 63 Hz on
# membrane I), with a status line every few seconds (simulation time,
# real-time factor, readings, commands, displacements). Ctrl-C stops both.
#   bash scripts/run.sh                      # device + drive, status lines
#   bash scripts/run.sh --bare [ROS ARGS]    # the device node alone, as deployed
#   STATUS_PERIOD=5 bash scripts/run.sh      # a status line every 5 s
#   RUN_SKIP_SETUP=1 bash scripts/run.sh     # .venv is set up already (the test does this)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${RUN_SKIP_SETUP:-}" ]; then
  bash scripts/setup.sh
fi
source scripts/env.sh
if [ "${1:-}" = "--bare" ]; then
  shift
  exec .venv/bin/mcdea_sim_node "$@"
fi
.venv/bin/mcdea_drive_node --ros-args -p scene:=paper_case_a &
drive=$!
# the drive node stops with the device (Ctrl-C reaches both; this covers the rest)
trap 'kill -INT "$drive" 2>/dev/null || true; wait "$drive" 2>/dev/null || true' EXIT
.venv/bin/mcdea_sim_node --ros-args -p status_period:="${STATUS_PERIOD:-2.0}" "$@"
