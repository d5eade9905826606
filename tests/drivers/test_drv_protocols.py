"""The drivers implement the Protocols the sequencer depends on, and construct without I/O."""

from __future__ import annotations

from pymodbus.client import ModbusTcpClient

from drivers.actuator import ModbusActuator
from drivers.daq import SerialDaq
from drivers.protocols import Actuator, CoilSupply, Daq, Device
from drivers.supply import ScpiSupply
from drivers.testing import ScriptedTransport
from rig.core.config import default_rig_config


def test_drivers_are_the_protocols_and_touch_nothing_when_built() -> None:
    cfg = default_rig_config()
    client = ModbusTcpClient("127.0.0.1", port=1, timeout=0.1)
    act = ModbusActuator(client, cfg.actuator, cfg.limits)
    daq_port, psu_port = ScriptedTransport([]), ScriptedTransport([])
    daq = SerialDaq(daq_port, cfg.daq)
    psu = ScpiSupply(psu_port, cfg.supply, cfg.limits)
    assert isinstance(act, Actuator) and isinstance(daq, Daq) and isinstance(psu, CoilSupply)
    assert all(isinstance(d, Device) for d in (act, daq, psu))
    assert (act.name, daq.name, psu.name) == ("actuator", "daq", "supply")
    assert not client.connected
    assert daq_port.written == b"" and psu_port.written == b""
    assert daq.signals == ("x_m", "F_N", "I_A", "T_C") and daq.sample_rate_hz == 5000
    assert act.heartbeat_period_s == 0.1
    client.close()
