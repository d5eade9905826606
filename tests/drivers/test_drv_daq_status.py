"""DAQ frames with a status byte (overrun, ADC saturation) and the supported-rate list:
literal bytes through the driver (the emulator: tests/sim_devices/test_simdev_daq_status.py)."""

from __future__ import annotations

import binascii
import logging
import struct

import pytest

from drivers.daq import DaqStatusEvent, SerialDaq, parse_rates
from drivers.daqframe import FrameParser, encode_frame, frame_size
from drivers.testing import ScriptedTransport
from rig.core.config import DaqConfig, default_rig_config
from rig.core.errors import InputError, ProtocolError

pytestmark = pytest.mark.timeout(60)

# sequence 7, status 0x82 (overrun before this frame, channel 1 = F_N saturated), counts 1000,
# -2000, 300000, 250000; then sequence 8, status 0x08 (channel 3 = T_C saturated)
S7 = bytes.fromhex("a55a07000000 82 e8030000 30f8ffff e0930400 90d00300 3c3d")
S8 = bytes.fromhex("a55a08000000 08 e9030000 30f8ffff e0930400 ffff7f00 cd6f")


def _by_hand(seq: int, status: int, counts: list[int]) -> bytes:
    body = b"\xa5\x5a" + struct.pack("<IB4i", seq, status, *counts)
    return body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


def status_cfg() -> DaqConfig:
    return default_rig_config().daq.model_copy(update={"status_byte": True})


def test_status_frames_are_25_bytes_and_match_the_layout() -> None:
    assert frame_size(4, True) == 25 and status_cfg().frame_bytes == 25
    assert S7 == _by_hand(7, 0x82, [1000, -2000, 300000, 250000])
    assert S8 == _by_hand(8, 0x08, [1001, -2000, 300000, 8388607])
    assert encode_frame(7, [1000, -2000, 300000, 250000], 0x82) == S7
    batch = FrameParser(4, status_byte=True).feed(S7 + S8)
    assert batch.status is not None and batch.status.tolist() == [0x82, 0x08]
    assert batch.counts[1].tolist() == [1001, -2000, 300000, 8388607]
    with pytest.raises(ValueError, match="at most 7 channels"):
        frame_size(8, True)


def test_the_driver_counts_and_logs_overruns_and_saturation_onsets(
    caplog: pytest.LogCaptureFixture,
) -> None:
    s9 = _by_hand(9, 0x08, [1, 2, 3, 8388607])      # T_C still saturated: no new onset
    s10 = _by_hand(10, 0x00, [1, 2, 3, 4])
    s11 = _by_hand(11, 0x88, [1, 2, 3, 8388607])    # overrun, and T_C saturates again
    port = ScriptedTransport([(b"START\n", b"OK\n" + S7 + S8 + s9 + s10 + s11),
                              (b"STOP\n", b"STOPPED 12\n")])
    daq = SerialDaq(port, status_cfg())
    daq.start()
    daq._parser.reset(expect_seq=7)
    with caplog.at_level(logging.WARNING, logger="drivers.daq"):
        block = daq.read_block()
    assert len(block) == 5 and (block.overruns, block.saturated_frames) == (2, 4)
    assert block.T_C is not None and block.T_C[1] == pytest.approx(838.8607)
    assert daq.events == [DaqStatusEvent("overrun", 7), DaqStatusEvent("saturation", 7, "F_N"),
                          DaqStatusEvent("saturation", 8, "T_C"), DaqStatusEvent("overrun", 11),
                          DaqStatusEvent("saturation", 11, "T_C")]
    assert daq.overruns_total == 2
    assert daq.saturated_frames_total == {"x_m": 0, "F_N": 1, "I_A": 0, "T_C": 3}
    assert [r.getMessage() for r in caplog.records] == [
        "daq: FIFO overrun before frame 7 (frames discarded by the DAQ)",
        "daq: channel F_N ADC saturated from frame 7",
        "daq: channel T_C ADC saturated from frame 8",
        "daq: FIFO overrun before frame 11 (frames discarded by the DAQ)",
        "daq: channel T_C ADC saturated from frame 11"]
    assert daq.stop() == 12
    port.check()


def test_rates_are_chosen_from_the_devices_list() -> None:
    assert parse_rates("1000,5000,2500") == (1000, 2500, 5000)
    assert parse_rates("100..100000") is None
    with pytest.raises(ProtocolError, match="not a list of rates"):
        parse_rates("fast")
    cfg = default_rig_config().daq
    port = ScriptedTransport([
        (b"*IDN?\n", b"LAB,UDAQ,1,0.3\n"), (b"CHAN?\n", b"4\n"),
        (b"RATES?\n", b"1000,2500,5000,10000\n"),
        (b"RATE 5000\n", b"OK\n"), (b"RATE?\n", b"5000\n"),
        (b"RATE 2500\n", b"OK\n"), (b"RATE?\n", b"2500\n")])
    daq = SerialDaq(port, cfg)
    daq.initialize()
    assert daq.supported_rates == (1000, 2500, 5000, 10000)
    with pytest.raises(InputError) as err:
        daq.configure(3000)
    assert str(err.value) == ("daq: sample rate 3000 Hz is not one the DAQ supports (1000, "
                              "2500, 5000, 10000 Hz); nearest: 2500 or 5000 Hz")
    daq.configure(2500)
    port.check()
    # older firmware without RATES?: any whole rate in the range
    port = ScriptedTransport([
        (b"*IDN?\n", b"X,Y,Z,1\n"), (b"CHAN?\n", b"4\n"),
        (b"RATES?\n", b"ERR 1 unknown command\n"),
        (b"RATE 5000\n", b"OK\n"), (b"RATE?\n", b"5000\n")])
    daq = SerialDaq(port, cfg)
    daq.initialize()
    assert daq.supported_rates is None
    port.check()
