#!/usr/bin/env python3
"""The table of docs/calibration.md from two reports of ``mcdea-sim calibrate``.

    mcdea-sim calibrate paper --set device.gap=1.35e-3 --set device.mass=1.35e-3 \\
        --set effects.viscosity.eta=550 --out before.json
    mcdea-sim calibrate paper --out after.json
    .venv/bin/python scripts/calibration_table.py before.json after.json

prints one Markdown row per target: the published number (and the
experiment's, where published), ours before and after (a missing
bifurcation says so, with the stand-in value), whether the goal is met,
and the command that measures it after.
"""

from __future__ import annotations

import json
import sys


def _ours(row: dict) -> str:
    if row["ours"] is None:
        return f"none ({row['failure']})"
    value = row["ours"]
    text = f"{value:.3g}" if abs(value) < 10 else f"{value:.2f}"
    if not row["exists"]:
        text = f"**none** ({row['failure']}; nearest {text})"
    return text + (" yes" if row["met"] else " no")


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    reports = []
    for path in argv:
        with open(path, encoding="utf-8") as f:
            reports.append(json.load(f))
    before, after = reports
    rows_before = {r["name"]: r for r in before["rows"]}
    print("| target | source | published (measured) | tolerance | ours before | ours after | command (after) |")
    print("|---|---|---|---|---|---|---|")
    for row in after["rows"]:
        old = rows_before[row["name"]]
        published = f"{row['published']:g}"
        if row["measured"] is not None:
            published += f" ({row['measured']:g})"
        print(f"| {row['name']} | {row['source']} | {published} | {row['tolerance']:.3g} | "
              f"{_ours(old)} | {_ours(row)} | `{row['command']}` |")
    for label, report in (("before", before), ("after", after)):
        met = sum(r["met"] for r in report["rows"] if r["weight"] > 0)
        fitted = sum(r["weight"] > 0 for r in report["rows"])
        chi2 = sum(r["residual"] ** 2 + r["existence_residual"] ** 2 for r in report["rows"])
        print(f"\n{label}: {met} of {fitted} fitted targets met, sum of squared residuals {chi2:.3g}",
              end="")
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
