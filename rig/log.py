"""The campaign log: one HDF5 file per campaign that survives a SIGKILL or a power cut at any point.

What the user sees
------------------
``LOG`` (for example ``run1.h5``) is an ordinary HDF5 file, readable with h5py, MATLAB or HDFView::

    /                       attrs: format="rig-campaign-log", format_version, created_utc,
    │                              rig_version, campaign_config (+_format), rig_config (+_format),
    │                              meta_json, writer_open
    ├── sessions            JSON text per writer session (create / resume), one row each
    ├── events              campaign-level events (JSON text per EventRecord)
    ├── tests/<test_id>     one group per test; attrs test_id, attempt, seq, status, complete,
    │   │                   current_A, frequency_Hz, amplitude_m, spec_json, channels, ...
    │   ├── raw/t_s x_m F_N I_A T_C          the appended SampleBlock channels (float64, SI)
    │   ├── blocks/start seq0 lost_frames crc_errors   where each block starts in raw/
    │   ├── cycles/index start end t_start t_end frequency_Hz current_A
    │   │                   ``start:end`` (end exclusive) indexes raw/ for each recorded cycle
    │   ├── fits/cycle_index energy_J Ceq_Ns_m Kstorage_N_m Kloss_N_m latency_s json
    │   │   └── models/<model>   one row per fit, attr columns = ["params/k", ...,
    │   │                        "force_error", "damping_error", "converged", ...] (nan: absent)
    │   └── events          JSON text per EventRecord of this test
    └── attempts/<test_id>@<attempt>   tests that did not complete (tripped, faulted, or cut
                            short by a crash), same layout; kept, never deleted, never counted
                            as done

``/tests`` holds at most one group per test id, and a group there is ``complete`` only when the
engine ended it as completed (every cycle, fit and event of it committed first). A test that ends
incomplete, or that a crash interrupted, moves to ``/attempts``; a resumed campaign re-runs it from
scratch, so no test ever appears twice in ``/tests``.

Why a journal (the design)
--------------------------
Plain HDF5 is not journaled: appending to a dataset rewrites B-tree nodes, heaps and the superblock
in place, and a process killed in the middle of a metadata flush can leave the *whole* file
unreadable. The alternatives were weighed:

* SWMR mode keeps the file readable while written, but forbids creating groups/datasets (we need
  one group per test, created as the campaign goes) and its ordering guarantees are about readers
  of a live file, not about a writer killed half-way through a flush or a power cut.
* Pre-created resizable datasets still update metadata in place on every resize.
* One HDF5 per test plus an index still puts the test in progress at risk and gives the user a
  folder instead of the single file the issue asks for.

So the log is an HDF5 file **plus an append-only sidecar journal** ``LOG.journal``, the source of
truth. Every change is first encoded as a self-describing record (JSON header + raw little-endian
float64 arrays, so numbers are bit-exact), framed with its length and a CRC-32. A *commit* joins the
pending frames into one ``write()``, ``fdatasync``s it (``sync=True``, the default; ``sync=False``
keeps SIGKILL safety and gives up power-cut safety), then applies the same records to the HDF5 file
and flushes it. A commit happens on every cycle, fit, event, test start and test end, and whenever
``max_pending_samples`` block samples are waiting, so a crash loses at most the samples of the cycle
in progress.

Opening a log (:meth:`CampaignLog.resume`, :func:`open_log`) CRC-checks the whole journal. A torn
tail (a commit cut short) is copied aside to ``LOG.journal.torn-N`` and cut off; nothing is ever
deleted. Unless the journal ends with the ``close`` record of a clean shutdown and the HDF5 file
matches it, the HDF5 file is rebuilt from the journal by *the same code that writes it live*, into a
temporary file that atomically replaces ``LOG`` - so whatever state the HDF5 file was killed in is
irrelevant. The interrupted test (if any) is then moved to ``/attempts`` by an ``abort`` record.
The cost is disk space: the journal holds a second copy of every sample. So when a campaign
completes cleanly ``rig run`` deletes the journal (:func:`drop_journal`, only once the HDF5 file
has been checked against it: every count and every dataset checksum), unless ``--keep-journal``;
a campaign that stopped, tripped or was interrupted keeps its journal, which ``--resume`` needs.

Every numeric dataset of a test carries the CRC-32 of the bytes meant to be in it (attribute
``checksums`` of the test group, written when the test ends, by the same code live and in a
rebuild). Readers compare them: with the journal, a mismatch means the HDF5 view is rebuilt from
the journal's CRC'd copies; without it, :meth:`LogReader.check_intact` names the damaged tests
and export, report and diagnose refuse them.

Readers (:func:`open_log`: export, report, diagnose, ``rig run --dry-run``) never change a
file: a stale or damaged HDF5 file is rebuilt into a private temporary copy. A damaged frame
with intact frames after it is corruption, not a torn tail: it is reported (LogError naming the
byte offset) and nothing is cut, moved or rebuilt.

The journal itself appears atomically (written under a temporary name with the campaign record,
fsynced, then hard-linked into place), so a kill during creation leaves either no log or a
resumable one.

A writer holds an exclusive ``flock`` on the journal (released by the kernel when the process
dies), so two campaigns never write one log and a reader never reads a log being written.

API
---
* :meth:`CampaignLog.create` / :meth:`CampaignLog.resume` give a writer with ``start_test``,
  ``append_block``, ``add_cycle``, ``add_fit``, ``add_event``, ``end_test``, ``commit``, ``close``.
  ``resume`` reports :class:`ResumeInfo` (completed test ids, discarded attempts, whether the
  HDF5 file was rebuilt).
* :func:`open_log` gives a :class:`LogReader`: ``tests()``, ``attempts()``, ``events()``,
  ``config``; each :class:`TestView` has ``raw()``, ``cycles()``, ``cycle_data()``, ``fits()``,
  ``events()``, ``blocks()`` and its :class:`TestSetpoint`.

Every problem is a :class:`rig.errors.LogError` naming the file.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple, Protocol, runtime_checkable

import h5py
import numpy as np

import rig
from rig.errors import LogError
from rig.records import CycleRecord, EventRecord, FitRecord, SampleBlock

Array = np.ndarray

FORMAT = "rig-campaign-log"
FORMAT_VERSION = 1
JOURNAL_SUFFIX = ".journal"
CHANNELS = ("t_s", "x_m", "F_N", "I_A", "T_C")
_BLOCK_FIELDS = ("t", "x_m", "F_N", "I_A", "T_C")  # SampleBlock attribute per channel

_FILE_MAGIC = b"RIGLOG-JOURNAL 1\n"
_FRAME_MAGIC = b"RJ\x01\x00"
_FRAME = struct.Struct("<4sII")  # magic, payload length, crc32(payload)
_U32 = struct.Struct("<I")
_MAX_PAYLOAD = 1 << 30
_CHUNK = 4096


# ----------------------------------------------------------------------------- setpoints


@runtime_checkable
class SpecLike(Protocol):
    """What the log needs to know about a test: anything with these four attributes.

    The campaign's own test spec (``sequences``) satisfies it; so does :class:`TestSetpoint`.
    """

    @property
    def test_id(self) -> str:
        """Unique id of the test within the campaign."""
        ...

    @property
    def current_a(self) -> float:
        """Coil current setpoint, A."""
        ...

    @property
    def frequency_hz(self) -> float:
        """Drive frequency, Hz."""
        ...

    @property
    def amplitude_m(self) -> float:
        """Displacement amplitude, m."""
        ...


@dataclass(frozen=True)
class TestSetpoint:
    """The setpoints of one test as the log stores them; ``extra`` keeps the rest of the spec."""

    test_id: str
    current_a: float
    frequency_hz: float
    amplitude_m: float
    extra: Mapping[str, Any] = field(default_factory=dict)

    __test__ = False  # not a pytest test class

    @classmethod
    def from_spec(cls, spec: SpecLike) -> TestSetpoint:
        """Take the setpoints from any spec-like object; its other fields go into ``extra``."""
        if isinstance(spec, TestSetpoint):
            return spec
        extra: dict[str, Any] = {}
        dump = getattr(spec, "model_dump", None)
        if callable(dump):  # pydantic model
            extra = dict(dump(mode="json"))
        elif is_dataclass(spec) and not isinstance(spec, type):
            extra = {f.name: getattr(spec, f.name) for f in fields(spec)}
        for k in ("test_id", "current_a", "frequency_hz", "amplitude_m"):
            extra.pop(k, None)
        return cls(
            test_id=str(spec.test_id), current_a=float(spec.current_a),
            frequency_hz=float(spec.frequency_hz), amplitude_m=float(spec.amplitude_m),
            extra=json.loads(_dumps(extra)),
        )


# ----------------------------------------------------------------------------- read-side records


@dataclass(frozen=True)
class ConfigSnapshot:
    """The campaign and rig configuration as they were when the log was created."""

    campaign_config: str
    campaign_format: str
    rig_config: str
    rig_format: str
    meta: Mapping[str, Any]
    created_utc: str
    rig_version: str


@dataclass(frozen=True)
class RawData:
    """Raw channels of a test (or a slice of one), SI; ``I_A``/``T_C`` are None if never logged."""

    t: Array
    x_m: Array
    F_N: Array
    I_A: Array | None = None
    T_C: Array | None = None

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, start: int, end: int) -> RawData:
        """Samples ``start:end`` of every channel."""
        return RawData(
            self.t[start:end], self.x_m[start:end], self.F_N[start:end],
            None if self.I_A is None else self.I_A[start:end],
            None if self.T_C is None else self.T_C[start:end],
        )


@dataclass(frozen=True)
class CycleSpan:
    """Where one recorded cycle lies in its test's raw arrays (``start:end``, end exclusive)."""

    index: int
    start: int
    end: int
    t_start: float
    t_end: float
    frequency_hz: float
    current_a: float


