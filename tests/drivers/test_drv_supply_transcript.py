"""Supply driver transcripts: exact SCPI lines, ramp steps and sleeps, faults, safe state."""

from __future__ import annotations

import pytest

from drivers.supply import ScpiSupply
from drivers.testing import ScriptedTransport
from rig.core.config import RigConfig, SupplyCommands, default_rig_config
from rig.core.errors import DeviceFault, DeviceTimeout, LimitError, LinkError, ProtocolError

pytestmark = pytest.mark.timeout(30)

NO_ERR = b'0,"No error"\n'


@pytest.fixture
def cfg() -> RigConfig:
    return default_rig_config()


def make(cfg: RigConfig, script: list[tuple[bytes | None, bytes | BaseException | None]],
         **supply: object) -> tuple[ScriptedTransport, ScpiSupply, list[float]]:
    port = ScriptedTransport(script)
    sleeps: list[float] = []
    sc = cfg.supply.model_copy(update=supply) if supply else cfg.supply
    return port, ScpiSupply(port, sc, cfg.limits, sleep=sleeps.append), sleeps


def test_initialize_output_and_a_ramped_change(cfg: RigConfig) -> None:
    port, psu, sleeps = make(cfg, [
        (b"*IDN?\n", b"RIGSIM,PSU-1,SN0002,1.0\n"),
        (b"CURR?\n", b"0.0000\n"),
        (b"OUTP?\n", b"0\n"),
        (b"SYST:ERR?\n", NO_ERR),
        (b"OUTP ON\n", None),
        (b"OUTP?\n", b"1\n"),
        (b"SYST:ERR?\n", NO_ERR),
        (b"CURR 0.0875\n", None),   # 0.35 A at 10 A/s in 10 ms steps: 4 equal steps
        (b"CURR 0.1750\n", None),
        (b"CURR 0.2625\n", None),
        (b"CURR 0.3500\n", None),
        (b"CURR?\n", b"0.3500\n"),
        (b"SYST:ERR?\n", NO_ERR),
        (b"MEAS:CURR?\n", b"0.3498\n"),
    ])
    assert psu.initialize() == "RIGSIM,PSU-1,SN0002,1.0"
    psu.set_output(True)
    psu.set_current(0.35)
    assert sleeps == [0.01, 0.01, 0.01]
    assert psu.setpoint_a == 0.35 and psu.output_on is True
    assert psu.measure_current() == 0.3498
    port.check()


def test_setpoints_beyond_the_limit_send_nothing(cfg: RigConfig) -> None:
    port, psu, _ = make(cfg, [])
    for bad in (2.5, -2.01, float("nan")):
        with pytest.raises(LimitError):
            psu.set_current(bad)
    assert port.written == b""


def test_safe_state_ramps_down_switches_off_and_confirms(cfg: RigConfig) -> None:
    port, psu, sleeps = make(cfg, [
        (b"CURR?\n", b"1.0000\n"),          # setpoint unknown to the driver: ask
        *[(f"CURR {v:.4f}\n".encode(), None) for v in (0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3,
                                                        0.2, 0.1, 0.0)],
        (b"CURR?\n", b"0.0000\n"),
        (b"OUTP OFF\n", None),
        (b"CURR?\n", b"0.0000\n"),
        (b"OUTP?\n", b"0\n"),
    ])
    psu.safe_state()
    assert len(sleeps) == 9
    assert psu.setpoint_a == 0.0 and psu.output_on is False
    port.check()


def test_device_error_queue_is_a_device_fault_with_the_first_code(cfg: RigConfig) -> None:
    port, psu, _ = make(cfg, [
        (b"CURR?\n", b"0.0000\n"), (b"CURR 0.0000\n", None), (b"CURR?\n", b"0.0000\n"),
        (b"OUTP OFF\n", None), (b"OUTP?\n", b"0\n"),
        (b"SYST:ERR?\n", b'301,"Coil open circuit; output tripped"\n'),
        (b"SYST:ERR?\n", b'-222,"Data out of range"\n'),
        (b"SYST:ERR?\n", NO_ERR),
    ])
    with pytest.raises(DeviceFault, match=r'301,"Coil open circuit; output tripped"; '
                                          r'-222,"Data out of range"') as err:
        psu.set_output(False)
    assert err.value.code == 301
    port.check()


def test_garbled_missing_and_failed_replies(cfg: RigConfig) -> None:
    port, psu, _ = make(cfg, [(b"MEAS:CURR?\n", b"p.3500\n"),
                              (b"MEAS:CURR?\n", b"0.35"),
                              (b"MEAS:CURR?\n", OSError("write failed: [Errno 5]"))],
                        timeout_s=0.05)
    with pytest.raises(ProtocolError, match=r"reply to 'MEAS:CURR\?' is not a number: 'p\.3500'"):
        psu.measure_current()
    with pytest.raises(DeviceTimeout, match=r"no reply to 'MEAS:CURR\?' within 0\.05 s "
                                            r"\(got b'0\.35'\)"):
        psu.measure_current()
    with pytest.raises(LinkError, match="link lost"):
        psu.measure_current()
    port.check()
    # the next command reopens the port first and has to re-learn the setpoint
    port.add((b"CURR?\n", b"0.2000\n"), (b"CURR 0.1000\n", None), (b"CURR 0.0000\n", None),
             (b"CURR?\n", b"0.0000\n"), (b"OUTP OFF\n", None), (b"CURR?\n", b"0.0000\n"),
             (b"OUTP?\n", b"0\n"))
    psu.safe_state()
    assert port.open_count == 1
    port.check()


def test_safe_state_still_switches_off_when_the_ramp_fails(cfg: RigConfig) -> None:
    port, psu, _ = make(cfg, [
        (b"CURR?\n", b"garbage\n"),            # the ramp cannot start...
        (b"CURR 0.0000\n", None),              # ...so zero is sent directly
        (b"OUTP OFF\n", None),
        (b"CURR?\n", b"0.0000\n"),
        (b"OUTP?\n", b"0\n"),
    ])
    with pytest.raises(ProtocolError, match="safe state not confirmed: reply to 'CURR\\?'"):
        psu.safe_state()
    port.check()


def test_templates_from_the_config_change_the_bytes(cfg: RigConfig) -> None:
    cmds = SupplyCommands(set_current="SOUR:CURR {value:.3f}", query_current="SOUR:CURR?",
                          query_error="SYST:ERR:NEXT?", query_output=None,
                          write_termination="\r\n", read_termination="\r\n")
    port, psu, _ = make(cfg, [
        (b"SOUR:CURR?\r\n", b"0.000\r\n"),
        (b"SOUR:CURR 0.500\r\n", None),
        (b"SOUR:CURR?\r\n", b"0.500\r\n"),
        (b"SYST:ERR:NEXT?\r\n", b'0,"No error"\r\n'),
    ], commands=cmds, slew_rate_A_s=100.0)
    psu.set_current(0.5)
    port.check()
