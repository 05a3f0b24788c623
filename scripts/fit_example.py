#!/usr/bin/env python3
"""Write the README's example recording for ``mcdea-sim fit``: a "rig" bag
as someone else's recorder would write it (``mcap_ros2.writer``, only the
command and laser topics, no metadata of ours), from our simulator with
g = 1.2 mm and eta = 450 Pa s, five voltage steps over 1 s, both lasers at
1 kHz with 3 um noise and 2 um resolution (tests/fit_data.py).

Usage: ``.venv/bin/python scripts/fit_example.py rig.mcap``, then
``mcdea-sim fit rig.mcap --scene paper_case_a --params device.gap,effects.viscosity.eta``
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fit_data as fd

TRUTH = {"device.gap": 1.2e-3, "effects.viscosity.eta": 450.0}


def main() -> int:
    if len(sys.argv) != 2 or not sys.argv[1].endswith(".mcap"):
        print("usage: fit_example.py OUT.mcap", file=sys.stderr)
        return 2
    samples = fd.simulate(TRUTH)
    readings = fd.laser(samples, 3e-6, 2e-6, seed=1)
    fd.write_foreign_bag(sys.argv[1], [samples.t, samples.t], readings, fd.STEP_COMMANDS)
    print(f"{sys.argv[1]}: {len(samples)} readings per laser, {len(fd.STEP_COMMANDS)} commands, "
          f"true values {TRUTH}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
