"""The ``cia402`` preset against the drive emulator playing it: pymodbus server, TCP and RTU."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from drivers.cia402 import State
from rig.core.config import RigConfig, rig_config_from_dict
from rig.core.errors import DeviceFault, DeviceTimeout
from rig.wiring import RigDevices
from sim.devices.rig import SimulatedRig

pytestmark = pytest.mark.timeout(60)

STATUS_WORD_ADDRESS = 0x6041
CONTROL_WORD_ADDRESS = 0x6040


def cia402_rig(fast: RigConfig, **cia402: Any) -> RigConfig:
    d = fast.model_dump(mode="python")
    act = d["actuator"]
    d["actuator"] = {"preset": "cia402", "link": act["link"], "timeout_s": 0.2, "retries": 1,
                     "watchdog": act["watchdog"], "cia402": cia402}
    return rig_config_from_dict(d, "cia402 rig")


@pytest.mark.parametrize("link", ["tcp", "rtu"])
def test_enable_run_fault_reset_and_safe_state_on_the_emulated_cia402_drive(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices], link: str,
    fast_config: RigConfig,
) -> None:
    sim = make_rig({"actuator": {"link": link, "identity": "ACME,SD-7,2.1"}},
                   rig_config=cia402_rig(fast_config))
    dev = open_devices(sim.config)
    act, daq = dev.actuator, dev.daq
    assert act.identify() == {"VendorName": "ACME", "ProductCode": "SD-7",
                              "MajorMinorRevision": "2.1"}
    st = act.initialize()
    assert (st.ready, st.fault, st.status_word) == (False, False, 0x0240)
    act.enable()
    model = sim.actuator.model
    assert model.cia402 is not None
    assert model.cia402.history == [State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON,
                                    State.SWITCHED_ON, State.OPERATION_ENABLED]
    writes = [r.values[0] for r in sim.actuator.requests
              if r.function_code == 6 and r.address == CONTROL_WORD_ADDRESS]
    assert writes == [0x0006, 0x0007, 0x000F]
    act.set_sine(0.02, 2.0)
    act.start()
    assert act.status().running
    assert model.amplitude_m == pytest.approx(0.02, abs=0.01 / 131072)   # low word first
    daq.start()
    x = []
    while sum(len(b) for b in x) < 5000:   # 1 s of virtual time: two cycles at 2 Hz
        x.append(daq.read_block().x_m)
        act.heartbeat()
    daq.stop()
    xs = np.concatenate(x)[:5000]
    assert np.abs(xs[-2500:]).max() == pytest.approx(0.02, rel=3e-3)
    assert act.status().position_m == pytest.approx(sim.world.state().x_m, abs=1e-7)
    model.trip(2)   # overload
    with pytest.raises(DeviceFault, match=r"drive fault 8976: continuous over-current") as err:
        act.check()
    assert err.value.code == 0x2310
    with pytest.raises(DeviceFault, match="reset the fault first"):
        act.enable()
    act.reset_fault()
    assert model.fault_code == 0 and model.cia402.state is State.SWITCH_ON_DISABLED
    act.enable()
    assert act.status().ready
    act.safe_state()
    st = act.status()
    assert not st.ready and not st.running
    assert model.cia402.state is State.READY_TO_SWITCH_ON   # shutdown: power stage off


@pytest.mark.parametrize("link", ["tcp", "rtu"])
def test_a_drive_stuck_in_ready_to_switch_on_is_named_after_the_timeout(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices], link: str,
    fast_config: RigConfig,
) -> None:
    sim = make_rig({"actuator": {"link": link,
                                 "faults": {"cia402_stuck_in": "ready to switch on"}}},
                   rig_config=cia402_rig(fast_config, transition_timeout_s=0.2, poll_s=0.02))
    act = open_devices(sim.config).actuator
    act.initialize()
    with pytest.raises(DeviceTimeout) as err:
        act.enable()
    assert str(err.value) == (
        "actuator: drive stuck in state 'ready to switch on' (status word 0x0221) 0.2 s after "
        "'switch on' (control word 0x0007); expected 'switched on'")
    act.safe_state()   # still works


def test_a_slow_drive_is_polled_until_each_transition_shows(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices],
    fast_config: RigConfig,
) -> None:
    sim = make_rig({"actuator": {"faults": {"cia402_delay_reads": 3}}},
                   rig_config=cia402_rig(fast_config, poll_s=0.001))
    act = open_devices(sim.config).actuator
    act.initialize()
    n0 = len(sim.actuator.requests)
    act.enable()
    seq = [("W", r.values[0]) if r.function_code == 6 else ("R", r.address)
           for r in sim.actuator.requests[n0:]]
    reads = [("R", STATUS_WORD_ADDRESS)] * 4   # three see the old state, the fourth the new
    assert seq == [("R", STATUS_WORD_ADDRESS),
                   ("W", 0x0006), *reads, ("W", 0x0007), *reads, ("W", 0x000F), *reads]
    assert act.status().ready
