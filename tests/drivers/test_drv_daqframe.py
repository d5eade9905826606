"""The DAQ frame codec and stream parser, pinned with literal bytes and property tests."""

from __future__ import annotations

import binascii

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.daqframe import (
    SYNC,
    FrameParser,
    crc16,
    crc16_rows,
    decode_frame,
    encode_frame,
    encode_frames,
    frame_size,
)

# One 4-channel frame, written out by hand from the layout in docs/protocols.md:
# sync A5 5A | seq 7 (u32 LE) | 1000, -2000, 300000, 250000 (i32 LE) | CRC-16/CCITT-FALSE (LE)
FRAME_7 = bytes.fromhex(
    "a55a" "07000000" "e8030000" "30f8ffff" "e0930400" "90d00300" "5e30"
)
FRAME_0 = bytes.fromhex(
    "a55a" "00000000" "e8030000" "30f8ffff" "e0930400" "90d00300" "47b8"
)

PROPS = settings(max_examples=100, derandomize=True, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow])


def test_crc_is_ccitt_false_with_its_check_value() -> None:
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF


def test_frame_layout_is_pinned_byte_for_byte() -> None:
    assert frame_size(4) == 24
    assert encode_frame(7, [1000, -2000, 300000, 250000]) == FRAME_7
    assert encode_frame(0, [1000, -2000, 300000, 250000]) == FRAME_0
    assert int.from_bytes(FRAME_7[-2:], "little") == binascii.crc_hqx(FRAME_7[:-2], 0xFFFF)
    assert decode_frame(FRAME_7, 4) == (7, [1000, -2000, 300000, 250000])


def test_vectorised_crc_matches_the_reference_row_by_row() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 16, 17, 64):  # both the row-by-row and the vectorised path
        rows = rng.integers(0, 256, size=(n, 22), dtype=np.uint8)
        got = crc16_rows(rows)
        want = [binascii.crc_hqx(r.tobytes(), 0xFFFF) for r in rows]
        assert got.tolist() == want


