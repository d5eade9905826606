"""The simulated devices answer exactly what docs/protocols.md says (issue 13, items 13 and 14)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import serial
from pymodbus.client import ModbusTcpClient
from pymodbus.constants import ExcCodes

from drivers.daq import SerialDaq
from drivers.testing import ScriptedTransport
from rig.core.config import (
    TcpLink,
    default_rig_config,
    dump_rig_config,
    parse_rig_config,
)
from rig.core.errors import ConfigError, InputError
from sim.devices.actuator import FAULT_WATCHDOG, DriveModel
from sim.devices.config import ActuatorSimConfig
from sim.devices.rig import SimulatedRig
from sim.devices.world import SimWorld, VirtualClock
from sim.plant import SimplePlant

pytestmark = pytest.mark.timeout(60)

ROOT = Path(__file__).resolve().parents[2]


def _client(sim: SimulatedRig) -> ModbusTcpClient:
    link = sim.config.actuator.link
    assert isinstance(link, TcpLink)
    c = ModbusTcpClient(link.host, port=link.port, timeout=1.0, retries=0)
    assert c.connect()
    return c


def test_fc4_on_a_map_without_input_fields_is_illegal_data_address(
    make_rig: Callable[..., SimulatedRig],
) -> None:
    sim = make_rig()
    assert all(f.table == "holding" for f in sim.config.actuator.registers.fields().values())
    c = _client(sim)
    try:
        rr = c.read_input_registers(10, count=4, device_id=1)
        assert rr.isError() and rr.exception_code == ExcCodes.ILLEGAL_ADDRESS
        rr = c.read_input_registers(0, count=1, device_id=1)
        assert rr.isError() and rr.exception_code == ExcCodes.ILLEGAL_ADDRESS
        rr = c.read_holding_registers(10, count=4, device_id=1)   # FC3 still answers
        assert not rr.isError() and len(rr.registers) == 4
    finally:
        c.close()


def test_an_unconfigured_fault_reset_value_is_illegal_data_value(
    make_rig: Callable[..., SimulatedRig],
) -> None:
    sim = make_rig()
    sim.actuator.model.trip(2)
    c = _client(sim)
    try:
        for bad in (0, 2, 0xFFFF):
            rr = c.write_register(5, bad, device_id=1)
            assert rr.isError() and rr.exception_code == ExcCodes.ILLEGAL_VALUE, bad
            assert sim.actuator.model.fault_code == 2
        rr = c.write_register(5, 1, device_id=1)    # the configured value clears the fault
        assert not rr.isError()
        assert sim.actuator.model.fault_code == 0
    finally:
        c.close()


class _Mono:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _model() -> tuple[DriveModel, _Mono]:
    mono = _Mono()
    world = SimWorld(SimplePlant(), VirtualClock("max"))
    model = DriveModel(default_rig_config().actuator, world, ActuatorSimConfig(),
                       monotonic=mono)
    assert model.write(7, [500]) is None       # watchdog 0.5 s
    assert model.write(0, [1]) is None         # enabled
    return model, mono


@pytest.mark.parametrize(("values", "tripped"), [([5, 5, 5, 5], True), ([5, 6, 5, 6], False)])
def test_only_a_new_heartbeat_value_feeds_the_watchdog(values: list[int], tripped: bool) -> None:
    model, mono = _model()
    for v in values:           # one write every 0.3 s, well inside the 0.5 s timeout
        mono.t += 0.3
        assert model.write(6, [v]) is None
        model.tick()
    mono.t += 0.3
    model.tick()
    # the same value resent: the last new value was 1.2 s ago, so the watchdog has tripped
    assert model.fault_code == (FAULT_WATCHDOG if tripped else 0)


def test_rate_that_is_not_whole_hertz_gets_the_documented_reply(
    make_rig: Callable[..., SimulatedRig],
) -> None:
    sim = make_rig()
    with serial.serial_for_url(sim.config.daq.port.url, timeout=2.0) as port:
        for cmd in (b"RATE 2500.5", b"RATE 5e3", b"RATE", b"RATE 99", b"RATE 100001"):
            port.write(cmd + b"\n")
            assert port.readline() == b"ERR 2 rate out of range 100..100000\n", cmd
        port.write(b"RATE 2500\n")
        assert port.readline() == b"OK\n"
        port.write(b"RATE?\n")
        assert port.readline() == b"2500\n"


@pytest.mark.timeout(400)  # three interpreters start and import on a possibly loaded machine
def test_rig_sim_serve_honours_devices_speed_of_the_sim_toml(tmp_path: Path) -> None:
    sim_toml = tmp_path / "sim.toml"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for text, want in (('[devices]\nspeed = "max"\n', "as fast as the DAQ is read"),
                       ("[devices]\nspeed = 4.0\n", "speed 4.0"),
                       ("seed = 1\n", "speed realtime")):
        sim_toml.write_text(text, encoding="utf-8")
        r = subprocess.run(
            [sys.executable, "-m", "rig", "sim", "serve", "--config", str(sim_toml),
             "--plant", "simple", "--duration", "0.1"],
            capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        first = r.stdout.splitlines()[0]
        assert first == f"rig sim serve: simulated devices running ({want}, simple plant)"


def _rig_toml_with_daq_port(**port: object) -> str:
    text = dump_rig_config(default_rig_config())
    head, rest = text.split("[daq.port]\n", 1)
    _, tail = rest.split("\n\n", 1)
    lines = "".join(f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}\n"
                    for k, v in port.items())
    return head + "[daq.port]\nurl = '/dev/ttyUSB3'\n" + lines + "\n" + tail


def test_a_uart_that_cannot_carry_the_frames_is_refused_with_the_figures() -> None:
    text = _rig_toml_with_daq_port(baudrate=921600, usb_cdc=False)
    with pytest.raises(ConfigError) as err:
        parse_rig_config(text, "rig.toml")
    assert str(err.value) == (
        "rig.toml: daq: 4 channels at 5000 Hz need 24 B x 5000 Hz = 120000 B/s, but port "
        "baudrate 921600 carries 92160 B/s (10 bits per byte: start + 8 + 1 stop); raise "
        "baudrate to at least 1200000, lower sample_rate_hz to at most 3840, or set "
        "port.usb_cdc = true if the DAQ is a USB CDC device (nominal baud rate)")
    # even parity and 2 stop bits: 12 bits per byte
    text = _rig_toml_with_daq_port(baudrate=1200000, parity="E", stopbits=2)
    with pytest.raises(ConfigError, match=r"carries 100000 B/s \(12 bits per byte: start \+ "
                                          r"8 \+ parity \+ 2 stop\)"):
        parse_rig_config(text, "rig.toml")
    assert parse_rig_config(_rig_toml_with_daq_port(baudrate=1200000)).daq.port.usb_cdc is False
    cdc = parse_rig_config(_rig_toml_with_daq_port(baudrate=9600, usb_cdc=True))
    assert cdc.daq.port.usb_cdc and cdc.daq.port.line_bytes_s == float("inf")
    assert default_rig_config().daq.port.usb_cdc   # /dev/ttyACM0: the simulated DAQ is CDC


def test_the_driver_refuses_a_rate_the_uart_cannot_carry_before_sending() -> None:
    cfg = parse_rig_config(_rig_toml_with_daq_port(baudrate=2_000_000)).daq
    port = ScriptedTransport([(b"RATE 8000\n", b"OK\n"), (b"RATE?\n", b"8000\n")])
    daq = SerialDaq(port, cfg)
    with pytest.raises(InputError, match=r"^daq: 4 channels at 9000 Hz need 24 B x 9000 Hz = "
                                         r"216000 B/s, but port baudrate 2000000 carries "
                                         r"200000 B/s"):
        daq.configure(9000)
    daq.configure(8000)   # 192000 B/s fits
    port.check()
