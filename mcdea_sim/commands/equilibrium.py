"""``mcdea-sim equilibrium``: the rest state and the linear mode frequencies."""

from __future__ import annotations

from .. import scenes, status
from ..model import mode_kind
from .base import Command, scene_overrides


class EquilibriumCommand(Command):
    name = "equilibrium"
    position = 20
    help = "rest state and linear mode frequencies"
    description = "Print the no-voltage rest state and the linear mode frequencies."

    def add_arguments(self, p) -> None:
        p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
        p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field")
        p.add_argument("--json", action="store_true", help="print JSON")

    def run(self, args) -> int:
        scene = scenes.load(args.scene, scene_overrides(args.set))
        model = scene.model()
        rest = scene.equilibrium((0.0, 0.0), model)
        freqs, shapes = model.linear_modes(rest)
        result = {
            "scene": scene.name,
            "rest": {"d_I_m": rest[0], "d_II_m": rest[1],
                     "gap_m": scene.device.gap + rest[0] - rest[1]},
            "modes": [{"frequency_hz": float(f), "mode": mode_kind(shapes[:, i]),
                       "shape": [float(x) for x in shapes[:, i]]} for i, f in enumerate(freqs)],
        }
        if args.json:
            print(status.dumps(result))
        else:
            print(f"scene {scene.name}: rest d_I = {rest[0] * 1e3:.6f} mm, "
                  f"d_II = {rest[1] * 1e3:.6f} mm, "
                  f"magnet distance {result['rest']['gap_m'] * 1e3:.6f} mm")
            for m in result["modes"]:
                print(f"  {m['mode']:9s} mode {m['frequency_hz']:8.3f} Hz  shape {m['shape']}")
        return 0
