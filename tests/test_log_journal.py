"""The journal codec of the campaign log, pinned with literal bytes (no file system, no HDF5)."""

from __future__ import annotations

import io
import zlib
from pathlib import Path

import numpy as np
import pytest

from rig.core.errors import LogError
from rig.log.journal import (
    FILE_MAGIC,
    FRAME_MAGIC,
    Record,
    decode,
    encode,
    read_frames,
    valid_frames_after,
)

# one block record of two samples: frame magic, payload length 64, CRC-32 of the payload, then
# the payload: JSON length 44, the JSON head, two little-endian float64 (0.0 and 0.5)
BLOCK = Record("block", {"test_id": "T1"}, {"t_s": np.array([0.0, 0.5])})
BLOCK_BYTES = (
    b"RJ\x01\x00" b"@\x00\x00\x00" b"K\xe6;z"
    b",\x00\x00\x00" b'{"test_id":"T1","k":"block","a":[["t_s",2]]}'
    b"\x00\x00\x00\x00\x00\x00\x00\x00" b"\x00\x00\x00\x00\x00\x00\xe0?"
)
END = Record("end", {"test_id": "T1", "completed": True}, {})
SOURCE = Path("LOG.journal")


def test_a_record_encodes_to_these_bytes() -> None:
    assert encode(BLOCK) == BLOCK_BYTES
    payload = BLOCK_BYTES[12:]
    assert int.from_bytes(BLOCK_BYTES[8:12], "little") == zlib.crc32(payload)


def test_the_payload_decodes_back_bit_exact() -> None:
    rec = decode(BLOCK_BYTES[12:])
    assert rec.kind == "block"
    assert rec.head == {"test_id": "T1"}
    assert list(rec.arrays) == ["t_s"]
    assert rec.arrays["t_s"].tobytes() == np.array([0.0, 0.5]).tobytes()


def test_a_payload_longer_than_its_arrays_is_refused() -> None:
    with pytest.raises(ValueError, match="payload length"):
        decode(BLOCK_BYTES[12:] + b"\x00")


def test_frames_are_read_up_to_a_torn_tail() -> None:
    whole = FILE_MAGIC + BLOCK_BYTES + encode(END)
    got = list(read_frames(io.BytesIO(whole), SOURCE))
    assert [r.kind for _, r in got] == ["block", "end"]
    assert got[0][0] == len(FILE_MAGIC) + len(BLOCK_BYTES)
    assert got[1][0] == len(whole)
    torn = whole[:-3]  # the last commit cut short
    got = list(read_frames(io.BytesIO(torn), SOURCE))
    assert [r.kind for _, r in got] == ["block"]
    assert valid_frames_after(io.BytesIO(torn), got[0][0], len(torn)) == 0


def test_a_damaged_frame_before_intact_ones_is_told_apart_from_a_torn_tail() -> None:
    whole = bytearray(FILE_MAGIC + BLOCK_BYTES + encode(END) + encode(END))
    whole[len(FILE_MAGIC) + 20] ^= 0xFF  # one flipped byte inside the first payload
    got = list(read_frames(io.BytesIO(bytes(whole)), SOURCE))
    assert got == []
    assert valid_frames_after(io.BytesIO(bytes(whole)), len(FILE_MAGIC), len(whole)) == 2
    assert FRAME_MAGIC == BLOCK_BYTES[:4]


def test_a_file_without_the_journal_header_is_refused() -> None:
    with pytest.raises(LogError, match=r"LOG\.journal: not a rig campaign log journal"):
        list(read_frames(io.BytesIO(b"PK\x03\x04" + BLOCK_BYTES), SOURCE))
