"""The supply driver against the supply emulator over a real pseudo-terminal, faults included."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

from drivers.scpi import command_header
from drivers.supply import ramp_steps
from rig.core.errors import DeviceFault, DeviceTimeout, LimitError, LinkError, ProtocolError
from rig.wiring import RigDevices, open_supply
from sim.devices.rig import SimulatedRig

pytestmark = pytest.mark.timeout(60)


def allowed_headers(sim: SimulatedRig) -> set[str]:
    c = sim.config.supply.commands
    return {command_header(t.format(value=0.0)) for t in
            (c.identify, c.set_current, c.query_current, c.measure_current, c.output_on,
             c.output_off, c.query_error, c.query_output) if t}


def test_ramped_current_reaches_the_coil_and_only_configured_commands_are_sent(
    make_rig: Callable[..., SimulatedRig],
) -> None:
    sim = make_rig(speed="realtime")
    psu = open_supply(sim.config)
    try:
        assert psu.initialize() == "RIGSIM,PSU-1,SN0002,1.0"
        psu.set_output(True)
        t0 = time.monotonic()
        psu.set_current(1.5)
        took = time.monotonic() - t0
        time.sleep(0.15)  # seven coil time constants (20 ms) in real time
        measured = psu.measure_current()
        psu.safe_state()
    finally:
        psu.close()
    steps = [f"CURR {v:.4f}" for v in ramp_steps(0.0, 1.5, 50.0, 0.01)]
    sent = [c for c in sim.supply.commands if c.startswith("CURR ")]
    assert sent[:len(steps)] == steps == ["CURR 0.5000", "CURR 1.0000", "CURR 1.5000"]
    assert took >= 2 * 0.01
    assert measured == pytest.approx(1.5, abs=2e-3)
    assert {command_header(c) for c in sim.supply.commands} <= allowed_headers(sim)
    assert (sim.supply.setpoint, sim.supply.output) == (0.0, False)


def test_limits_are_refused_before_anything_reaches_the_supply(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig()
    dev = open_devices(sim.config)
    dev.supply.initialize()
    n = sim.supply.count
    with pytest.raises(LimitError, match="max_current_A"):
        dev.supply.set_current(2.5)
    time.sleep(0.05)
    assert sim.supply.count == n


def test_a_supply_that_stops_answering_times_out_then_safe_state_recovers(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"supply": {"faults": {"silent_after_commands": 7, "silent_s": 0.5}}})
    dev = open_devices(sim.config)
    dev.supply.initialize()             # 4 commands
    dev.supply.set_output(True)         # OUTP ON, OUTP?, SYST:ERR? (7)
    with pytest.raises(DeviceTimeout, match=r"supply: no reply to 'CURR\?' within 0\.2 s"):
        dev.supply.set_current(1.0)     # the ramp steps go unheard, the check gets no answer
    with pytest.raises(DeviceTimeout):
        dev.supply.measure_current()
    time.sleep(0.3)
    dev.supply.safe_state()
    assert (sim.supply.setpoint, sim.supply.output) == (0.0, False)


def test_a_device_fault_is_reported_with_its_code_and_safe_state_still_works(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"supply": {"faults": {"fault_after_commands": 9}}})
    dev = open_devices(sim.config)
    dev.supply.initialize()
    dev.supply.set_output(True)         # commands 5-7
    with pytest.raises(DeviceFault, match=r'301,"Coil open circuit; output tripped"') as err:
        dev.supply.set_current(0.5)     # CURR, CURR (9), trip before command 10 ...
    assert err.value.code == 301 and err.value.device == "supply"
    assert sim.supply.tripped and not sim.supply.output
    dev.supply.safe_state()
    assert (sim.supply.setpoint, sim.supply.output) == (0.0, False)
    with pytest.raises(DeviceFault, match="302") as err2:
        dev.supply.set_output(True)     # refused while tripped
    assert err2.value.code == 302


def test_a_line_that_drops_and_comes_back_is_reopened(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"supply": {"faults": {"disconnect_after_commands": 5, "disconnect_s": 0.4}}})
    dev = open_devices(sim.config)
    dev.supply.initialize()             # 4 commands
    with pytest.raises(LinkError, match="supply: link lost during 'CURR\\?'"):
        dev.supply.set_current(0.2)     # CURR 0.2000 (5), then the line is unplugged
    failures = 0
    deadline = time.monotonic() + 3.0
    while True:
        try:
            dev.supply.safe_state()
            break
        except (LinkError, DeviceTimeout) as err:
            assert time.monotonic() < deadline, err
            failures += 1
            time.sleep(0.05)
    assert failures >= 1
    assert sim.supply.port.generation == 2
    assert (sim.supply.setpoint, sim.supply.output) == (0.0, False)


@pytest.mark.parametrize(("fault", "error"), [("corrupt_replies", ProtocolError),
                                              ("drop_reply_bytes", DeviceTimeout)])
def test_damaged_replies_are_errors_and_the_next_exchange_is_clean(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices],
    fault: str, error: type[Exception],
) -> None:
    sim = make_rig({"supply": {"faults": {fault: [2]}}})
    dev = open_devices(sim.config)
    with pytest.raises(error):
        dev.supply.initialize()         # *IDN? fine, CURR? (2) damaged
    dev.supply.initialize()
    assert dev.supply.setpoint_a == 0.0
    dev.supply.safe_state()
