#!/usr/bin/env bash
# Refresh the pinned list requirements/lock.txt from setup.py (requirements
# and every extra) and requirements/tools.in, for CPython 3.11 on x86_64 Linux.
#   bash scripts/lock.sh                           # keep today's pins, add what setup.py gained
#   bash scripts/lock.sh --upgrade-package numba   # one package to its newest, the rest kept
#   bash scripts/lock.sh --upgrade                 # every package to its newest
# Always wheels only (but requirements/source-builds.txt). Run it when
# setup.py's requirements change or to take newer releases on purpose, then
# run bash scripts/test.sh in a fresh clone before committing the lock.
# The resolver is uv (pinned below), run from a throwaway environment.
set -euo pipefail
cd "$(dirname "$0")/.."
UV_VERSION=0.13.15
TOOLS="${TMPDIR:-/tmp}/mcdea-lock-tools"
PYTHON=${PYTHON:-python3.11}
if [ ! -x "$TOOLS/bin/uv" ] || [ "$("$TOOLS/bin/uv" --version | cut -d' ' -f2)" != "$UV_VERSION" ]; then
  "$PYTHON" -m venv "$TOOLS"
  "$TOOLS/bin/python" -m pip install --quiet --disable-pip-version-check "uv==$UV_VERSION"
fi
mapfile -t SOURCE_BUILDS < <(grep -vE '^\s*(#|$)' requirements/source-builds.txt)
LOCK=requirements/lock.txt
compile() {
  "$TOOLS/bin/uv" pip compile setup.py requirements/tools.in --all-extras \
    --python-version 3.11 --python-platform x86_64-manylinux_2_28 \
    --custom-compile-command "bash scripts/lock.sh" --quiet "$@"
}
# Every other package must come as a wheel: resolve, forbid source builds of
# every package found, resolve again (a version without a wheel is then passed
# over), until the set of names stops changing.
args=()
names=""
# uv keeps the versions of an existing output file unless told to upgrade
[ -f "$LOCK" ] && cp "$LOCK" "$LOCK.new"
for _ in 1 2 3 4; do
  compile "${args[@]}" "$@" -o "$LOCK.new"
  new=$(grep -oE '^[A-Za-z0-9._-]+' "$LOCK.new" | sort -u)
  [ "$new" = "$names" ] && break
  names=$new
  args=()
  for name in $names; do
    [[ " ${SOURCE_BUILDS[*]} mcdea-ros " == *" $name "* ]] || args+=(--only-binary "$name")
  done
done
mv "$LOCK.new" "$LOCK"
echo "lock: $(grep -cE '^[A-Za-z0-9]' "$LOCK") packages pinned in $LOCK"
