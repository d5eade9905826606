"""Configuration of the plant (``[plant]`` of a sim config): damper model, effects, sensors."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class PlantConfig(BaseModel):
    """Plant settings; the physics extends this."""

    model_config = ConfigDict(extra="forbid")
