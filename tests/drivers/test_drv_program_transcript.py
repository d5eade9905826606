"""Displacement programs on the drive: the exact Modbus RTU bytes of a waveform-table upload.

The FC16 requests are written out here from the default register map (``[actuator.program]``
of rig/default_rig.toml: table of int16 x 0.01 mm from register 1000 = 0x03E8, length at 20,
period in µs at 21, setpoint at 22-23); the blocks of a long table are built by hand (123
registers each, byte count 0xF6) and compared byte for byte.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from pymodbus.client import ModbusSerialClient

from drivers.actuator import ModbusActuator
from drivers.testing import ScriptedTransport, rtu
from rig.core.config import ProgramConfig, RegisterField, RigConfig, default_rig_config
from rig.core.errors import LimitError, ProtocolError

pytestmark = pytest.mark.timeout(30)



def _with(cfg: RigConfig, program: ProgramConfig | None = None) -> RigConfig:
    act = cfg.actuator.model_copy(update={"timeout_s": 0.15, "retries": 0,
                                          **({"program": program} if program else {})})
    return cfg.model_copy(update={"actuator": act})


def _actuator(cfg: RigConfig) -> tuple[ScriptedTransport, ModbusActuator, ModbusSerialClient]:
    port = ScriptedTransport([])
    client = ModbusSerialClient("script://", timeout=cfg.actuator.timeout_s, retries=0)
    client.socket = port
    return port, ModbusActuator(client, cfg.actuator, cfg.limits), client


@pytest.fixture
def table() -> Iterator[tuple[ScriptedTransport, ModbusActuator]]:
    port, act, client = _actuator(_with(default_rig_config()))
    yield port, act
    client.close()


def echo(port: ScriptedTransport, *requests: str) -> None:
    port.add(*((rtu(r), rtu(r)) for r in requests))


def test_a_short_table_upload_and_start_are_these_bytes(
    table: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = table
    echo(port, "01 06 00 01 00 02")                       # mode = table (mode_table 2)
    # 5 points from register 1000: 0, +0.01 mm, -0.02 mm, +10 mm, 0 (int16 x 1e-5 m)
    port.add((rtu("01 10 03 E8 00 05 0A 0000 0001 FFFE 03E8 0000"), rtu("01 10 03 E8 00 05")))
    echo(port, "01 06 00 14 00 05",                      # length 5 points
               "01 06 00 15 03 E8")                      # period 1000 µs (1 kHz)
    port.add((rtu("01 03 00 0A 00 04"), rtu("01 03 08 0001 0000 0000 0000")),   # ready
             (rtu("01 06 00 04 00 01"), rtu("01 06 00 04 00 01")))              # run
    sent = act.load_program([0.0, 1e-5, -2e-5, 0.01, 0.0])
    act.start()
    assert sent == 4
    port.check()


def test_a_long_table_goes_in_blocks_of_123_registers(
    table: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = table
    counts = [(k * 37) % 2001 - 1000 for k in range(250)]   # -10..+10 mm
    x = [c * 1e-5 for c in counts]
    echo(port, "01 06 00 01 00 02")
    for start, n, addr in ((0, 123, "03 E8"), (123, 123, "04 63"), (246, 4, "04 DE")):
        words = " ".join(f"{c & 0xFFFF:04X}" for c in counts[start:start + n])
        port.add((rtu(f"01 10 {addr} {n:04X} {2 * n:02X} {words}"),
                  rtu(f"01 10 {addr} {n:04X}")))
    echo(port, "01 06 00 14 00 FA", "01 06 00 15 03 E8")
    assert act.load_program(x) == 6
    port.check()


def test_a_table_larger_than_the_buffer_sends_nothing(
    table: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = table
    with pytest.raises(LimitError) as err:
        act.load_program([0.0] * 20001)
    assert str(err.value) == (
        "actuator waveform table: 20001 points exceed the drive's buffer of 20000 points "
        "(register 1000..20999); shorten the program or lower [actuator.program] rate_hz")
    with pytest.raises(LimitError, match=r"program displacement 51 mm exceeds "
                                         r"limits.max_stroke_mm = 50"):
        act.load_program([0.0, 0.051, 0.0])
    with pytest.raises(LimitError, match="point 1 is not finite"):
        act.load_program([0.0, float("nan"), 0.0])
    assert port.written == b""
    port.check()


def test_streamed_setpoints_are_these_bytes() -> None:
    base = default_rig_config()
    assert base.actuator.program is not None
    stream = base.actuator.program.model_copy(update={"kind": "stream"})
    port, act, client = _actuator(_with(base, stream))
    try:
        echo(port, "01 06 00 01 00 03")                   # mode = stream (mode_stream 3)
        port.add((rtu("01 10 00 16 00 02 04 0000 03E8"), rtu("01 10 00 16 00 02")))  # 1 mm
        port.add((rtu("01 03 00 0A 00 04"), rtu("01 03 08 0001 0000 0000 0000")),
                 (rtu("01 06 00 04 00 01"), rtu("01 06 00 04 00 01")))
        port.add((rtu("01 10 00 16 00 02 04 FFFF FC18"), rtu("01 10 00 16 00 02")))  # -1 mm
        act.start_stream(0.001)
        act.write_setpoint(-0.001)
        with pytest.raises(ProtocolError, match=r"program\.kind is \"stream\""):
            act.load_program([0.0, 0.001])
        with pytest.raises(LimitError, match=r"exceeds limits\.max_stroke_mm"):
            act.write_setpoint(0.06)
        port.check()
    finally:
        client.close()


def test_a_drive_without_a_program_section_refuses_in_one_line() -> None:
    base = default_rig_config()
    cfg = base.model_copy(update={"actuator": base.actuator.model_copy(
        update={"program": None, "timeout_s": 0.15, "retries": 0})})
    port, act, client = _actuator(cfg)
    try:
        with pytest.raises(ProtocolError, match=r"no \[actuator.program\]"):
            act.load_program([0.0, 0.001])
        assert port.written == b""
    finally:
        client.close()


def test_the_program_registers_may_not_overlap_the_map() -> None:
    base = default_rig_config()
    assert base.actuator.program is not None
    bad = base.actuator.program.model_copy(update={"length": RegisterField(address=10)})
    data = base.actuator.model_dump()
    data["program"] = bad.model_dump()
    from rig.core.config import ActuatorConfig

    with pytest.raises(ValueError, match=r"program\.length: register 10 overlaps status"):
        ActuatorConfig.model_validate(data)