@dataclass(frozen=True)
class BlockTable:
    """Per-block bookkeeping of a test: start index in raw/, sequence numbers, frame losses."""

    start: Array
    seq0: Array
    lost_frames: Array
    crc_errors: Array


@dataclass(frozen=True)
class DiscardedAttempt:
    """A test found in progress when a log was resumed, moved to ``/attempts`` to be re-run."""

    test_id: str
    attempt: int
    n_samples: int
    n_cycles: int
    n_fits: int


@dataclass(frozen=True)
class ResumeInfo:
    """What :meth:`CampaignLog.resume` found and did."""

    completed: tuple[str, ...]
    discarded: tuple[DiscardedAttempt, ...]
    rebuilt: bool
    torn_bytes: int
    torn_path: Path | None
    clean_shutdown: bool


# ----------------------------------------------------------------------------- journal records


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


class _Rec(NamedTuple):
    kind: str
    head: dict[str, Any]
    arrays: dict[str, Array]


def _encode(rec: _Rec) -> bytes:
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
    return _FRAME.pack(_FRAME_MAGIC, len(payload), zlib.crc32(payload)) + payload


def _decode(payload: bytes) -> _Rec:
    (n,) = _U32.unpack_from(payload, 0)
    meta = json.loads(payload[4:4 + n].decode("utf-8"))
    pos = 4 + n
    arrays: dict[str, Array] = {}
    for name, size in meta.pop("a"):
        arrays[name] = np.frombuffer(payload, dtype="<f8", count=size, offset=pos).astype(float)
        pos += 8 * size
    if pos != len(payload):
        raise ValueError("payload length does not match its arrays")
    return _Rec(meta.pop("k"), meta, arrays)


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


# ----------------------------------------------------------------------------- state machine


class _Invalid(Exception):
    """A record that the log's state does not allow (internal; turned into LogError)."""


@dataclass
class _TestState:
    test_id: str
    attempt: int
    seq: int
    n_samples: int = 0
    n_cycles: int = 0
    n_fits: int = 0
    status: str = "running"
    program: bool = False   # a displacement program: complete with samples and no cycle


class _State:
    """What the records so far say: the tests, the test in progress, a clean shutdown."""

    def __init__(self) -> None:
        self.campaign: dict[str, Any] | None = None
        self.tests: dict[str, _TestState] = {}  # groups in /tests
        self.aborted: list[_TestState] = []  # groups in /attempts
        self.attempts: dict[str, int] = {}
        self.current: str | None = None
        self.seq = 0
        self.clean = False
        self.n_records = 0

    def completed(self) -> tuple[str, ...]:
        done = [s for s in self.tests.values() if s.status == "complete"]
        return tuple(s.test_id for s in sorted(done, key=lambda s: s.seq))

    def _need_current(self, test_id: str, what: str) -> _TestState:
        if self.current is None:
            raise _Invalid(f"{what} for test {test_id!r} but no test is in progress")
        if test_id != self.current:
            raise _Invalid(f"{what} for test {test_id!r} but test {self.current!r} is in progress")
        return self.tests[test_id]

    def advance(self, rec: _Rec) -> None:
        """Check that ``rec`` may follow the records so far, then take it into account."""
        k, h = rec.kind, rec.head
        if self.campaign is None and k != "campaign":
            raise _Invalid(f"first record is {k!r}, expected the campaign record")
        if k == "campaign":
            if self.campaign is not None:
                raise _Invalid("second campaign record")
            self.campaign = h
        elif k == "session":
            if self.current is not None:
                raise _Invalid("session record while a test is in progress")
            self.clean = False
        elif k == "test_start":
            tid = h["test_id"]
            if self.current is not None:
                raise _Invalid(f"test {tid!r} started while test {self.current!r} is in progress")
            if tid in self.tests:
                raise _Invalid(
                    f"test {tid!r} is already complete in this log; a test is never run twice"
                )
            self.attempts[tid] = self.attempts.get(tid, 0) + 1
            if h["attempt"] != self.attempts[tid] or h["seq"] != self.seq + 1:
                raise _Invalid(f"test {tid!r} has inconsistent attempt/sequence numbers")
            self.seq += 1
            self.tests[tid] = _TestState(tid, self.attempts[tid], self.seq, program=(
                (h.get("spec") or {}).get("kind") == "program"))
            self.current = tid
        elif k == "block":
            st = self._need_current(h["test_id"], "sample block")
            st.n_samples += len(rec.arrays["t_s"])
        elif k == "cycle":
            self._need_current(h["test_id"], "cycle").n_cycles += 1
        elif k == "fit":
            self._need_current(h["fit"]["test_id"], "fit").n_fits += 1
        elif k == "event":
            if h["scope"] == "test":
                self._need_current(h["event"]["test_id"], "event")
        elif k in ("test_end", "abort"):
            st = self._need_current(h["test_id"], "end" if k == "test_end" else "abort")
            if k == "test_end" and h["completed"]:
                if st.n_cycles == 0 and not (st.program and st.n_samples > 0):
                    raise _Invalid(
                        f"test {st.test_id!r} has no recorded cycle and cannot be complete"
                    )
                st.status = "complete"
            else:
                st.status = "incomplete" if k == "test_end" else "aborted"
                del self.tests[st.test_id]
                self.aborted.append(st)
            self.current = None
        elif k == "close":
            if self.current is not None:
                raise _Invalid("close record while a test is in progress")
            self.clean = True
            self.n_records += 1
            return
        else:
            raise _Invalid(f"unknown record kind {k!r}")
        self.clean = False
        self.n_records += 1


# ----------------------------------------------------------------------------- HDF5 view

