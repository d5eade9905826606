"""The sim config (SIM.toml): ``[plant]`` for the physics, ``[devices]`` for the emulators."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from sim.devices.config import DevicesConfig
from sim.physics.config import PlantConfig


class SimConfig(BaseModel):
    """A whole simulated rig: the plant and the devices in front of it."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 0
    plant: PlantConfig = Field(default_factory=PlantConfig)
    devices: DevicesConfig = Field(default_factory=DevicesConfig)
