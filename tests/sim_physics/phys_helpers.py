"""Shared helpers of the physics tests: exact plants (no sensor noise) driven by a sine."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.physics.config import PlantConfig
from sim.physics.plant import PhysicsPlant, Trace
from sim.plant import SensorBlock

FS = 2000.0
AMP = 0.0254


def config(
    effects: tuple[str, ...] = (), ideal: bool = True, **sections: dict[str, Any]
) -> PlantConfig:
    """A plant config without sensor noise, ideal actuator by default, given effects on."""
    data: dict[str, Any] = {"sensors": {"enabled": False}}
    if ideal:
        data["actuator"] = {"mode": "ideal"}
    for key, val in sections.items():
        data[key] = {**data.get(key, {}), **val}
    for e in effects:
        data[e] = {**data.get(e, {}), "enabled": True}
    return PlantConfig.model_validate(data)


@dataclass
class Run:
    block: SensorBlock
    trace: Trace
    plant: PhysicsPlant

    @property
    def t(self) -> np.ndarray:
        return self.block.t


def sine(
    cfg: PlantConfig,
    current: float = 1.0,
    freq: float = 2.0,
    cycles: float = 3.0,
    amp: float = AMP,
    fs: float = FS,
    plant: PhysicsPlant | None = None,
    seed: int = 0,
) -> Run:
    """Set the current, start the sine and run ``cycles`` cycles (ramp included) at ``fs``."""
    p = plant or PhysicsPlant(cfg, seed=seed)
    p.set_current(current)
    p.set_drive(amp, freq, True)
    n = round(cycles * fs / freq)
    b = p.run(p.t + np.arange(1, n + 1) / fs)
    assert p.trace is not None
    return Run(b, p.trace, p)


def steady(run: Run, freq: float, from_cycle: float) -> np.ndarray:
    """Boolean mask of samples after ``from_cycle`` cycles of the run."""
    return (run.t - run.t[0]) >= from_cycle / freq


def first_harmonic(t: np.ndarray, y: np.ndarray, freq: float) -> complex:
    """Complex amplitude of y at ``freq`` over whole cycles: y ~ Re(c exp(j w t))."""
    w = 2 * np.pi * freq
    return complex(2 * np.mean(y * np.exp(-1j * w * t)))
