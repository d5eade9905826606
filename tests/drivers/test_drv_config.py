"""The rig config: loading, errors that name file and field, limits, round trip."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from rig.core.config import (
    RtuLink,
    TcpLink,
    default_rig_config,
    dump_rig_config,
    load_rig_config,
    parse_rig_config,
)
from rig.core.errors import ConfigError, LimitError


def test_default_config_describes_the_simulated_rig() -> None:
    c = default_rig_config()
    assert isinstance(c.actuator.link, TcpLink)
    assert c.actuator.registers.position.words == 2
    assert c.actuator.registers.writable_addresses() == frozenset(range(8))
    assert [ch.signal for ch in c.daq.channels] == ["x_m", "F_N", "I_A", "T_C"]
    assert c.daq.sample_rate_hz == 5000
    assert c.supply.commands.set_current == "CURR {value:.4f}"
    assert c.limits.max_current_A == 2.0
    assert c.actuator.fault_codes[3].startswith("watchdog")


def test_dump_and_parse_round_trip(tmp_path: Path) -> None:
    c = default_rig_config()
    p = tmp_path / "rig.toml"
    p.write_text(dump_rig_config(c), encoding="utf-8")
    assert load_rig_config(p) == c
    rtu = c.model_copy(update={"actuator": c.actuator.model_copy(
        update={"link": RtuLink(url="/dev/ttyUSB0", baudrate=57600, parity="E")})})
    assert parse_rig_config(dump_rig_config(rtu)) == rtu


def _edited(tmp_path: Path, edit: str, where: str = "") -> Path:
    data = dump_rig_config(default_rig_config())
    if where:
        assert where in data, where
        data = data.replace(where, edit)
    else:
        data += edit
    p = tmp_path / "bad_rig.toml"
    p.write_text(data, encoding="utf-8")
    return p


@pytest.mark.parametrize(
    ("edit", "where", "message"),
    [
        ("max_force = 3\n", "", "limits.max_force: unknown key"),
        ("scale = -1e-05\n", "scale = 1e-05\n",
         "actuator.registers.amplitude.scale: Input should be greater than 0"),
        ('port = "fast"\n', "port = 5020\n", "actuator.link.port: Input should be a valid integer"),
        ("address = 12\n", "address = 10\n",
         "actuator.registers: position: register 12 overlaps status"),
        ('set_current = "CURR"\n', 'set_current = "CURR {value:.4f}"\n',
         "supply.commands: set_current: template 'CURR' must contain exactly one {value}"),
        ('signal = "x_m"\ngain = 0.001\n', 'signal = "F_N"\ngain = 0.001\n',
         "daq: each signal may appear on one channel only"),
        ("sample_rate_hz = 50\n", "sample_rate_hz = 5000\n", "daq.sample_rate_hz: Input should be"),
        ("timeout_s = 0.05\n", "timeout_s = 0.5\n\n[actuator.fault_codes]",
         "actuator.watchdog: timeout_s must be longer than period_s"),
        ('kind = "udp"\n', 'kind = "tcp"\n', "actuator.link"),
    ],
)
def test_errors_name_the_file_and_the_field(tmp_path: Path, edit: str, where: str,
                                            message: str) -> None:
    if "fault_codes" in where:
        edit = edit + "\n[actuator.fault_codes]"
    p = _edited(tmp_path, edit, where)
    with pytest.raises(ConfigError) as err:
        load_rig_config(p)
    text = str(err.value)
    assert text.startswith(f"{p}: ")
    assert message in text


def test_missing_section_and_bad_toml_and_missing_file(tmp_path: Path) -> None:
    data = tomllib.loads(dump_rig_config(default_rig_config()))
    del data["limits"]
    with pytest.raises(ConfigError, match="limits: required key missing"):
        from rig.core.config import rig_config_from_dict
        rig_config_from_dict(data, "x.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("[actuator\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"broken.toml: invalid TOML"):
        load_rig_config(bad)
    with pytest.raises(ConfigError, match=r"nothere.toml: cannot read rig config"):
        load_rig_config(tmp_path / "nothere.toml")


def test_writable_registers_must_be_holding_registers() -> None:
    text = dump_rig_config(default_rig_config()).replace(
        '[actuator.registers.run]\naddress = 4\nwords = 1\nsigned = false\nscale = 1.0\n'
        'table = "holding"', '[actuator.registers.run]\naddress = 4\ntable = "input"')
    with pytest.raises(ConfigError, match="run: a written register must be in the holding"):
        parse_rig_config(text, "r.toml")


def test_limits_refuse_out_of_envelope_setpoints_with_the_key_name() -> None:
    lim = default_rig_config().limits
    lim.check_sine(0.0254, 3.0)
    lim.check_current(2.0)
    with pytest.raises(LimitError, match="min_current_A = 0"):  # the supply is unipolar
        lim.check_current(-0.5)
    lim.model_copy(update={"min_current_A": -2.0}).check_current(-2.0)
    for args, key in [((0.051, 1.0), "max_stroke_mm"), ((0.0254, 21.0), "max_frequency_hz"),
                      ((0.04, 5.0), "max_velocity_m_s"), ((-0.01, 1.0), "negative"),
                      ((0.01, 0.0), "positive"), ((float("nan"), 1.0), "finite")]:
        with pytest.raises(LimitError, match=key):
            lim.check_sine(*args)
    with pytest.raises(LimitError, match="max_current_A = 2"):
        lim.check_current(2.01)
    with pytest.raises(LimitError, match="max_force_N"):
        lim.check_force(6001.0)
    with pytest.raises(LimitError, match="max_temperature_C"):
        lim.check_temperature(80.5)