def test_encode_frames_matches_single_frames_and_wraps_the_counter() -> None:
    counts = np.array([[1, -1, 2**23 - 1, -(2**23)], [5, 6, 7, 8], [0, 0, 0, 0]])
    data = encode_frames(2**32 - 2, counts)
    assert data == b"".join(encode_frame(s, list(c)) for s, c in
                            zip([2**32 - 2, 2**32 - 1, 0], counts.tolist(), strict=True))


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (FRAME_7[:-1], "23 bytes"),
        (b"\x00" + FRAME_7[1:], "sync"),
        (FRAME_7[:10] + bytes([FRAME_7[10] ^ 1]) + FRAME_7[11:], "CRC mismatch"),
    ],
)
def test_decode_frame_refuses_bad_frames(frame: bytes, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        decode_frame(frame, 4)


def _stream(n: int, seed: int = 1) -> tuple[bytes, np.ndarray]:
    counts = np.random.default_rng(seed).integers(-(2**23), 2**23, size=(n, 4))
    return encode_frames(0, counts), counts


def test_parser_returns_every_frame_whatever_the_chunking() -> None:
    data, counts = _stream(120)
    for chunk in (1, 5, 23, 24, 25, 1000, len(data)):
        p = FrameParser(4)
        seqs, got = [], []
        for i in range(0, len(data), chunk):
            b = p.feed(data[i:i + chunk])
            seqs.append(b.seq)
            got.append(b.counts)
        assert np.array_equal(np.concatenate(seqs), np.arange(120))
        assert np.array_equal(np.concatenate(got), counts)
        assert (p.frames, p.lost_frames, p.crc_errors, p.bytes_skipped, p.buffered) == (
            120, 0, 0, 0, 0)


def test_parser_counts_each_kind_of_damage_exactly() -> None:
    data, counts = _stream(100)
    d = bytearray(data)
    d[24 * 10 + 8] ^= 0xFF          # frame 10: payload byte flipped -> CRC error
    del d[24 * 20 + 5]              # frame 20: one byte lost -> CRC error, resync
    d[24 * 30 - 1] = 0x00           # frame 30 (one byte earlier now): sync hit, no candidate
    d[:0] = b"\x5a\xa5\x00garbage"  # leading noise
    p = FrameParser(4)
    b = p.feed(bytes(d))
    assert len(b) == 97
    assert b.lost_frames == 3
    assert b.crc_errors == 2
    kept = np.setdiff1d(np.arange(100), [10, 20, 30])
    assert np.array_equal(b.seq, kept)
    assert np.array_equal(b.counts, counts[kept])
    assert len(d) == len(b) * 24 + b.bytes_skipped + p.buffered


def test_parser_unwraps_the_32_bit_counter_and_counts_the_gap_across_it() -> None:
    counts = np.zeros((4, 4), dtype=np.int64)
    frames = encode_frames(2**32 - 2, counts)
    p = FrameParser(4)
    p.reset(expect_seq=None)
    b = p.feed(frames[:48] + frames[72:])  # drop the frame with sequence 0
    assert b.raw_seq.tolist() == [2**32 - 2, 2**32 - 1, 1]
    assert b.seq.tolist() == [2**32 - 2, 2**32 - 1, 2**32 + 1]
    assert b.lost_frames == 1


def test_reset_expects_sequence_zero_so_missing_first_frames_count() -> None:
    data, _ = _stream(10)
    p = FrameParser(4)
    p.reset(expect_seq=0)
    b = p.feed(data[3 * 24:])
    assert b.seq[0] == 3 and b.lost_frames == 3


def _split(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    out, prev = [], 0
    for c in [*points, len(data)]:
        out.append(data[prev:c])
        prev = c
    return out


@PROPS
@given(data=st.binary(max_size=3000), cuts=st.lists(st.integers(0, 10_000), max_size=20))
def test_random_bytes_never_crash_and_never_yield_a_frame_that_fails_its_crc(
    data: bytes, cuts: list[int]
) -> None:
    p = FrameParser(4)
    frames = []
    for chunk in _split(data, cuts):
        b = p.feed(chunk)
        for raw, c in zip(b.raw_seq.tolist(), b.counts.tolist(), strict=True):
            frames.append(encode_frame(raw, c))
    for f in frames:
        assert f in data                      # it was really in the input...
        assert crc16(f[:-2]) == int.from_bytes(f[-2:], "little")  # ...with a valid CRC
    assert len(data) == p.frames * 24 + p.bytes_skipped + p.buffered


mutation = st.tuples(st.sampled_from(["flip", "delete", "insert"]), st.integers(0, 10**6),
                     st.integers(1, 255))


@PROPS
@given(n=st.integers(1, 60), muts=st.lists(mutation, max_size=8),
       cuts=st.lists(st.integers(0, 10_000), max_size=10), seed=st.integers(0, 2**16))
def test_mangled_streams_resynchronise_and_only_damaged_frames_are_lost(
    n: int, muts: list[tuple[str, int, int]], cuts: list[int], seed: int
) -> None:
    clean, counts = _stream(n, seed)
    size = 24
    # apply the mutations from the end backwards so earlier positions stay meaningful
    data = bytearray(clean)
    touched: set[int] = set()
    for op, where, value in sorted(muts, key=lambda m: m[1] % len(clean), reverse=True):
        pos = where % len(clean)
        if op == "flip":
            data[pos] ^= value
            touched.add(pos // size)
        elif op == "delete":
            del data[pos]
            touched.add(pos // size)
        else:
            data[pos:pos] = bytes([value])
            if pos % size:
                touched.add(pos // size)
    p = FrameParser(4)
    p.reset(expect_seq=0)
    got_seq, got_counts = [], []
    for chunk in _split(bytes(data), cuts):
        b = p.feed(chunk)
        got_seq += b.seq.tolist()
        got_counts += b.counts.tolist()
    for s, c in zip(got_seq, got_counts, strict=True):
        f = encode_frame(s % 2**32, c)
        assert crc16(f[:-2]) == int.from_bytes(f[-2:], "little")
    originals = all(0 <= s < n and c == counts[s].tolist()
                    for s, c in zip(got_seq, got_counts, strict=True))
    if originals:  # unless a spurious CRC match (p ~ 2^-16) was taken for a frame:
        assert set(range(n)) - touched <= set(got_seq)
        assert got_seq == sorted(got_seq)
        if got_seq:
            assert p.lost_frames == got_seq[-1] + 1 - len(got_seq)


def test_sync_word_is_a5_5a() -> None:
    assert SYNC == b"\xa5\x5a"
