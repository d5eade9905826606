"""The actuator driver against the drive emulator: a real pymodbus server, TCP and RTU."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient

from rig.core.config import RigConfig, TcpLink
from rig.core.errors import DeviceFault, DeviceTimeout, LimitError, LinkError, ProtocolError
from rig.wiring import RigDevices, open_actuator
from sim.devices.rig import SimulatedRig

pytestmark = pytest.mark.timeout(60)


def check_requests_stay_in_the_map(sim: SimulatedRig) -> None:
    regs = sim.config.actuator.registers
    writable = regs.writable_addresses()
    mapped = {a for f in regs.fields().values() for a in f.addresses}
    assert sim.actuator.requests
    for r in sim.actuator.requests:
        span = set(range(r.address, r.address + max(r.count, len(r.values), 1)))
        if r.function_code in (6, 16):
            assert span <= writable, r
        else:
            assert r.function_code in (3, 4) and span <= mapped, r


@pytest.mark.parametrize("link", ["tcp", "rtu"])
def test_the_drive_runs_the_commanded_sine_and_stops_safely(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices], link: str
) -> None:
    sim = make_rig({"actuator": {"link": link}})
    assert sim.config.actuator.link.kind == link
    dev = open_devices(sim.config)
    act, daq = dev.actuator, dev.daq
    st = act.initialize()
    assert (st.ready, st.running, st.fault) == (False, False, False)
    assert sim.actuator.model.watchdog_timeout_s == pytest.approx(3.0)
    with pytest.raises(ProtocolError, match="not ready"):
        act.start()
    act.enable()
    act.set_sine(0.015, 2.5)
    act.start()
    st = act.status()
    assert st.ready and st.running and not st.fault
    assert sim.actuator.model.amplitude_m == pytest.approx(0.015, abs=1e-12)
    assert sim.actuator.model.frequency_hz == pytest.approx(2.5, abs=1e-12)
    daq.start()
    x = []
    while sum(len(b) for b in x) < 5000:   # 1 s of virtual time at 5 kHz
        x.append(daq.read_block().x_m)
        act.heartbeat()
    daq.stop()
    xs = np.concatenate(x)[:5000]
    assert np.abs(xs[-2000:]).max() == pytest.approx(0.015, rel=2e-3)  # 2.5 Hz: 1 cycle ramp
    pos = act.status().position_m
    assert pos == pytest.approx(sim.world.state().x_m, abs=1e-6)   # micrometre register
    act.safe_state()
    st = act.status()
    assert not st.running and not st.ready
    assert not sim.actuator.model.enabled
    check_requests_stay_in_the_map(sim)


def test_limits_are_refused_before_a_request_reaches_the_drive(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig()
    act = open_devices(sim.config).actuator
    act.initialize()
    n = len(sim.actuator.requests)
    for amp, freq in [(0.06, 1.0), (0.03, 6.0), (0.001, 30.0)]:
        with pytest.raises(LimitError):
            act.set_sine(amp, freq)
    assert len(sim.actuator.requests) == n


def test_the_emulated_drive_refuses_what_a_real_one_would(
    make_rig: Callable[..., SimulatedRig],
) -> None:
    sim = make_rig()
    link: Any = sim.config.actuator.link
    c = ModbusTcpClient(link.host, port=link.port, timeout=0.5, retries=0)
    assert c.connect()
    try:
        def exc(rr: Any) -> int | None:
            return rr.exception_code if rr.isError() else None
        assert exc(c.write_register(4, 1, device_id=1)) == 3        # start while disabled
        assert exc(c.write_register(2, 8000, device_id=1)) == 3     # 80 mm: beyond travel
        assert exc(c.write_register(10, 1, device_id=1)) == 2       # status is read-only
        assert exc(c.read_holding_registers(8, count=2, device_id=1)) == 2   # unmapped
        assert exc(c.write_register(0, 7, device_id=1)) == 3        # not an enable value
        assert exc(c.read_holding_registers(0, count=8, device_id=1)) is None
    finally:
        c.close()


def test_a_modbus_exception_is_a_protocol_error_and_the_link_stays_usable(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"actuator": {"faults": {"exception_at_requests": [3],
                                            "exception_code": 6}}})
    act = open_devices(sim.config).actuator
    with pytest.raises(ProtocolError, match=r"actuator: reading status, fault_code, position "
                                            r"\(registers 10\.\.13\): Modbus exception 6 "
                                            r"\(server device busy\)"):
        act.initialize()               # watchdog timeout (1), heartbeat (2), status (3)
    act.enable()
    assert act.status().ready
    act.safe_state()


@pytest.mark.parametrize("link", ["tcp", "rtu"])
def test_a_drive_that_stops_answering_times_out_then_safe_state_works(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices], link: str
) -> None:
    sim = make_rig({"actuator": {"link": link,
                                 "faults": {"silent_after_requests": 5, "silent_s": 0.7}}})
    act = open_devices(sim.config).actuator
    act.initialize()                   # 3 requests
    act.enable()                       # 4
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"actuator: writing amplitude \(register 2\): no "
                                            r"valid reply within 0\.2 s"):
        act.set_sine(0.01, 1.0)        # mode (5) is written, then the drive goes silent
    assert 0.3 < time.monotonic() - t0 < 1.5      # one retry of 0.2 s each
    assert sim.actuator.model.sine_mode
    assert sim.actuator.model.amplitude_m == 0.0  # ignored while silent
    with pytest.raises(DeviceTimeout):
        act.safe_state()               # fails clearly while the drive is silent...
    time.sleep(0.5)
    act.safe_state()                   # ...and works once it answers again
    assert not sim.actuator.model.enabled and not sim.actuator.model.started


@pytest.mark.parametrize("link", ["tcp", "rtu"])
def test_a_link_that_drops_and_comes_back_is_reconnected(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices], link: str
) -> None:
    sim = make_rig({"actuator": {"link": link, "faults": {"disconnect_after_requests": 4,
                                                          "disconnect_s": 0.5}}})
    act = open_devices(sim.config).actuator
    act.initialize()                   # 3
    act.enable()                       # 4
    with pytest.raises((LinkError, DeviceTimeout)) as err:
        act.stop()                     # 5: the link drops
    assert err.value.device == "actuator"
    outage = []
    deadline = time.monotonic() + 5.0
    while True:
        try:
            st = act.status()          # reads reconnect by themselves once the drive is back
            break
        except (LinkError, DeviceTimeout) as e:
            assert time.monotonic() < deadline, e
            outage.append(type(e).__name__)
            time.sleep(0.05)
    assert st.ready                    # the drive kept its state through the outage
    act.safe_state()
    assert not sim.actuator.model.enabled
    check_requests_stay_in_the_map(sim)


@pytest.mark.parametrize("fault", ["corrupt_responses", "drop_response_bytes"])
def test_a_damaged_rtu_reply_is_retried_by_the_client(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices], fault: str
) -> None:
    sim = make_rig({"actuator": {"link": "rtu", "faults": {fault: [3]}}})
    act = open_devices(sim.config).actuator
    st = act.initialize()              # the status read (3) gets a bad reply, its retry (4) not
    assert not st.fault
    reqs = sim.actuator.requests
    assert [(r.function_code, r.address) for r in reqs[2:4]] == [(3, 10), (3, 10)]


def test_without_retries_a_damaged_rtu_reply_is_a_timeout(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices],
    fast_config: RigConfig,
) -> None:
    base = fast_config
    cfg = base.model_copy(update={"actuator": base.actuator.model_copy(update={"retries": 0})})
    sim = make_rig({"actuator": {"link": "rtu", "faults": {"corrupt_responses": [1]}}},
                   rig_config=cfg)
    act = open_devices(sim.config).actuator
    with pytest.raises(DeviceTimeout):
        act.initialize()
    act.initialize()


def test_a_drive_fault_is_a_device_fault_and_safe_state_and_reset_work(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"actuator": {"faults": {"fault_after_requests": 9, "fault_code": 2}}})
    act = open_devices(sim.config).actuator
    act.initialize()
    act.enable()
    act.set_sine(0.01, 1.0)
    act.start()                        # status (8), run (9); the drive trips after it
    with pytest.raises(DeviceFault, match="drive fault 2: overload") as err:
        act.check()
    assert err.value.code == 2
    st = act.status()
    assert st.fault and not st.running and st.fault_code == 2 and st.fault_text == "overload"
    with pytest.raises(DeviceFault):
        act.start()
    act.safe_state()
    assert not sim.actuator.model.enabled
    act.reset_fault()
    assert act.check().fault_code == 0


def test_the_watchdog_stops_a_drive_whose_controller_goes_silent(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices],
    fast_config: RigConfig,
) -> None:
    base = fast_config
    cfg: RigConfig = base.model_copy(update={"actuator": base.actuator.model_copy(update={
        "watchdog": base.actuator.watchdog.model_copy(update={"period_s": 0.05,
                                                              "timeout_s": 0.4})})})
    sim = make_rig(rig_config=cfg)
    act = open_devices(sim.config).actuator
    act.initialize()
    act.enable()
    act.set_sine(0.01, 1.0)
    act.start()
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:    # fed: no fault
        act.heartbeat()
        time.sleep(act.heartbeat_period_s)
    assert act.check().running
    time.sleep(0.7)                    # silent for longer than the drive's timeout
    st = act.status()
    assert st.fault and not st.running and st.fault_code == 3
    assert st.fault_text.startswith("watchdog")
    act.safe_state()
    act.reset_fault()
    assert not act.status().fault


def test_a_fault_scheduled_in_virtual_time_trips_while_the_daq_streams(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices]
) -> None:
    sim = make_rig({"actuator": {"faults": {"fault_at_s": 0.5, "fault_code": 4}}})
    dev = open_devices(sim.config)
    dev.actuator.initialize()
    dev.actuator.enable()
    dev.actuator.set_sine(0.01, 2.0)
    dev.actuator.start()
    dev.daq.start()
    n = 0
    while n < 5000:                    # 1 s of virtual time
        n += len(dev.daq.read_block())
    dev.daq.stop()
    st = dev.actuator.status()
    assert st.fault_code == 4 and st.fault_text == "following error"


def test_open_actuator_names_the_address_it_cannot_reach(fast_config: RigConfig) -> None:
    base = fast_config
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    cfg = base.model_copy(update={"actuator": base.actuator.model_copy(
        update={"link": TcpLink(host="127.0.0.1", port=port)})})
    with pytest.raises(LinkError, match=f"actuator: cannot connect to Modbus TCP 127.0.0.1:{port}"):
        open_actuator(cfg)
