#!/usr/bin/env bash
# Set up from a fresh clone and run the test suite (the fast default set;
# pass -m slow for the long validation runs). CI runs exactly this.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --bench
source scripts/env.sh
.venv/bin/python -m pytest "$@"
