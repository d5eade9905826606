"""Fixtures for the emulator and driver-integration tests: simulated rigs that always clean up."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from rig.core.config import RigConfig, default_rig_config
from rig.wiring import RigDevices, open_rig
from sim.config import SimConfig
from sim.devices.config import DevicesConfig
from sim.devices.rig import SimulatedRig, start_simulated_rig


def fast_rig_config() -> RigConfig:
    """The simulated rig with short timeouts, so fault tests take fractions of a second."""
    c = default_rig_config()
    return c.model_copy(update={
        "actuator": c.actuator.model_copy(update={
            "timeout_s": 0.2, "retries": 1,
            "watchdog": c.actuator.watchdog.model_copy(update={"period_s": 0.1,
                                                               "timeout_s": 3.0})}),
        "daq": c.daq.model_copy(update={"timeout_s": 1.0}),
        "supply": c.supply.model_copy(update={"timeout_s": 0.2, "slew_rate_A_s": 50.0}),
    })


@pytest.fixture
def fast_config() -> RigConfig:
    """:func:`fast_rig_config` as a fixture."""
    return fast_rig_config()


def sim_config(devices: dict[str, Any] | None = None, seed: int = 0) -> SimConfig:
    """A sim config whose ``[devices]`` section is ``devices``."""
    return SimConfig(seed=seed, devices=DevicesConfig.model_validate(devices or {}))


@pytest.fixture
def make_rig() -> Iterator[Callable[..., SimulatedRig]]:
    """Start simulated rigs; each is closed, and checked for emulator errors, at teardown."""
    rigs: list[SimulatedRig] = []
    before = {t.name for t in threading.enumerate()}

    def start(devices: dict[str, Any] | None = None, *, seed: int = 0,
              rig_config: RigConfig | None = None, **kw: Any) -> SimulatedRig:
        rig = start_simulated_rig(sim_config(devices, seed), rig_config=rig_config or
                                  fast_rig_config(), **kw)
        rigs.append(rig)
        return rig

    yield start
    errors = []
    for rig in rigs:
        errors += rig.errors()
        rig.close()
        assert not rig.directory.exists()
    assert not errors, errors
    leaked = [t.name for t in threading.enumerate()
              if t.name.startswith("sim-") and t.name not in before]
    assert not leaked, leaked


@pytest.fixture
def open_devices(
    make_rig: Callable[..., SimulatedRig],
) -> Iterator[Callable[[RigConfig], RigDevices]]:
    """Open the drivers of a rig config; closed at teardown, before the emulators."""
    opened: list[RigDevices] = []

    def open_(config: RigConfig) -> RigDevices:
        devices = open_rig(config)
        opened.append(devices)
        return devices

    yield open_
    for d in opened:
        d.close()
