"""The sim config (SIM.toml): ``[plant]`` for the physics, ``[devices]`` for the emulators.

::

    seed = 0

    [record]                # rig sim record
    sample_rate_Hz = 2000.0

    [plant.damper]          # see sim.physics.config and docs/physics.md
    model = "nvep"

    [plant.friction]
    enabled = true
    force_N = 30.0

:func:`load_sim_config` validates the file (unknown keys are refused) and raises
:class:`rig.core.errors.ConfigError` naming the file and the offending field.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from sequences.campaign import load_toml_model
from sim.devices.config import DevicesConfig
from sim.physics.config import PlantConfig


class RecordConfig(BaseModel):
    """How ``rig sim record`` samples and runs each test."""

    model_config = ConfigDict(extra="forbid", strict=True)
    sample_rate_Hz: float = Field(default=2000.0, gt=0, le=1.0e6)
    current_settle_s: float = Field(default=0.2, ge=0)
    include_settle: bool = False


class SimConfig(BaseModel):
    """A whole simulated rig: the plant and the devices in front of it."""

    model_config = ConfigDict(extra="forbid", strict=True)
    seed: int = Field(default=0, ge=0)
    record: RecordConfig = Field(default_factory=RecordConfig)
    plant: PlantConfig = Field(default_factory=PlantConfig)
    devices: DevicesConfig = Field(default_factory=DevicesConfig)


def load_sim_config(path: str | Path) -> SimConfig:
    """Load and validate a sim config file; raises ``ConfigError`` naming file and field."""
    return load_toml_model(path, SimConfig)
