"""Settings of the simulated devices (``[devices]`` of a sim config): links, faults."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class DevicesConfig(BaseModel):
    """Simulated device settings; the device emulators extend this."""

    model_config = ConfigDict(extra="forbid")
