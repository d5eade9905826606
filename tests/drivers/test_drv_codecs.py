"""Register map and SCPI codecs: pure functions, literal values."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from drivers.registers import (
    counts_to_words,
    decode,
    encode,
    read_spans,
    status_flags,
    words_to_counts,
)
from drivers.scpi import (
    command_header,
    encode_command,
    parse_bool,
    parse_error,
    parse_float,
    parse_identity,
    render,
)
from drivers.supply import ramp_steps
from rig.core.config import RegisterField, StatusBits, default_rig_config
from rig.core.errors import LimitError, ProtocolError

AMP = RegisterField(address=2, scale=1e-5)
POS = RegisterField(address=12, words=2, signed=True, scale=1e-6)


def test_unsigned_single_word_scaling() -> None:
    assert encode(AMP, 0.0254) == [2540]
    assert encode(AMP, 0.0) == [0]
    assert encode(AMP, 0.65535) == [65535]
    assert decode(AMP, [2540]) == pytest.approx(0.0254, abs=1e-12)


def test_signed_two_word_values_are_high_word_first() -> None:
    assert encode(POS, -0.012345) == [0xFFFF, 0xCFC7]
    assert encode(POS, 0.1) == [0x0001, 0x86A0]
    assert decode(POS, [0xFFFF, 0xCFC7]) == pytest.approx(-0.012345, abs=1e-12)
    assert words_to_counts(POS, [0x8000, 0x0000]) == -(2**31)
    assert counts_to_words(POS, 2**31 - 1) == [0x7FFF, 0xFFFF]


@pytest.mark.parametrize("value", [-1e-5, 0.65536, float("nan"), float("inf")])
def test_values_the_register_cannot_hold_are_refused(value: float) -> None:
    with pytest.raises(LimitError, match="amplitude"):
        encode(AMP, value, name="amplitude")


def test_word_checks() -> None:
    with pytest.raises(ValueError, match="2 word"):
        words_to_counts(POS, [1])
    with pytest.raises(ValueError, match="16-bit"):
        words_to_counts(AMP, [70000])


def test_status_flags_follow_the_configured_bits() -> None:
    bits = StatusBits(ready=0, running=1, fault=2, at_limit=3)
    assert status_flags(0b1011, bits) == {"ready": True, "running": True, "fault": False,
                                         "at_limit": True}
    swapped = StatusBits(ready=15, running=8, fault=0, at_limit=1)
    assert status_flags(0x8001, swapped) == {"ready": True, "running": False, "fault": True,
                                            "at_limit": False}


def test_read_spans_merge_only_contiguous_fields_of_one_table() -> None:
    m = default_rig_config().actuator.registers
    spans = read_spans({"status": m.status, "fault_code": m.fault_code, "position": m.position})
    assert [(s.table, s.address, s.count, s.fields) for s in spans] == [
        ("holding", 10, 4, ("status", "fault_code", "position"))]
    split = read_spans({"a": RegisterField(address=10), "b": RegisterField(address=12),
                        "c": RegisterField(address=11, table="input")})
    assert [(s.table, s.address, s.count) for s in split] == [
        ("holding", 10, 1), ("holding", 12, 1), ("input", 11, 1)]
    assert spans[0].slice(m.position, [1, 2, 3, 4]) == [3, 4]


def test_scpi_rendering_and_framing() -> None:
    assert render("CURR {value:.4f}", 0.35) == "CURR 0.3500"
    assert render("OUTP ON") == "OUTP ON"
    assert encode_command("CURR 0.3500", "\n") == b"CURR 0.3500\n"
    assert encode_command("*IDN?", "\r\n") == b"*IDN?\r\n"
    assert command_header(" curr 0.5 ") == "CURR"
    with pytest.raises(ValueError, match="needs a value"):
        render("CURR {value}")


def test_scpi_reply_parsing() -> None:
    assert parse_float(b"0.3500\n", "psu", "CURR?") == 0.35
    assert parse_float("+5.000E-01", "psu", "CURR?") == 0.5
    assert parse_bool("1", "psu", "OUTP?") is True
    assert parse_bool(b"OFF\n", "psu", "OUTP?") is False
    assert parse_error('-222,"Data out of range"', "psu", "SYST:ERR?") == (-222,
                                                                           "Data out of range")
    assert parse_error('0,"No error"', "psu", "SYST:ERR?") == (0, "No error")
    idn = parse_identity("RIGSIM,PSU-1,SN0002,1.0", "psu")
    assert (idn.manufacturer, idn.model, idn.serial, idn.firmware) == (
        "RIGSIM", "PSU-1", "SN0002", "1.0")


@pytest.mark.parametrize(
    ("fn", "reply", "match"),
    [
        (parse_float, "p.3500", "not a number"),
        (parse_float, "nan", "not a number"),
        (parse_float, b"\xff1", "not ASCII"),
        (parse_bool, "2", "not a boolean"),
        (parse_error, "-222 Data out of range", "not an error entry"),
        (parse_identity, "RIGSIM PSU", "not an identity"),
    ],
)
def test_scpi_garbage_is_a_protocol_error_naming_device_and_command(
    fn: Callable[..., object], reply: str | bytes, match: str
) -> None:
    with pytest.raises(ProtocolError, match=match) as err:
        fn(reply, "supply", "CURR?")
    assert err.value.device == "supply"


def test_ramp_steps_never_exceed_the_slew_rate() -> None:
    assert ramp_steps(0.0, 0.35, 10.0, 0.01) == pytest.approx([0.0875, 0.175, 0.2625, 0.35])
    assert ramp_steps(0.35, 0.35, 10.0, 0.01) == [0.35]
    assert ramp_steps(1.0, 0.0, 5.0, 0.1) == [0.5, 0.0]
    steps = ramp_steps(0.123, 1.987, 2.5, 0.02)
    diffs = [b - a for a, b in zip([0.123, *steps], steps, strict=False)]
    assert max(diffs) <= 2.5 * 0.02 + 1e-12
    assert steps[-1] == 1.987 and len(steps) == 38
