#!/usr/bin/env bash
# Set up everything from a fresh clone: a virtual environment in .venv with
# the core, the ROS 2 wheels from PyPI, the test and documentation tools.
# Idempotent. Every version comes from requirements/lock.txt (refresh it with
# bash scripts/lock.sh), every package as a wheel except the few listed in
# requirements/source-builds.txt, and the environment is checked against the
# lock at the end (scripts/check_lock.py): a difference fails the set-up.
#   --bench: also the compiled peers of the accuracy benchmark, heyoka and
#   numbalsoda (gfortran from apt-get for it). They are optional: one that
#   cannot be installed is said in one line and the set-up goes on.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
LOCK=requirements/lock.txt
LOG=$(mktemp "${TMPDIR:-/tmp}/mcdea-setup.XXXXXX")
trap 'rm -f "$LOG"' EXIT
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
mapfile -t SOURCE_BUILDS < <(grep -vE '^\s*(#|$)' requirements/source-builds.txt)
NO_BINARY=()
for name in "${SOURCE_BUILDS[@]}"; do NO_BINARY+=(--no-binary "$name"); done
# pinned versions only (-c), wheels only but the declared source builds, and
# no build isolation: what builds here uses the pinned setuptools, not the newest
PIP=(.venv/bin/python -m pip install --quiet --disable-pip-version-check --constraint "$LOCK"
     --only-binary :all: "${NO_BINARY[@]}" --no-build-isolation)

# the package pip could not install, from its own messages (for the one-line summary)
failed_package() {
  grep -oE "(requirement|distribution found for|Failed to build|Failed building wheel for|building wheel for) [A-Za-z0-9._-]+" "$LOG" \
    | awk '{print $NF}' | head -1 || true
}
install() {  # install REQUIRED|OPTIONAL WHAT-IT-IS-FOR PACKAGES...
  local kind=$1 purpose=$2
  shift 2
  if "${PIP[@]}" "$@" 2>"$LOG"; then
    return 0
  fi
  local name
  name=$(failed_package)
  if [ "$kind" = OPTIONAL ]; then
    echo "setup: could not install ${name:-$*}; $purpose" >&2
    return 1
  fi
  cat "$LOG" >&2
  echo "setup: could not install ${name:-the required packages} (required: $purpose); pip's message is above" >&2
  exit 1
}

install REQUIRED "the installers" pip setuptools wheel
# --use-pep517: without it pip falls back to `setup.py develop`, which puts the
# console scripts where setup.cfg sends them for ros2 run (.venv/lib/mcdea_ros)
# instead of .venv/bin
install REQUIRED "the package and its extras" --use-pep517 -e '.[ros,test,figures,campaign,docs]'
if [ "${1:-}" = "--bench" ]; then
  install OPTIONAL "the accuracy benchmark's heyoka rows will be absent" heyoka || true
  if ! command -v gfortran >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gfortran) >/dev/null 2>&1 \
      || echo "setup: could not install gfortran with apt-get" >&2
  fi
  if ! command -v gfortran >/dev/null 2>&1; then
    echo "setup: no gfortran to build numbalsoda; the accuracy benchmark's numbalsoda rows will be absent" >&2
  elif .venv/bin/python -c "import numbalsoda" 2>/dev/null; then
    :  # built before
  elif install OPTIONAL "the accuracy benchmark's numbalsoda rows will be absent" scikit-build cmake ninja; then
    install OPTIONAL "the accuracy benchmark's numbalsoda rows will be absent" numbalsoda || true
  fi
fi
.venv/bin/python scripts/check_lock.py "$LOCK"
