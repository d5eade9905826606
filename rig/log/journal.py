"""The journal codec: how every change to a campaign log is framed as bytes, and read back.

A journal is ``FILE_MAGIC`` followed by frames. A frame is ``FRAME_MAGIC`` (4 bytes), the
payload length and the CRC-32 of the payload (little-endian ``u32`` each), then the payload: a
``u32`` length, that many bytes of compact JSON (the record kind ``"k"``, its header fields and
``"a"``, the list of ``[name, size]`` of its arrays), then the arrays as raw little-endian float64,
so numbers are bit-exact. Pure functions over bytes and file-like objects; no file system here.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

import numpy as np

from rig.core.errors import LogError
from rig.core.records import EventRecord, FitRecord

Array = np.ndarray

FORMAT = "rig-campaign-log"
FORMAT_VERSION = 1
JOURNAL_SUFFIX = ".journal"
CHANNELS = ("t_s", "x_m", "F_N", "I_A", "T_C")
_BLOCK_FIELDS = ("t", "x_m", "F_N", "I_A", "T_C")  # SampleBlock attribute per channel

FILE_MAGIC = b"RIGLOG-JOURNAL 1\n"
FRAME_MAGIC = b"RJ\x01\x00"
_FRAME = struct.Struct("<4sII")  # magic, payload length, crc32(payload)
_U32 = struct.Struct("<I")
_MAX_PAYLOAD = 1 << 30
_CHUNK = 4096


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Mapping):
        return dict(obj)
    if isinstance(obj, set | frozenset | tuple):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    dump = getattr(obj, "model_dump", None)
    if callable(dump):  # a pydantic model in a spec (a test's displacement program)
        return dump(mode="json")
    return repr(obj)


def _dumps(obj: Any) -> str:
    return json.dumps(obj, default=_json_default, separators=(",", ":"), allow_nan=True)


class Record(NamedTuple):
    """One journal record: its kind (``campaign``, ``start``, ``block``, ...), JSON head, arrays."""

    kind: str
    head: dict[str, Any]
    arrays: dict[str, Array]


def encode(rec: Record) -> bytes:
    """The whole frame of one record: frame header (magic, length, CRC-32), then the payload."""
    meta = dict(rec.head)
    meta["k"] = rec.kind
    descr: list[list[Any]] = []
    blobs: list[bytes] = []
    for name, a in rec.arrays.items():
        b = np.ascontiguousarray(a, dtype="<f8")
        descr.append([name, int(b.size)])
        blobs.append(b.tobytes())
    meta["a"] = descr
    js = _dumps(meta).encode("utf-8")
    payload = _U32.pack(len(js)) + js + b"".join(blobs)
    return _FRAME.pack(FRAME_MAGIC, len(payload), zlib.crc32(payload)) + payload


def decode(payload: bytes) -> Record:
    """The record in one frame's payload; ValueError/KeyError if it does not hold one."""
    (n,) = _U32.unpack_from(payload, 0)
    meta = json.loads(payload[4:4 + n].decode("utf-8"))
    pos = 4 + n
    arrays: dict[str, Array] = {}
    for name, size in meta.pop("a"):
        arrays[name] = np.frombuffer(payload, dtype="<f8", count=size, offset=pos).astype(float)
        pos += 8 * size
    if pos != len(payload):
        raise ValueError("payload length does not match its arrays")
    return Record(meta.pop("k"), meta, arrays)


def _fit_json(fit: FitRecord) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(_dumps({
        "test_id": fit.test_id, "cycle_index": int(fit.cycle_index),
        "energy_J": float(fit.energy_J), "Ceq_Ns_m": float(fit.Ceq_Ns_m),
        "Kstorage_N_m": float(fit.Kstorage_N_m), "Kloss_N_m": float(fit.Kloss_N_m),
        "models": fit.models, "latency_s": float(fit.latency_s),
    }))
    return out


def _event_json(ev: EventRecord) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(_dumps({
        "t_wall": float(ev.t_wall), "kind": ev.kind, "message": ev.message,
        "test_id": ev.test_id, "data": ev.data,
    }))
    return out


def _fit_from_json(d: Mapping[str, Any]) -> FitRecord:
    return FitRecord(
        test_id=d["test_id"], cycle_index=int(d["cycle_index"]), energy_J=d["energy_J"],
        Ceq_Ns_m=d["Ceq_Ns_m"], Kstorage_N_m=d["Kstorage_N_m"], Kloss_N_m=d["Kloss_N_m"],
        models=d["models"], latency_s=d["latency_s"],
    )


def _event_from_json(d: Mapping[str, Any]) -> EventRecord:
    return EventRecord(
        t_wall=d["t_wall"], kind=d["kind"], message=d["message"], test_id=d["test_id"],
        data=d["data"],
    )


def read_frames(fh: BinaryIO, source: Path) -> Iterator[tuple[int, Record]]:
    """Yield (end offset, record) for every valid frame, stopping at the first invalid one."""
    fh.seek(0)
    if fh.read(len(FILE_MAGIC)) != FILE_MAGIC:
        raise LogError(f"{source}: not a rig campaign log journal (bad header)")
    pos = len(FILE_MAGIC)
    while True:
        hdr = fh.read(_FRAME.size)
        if len(hdr) < _FRAME.size:
            return
        magic, n, crc = _FRAME.unpack(hdr)
        if magic != FRAME_MAGIC or n > _MAX_PAYLOAD:
            return
        payload = fh.read(n)
        if len(payload) < n or zlib.crc32(payload) != crc:
            return
        try:
            rec = decode(payload)
        except (ValueError, KeyError, UnicodeDecodeError):
            return
        pos += _FRAME.size + n
        yield pos, rec


def valid_frames_after(fh: BinaryIO, start: int, size: int) -> int:
    """How many intact frames (magic, length, CRC) lie anywhere after byte ``start``."""
    fh.seek(start + 1)
    data = fh.read(size - start - 1)
    count, i = 0, 0
    while True:
        i = data.find(FRAME_MAGIC, i)
        if i < 0 or i + _FRAME.size > len(data):
            return count
        _, n, crc = _FRAME.unpack_from(data, i)
        end = i + _FRAME.size + n
        if n <= _MAX_PAYLOAD and end <= len(data) and \
                zlib.crc32(data[i + _FRAME.size:end]) == crc:
            count += 1
            i = end
        else:
            i += 1