_STR = h5py.string_dtype("utf-8")
_NP = {"f8": np.float64, "i8": np.int64, "i1": np.int8, "str": object}


def _gname(name: str) -> str:
    """An HDF5 link name for an arbitrary id (``/`` and ``%`` escaped, no ``.``)."""
    s = name.replace("%", "%25").replace("/", "%2F")
    return "%2E" if s in ("", ".") else s


def _new(group: h5py.Group, name: str, kind: str, n: int = 0, chunk: int = 64) -> h5py.Dataset:
    """A resizable 1-D column: float (fill nan), int, bool as int8 (fill -1) or UTF-8 text."""
    dtype = _STR if kind == "str" else kind
    fill = {"f8": np.nan, "i1": -1}.get(kind)
    return group.create_dataset(name, shape=(n,), maxshape=(None,), dtype=dtype,
                                chunks=(chunk,), fillvalue=fill)


class _Col:
    """Appends to a 1-D column or a 2-D table through h5py's low-level API (4x faster)."""

    __slots__ = ("crc", "ds", "n", "np_dtype", "width")

    def __init__(self, ds: h5py.Dataset) -> None:
        self.ds = ds
        self.n = int(ds.shape[0])
        self.width: int | None = int(ds.shape[1]) if len(ds.shape) == 2 else None
        self.np_dtype = object if h5py.check_string_dtype(ds.dtype) else ds.dtype
        # CRC-32 of the bytes meant to be in a numeric column (None: text)
        self.crc: int | None = None if self.np_dtype is object else (
            _crc_of(ds) if self.n else 0)

    def append(self, values: Any) -> None:
        """Append values (1-D column) or rows (2-D table)."""
        if self.np_dtype is object:
            arr = np.array(list(values), dtype=object)
        else:
            arr = np.ascontiguousarray(values, dtype=self.np_dtype)
        m = len(arr)
        if m == 0:
            return
        dsid = self.ds.id
        fspace: Any
        if self.width is None:
            dsid.set_extent((self.n + m,))
            fspace = dsid.get_space()
            fspace.select_hyperslab((self.n,), (m,))
            mspace = h5py.h5s.create_simple((m,))
        else:
            dsid.set_extent((self.n + m, self.width))
            fspace = dsid.get_space()
            fspace.select_hyperslab((self.n, 0), (m, self.width))
            mspace = h5py.h5s.create_simple((m, self.width))
        dsid.write(mspace, fspace, arr)
        self.n += m
        if self.crc is not None:
            self.crc = zlib.crc32(arr.data, self.crc)

    def extend_to(self, n: int) -> None:
        """Grow to ``n`` rows; the new rows hold the fill value."""
        if self.n < n:
            shape = (n,) if self.width is None else (n, self.width)
            self.ds.id.set_extent(shape)
            if self.crc is not None:
                rows = (n - self.n,) if self.width is None else (n - self.n, self.width)
                fill = np.full(rows, self.ds.fillvalue, dtype=self.np_dtype)
                self.crc = zlib.crc32(fill.data, self.crc)
            self.n = n


def _crc_of(ds: h5py.Dataset) -> int:
    """CRC-32 of a numeric dataset's bytes as stored (little-endian, C order)."""
    return zlib.crc32(np.ascontiguousarray(ds[()]).data)


def damaged_datasets(g: h5py.Group) -> list[str] | None:
    """The datasets of a test group whose bytes differ from the checksums written with them.

    ``None`` when the group carries no checksums (a log written before they were kept).
    """
    text = g.attrs.get("checksums")
    if text is None:
        return None
    bad = []
    for name, crc in json.loads(str(text)).items():
        try:
            ok = _crc_of(g[name]) == int(crc)
        except (KeyError, OSError, ValueError, TypeError):
            ok = False
        if not ok:
            bad.append(name)
    return bad


_LINEAR = ("energy_J", "Ceq_Ns_m", "Kstorage_N_m", "Kloss_N_m", "latency_s")
_CYCLE_INT = ("index", "start", "end")
_CYCLE_F = ("t_start", "t_end", "frequency_Hz", "current_A")
_BLOCK_INT = ("start", "seq0", "lost_frames", "crc_errors")


def _model_row(summary: Mapping[str, Any]) -> dict[str, float]:
    """The numbers of one model's fit summary, flattened: ``params/k1``, ``force_error``, ...

    Numbers and booleans (as 1.0/0.0) are kept; nested mappings of numbers (``params``,
    ``stderr``) become ``key/name``; text and lists are left to the JSON copy of the record.
    """
    row: dict[str, float] = {}
    for key, val in summary.items():
        if isinstance(val, Mapping):
            for k2, v2 in val.items():
                if isinstance(v2, int | float) and not isinstance(v2, bool):
                    row[f"{key}/{k2}"] = float(v2)
        elif isinstance(val, bool | int | float):
            row[str(key)] = float(val)
    return row


