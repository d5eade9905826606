"""The DAQ emulator's status byte (overrun, ADC saturation) and rate list, over a real pty."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from drivers.daq import DaqStatusEvent
from rig.core.config import RigConfig
from rig.core.errors import InputError
from rig.wiring import RigDevices
from sim.devices.rig import SimulatedRig

pytestmark = pytest.mark.timeout(60)


def test_the_emulator_flags_overruns_and_saturation_over_a_pty(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices],
    fast_config: RigConfig,
) -> None:
    channels = list(fast_config.daq.channels)
    channels[3] = channels[3].model_copy(update={"gain": 1e-6})   # 25 °C = 25e6 counts: clips
    rig = fast_config.model_copy(update={"daq": fast_config.daq.model_copy(
        update={"status_byte": True, "channels": channels})})
    sim = make_rig({"daq": {"rates_hz": [1000, 2500, 5000],
                            "faults": {"overrun_frames": [100, 101, 300]}}}, rig_config=rig)
    daq = open_devices(sim.config).daq
    daq.initialize()
    assert daq.supported_rates == (1000, 2500, 5000)
    with pytest.raises(InputError, match="nearest: 5000 Hz"):
        daq.configure(20000)
    daq.start()
    n = over = sat = 0
    while n < 500:
        b = daq.read_block()
        n += len(b)
        over += b.overruns
        sat += b.saturated_frames
    daq.stop()
    assert over == 3 and sat == n
    assert [e for e in daq.events if e.kind == "overrun"] == [
        DaqStatusEvent("overrun", 100), DaqStatusEvent("overrun", 101),
        DaqStatusEvent("overrun", 300)]
    assert [e for e in daq.events if e.kind == "saturation"] == [
        DaqStatusEvent("saturation", 0, "T_C")]
    assert daq.saturated_frames_total["T_C"] == n and daq.saturated_frames_total["F_N"] == 0
