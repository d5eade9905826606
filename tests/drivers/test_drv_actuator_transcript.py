"""Actuator driver transcripts: the exact Modbus bytes both ways, RTU and TCP.

RTU goes through a real pymodbus ``ModbusSerialClient`` whose port is a scripted transport; TCP
through a real ``ModbusTcpClient`` talking to a scripted peer on 127.0.0.1. The request bytes are
written out from the register map in rig/default_rig.toml; only the RTU CRC is computed, by an
independent bitwise implementation checked against the textbook example.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from pymodbus.client import ModbusSerialClient, ModbusTcpClient

from drivers.actuator import ModbusActuator
from drivers.testing import ScriptedTcpPeer, ScriptedTransport, rtu
from rig.core.config import RigConfig, default_rig_config
from rig.core.errors import DeviceFault, DeviceTimeout, LimitError, LinkError, ProtocolError

pytestmark = pytest.mark.timeout(30)



def test_crc_helper_matches_the_textbook_frame() -> None:
    assert rtu("01 03 00 00 00 0A") == bytes.fromhex("01 03 00 00 00 0A C5 CD")


@pytest.fixture
def cfg() -> RigConfig:
    c = default_rig_config()
    return c.model_copy(update={"actuator": c.actuator.model_copy(
        update={"timeout_s": 0.15, "retries": 0})})


@pytest.fixture
def scripted(cfg: RigConfig) -> Iterator[tuple[ScriptedTransport, ModbusActuator]]:
    port = ScriptedTransport([])
    client = ModbusSerialClient("script://", timeout=cfg.actuator.timeout_s, retries=0)
    client.socket = port  # the pymodbus client uses our transport as its serial port
    yield port, ModbusActuator(client, cfg.actuator, cfg.limits)
    client.close()


def load(port: ScriptedTransport, *exchanges: tuple[str, str | None]) -> None:
    port.add(*((rtu(a), None if b is None else rtu(b)) for a, b in exchanges))


STATUS_REQ = "01 03 00 0A 00 04"


def status_reply(word: int, code: int = 0, pos_counts: int = 0) -> str:
    u = pos_counts & 0xFFFFFFFF
    return f"01 03 08 {word:04X} {code:04X} {u >> 16:04X} {u & 0xFFFF:04X}"


def test_initialize_enable_sine_start_stop_safe_state_bytes(
    scripted: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = scripted
    load(port,
         ("01 06 00 07 01 F4", "01 06 00 07 01 F4"),       # watchdog timeout 500 ms
         ("01 06 00 06 00 01", "01 06 00 06 00 01"),       # heartbeat 1
         (STATUS_REQ, status_reply(0)),
         ("01 06 00 00 00 01", "01 06 00 00 00 01"),       # enable
         ("01 06 00 01 00 01", "01 06 00 01 00 01"),       # mode sine
         ("01 06 00 02 09 EC", "01 06 00 02 09 EC"),       # 25.40 mm = 2540 counts
         ("01 06 00 03 07 D0", "01 06 00 03 07 D0"),       # 2.000 Hz = 2000 counts
         (STATUS_REQ, status_reply(0b0001)),               # ready
         ("01 06 00 04 00 01", "01 06 00 04 00 01"),       # run
         (STATUS_REQ, status_reply(0b0011, 0, -12345)),    # running at -12.345 mm
         ("01 06 00 06 00 02", "01 06 00 06 00 02"),       # heartbeat 2
         ("01 06 00 04 00 00", "01 06 00 04 00 00"),       # stop
         ("01 06 00 04 00 00", "01 06 00 04 00 00"),       # safe state: stop,
         ("01 06 00 00 00 00", "01 06 00 00 00 00"),       # disable,
         (STATUS_REQ, status_reply(0)))                    # and confirm
    st = act.initialize()
    assert (st.ready, st.running, st.fault, st.position_m) == (False, False, False, 0.0)
    act.enable()
    act.set_sine(0.0254, 2.0)
    act.start()
    st = act.status()
    assert st.running and st.ready and not st.at_limit
    assert st.position_m == pytest.approx(-0.012345, abs=1e-12)
    act.heartbeat()
    act.stop()
    act.safe_state()
    port.check()


def test_setpoints_beyond_the_limits_send_nothing(
    scripted: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = scripted
    for amp, freq in [(0.051, 1.0), (0.04, 5.0), (0.01, 25.0), (-0.001, 1.0)]:
        with pytest.raises(LimitError):
            act.set_sine(amp, freq)
    assert port.written == b""
    port.check()


def test_a_modbus_exception_response_is_a_protocol_error_with_its_code(
    scripted: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = scripted
    load(port, (STATUS_REQ, "01 83 04"),
         ("01 06 00 00 00 01", "01 86 03"))
    with pytest.raises(ProtocolError, match=r"registers 10\.\.13\): Modbus exception 4 \(server "
                                            r"device failure\)") as err:
        act.status()
    assert err.value.device == "actuator"
    with pytest.raises(ProtocolError, match=r"writing enable \(register 0\): Modbus exception 3"):
        act.enable()
    port.check()


def test_a_drive_fault_is_a_device_fault_with_the_drive_code(
    scripted: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = scripted
    load(port, (STATUS_REQ, status_reply(0b0100, 2)),
         ("01 06 00 05 00 01", "01 06 00 05 00 01"))  # fault reset
    with pytest.raises(DeviceFault, match="drive fault 2: overload") as err:
        act.start()  # reads the status first and refuses to start
    assert err.value.code == 2
    act.reset_fault()
    port.check()


def test_no_reply_is_a_timeout_and_a_failing_port_a_link_error(
    scripted: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = scripted
    load(port, (STATUS_REQ, None))
    with pytest.raises(DeviceTimeout, match=r"no valid reply within 0\.15 s"):
        act.status()
    port.check()
    port.add((rtu("01 06 00 04 00 00"), OSError("device disconnected")))
    with pytest.raises(LinkError, match="link lost"):
        act.stop()


def test_a_reply_with_a_bad_crc_is_not_accepted(
    scripted: tuple[ScriptedTransport, ModbusActuator]
) -> None:
    port, act = scripted
    good = rtu(status_reply(0b0011))
    bad = good[:5] + bytes([good[5] ^ 0x01]) + good[6:]
    port.add((rtu(STATUS_REQ), bad))
    with pytest.raises(DeviceTimeout):
        act.status()


def test_modbus_tcp_transcript_through_a_real_socket(cfg: RigConfig) -> None:
    def mbap(tid: int, pdu_hex: str) -> bytes:
        pdu = bytes.fromhex(pdu_hex)
        return tid.to_bytes(2, "big") + b"\x00\x00" + (len(pdu)).to_bytes(2, "big") + pdu

    script = [
        (mbap(1, "01 06 00 00 00 01"), mbap(1, "01 06 00 00 00 01")),
        (mbap(2, STATUS_REQ), mbap(2, status_reply(0b0011, 0, 25400))),
        (mbap(3, "01 06 00 04 00 00"), mbap(3, "01 86 04")),
    ]
    with ScriptedTcpPeer(script) as peer:
        client = ModbusTcpClient("127.0.0.1", port=peer.port, timeout=0.5, retries=0)
        assert client.connect()
        act = ModbusActuator(client, cfg.actuator, cfg.limits)
        try:
            act.enable()
            st = act.status()
            assert st.running and st.position_m == pytest.approx(0.0254, abs=1e-12)
            with pytest.raises(ProtocolError, match="Modbus exception 4"):
                act.stop()
        finally:
            act.close()
    assert peer.received == b"".join(req for req, _ in script)
