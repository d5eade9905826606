"""The ``cia402`` preset: exact Modbus RTU bytes of the enable sequence, fault reset, a stuck
transition, low-word-first encoder counts and FC 43/14, through a real pymodbus client.

The request bytes are written out from rig/actuator_cia402.toml (control word 0x6040, status
word 0x6041, error code 0x603F, position 0x6064-0x6065 low word first, amplitude 0x2000-0x2001
low word first, 0.01 m / 131072 counts); the clock is a fake that advances only when the driver
sleeps, so the stuck-transition timeout is exact and takes no wall time.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from pymodbus.client import ModbusSerialClient

from drivers import cia402
from drivers.actuator import ModbusActuator
from drivers.cia402 import State, state_of
from drivers.registers import decode, encode
from drivers.testing import ScriptedTransport, rtu
from rig.core.config import RigConfig, default_rig_config, dump_rig_config, parse_rig_config
from rig.core.errors import ConfigError, DeviceFault, DeviceTimeout

pytestmark = pytest.mark.timeout(30)



def cia402_config() -> RigConfig:
    text = dump_rig_config(default_rig_config())
    head, rest = text.split("[actuator]\n", 1)
    _, tail = rest.split("\n[daq]", 1)
    return parse_rig_config(head + "[actuator]\npreset = \"cia402\"\ntimeout_s = 0.15\n"
                            "retries = 0\n\n[actuator.link]\nkind = \"tcp\"\n\n[daq]" + tail,
                            "cia402.toml")


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s


@pytest.fixture
def scripted() -> Iterator[tuple[ScriptedTransport, ModbusActuator, FakeClock]]:
    cfg = cia402_config()
    port = ScriptedTransport([])
    client = ModbusSerialClient("script://", timeout=0.15, retries=0)
    client.socket = port
    clock = FakeClock()
    yield port, ModbusActuator(client, cfg.actuator, cfg.limits, clock=clock,
                               sleep=clock.sleep), clock
    client.close()


def load(port: ScriptedTransport, *exchanges: tuple[str, str]) -> None:
    port.add(*((rtu(a), rtu(b)) for a, b in exchanges))


def sw(word: int) -> tuple[str, str]:
    """A read of the status word (0x6041) answered with ``word``."""
    return "01 03 60 41 00 01", f"01 03 02 {word:04X}"


def cw(word: int) -> tuple[str, str]:
    """A write of the control word (0x6040), echoed."""
    return f"01 06 60 40 {word:04X}", f"01 06 60 40 {word:04X}"


def test_the_preset_is_data_and_round_trips() -> None:
    cfg = cia402_config()
    a = cfg.actuator
    assert (a.preset, a.profile) == ("cia402", "cia402")
    assert a.registers.enable.address == 0x6040 and a.registers.status.address == 0x6041
    assert a.registers.position.word_order == "low_first"
    assert a.registers.position.scale == pytest.approx(0.01 / 131072, rel=1e-15)
    assert (a.values.enable_on, a.values.enable_off) == (0x000F, 0x0006)
    assert a.fault_codes[0x8130].startswith("life guard")
    assert parse_rig_config(dump_rig_config(cfg)) == cfg
    # a key given beside the preset overrides it, table by table
    text = dump_rig_config(cfg).replace("[actuator.registers.status]\naddress = 24641",
                                        "[actuator.registers.status]\naddress = 100")
    assert parse_rig_config(text).actuator.registers.status.address == 100
    with pytest.raises(ConfigError, match="unknown preset 'ds402x'"):
        parse_rig_config(dump_rig_config(cfg).replace('preset = "cia402"',
                                                      'preset = "ds402x"'), "r.toml")


def test_low_word_first_encoder_counts() -> None:
    reg = cia402_config().actuator.registers
    assert encode(reg.amplitude, 0.0254, name="amplitude") == [0x147B, 0x0005]  # 332923 counts
    assert decode(reg.position, [0xCFC7, 0xFFFF]) == pytest.approx(-12345 * 0.01 / 131072)


def test_status_words_decode_to_the_eight_states() -> None:
    assert [state_of(w) for w in (0x0000, 0x0250, 0x0231, 0x0233, 0x0237, 0x0217, 0x021F,
                                  0x0208, 0x1237)] == [
        State.NOT_READY, State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
        State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE,
        State.FAULT, State.OPERATION_ENABLED]


def test_enable_steps_shutdown_switch_on_enable_operation_with_exact_bytes(
    scripted: tuple[ScriptedTransport, ModbusActuator, FakeClock],
) -> None:
    port, act, clock = scripted
    load(port,
         ("01 06 20 11 01 F4", "01 06 20 11 01 F4"),      # watchdog 500 ms
         ("01 06 20 10 00 01", "01 06 20 10 00 01"),      # heartbeat 1
         ("01 03 60 3F 00 01", "01 03 02 0000"),          # error code: none
         sw(0x0250),                                      # switch on disabled
         ("01 03 60 64 00 02", "01 03 04 CFC7 FFFF"),     # position, low word first
         sw(0x0250),
         cw(0x0006), sw(0x0250), sw(0x0231),              # shutdown: one poll, then ready
         cw(0x0007), sw(0x0233),                          # switch on
         cw(0x000F), sw(0x0237),                          # enable operation
         ("01 06 60 60 FF FF", "01 06 60 60 FF FF"),      # mode: vendor sine (-1)
         ("01 10 20 00 00 02 04 14 7B 00 05", "01 10 20 00 00 02"),   # 332923 counts, low first
         ("01 06 20 02 07 D0", "01 06 20 02 07 D0"),      # 2 Hz
         ("01 03 60 3F 00 01", "01 03 02 0000"), sw(0x0237),
         ("01 03 60 64 00 02", "01 03 04 0000 0000"),
         ("01 06 20 03 00 01", "01 06 20 03 00 01"),      # run
         ("01 06 20 03 00 00", "01 06 20 03 00 00"),      # safe state: stop,
         cw(0x0006),                                      # shutdown,
         ("01 03 60 3F 00 01", "01 03 02 0000"), sw(0x0231),   # confirmed
         ("01 03 60 64 00 02", "01 03 04 0000 0000"))
    st = act.initialize()
    assert (st.ready, st.fault) == (False, False)
    assert st.position_m == pytest.approx(-12345 * 0.01 / 131072, abs=1e-15)
    act.enable()
    assert clock.sleeps == [0.005]            # one poll while the shutdown was pending
    act.set_sine(0.0254, 2.0)
    act.start()
    act.safe_state()
    port.check()


def test_a_stuck_transition_names_the_state_after_the_timeout(
    scripted: tuple[ScriptedTransport, ModbusActuator, FakeClock],
) -> None:
    port, act, clock = scripted
    polls = 101           # 0.5 s / 0.005 s polls after the first read, then the deadline
    load(port, sw(0x0250), cw(0x0006), sw(0x0231), cw(0x0007),
         *[sw(0x0231)] * polls)
    with pytest.raises(DeviceTimeout) as err:
        act.enable()
    assert str(err.value) == (
        "actuator: drive stuck in state 'ready to switch on' (status word 0x0231) 0.5 s after "
        "'switch on' (control word 0x0007); expected 'switched on'")
    assert clock.t == pytest.approx(0.5, abs=1e-9)
    port.check()


def test_a_drive_in_fault_is_reset_on_a_rising_edge_of_bit_7(
    scripted: tuple[ScriptedTransport, ModbusActuator, FakeClock],
) -> None:
    port, act, _ = scripted
    load(port,
         sw(0x0208),                                       # enable refused: in fault
         sw(0x0208), cw(0x0000), cw(0x0080),               # reset: bit 7 low, then high,
         sw(0x0208), sw(0x0250), cw(0x0000),               # wait, bit 7 low again
         ("01 03 60 3F 00 01", "01 03 02 2310"), sw(0x0208),
         ("01 03 60 64 00 02", "01 03 04 0000 0000"),
         sw(0x0250))                                       # reset with no fault: no write
    with pytest.raises(DeviceFault, match="drive in state 'fault': reset the fault first"):
        act.enable()
    act.reset_fault()
    st = act.status()
    assert (st.fault, st.fault_code, st.fault_text) == (True, 0x2310,
                                                        "continuous over-current (overload)")
    act.reset_fault()
    port.check()


def test_a_fault_during_a_transition_is_a_device_fault() -> None:
    words = iter([0x0231, 0x0208])
    written: list[int] = []
    clock = FakeClock()
    with pytest.raises(DeviceFault, match=r"drive went to 'fault' \(status word 0x0208\) after "
                                          r"'switch on' \(control word 0x0007\)"):
        cia402.enable_operation(written.append, lambda: next(words), timeout_s=0.5,
                                poll_s=0.01, clock=clock, sleep=clock.sleep)
    assert written == [0x0007]


def test_device_identification_fc43_bytes(
    scripted: tuple[ScriptedTransport, ModbusActuator, FakeClock],
) -> None:
    port, act, _ = scripted
    # request: unit 1, FC 0x2B, MEI 0x0E, read code 1, object 0; reply: conformity 0x01, no
    # more, 3 objects: 0 "ACME", 1 "SD-7", 2 "2.1"
    load(port, ("01 2B 0E 01 00",
                "01 2B 0E 01 01 00 00 03 00 04 41434D45 01 04 53442D37 02 03 322E31"))
    assert act.identify() == {"VendorName": "ACME", "ProductCode": "SD-7",
                              "MajorMinorRevision": "2.1"}
    port.check()
