"""The parameters of a periodic-orbit computation: a scene whose drive,
device and effect parameters are set by dotted key, and the driven model
(compiled model, input array, drive period) at one parameter point."""

from __future__ import annotations

import dataclasses

import numpy as np

from ... import keys, scenes
from ...model import Model
from ...params import ConfigError
from ...signals import Signal

#: models (parameter values) a ParameterSpace keeps
MODELS_KEPT = 16


class OrbitFailure(Exception):
    """Shooting or continuation did not converge: ``reason`` and ``where``."""

    def __init__(self, reason: str, where: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.where = where


@dataclasses.dataclass
class DrivenModel:
    """The device at one parameter point: the compiled model, its input
    array (drive and parameter values) and the drive period."""
    model: Model
    inputs: np.ndarray
    period: float          # drive period T, s


class ParameterSpace:
    """A scene whose drive, device or effect parameters can be set by key.

    Parameters
    ----------
    scene_name:
        Shipped scene name or path.
    overrides:
        ``--set`` overrides applied to every point.
    """

    def __init__(self, scene_name: str, overrides: dict | None = None) -> None:
        self.scene_name = scene_name
        self.overrides = dict(overrides or {})
        self.scene = scenes.load(scene_name, self.overrides)
        self._scenes: dict[tuple, tuple[scenes.Scene, Model]] = {}
        self.base_frequency()   # refuses a scene without one common drive frequency

    # -- keys
    @staticmethod
    def is_drive(key: str) -> bool:
        """Drive parameters change the signals; the others rebuild the scene
        (its parameter values; the compiled model is shared)."""
        return key.startswith("drive.")

    def parameter(self, key: str) -> keys.Parameter:
        """The number ``key`` names in the scene (:func:`mcdea_sim.keys.lookup`)."""
        try:
            return keys.lookup(self.scene, key)
        except ConfigError as exc:
            raise ConfigError(f"--param {key}: {exc}") from None

    def value(self, key: str) -> float:
        """The scene's value of ``key``."""
        return self.parameter(key).value

    @staticmethod
    def ac_sides(scene: scenes.Scene) -> list[int]:
        """The membranes driven at a frequency (:func:`mcdea_sim.keys.driven_sides`)."""
        return keys.driven_sides(scene.drive)

    def base_frequency(self, scene: scenes.Scene | None = None) -> float:
        scene = scene or self.scene
        freqs = {float(scene.drive[k].freq) for k in self.ac_sides(scene)}
        if not freqs:
            raise ConfigError(f"scene {scene.name!r}: no AC drive (drive.I/II need a cosine or "
                              "fixed_power signal with freq > 0): no periodic forcing")
        if len(freqs) > 1:
            raise ConfigError(f"scene {scene.name!r}: the membranes are driven at "
                              f"{sorted(freqs)} Hz; periodic orbits need one common drive frequency")
        return freqs.pop()

    # -- points
    def _scene_with(self, values: dict[str, float]) -> tuple[scenes.Scene, Model]:
        """The scene and model with the device and effect ``values`` set (a
        few recent ones kept: a corrector comes back to the same values)."""
        key = tuple(sorted((k, float(v)) for k, v in values.items() if not self.is_drive(k)))
        if key not in self._scenes:
            try:
                scene = scenes.with_overrides(self.scene, dict(key)) if key else self.scene
            except ConfigError as exc:
                raise OrbitFailure(f"parameter outside its allowed range ({exc})") from exc
            if len(self._scenes) >= MODELS_KEPT:
                self._scenes.pop(next(iter(self._scenes)))
            self._scenes[key] = (scene, scene.model())
        return self._scenes[key]

    def setup(self, values: dict[str, float]) -> DrivenModel:
        """Model, inputs and drive period with ``values`` (key -> value) set."""
        model = self._scene_with(values)[1]
        scene = self.scene_at(values)
        signals = list(scene.drive)
        freq = {float(signals[k].freq) for k in self.ac_sides(scene) if signals[k].freq > 0}
        if len(freq) != 1:
            raise OrbitFailure(f"the drive has no single frequency ({sorted(freq)} Hz)")
        return DrivenModel(model, model.make_inputs(signals), 1.0 / freq.pop())

    def scene_at(self, values: dict[str, float]) -> scenes.Scene:
        """The scene with ``values`` set (for brute-force runs)."""
        scene = self._scene_with(values)[0]
        signals = list(scene.drive)
        for key, value in values.items():
            if self.is_drive(key):
                target = self.parameter(key)
                for k in target.sides:
                    signals[k] = _replace_signal(signals[k], target.field, float(value), key)
        return dataclasses.replace(scene, drive=tuple(signals))


def _replace_signal(signal: Signal, name: str, value: float, key: str) -> Signal:
    try:
        return dataclasses.replace(signal, **{name: value})
    except ConfigError as exc:
        raise OrbitFailure(f"{key} = {value:.6g} is outside its allowed range ({exc})", value) from exc
