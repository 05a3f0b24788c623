#!/usr/bin/env bash
# Screenshots of a Rerun recording as the installed viewer draws it:
#   bash scripts/screenshots.sh FILE.rrd OUT_DIR [--window 1600x1000] [--wait SECONDS]
# Writes OUT_DIR/viewer.png (the whole window), one PNG per view and
# views.json. The native viewer runs under Xvfb with Mesa's software Vulkan
# (lavapipe; the gl renderer fails there), and the viewer saves the images
# itself (a grab of the X window would be black).
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: bash scripts/screenshots.sh FILE.rrd OUT_DIR [--window WxH] [--wait SECONDS]" >&2
  exit 2
fi
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
bash "$ROOT/scripts/install_viewer_deps.sh"
PYTHON="$ROOT/.venv/bin/python"
[ -x "$PYTHON" ] || PYTHON=python3
# a private X server for this run (-a: the first free display number); the pointer
# starts at the centre of the screen, so a screen twice the window's size keeps it
# off the window (no hover tooltip in the pictures) for windows up to 1800x1200
exec xvfb-run -a -s "-screen 0 3600x2400x24" "$PYTHON" -m mcdea_sim.viz.screenshots "$@"
