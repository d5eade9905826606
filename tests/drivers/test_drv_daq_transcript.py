"""DAQ driver transcripts: exact command bytes, literal frames, SI values and loss accounting."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.daq import SerialDaq
from drivers.daqframe import encode_frames
from drivers.testing import ScriptedTransport
from rig.core.config import DaqConfig, default_rig_config
from rig.core.errors import DeviceTimeout, InputError, LinkError, ProtocolError

pytestmark = pytest.mark.timeout(30)

# Frames 0 and 1 written out by hand (layout in docs/protocols.md):
# x = 1000 counts, F = -2000, I = 300000, T = 250000; then 1001, -1990, 300100, 250001.
F0 = bytes.fromhex("a55a00000000e803000030f8ffffe093040090d0030047b8")
F1 = bytes.fromhex("a55a01000000e90300003af8ffff4494040091d00300e6de")


@pytest.fixture
def cfg() -> DaqConfig:
    return default_rig_config().daq


def test_literal_frames_match_the_encoder() -> None:
    assert encode_frames(0, np.array([[1000, -2000, 300000, 250000],
                                      [1001, -1990, 300100, 250001]])) == F0 + F1


def test_initialize_zero_start_read_stop_bytes(cfg: DaqConfig) -> None:
    port = ScriptedTransport([
        (b"*IDN?\n", b"RIGSIM,DAQ-4,SN0001,1.0\n"),
        (b"CHAN?\n", b"4\n"),
        (b"RATES?\n", b"100..100000\n"),
        (b"RATE 5000\n", b"OK\n"),
        (b"RATE?\n", b"5000\n"),
        (b"ZERO 1\n", b"OK\n"),
        (b"START\n", b"OK\n" + F0 + F1[:10]),
        (None, F1[10:]),
        (b"STOP\n", F0[:7] + b"STOPPED 3\n"),   # a part frame in flight, then the reply
    ])
    daq = SerialDaq(port, cfg)
    assert daq.initialize() == "RIGSIM,DAQ-4,SN0001,1.0"
    daq.zero("F_N")
    daq.start()
    block = daq.read_block()
    assert len(block) == 2 and block.seq0 == 0
    assert block.t.tolist() == [0.0, 1 / 5000]
    assert block.x_m.tolist() == pytest.approx([1000e-8, 1001e-8], abs=1e-15)
    assert block.F_N.tolist() == pytest.approx([-2.0, -1.99], abs=1e-12)
    assert block.I_A is not None and block.I_A.tolist() == pytest.approx([0.3, 0.3001])
    assert block.T_C is not None and block.T_C.tolist() == pytest.approx([25.0, 25.0001])
    assert (block.lost_frames, block.crc_errors) == (0, 0)
    assert daq.stop() == 3
    port.check()


def test_gaps_and_crc_errors_are_reported_with_the_block_they_precede(cfg: DaqConfig) -> None:
    counts = np.arange(40).reshape(10, 4) * 1000
    frames = bytearray(encode_frames(0, counts))
    frames[3 * 24 + 9] ^= 0x10           # frame 3: CRC error
    del frames[6 * 24:7 * 24]            # frame 6: missing
    port = ScriptedTransport([(b"START\n", b"OK\n" + bytes(frames)),
                              (b"STOP\n", b"STOPPED 10\n")])
    daq = SerialDaq(port, cfg)
    daq.start()
    b1 = daq.read_block(max_frames=4)
    assert b1.seq0 == 0 and len(b1) == 4
    assert (b1.lost_frames, b1.crc_errors) == (1, 1)   # frames 0 1 2 4: frame 3 bad
    b2 = daq.read_block()
    assert b2.seq0 == 5
    assert (b2.lost_frames, b2.crc_errors) == (1, 0)   # frames 5 7 8 9: frame 6 missing
    seqs = np.concatenate([b1.t, b2.t]) * 5000
    assert np.rint(seqs).astype(int).tolist() == [0, 1, 2, 4, 5, 7, 8, 9]
    assert b2.x_m.tolist() == pytest.approx((counts[[5, 7, 8, 9], 0] * 1e-8).tolist())
    assert (daq.frames_received, daq.lost_frames_total, daq.crc_errors_total) == (8, 2, 1)
    assert daq.stop() == 10
    port.check()


def test_commands_are_refused_while_streaming_without_writing(cfg: DaqConfig) -> None:
    port = ScriptedTransport([(b"START\n", b"OK\n")])
    daq = SerialDaq(port, cfg)
    daq.start()
    before = bytes(port.written)
    with pytest.raises(ProtocolError, match="not allowed while streaming"):
        daq.configure(10000)
    with pytest.raises(ProtocolError, match="not allowed while streaming"):
        daq.zero("x_m")
    assert bytes(port.written) == before
    port.check()


def test_bad_arguments_are_refused_before_anything_is_sent(cfg: DaqConfig) -> None:
    port = ScriptedTransport([])
    daq = SerialDaq(port, cfg)
    with pytest.raises(InputError, match=r"100 \.\. 100000"):
        daq.configure(200_000)
    with pytest.raises(InputError, match="no channel carries 'v_m_s'"):
        daq.zero("v_m_s")
    with pytest.raises(ProtocolError, match="before start"):
        daq.read_block()
    assert port.written == b""


def test_device_errors_and_wrong_channel_count(cfg: DaqConfig) -> None:
    port = ScriptedTransport([(b"*IDN?\n", b"X,Y,Z,1\n"), (b"CHAN?\n", b"3\n"),
                              (b"RATE 5000\n", b"ERR 2 rate out of range 100..100000\n")])
    daq = SerialDaq(port, cfg)
    with pytest.raises(ProtocolError, match="DAQ streams 3 channels, the rig config lists 4"):
        daq.initialize()
    with pytest.raises(ProtocolError, match="'RATE 5000' refused: ERR 2 rate out of range"):
        daq.configure(5000)
    port.check()


def test_silence_is_a_timeout_and_a_dead_port_a_link_error_then_reconnect(
    cfg: DaqConfig,
) -> None:
    port = ScriptedTransport([(b"*IDN?\n", None)])
    daq = SerialDaq(port, cfg.model_copy(update={"timeout_s": 0.05}))
    with pytest.raises(DeviceTimeout, match=r"no reply to '\*IDN\?' within 0\.05 s"):
        daq.initialize()
    port.add((b"START\n", b"OK\n" + F0 + F1[:5]))
    daq.start()
    assert len(daq.read_block()) == 1
    with pytest.raises(DeviceTimeout, match="no complete frame"):
        daq.read_block(timeout_s=0.02)
    port.add((None, OSError("[Errno 5] Input/output error")))
    port.reset_input_buffer()
    with pytest.raises(LinkError, match="link lost while reading frames"):
        daq.read_block()
    port.fail_open = OSError("could not open port /tmp/x/daq: No such file")
    with pytest.raises(LinkError, match="link down and cannot be reopened"):
        daq.read_block()
    port.add((None, F1))
    block = daq.read_block()   # reopened; frame 1 arrives
    assert block.seq0 == 1 and port.open_count == 1
    port.check()
