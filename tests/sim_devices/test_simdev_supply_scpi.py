"""A real-SCPI supply dialect: NR3 replies, ``+0,"No error"``, ``;``-joined commands, short and
long keywords, SYST:REM, CURR:SLEW with *OPC?, CV/CC; over LAN (socket://) and a pty."""

from __future__ import annotations

import socket
from collections.abc import Callable

import pytest

from drivers.supply import ScpiSupply
from drivers.testing import ScriptedTransport
from rig.core.config import RigConfig, SupplyCommands
from rig.core.errors import DeviceFault
from rig.wiring import RigDevices, open_supply
from sim.devices.rig import SimulatedRig

pytestmark = pytest.mark.timeout(60)

SCPI = SupplyCommands(
    identify="*IDN?", set_current="SOURce:CURRent:LEVel {value:.5E}", query_current="CURR?",
    measure_current="MEASure:CURRent?", output_on="OUTPut:STATe ON", output_off="OUTP OFF",
    query_error="SYSTem:ERRor?", query_output="OUTP?", remote="SYST:REM",
    set_slew="CURR:SLEW {value:.4f}", operation_complete="*OPC?", query_mode="OUTP:CVCC?")

SIM_SCPI = {"dialect": "scpi", "require_remote": True, "coil_resistance_ohm": 4.0,
            "voltage_limit_V": 4.0}   # CV above 1 A


def scpi_rig(fast: RigConfig, **supply: object) -> RigConfig:
    return fast.model_copy(update={"supply": fast.supply.model_copy(
        update={"commands": SCPI, "slew_rate_A_s": 5.0, "timeout_s": 0.5, **supply})})


@pytest.mark.parametrize("link", ["tcp", "pty"])
def test_the_driver_runs_an_nr3_supply_with_its_own_slew_over_lan_and_serial(
    make_rig: Callable[..., SimulatedRig], open_devices: Callable[..., RigDevices],
    fast_config: RigConfig, link: str,
) -> None:
    sim = make_rig({"supply": {**SIM_SCPI, "link": link}}, rig_config=scpi_rig(fast_config))
    url = sim.config.supply.port.url
    assert url.startswith("socket://127.0.0.1:") == (link == "tcp")
    psu = open_supply(sim.config)
    try:
        assert psu.initialize() == "RIGSIM,PSU-1,SN0002,1.0"
        emu = sim.supply
        assert emu.remote and emu.slew_A_s == 5.0
        psu.set_output(True)
        n = len(emu.commands)
        psu.set_current(0.35)     # one command; the supply slews 0.07 s; *OPC? waits for it
        assert emu.commands[n:n + 2] == ["SOURce:CURRent:LEVel 3.50000E-01", "*OPC?"]
        assert emu.level == 0.35 and not emu.ramping
        assert psu.setpoint_a == 0.35
        assert psu.mode() == "CC"
        # the coil current lags (inductance) on the virtual clock, which stands still here
        assert psu.measure_current() == pytest.approx(sim.world.state().I_A, abs=1e-4)
        assert sim.plant._i_cmd == 0.35  # type: ignore[attr-defined]
        with pytest.raises(DeviceFault, match=r"supply in CV \(at its voltage limit\) at 1.5 A"):
            psu.set_current(1.5)  # 1.5 A x 4 ohm > 4 V
        assert sim.plant._i_cmd == 1.0  # type: ignore[attr-defined]   # V/R only
        psu.safe_state()
        assert (emu.setpoint, emu.output) == (0.0, False)
        if link == "tcp":
            assert sim.supply_bridge is not None and sim.supply_bridge.connections == 1
    finally:
        psu.close()


def _exchange(sock: socket.socket, line: bytes) -> bytes:
    sock.sendall(line + b"\n")
    buf = b""
    while not buf.endswith(b"\n"):
        chunk = sock.recv(4096)
        assert chunk
        buf += chunk
    return buf


def test_semicolon_commands_keywords_nr3_and_remote_over_a_raw_socket(
    make_rig: Callable[..., SimulatedRig], fast_config: RigConfig,
) -> None:
    sim = make_rig({"supply": {**SIM_SCPI, "link": "tcp"}}, rig_config=scpi_rig(fast_config))
    assert sim.supply_bridge is not None
    with socket.create_connection(("127.0.0.1", sim.supply_bridge.port), timeout=2.0) as s:
        assert _exchange(s, b"*IDN?;SYST:ERR?") == b'RIGSIM,PSU-1,SN0002,1.0;+0,"No error"\n'
        # not remote yet: the setting is refused and queued
        assert _exchange(s, b"CURR 0.1;SYSTEM:ERROR:NEXT?") == (
            b'-221,"Settings conflict; send SYST:REM first"\n')
        assert _exchange(s, b"SYST:REM;CURR 0.35;:SOURCE:CURRENT:LEVEL:IMMEDIATE:AMPLITUDE?;"
                            b"sour:curr?") == b"+3.50000E-01;+3.50000E-01\n"
        assert _exchange(s, b"OUTP ON;OUTPUT:STATE?;OUTP:CVCC?;*OPC?") == b"1;CC;1\n"
        assert _exchange(s, b"CURRENT 0.2E1;SYST:ERR?;CURRENT:SLEW?") == (
            b'+0,"No error";+0.00000E+00\n')
        assert _exchange(s, b"OUTP:CVCC?;CURRENT 9;SYST:ERR?") == b'CV;-222,"Data out of range"\n'
        assert _exchange(s, b"CURR:BOGUS 1;SYST:ERR?;SYST:ERR?") == (
            b'-113,"Undefined header";+0,"No error"\n')


def test_nr3_transcript_with_remote_slew_and_opc() -> None:
    from rig.core.config import default_rig_config

    c = default_rig_config()
    cfg = c.supply.model_copy(update={"commands": SCPI, "slew_rate_A_s": 5.0})
    port = ScriptedTransport([
        (b"SYST:REM\n", None),
        (b"*IDN?\n", b"ACME,PSU-9,1234,2.0\r\n"),
        (b"CURR:SLEW 5.0000\n", None),
        (b"CURR?\n", b"+0.00000E+00\n"),
        (b"OUTP?\n", b"0\n"),
        (b"SYSTem:ERRor?\n", b'+0,"No error"\n'),
        (b"SOURce:CURRent:LEVel 3.50000E-01\n", None),
        (b"*OPC?\n", b"1\n"),
        (b"CURR?\n", b"+3.50000E-01\n"),
        (b"SYSTem:ERRor?\n", b'+0,"No error"\n'),
    ])
    psu = ScpiSupply(port, cfg, c.limits, sleep=lambda s: None)
    assert psu.initialize() == "ACME,PSU-9,1234,2.0"
    psu.set_current(0.35)
    assert psu.setpoint_a == 0.35
    assert port.timeout == 0.0   # restored after the longer *OPC? wait
    port.check()