class _H5View:
    """Applies journal records to an open HDF5 file (the live file or a rebuild)."""

    def __init__(self, f: h5py.File) -> None:
        self.f = f
        self._cur: h5py.Group | None = None
        self._cols: dict[str, _Col] = {}  # columns of the current test, by path in its group
        self._models: dict[str, tuple[_Col, dict[str, int]]] = {}  # model -> table, columns
        self._root: dict[str, _Col] = {}
        self._channels: list[str] = []

    def _group(self) -> h5py.Group:
        if self._cur is None:
            raise _Invalid("no test group open")
        return self._cur

    def _root_col(self, name: str) -> _Col:
        col = self._root.get(name)
        if col is None:
            col = self._root[name] = _Col(self.f[name])
        return col

    def bind(self, test_id: str) -> None:
        """Make the in-progress test's existing group current (a file reopened mid-test)."""
        g = self.f["tests"][_gname(test_id)]
        self._cur = g
        self._channels = json.loads(g.attrs["channels"])
        self._cols, self._models = {}, {}

        def visit(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                if name.startswith("fits/models/"):
                    cols = json.loads(obj.attrs["columns"])
                    self._models[str(obj.attrs["model"])] = (
                        _Col(obj), {c: j for j, c in enumerate(cols)})
                else:
                    self._cols[name] = _Col(obj)

        g.visititems(visit)

    def apply_many(self, recs: Sequence[_Rec]) -> None:
        """Apply records in order; runs of sample blocks become one append per column."""
        run: list[_Rec] = []
        for rec in recs:
            if rec.kind == "block":
                run.append(rec)
                continue
            if run:
                self._blocks(run)
                run = []
            self.apply(rec)
        if run:
            self._blocks(run)

    def apply(self, rec: _Rec) -> None:
        """Apply one record."""
        k, h = rec.kind, rec.head
        f = self.f
        if k == "campaign":
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            for key in ("created_utc", "rig_version", "campaign_config", "campaign_format",
                        "rig_config", "rig_format"):
                f.attrs[key] = str(h[key])
            f.attrs["meta_json"] = _dumps(h["meta"])
            f.attrs["writer_open"] = 1
            f.attrs["rebuilt_from_bytes"] = -1
            f.create_group("tests")
            f.create_group("attempts")
            _new(f, "events", "str")
            _new(f, "sessions", "str")
        elif k == "session":
            self._root_col("sessions").append([_dumps(h)])
            f.attrs["writer_open"] = 1
            f.attrs["rebuilt_from_bytes"] = -1
        elif k == "test_start":
            self._start(h)
        elif k == "block":
            self._blocks([rec])
        elif k == "cycle":
            self._group()
            for c in _CYCLE_INT:
                self._cols[f"cycles/{c}"].append([int(h[c])])
            for c in _CYCLE_F:
                self._cols[f"cycles/{c}"].append([float(h[c])])
        elif k == "fit":
            self._fit(h["fit"])
        elif k == "event":
            if h["scope"] == "test":
                self._group()
                self._cols["events"].append([_dumps(h["event"])])
            else:
                self._root_col("events").append([_dumps(h["event"])])
        elif k in ("test_end", "abort"):
            g = self._group()
            cols = self._cols
            g.attrs["ended_wall"] = float(h["t_wall"])
            g.attrs["n_samples"] = cols["raw/t_s"].n
            g.attrs["n_cycles"] = cols["cycles/index"].n
            g.attrs["n_fits"] = cols["fits/cycle_index"].n
            g.attrs["lost_frames"] = int(np.sum(g["blocks/lost_frames"][()]))
            g.attrs["crc_errors"] = int(np.sum(g["blocks/crc_errors"][()]))
            sums = {name: col.crc for name, col in cols.items() if col.crc is not None}
            for col, _ in self._models.values():
                if col.crc is not None:
                    sums[col.ds.name.removeprefix(g.name + "/")] = col.crc
            g.attrs["checksums"] = _dumps(sums)
            if k == "test_end" and h["completed"]:
                g.attrs["status"] = "complete"
                g.attrs["complete"] = 1
            else:
                g.attrs["status"] = "incomplete" if k == "test_end" else "aborted"
                g.attrs["end_reason"] = str(h.get("reason", ""))
                dst = f"attempts/{_gname(h['test_id'])}@{int(g.attrs['attempt'])}"
                f.move(g.name, dst)
            self._cur = None
            self._cols, self._models = {}, {}
        elif k == "close":
            f.attrs["writer_open"] = 0
        else:  # pragma: no cover - the state machine rejects unknown kinds first
            raise _Invalid(f"unknown record kind {k!r}")

    def _start(self, h: Mapping[str, Any]) -> None:
        g = self.f["tests"].create_group(_gname(h["test_id"]))
        g.attrs["test_id"] = h["test_id"]
        g.attrs["attempt"] = int(h["attempt"])
        g.attrs["seq"] = int(h["seq"])
        g.attrs["status"] = "running"
        g.attrs["complete"] = 0
        g.attrs["current_A"] = float(h["current_A"])
        g.attrs["frequency_Hz"] = float(h["frequency_Hz"])
        g.attrs["amplitude_m"] = float(h["amplitude_m"])
        g.attrs["spec_json"] = _dumps(h["spec"])
        g.attrs["started_wall"] = float(h["t_wall"])
        g.attrs["channels"] = "[]"
        cols: dict[str, _Col] = {}
        layout: list[tuple[str, tuple[str, ...], str]] = [
            ("blocks", _BLOCK_INT, "i8"), ("cycles", _CYCLE_INT, "i8"),
            ("cycles", _CYCLE_F, "f8"), ("fits", ("cycle_index",), "i8"),
            ("fits", _LINEAR, "f8"), ("fits", ("json",), "str"),
        ]
        raw = g.create_group("raw")
        for c in CHANNELS:
            cols[f"raw/{c}"] = _Col(_new(raw, c, "f8", chunk=_CHUNK))
        for grp, names, kind in layout:
            sub = g.require_group(grp)
            for c in names:
                cols[f"{grp}/{c}"] = _Col(_new(sub, c, kind))
        g["fits"].create_group("models")
        cols["events"] = _Col(_new(g, "events", "str"))
        self._cur = g
        self._cols, self._models = cols, {}
        self._channels = []

    def _blocks(self, recs: Sequence[_Rec]) -> None:
        g = self._group()
        c = self._cols
        n0 = c["raw/t_s"].n
        lengths = [len(r.arrays["t_s"]) for r in recs]
        total = sum(lengths)
        present = [ch for ch in CHANNELS if any(ch in r.arrays for r in recs)]
        for ch in CHANNELS:
            col = c[f"raw/{ch}"]
            if ch not in present:
                col.extend_to(n0 + total)  # fill value nan
            elif len(recs) == 1:
                col.append(recs[0].arrays[ch])
            else:
                col.append(np.concatenate([r.arrays.get(ch, np.full(n, np.nan))
                                           for r, n in zip(recs, lengths, strict=True)]))
        starts = n0 + np.concatenate([[0], np.cumsum(lengths)[:-1]])
        c["blocks/start"].append(starts)
        for name in ("seq0", "lost_frames", "crc_errors"):
            c[f"blocks/{name}"].append([int(r.head[name]) for r in recs])
        new = [ch for ch in present if ch not in self._channels]
        if new:
            self._channels = [ch for ch in CHANNELS if ch in self._channels or ch in new]
            g.attrs["channels"] = _dumps(self._channels)

    def _fit(self, d: Mapping[str, Any]) -> None:
        g = self._group()
        c = self._cols
        n = c["fits/cycle_index"].n
        c["fits/cycle_index"].append([int(d["cycle_index"])])
        for name in _LINEAR:
            c[f"fits/{name}"].append([float(d[name])])
        c["fits/json"].append([_dumps(d)])
        for model, summary in d["models"].items():
            if not isinstance(summary, Mapping):
                continue
            row = _model_row(summary)
            entry = self._models.get(model)
            if entry is None:  # first fit of this model in the test fixes its columns
                names = list(row)
                ds = g["fits/models"].create_dataset(
                    _gname(str(model)), shape=(n, len(names)), maxshape=(None, len(names)),
                    dtype="f8", chunks=(64, max(len(names), 1)), fillvalue=np.nan)
                ds.attrs["model"] = str(model)
                ds.attrs["columns"] = _dumps(names)
                entry = self._models[model] = (_Col(ds), {c: j for j, c in enumerate(names)})
            col, index = entry
            vec = np.full(len(index), np.nan)
            for key, val in row.items():
                j = index.get(key)
                if j is not None:
                    vec[j] = val
            col.extend_to(n)
            col.append(vec[None, :])
        for col, _ in self._models.values():
            col.extend_to(n + 1)  # a model this fit does not have: a row of nan

    def flush(self) -> None:
        """Flush the HDF5 file (metadata and data) to the operating system."""
        self.f.flush()


# ----------------------------------------------------------------------------- file helpers


def journal_path(path: str | os.PathLike[str]) -> Path:
    """The sidecar journal of a log: ``LOG.journal``."""
    p = Path(path)
    return p.with_name(p.name + JOURNAL_SUFFIX)


def _fsync_dir(d: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _datasync(fd: int) -> None:
    sync = getattr(os, "fdatasync", os.fsync)
    sync(fd)


def _lock(fd: int, source: Path, exclusive: bool) -> None:
    try:
        fcntl.flock(fd, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise LogError(
            f"{source}: in use by another running rig process (the journal is locked)"
        ) from None


class _Scan(NamedTuple):
    state: _State
    good_end: int
    size: int


def _frames(fh: BinaryIO, source: Path) -> Iterator[tuple[int, _Rec]]:
    """Yield (end offset, record) for every valid frame, stopping at the first invalid one."""
    fh.seek(0)
    if fh.read(len(_FILE_MAGIC)) != _FILE_MAGIC:
        raise LogError(f"{source}: not a rig campaign log journal (bad header)")
    pos = len(_FILE_MAGIC)
    while True:
        hdr = fh.read(_FRAME.size)
        if len(hdr) < _FRAME.size:
            return
        magic, n, crc = _FRAME.unpack(hdr)
        if magic != _FRAME_MAGIC or n > _MAX_PAYLOAD:
            return
        payload = fh.read(n)
        if len(payload) < n or zlib.crc32(payload) != crc:
            return
        try:
            rec = _decode(payload)
        except (ValueError, KeyError, UnicodeDecodeError):
            return
        pos += _FRAME.size + n
        yield pos, rec


def _valid_frames_after(fh: BinaryIO, start: int, size: int) -> int:
    """How many intact frames (magic, length, CRC) lie anywhere after byte ``start``."""
    fh.seek(start + 1)
    data = fh.read(size - start - 1)
    count, i = 0, 0
    while True:
        i = data.find(_FRAME_MAGIC, i)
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


def _scan(fh: BinaryIO, source: Path, sink: Callable[[_Rec], None] | None = None) -> _Scan:
    state = _State()
    good_end = len(_FILE_MAGIC)
    for end, rec in _frames(fh, source):
        try:
            state.advance(rec)
        except _Invalid as err:
            raise LogError(f"{source}: journal inconsistent at byte {good_end}: {err}") from None
        if sink is not None:
            sink(rec)
        good_end = end
    size = fh.seek(0, os.SEEK_END)
    if state.campaign is None:
        raise LogError(f"{source}: journal holds no campaign record (the log was never created)")
    if good_end < size:
        after = _valid_frames_after(fh, good_end, size)
        if after:
            # not a torn tail (a commit cut short is always the last thing written)
            raise LogError(
                f"{source}: journal corrupt at byte {good_end} of {size}: a damaged frame with "
                f"{after} intact frame(s) after it (a torn tail is always last, so this is "
                "damage to the file, not a crash); nothing was changed or moved. Keep a copy; "
                "the tests before the damage are intact in it")
    return _Scan(state, good_end, size)


def _h5_matches(path: Path, scan: _Scan) -> bool:
    """True when the HDF5 file opens and agrees with the journal's state."""
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                return False
            if not scan.state.clean and int(f.attrs.get("rebuilt_from_bytes", -1)) != scan.good_end:
                return False
            tests = f["tests"]
            if set(tests) != {_gname(t) for t in scan.state.tests}:
                return False
            for tid, st in scan.state.tests.items():
                g = tests[_gname(tid)]
                if g.attrs["status"] != st.status or g["raw/t_s"].shape[0] != st.n_samples:
                    return False
                if g["cycles/index"].shape[0] != st.n_cycles:
                    return False
                if g["fits/cycle_index"].shape[0] != st.n_fits:
                    return False
            if len(f["attempts"]) != len(scan.state.aborted):
                return False
            # the data itself, against the checksums written with it (bit rot, overwrites)
            return not damaged_tests(f)
    except (OSError, KeyError, ValueError, TypeError, RuntimeError):
        return False


def damaged_tests(f: h5py.File) -> dict[str, list[str]]:
    """Tests (and attempts) whose data differ from their checksums: name -> datasets."""
    out: dict[str, list[str]] = {}
    for top in ("tests", "attempts"):
        for name, g in f[top].items():
            bad = damaged_datasets(g)
            if bad:
                out[str(g.attrs.get("test_id", name)) if top == "tests" else f"{top}/{name}"] = bad
    return out


def _rebuild(path: Path, jpath: Path, good_end: int, into: Path | None = None) -> None:
    """Write the HDF5 view afresh from the journal's first ``good_end`` bytes; atomic replace.

    With ``into`` the rebuild goes there instead and ``path`` is left as it is (readers).
    """
    tmp = into if into is not None else path.with_name(path.name + ".rebuild.tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    try:
        with open(jpath, "rb") as fh, h5py.File(tmp, "w-") as f:
            view = _H5View(f)
            batch: list[_Rec] = []
            for end, rec in _frames(fh, jpath):
                if end > good_end:
                    break
                batch.append(rec)
                if rec.kind != "block" or len(batch) >= 256:
                    view.apply_many(batch)
                    batch = []
            view.apply_many(batch)
            f.attrs["rebuilt_from_bytes"] = good_end
        if into is not None:
            return
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except (OSError, _Invalid) as err:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise LogError(f"{path}: cannot rebuild the HDF5 file from {jpath.name} ({err})") from err


def _save_torn_tail(jfd: int, jpath: Path, good_end: int, size: int) -> Path:
    """Copy the invalid tail of the journal aside (never delete bytes), then cut it off."""
    k = 1
    while True:
        dst = jpath.with_name(f"{jpath.name}.torn-{k}")
        if not dst.exists():
            break
        k += 1
    os.lseek(jfd, good_end, os.SEEK_SET)
    tail = b""
    while len(tail) < size - good_end:
        chunk = os.read(jfd, size - good_end - len(tail))
        if not chunk:
            break
        tail += chunk
    out = os.open(dst, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        _write_all(out, tail)
        os.fsync(out)
    finally:
        os.close(out)
    _fsync_dir(jpath.parent)
    os.ftruncate(jfd, good_end)
    os.fsync(jfd)
    return dst


def _remove_stale_creations(jpath: Path) -> None:
    """Delete journals of creations that were killed before they were complete (no data)."""
    for stale in jpath.parent.glob(f"{jpath.name}.creating-*"):
        try:
            fd = os.open(stale, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            stale.unlink(missing_ok=True)
        except BlockingIOError:
            pass  # a creation in progress
        finally:
            os.close(fd)


def _check_target(path: Path) -> None:
    if path.is_dir():
        raise LogError(f"{path}: is a folder; a campaign log is an HDF5 file such as run1.h5")
    if not path.parent.is_dir():
        raise LogError(f"{path}: folder {path.parent} does not exist")


def drop_journal(path: str | os.PathLike[str]) -> int:
    """Delete the journal of a log whose campaign ended cleanly; returns the bytes freed.

    Only when the journal is intact to its last byte and ends with the ``close`` record of a
    clean shutdown with no test in progress, and the HDF5 file agrees with it in every count
    and every dataset checksum, i.e. when the journal holds nothing the HDF5 file does not.
    Otherwise LogError (and the journal stays). Afterwards the HDF5 file's own checksums still
    detect damage (:meth:`LogReader.check_intact`), but only the journal could repair it.
    """
    path = Path(path)
    jpath = journal_path(path)
    fd = os.open(jpath, os.O_RDONLY)
    _lock(fd, jpath, exclusive=True)  # closes fd itself when it refuses
    try:
        with os.fdopen(os.dup(fd), "rb") as fh:
            scan = _scan(fh, jpath)
        if scan.good_end != scan.size or not scan.state.clean or scan.state.current is not None:
            raise LogError(f"{jpath}: kept (the campaign did not end cleanly)")
        if not _h5_matches(path, scan):
            raise LogError(f"{jpath}: kept ({path} does not match it)")
        jpath.unlink()
        _fsync_dir(jpath.parent)
        return scan.size
    finally:
        os.close(fd)


# ----------------------------------------------------------------------------- writer


class CampaignLog:
    """A campaign log open for writing. Make one with :meth:`create` or :meth:`resume`.

    The engine calls, per test: :meth:`start_test`, then any number of :meth:`append_block`,
    :meth:`add_cycle`, :meth:`add_fit` and :meth:`add_event` (the fits of a test must arrive before
    its end), then :meth:`end_test`; finally :meth:`close`. Each call except ``append_block``
    commits (journal write + fdatasync, then HDF5 update + flush) before returning, so when it
    returns that record survives a crash. ``append_block`` commits when ``max_pending_samples``
    samples are waiting. The methods are thread-safe.
    """

    def __init__(
        self,
        path: Path,
        jfd: int,
        f: h5py.File,
        state: _State,
        *,
        sync: bool,
        max_pending_samples: int,
        wall_clock: Callable[[], float],
        resume_info: ResumeInfo | None,
    ) -> None:
        self.path = path
        self.journal_path = journal_path(path)
        self.resume_info = resume_info
        self._jfd: int | None = jfd
        self._f = f
        self._view = _H5View(f)
        self._state = state
        self._sync = sync
        self._max_pending = max_pending_samples
        self._wall = wall_clock
        self._pending: list[_Rec] = []
        self._frames: list[bytes] = []
        self._pending_samples = 0
        self._t_parts: list[Array] = []
        self._broken: str | None = None
        self._lock = threading.RLock()

    # -- construction

    @classmethod
    def create(
        cls,
        path: str | os.PathLike[str],
        *,
        campaign_config: str = "",
        campaign_format: str = "toml",
        rig_config: str = "",
        rig_format: str = "toml",
        meta: Mapping[str, Any] | None = None,
        overwrite: bool = False,
        sync: bool = True,
        max_pending_samples: int = 50_000,
        wall_clock: Callable[[], float] = time.time,
    ) -> CampaignLog:
        """Create a new log at ``path`` (plus ``path.journal``) holding the config snapshot.

        An existing log is refused with a LogError naming it unless ``overwrite`` is true, in
        which case it is deleted first (only if no running process holds it).
        """
        path = Path(path)
        jpath = journal_path(path)
        _check_target(path)
        existing = [p for p in (path, jpath) if p.exists()]
        if existing and not overwrite:
            raise LogError(
                f"{existing[0]}: already exists; refusing to overwrite a campaign log "
                "(resume it, or pass overwrite=True / --overwrite to replace it)"
            )
        if jpath.exists():
            fd = os.open(jpath, os.O_RDONLY)
            _lock(fd, jpath, exclusive=True)
            os.close(fd)
        for p in existing:
            p.unlink()
        _remove_stale_creations(jpath)
        # The journal appears atomically (written under a temporary name, then hard-linked,
        # which fails if the name exists): a journal either holds the campaign record or is
        # not there, whenever the process is killed.
        tmp = jpath.with_name(f"{jpath.name}.creating-{os.getpid()}")
        try:
            jfd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        except OSError as err:
            raise LogError(f"{jpath}: cannot create the journal ({err.strerror})") from err
        _lock(jfd, tmp, exclusive=True)
        state = _State()
        recs = [
            _Rec("campaign", {
                "format": FORMAT, "format_version": FORMAT_VERSION,
                "created_utc": datetime.fromtimestamp(wall_clock(), UTC).isoformat(),
                "rig_version": rig.__version__,
                "campaign_config": campaign_config, "campaign_format": campaign_format,
                "rig_config": rig_config, "rig_format": rig_format,
                "meta": json.loads(_dumps(dict(meta or {}))),
            }, {}),
            _Rec("session", {"mode": "create", "pid": os.getpid(), "t_wall": wall_clock()}, {}),
        ]
        for r in recs:
            state.advance(r)
        try:
            _write_all(jfd, _FILE_MAGIC + b"".join(_encode(r) for r in recs))
            os.fsync(jfd)
            try:
                os.link(tmp, jpath)
            except FileExistsError:
                raise LogError(f"{jpath}: already exists (created by another process just "
                               "now); refusing to overwrite") from None
            finally:
                tmp.unlink()
            _fsync_dir(path.parent)
            f = h5py.File(path, "w-")
        except OSError as err:
            os.close(jfd)
            raise LogError(f"{path}: cannot create the log ({err})") from err
        except LogError:
            os.close(jfd)
            raise
        log = cls(path, jfd, f, state, sync=sync, max_pending_samples=max_pending_samples,
                  wall_clock=wall_clock, resume_info=None)
        log._view.apply_many(recs)
        log._view.flush()
        return log

    @classmethod
    def resume(
        cls,
        path: str | os.PathLike[str],
        *,
        sync: bool = True,
        max_pending_samples: int = 50_000,
        wall_clock: Callable[[], float] = time.time,
    ) -> CampaignLog:
        """Reopen a log to continue its campaign after a clean stop or any crash.

        Checks the journal, saves and cuts off a torn tail, rebuilds the HDF5 file unless it is
        known good, and moves a test that was in progress to ``/attempts`` so that it is re-run
        from scratch. :attr:`resume_info` says which tests are complete.
        """
        path = Path(path)
        jpath = journal_path(path)
        if not jpath.exists():
            if path.exists():
                raise LogError(
                    f"{jpath}: missing, so {path} cannot be resumed safely "
                    "(it can still be read and exported)"
                )
            raise LogError(f"{path}: no such campaign log")
        try:
            jfd = os.open(jpath, os.O_RDWR | os.O_APPEND)
        except OSError as err:
            raise LogError(f"{jpath}: cannot open the journal ({err.strerror})") from err
        _lock(jfd, jpath, exclusive=True)
        try:
            with os.fdopen(os.dup(jfd), "rb") as fh:
                scan = _scan(fh, jpath)
            torn_path = None
            if scan.good_end < scan.size:
                torn_path = _save_torn_tail(jfd, jpath, scan.good_end, scan.size)
            rebuilt = not _h5_matches(path, scan)
            if rebuilt:
                _rebuild(path, jpath, scan.good_end)
            state = scan.state
            clean = state.clean
            recs: list[_Rec] = []
            discarded: list[DiscardedAttempt] = []
            if state.current is not None:
                st = state.tests[state.current]
                discarded.append(DiscardedAttempt(st.test_id, st.attempt, st.n_samples,
                                                  st.n_cycles, st.n_fits))
                recs.append(_Rec("abort", {
                    "test_id": st.test_id, "t_wall": wall_clock(),
                    "reason": "interrupted (found in progress on resume); to be re-run",
                }, {}))
            recs.append(_Rec("session", {"mode": "resume", "pid": os.getpid(),
                                         "t_wall": wall_clock(), "rebuilt": rebuilt,
                                         "torn_bytes": scan.size - scan.good_end}, {}))
            for r in recs:
                state.advance(r)
            _write_all(jfd, b"".join(_encode(r) for r in recs))
            os.fsync(jfd)
            f = h5py.File(path, "r+")
        except (OSError, _Invalid) as err:
            os.close(jfd)
            raise LogError(f"{path}: cannot resume ({err})") from err
        except BaseException:
            os.close(jfd)
            raise
        info = ResumeInfo(
            completed=state.completed(), discarded=tuple(discarded), rebuilt=rebuilt,
            torn_bytes=scan.size - scan.good_end, torn_path=torn_path, clean_shutdown=clean,
        )
        log = cls(path, jfd, f, state, sync=sync, max_pending_samples=max_pending_samples,
                  wall_clock=wall_clock, resume_info=info)
        if discarded:
            log._view.bind(discarded[0].test_id)
        log._view.apply_many(recs)
        log._view.flush()
        return log

    # -- queries

    @property
    def completed(self) -> tuple[str, ...]:
        """Ids of the complete tests, in the order they were run."""
        return self._state.completed()

    def is_complete(self, test_id: str) -> bool:
        """True when ``test_id`` is complete in this log (the engine must skip it)."""
        st = self._state.tests.get(test_id)
        return st is not None and st.status == "complete"

    @property
    def current_test(self) -> str | None:
        """The test in progress, if any."""
        return self._state.current

    @property
    def config(self) -> ConfigSnapshot:
        """The configuration snapshot taken when the log was created."""
        c = self._state.campaign or {}
        return ConfigSnapshot(c["campaign_config"], c["campaign_format"], c["rig_config"],
                              c["rig_format"], c["meta"], c["created_utc"], c["rig_version"])

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._jfd is None

    # -- writing

    def _add(self, rec: _Rec, commit: bool) -> None:
        if self._jfd is None:
            raise LogError(f"{self.path}: log is closed")
        if self._broken is not None:
            raise LogError(f"{self.path}: log unusable after an earlier failure: {self._broken}")
        try:
            self._state.advance(rec)
        except _Invalid as err:
            raise LogError(f"{self.path}: {err}") from None
        self._pending.append(rec)
        self._frames.append(_encode(rec))
        if rec.kind == "block":
            self._pending_samples += len(rec.arrays["t_s"])
        if commit or self._pending_samples >= self._max_pending:
            self._commit()

    def _commit(self) -> None:
        if not self._pending or self._jfd is None:
            return
        data = b"".join(self._frames)
        try:
            _write_all(self._jfd, data)
            if self._sync:
                _datasync(self._jfd)
        except OSError as err:
            self._broken = f"journal write failed ({err})"
            raise LogError(f"{self.journal_path}: cannot write the journal ({err})") from err
        recs = self._pending
        self._pending, self._frames, self._pending_samples = [], [], 0
        try:
            self._view.apply_many(recs)
            self._view.flush()
        except (OSError, ValueError, KeyError, RuntimeError, _Invalid) as err:
            self._broken = f"HDF5 update failed ({err})"
            raise LogError(
                f"{self.path}: HDF5 update failed ({err}); every record is safe in "
                f"{self.journal_path.name} and resuming the log rebuilds the file"
            ) from err

    def commit(self) -> None:
        """Make everything passed so far durable now (blocks are otherwise batched)."""
        with self._lock:
            self._commit()

    def start_test(self, spec: SpecLike) -> TestSetpoint:
        """Begin a test; refused (LogError) if it is already complete or another is running."""
        sp = TestSetpoint.from_spec(spec)
        with self._lock:
            tid = sp.test_id
            rec = _Rec("test_start", {
                "test_id": tid, "attempt": self._state.attempts.get(tid, 0) + 1,
                "seq": self._state.seq + 1, "current_A": sp.current_a,
                "frequency_Hz": sp.frequency_hz, "amplitude_m": sp.amplitude_m,
                "spec": dict(sp.extra), "t_wall": self._wall(),
            }, {})
            self._add(rec, commit=True)
            self._t_parts = []
        return sp

    def append_block(self, block: SampleBlock) -> None:
        """Append a block of raw samples to the test in progress."""
        with self._lock:
            tid = self._state.current
            if tid is None:
                raise LogError(f"{self.path}: sample block but no test is in progress")
            arrays: dict[str, Array] = {}
            n = len(block.t)
            for name, attr in zip(CHANNELS, _BLOCK_FIELDS, strict=True):
                a = getattr(block, attr)
                if a is None:
                    continue
                if len(a) != n:
                    raise LogError(
                        f"{self.path}: sample block channel {name} has {len(a)} samples, "
                        f"t has {n}"
                    )
                arrays[name] = np.asarray(a, dtype=float)
            rec = _Rec("block", {"test_id": tid, "seq0": int(block.seq0),
                                 "lost_frames": int(block.lost_frames),
                                 "crc_errors": int(block.crc_errors)}, arrays)
            self._add(rec, commit=False)
            self._t_parts.append(arrays["t_s"])

    def add_cycle(self, cycle: CycleRecord) -> CycleSpan:
        """Record a cycle of the test in progress: where it lies in the raw samples.

        The blocks holding the cycle's samples must have been appended first; ``start``/``end``
        are found by the cycle's first and last time stamps.
        """
        with self._lock:
            if len(self._t_parts) > 1:
                self._t_parts = [np.concatenate(self._t_parts)]
            t = self._t_parts[0] if self._t_parts else np.empty(0)
            ct = np.asarray(cycle.t)
            start = int(np.searchsorted(t, ct[0], side="left")) if len(ct) else 0
            end = int(np.searchsorted(t, ct[-1], side="right")) if len(ct) else 0
            span = CycleSpan(int(cycle.index), start, end,
                             float(ct[0]) if len(ct) else math.nan,
                             float(ct[-1]) if len(ct) else math.nan,
                             float(cycle.frequency_hz), float(cycle.current_a))
            rec = _Rec("cycle", {"test_id": cycle.test_id, "index": span.index,
                                 "start": start, "end": end, "t_start": span.t_start,
                                 "t_end": span.t_end, "frequency_Hz": span.frequency_hz,
                                 "current_A": span.current_a}, {})
            self._add(rec, commit=True)
            return span

    def add_fit(self, fit: FitRecord) -> None:
        """Record the fits of one cycle of the test in progress."""
        with self._lock:
            self._add(_Rec("fit", {"fit": _fit_json(fit)}, {}), commit=True)

    def add_event(self, event: EventRecord) -> None:
        """Record an event: in the test's group when it names the test in progress, else root."""
        with self._lock:
            scope = "test" if (event.test_id is not None
                               and event.test_id == self._state.current) else "campaign"
            self._add(_Rec("event", {"scope": scope, "event": _event_json(event)}, {}),
                      commit=True)

    def end_test(self, test_id: str, completed: bool, reason: str = "") -> None:
        """End the test in progress; ``completed`` marks it whole (it needs one cycle at least).

        An incomplete test moves to ``/attempts`` and will be re-run by a resumed campaign.
        """
        with self._lock:
            self._add(_Rec("test_end", {"test_id": test_id, "completed": bool(completed),
                                        "reason": reason, "t_wall": self._wall()}, {}),
                      commit=True)
            self._t_parts = []

    def close(self) -> None:
        """Commit, end a test still in progress as incomplete, and close cleanly. Idempotent."""
        with self._lock:
            if self._jfd is None:
                return
            try:
                if self._broken is None:
                    if self._state.current is not None:
                        self.end_test(self._state.current, False,
                                      reason="log closed while the test was in progress")
                    self._commit()
                    close = _Rec("close", {"t_wall": self._wall()}, {})
                    self._state.advance(close)
                    self._view.apply(close)
                    self._f.close()
                    _write_all(self._jfd, _encode(close))
                    os.fsync(self._jfd)
            except OSError as err:
                raise LogError(f"{self.path}: cannot close the log cleanly ({err})") from err
            finally:
                if self._f.id.valid:
                    self._f.close()
                os.close(self._jfd)
                self._jfd = None

    def __enter__(self) -> CampaignLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------- reader


class TestView:
    """One test (or attempt) of a log; read its data with the methods below."""

    __test__ = False  # not a pytest test class

    def __init__(self, g: h5py.Group, source: Path) -> None:
        self._g = g
        self._source = source
        a = g.attrs
        self.test_id: str = str(a["test_id"])
        self.attempt: int = int(a["attempt"])
        self.seq: int = int(a["seq"])
        self.status: str = str(a["status"])
        self.complete: bool = bool(a["complete"]) and self.status == "complete"
        self.channels: tuple[str, ...] = tuple(json.loads(a["channels"]))
        self.setpoint = TestSetpoint(self.test_id, float(a["current_A"]),
                                     float(a["frequency_Hz"]), float(a["amplitude_m"]),
                                     json.loads(a["spec_json"]))
        self.started_wall: float = float(a["started_wall"])

    def __repr__(self) -> str:
        return f"TestView({self.test_id!r}, attempt={self.attempt}, status={self.status!r})"

    def _col(self, name: str) -> Array:
        return np.asarray(self._g[name][()])

    def raw(self) -> RawData:
        """Every raw sample of the test."""
        def ch(c: str) -> Array | None:
            return self._col(f"raw/{c}") if c in self.channels else None
        return RawData(self._col("raw/t_s"), self._col("raw/x_m"), self._col("raw/F_N"),
                       ch("I_A"), ch("T_C"))

    @property
    def n_samples(self) -> int:
        """Number of raw samples."""
        return int(self._g["raw/t_s"].shape[0])

    def blocks(self) -> BlockTable:
        """The block bookkeeping (start index, seq0, lost frames, CRC errors per block)."""
        return BlockTable(*(self._col(f"blocks/{c}") for c in _BLOCK_INT))

    @property
    def lost_frames(self) -> int:
        """Total frames lost over the test."""
        return int(np.sum(self._col("blocks/lost_frames")))

    def cycles(self) -> list[CycleSpan]:
        """The recorded cycles, in order."""
        cols = {c: self._col(f"cycles/{c}") for c in (*_CYCLE_INT, *_CYCLE_F)}
        return [
            CycleSpan(int(cols["index"][i]), int(cols["start"][i]), int(cols["end"][i]),
                      float(cols["t_start"][i]), float(cols["t_end"][i]),
                      float(cols["frequency_Hz"][i]), float(cols["current_A"][i]))
            for i in range(len(cols["index"]))
        ]

    def cycle_data(self, span: CycleSpan, raw: RawData | None = None) -> RawData:
        """The raw samples of one cycle (pass ``raw`` to avoid re-reading the arrays)."""
        return (raw or self.raw()).slice(span.start, span.end)

    def fits(self) -> list[FitRecord]:
        """The fit records, as they were logged."""
        return [_fit_from_json(json.loads(s)) for s in self._g["fits/json"].asstr()[()]]

    def fit_table(self, model: str) -> tuple[tuple[str, ...], Array]:
        """One model's numbers, a row per fit: (column names, array of shape (fits, columns))."""
        name = _gname(model)
        if name not in self._g["fits/models"]:
            raise LogError(f"{self._source}: test {self.test_id!r} has no fits of model {model!r}")
        ds = self._g["fits/models"][name]
        return tuple(json.loads(ds.attrs["columns"])), np.asarray(ds[()])

    def events(self) -> list[EventRecord]:
        """The events of this test."""
        return [_event_from_json(json.loads(s)) for s in self._g["events"].asstr()[()]]


class LogReader:
    """A campaign log open for reading (see :func:`open_log`); use it as a context manager."""

    def __init__(self, path: Path, f: h5py.File, lock_fd: int | None,
                 private_dir: Path | None = None, note: str = "") -> None:
        self.path = path
        self._f = f
        self._lock_fd = lock_fd
        self._private_dir = private_dir
        #: why the data come from a private rebuild of the journal ("" when read as it is)
        self.note = note
        a = f.attrs
        self.config = ConfigSnapshot(
            str(a["campaign_config"]), str(a["campaign_format"]), str(a["rig_config"]),
            str(a["rig_format"]), json.loads(a["meta_json"]), str(a["created_utc"]),
            str(a["rig_version"]),
        )

    def _views(self, group: str) -> list[TestView]:
        try:
            views = [TestView(g, self.path) for g in self._f[group].values()]
        except (KeyError, ValueError, OSError) as err:
            raise LogError(f"{self.path}: damaged group /{group} ({err})") from err
        return sorted(views, key=lambda v: v.seq)

    def tests(self, include_incomplete: bool = False) -> list[TestView]:
        """The tests in ``/tests`` in the order they ran; complete ones only by default."""
        return [v for v in self._views("tests") if include_incomplete or v.complete]

    def test(self, test_id: str) -> TestView:
        """One complete or in-progress test by id."""
        name = _gname(test_id)
        if name not in self._f["tests"]:
            raise LogError(f"{self.path}: no test {test_id!r} in the log")
        return TestView(self._f["tests"][name], self.path)

    def attempts(self) -> list[TestView]:
        """Attempts that did not complete (``/attempts``)."""
        return self._views("attempts")

    def completed_ids(self) -> tuple[str, ...]:
        """Ids of the complete tests in run order."""
        return tuple(v.test_id for v in self.tests())

    def events(self) -> list[EventRecord]:
        """Campaign-level events."""
        return [_event_from_json(json.loads(s)) for s in self._f["events"].asstr()[()]]

    def damaged(self) -> dict[str, list[str]]:
        """Tests whose data differ from the checksums written with them (test id -> datasets).

        Empty for a log read through its journal (the journal's CRC'd copies were used).
        """
        return damaged_tests(self._f)

    def check_intact(self) -> None:
        """Raise LogError naming every test whose data fail their checksums."""
        bad = self.damaged()
        if bad:
            names = ", ".join(f"{t} ({', '.join(d[:3])})" for t, d in list(bad.items())[:5])
            more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
            raise LogError(f"{self.path}: the data of {len(bad)} test(s) differ from the "
                           f"checksums written with them (the file is damaged): {names}{more}; "
                           "nothing was read from it. With its journal the log is read from the "
                           "journal's copies instead")

    def close(self) -> None:
        """Close the file, release the journal lock, delete a private rebuild."""
        if self._f.id.valid:
            self._f.close()
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
        if self._private_dir is not None:
            import shutil

            shutil.rmtree(self._private_dir, ignore_errors=True)
            self._private_dir = None

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_log(path: str | os.PathLike[str], recover: bool = True) -> LogReader:
    """Open a campaign log for reading; nothing on disk is ever changed.

    With its journal present the journal is checked first (a damaged frame with intact frames
    after it is corruption: LogError, nothing touched). If the HDF5 file is stale (a crash) or
    its data differ from their checksums, the HDF5 view is rebuilt from the journal into a
    private temporary file when ``recover`` is true (deleted on :meth:`LogReader.close`;
    :attr:`LogReader.note` says so; ``rig run --resume`` repairs the file itself), else
    LogError. A test cut short stays in ``/tests`` as ``running``. A log in use by a running
    campaign is refused. Without a journal the HDF5 file is read as it is
    (:meth:`LogReader.damaged` names tests whose data fail their checksums).
    """
    path = Path(path)
    jpath = journal_path(path)
    lock_fd: int | None = None
    read_path, private_dir, note = path, None, ""
    if jpath.exists():
        try:
            lock_fd = os.open(jpath, os.O_RDONLY)
        except OSError as err:
            raise LogError(f"{jpath}: cannot open the journal ({err.strerror})") from err
        _lock(lock_fd, jpath, exclusive=True)
        try:
            with os.fdopen(os.dup(lock_fd), "rb") as fh:
                scan = _scan(fh, jpath)
            if not _h5_matches(path, scan):
                if not recover:
                    raise LogError(f"{path}: stale or damaged after a crash; needs recovery")
                import tempfile

                private_dir = Path(tempfile.mkdtemp(prefix="rig-log-"))
                read_path = private_dir / path.name
                try:
                    _rebuild(path, jpath, scan.good_end, into=read_path)
                except BaseException:
                    import shutil

                    shutil.rmtree(private_dir, ignore_errors=True)
                    raise
                note = (f"{path}: the HDF5 file is stale or its data fail their checksums; "
                        f"read from the journal's CRC-checked copies instead (the file is "
                        f"unchanged; rig run --resume {path} rewrites it)")
            fcntl.flock(lock_fd, fcntl.LOCK_SH)
        except BaseException:
            os.close(lock_fd)
            raise
    elif not path.exists():
        raise LogError(f"{path}: no such campaign log")
    def cleanup() -> None:
        if lock_fd is not None:
            os.close(lock_fd)
        if private_dir is not None:
            import shutil

            shutil.rmtree(private_dir, ignore_errors=True)

    try:
        f = h5py.File(read_path, "r")
    except OSError as err:
        cleanup()
        raise LogError(f"{path}: not a readable HDF5 file ({err})") from err
    try:
        if f.attrs.get("format") != FORMAT:
            raise LogError(f"{path}: not a rig campaign log (HDF5 without format='{FORMAT}')")
        version = int(f.attrs.get("format_version", -1))
        if version != FORMAT_VERSION:
            raise LogError(f"{path}: log format version {version}, this rig reads "
                           f"{FORMAT_VERSION}")
        return LogReader(path, f, lock_fd, private_dir, note)
    except (KeyError, ValueError, TypeError) as err:
        f.close()
        cleanup()
        raise LogError(f"{path}: not a valid rig campaign log ({err})") from err
    except BaseException:
        f.close()
        cleanup()
        raise
