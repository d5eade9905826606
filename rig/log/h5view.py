"""The HDF5 view of a campaign log: applies journal records to the HDF5 file, live and in a rebuild.

The same code writes the file as the campaign runs and rebuilds it from the journal after a crash,
so the two never disagree; every numeric dataset carries the CRC-32 of the bytes meant to be in it.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import h5py
import numpy as np

from rig.log.journal import _CHUNK, CHANNELS, FORMAT, FORMAT_VERSION, Record, _dumps
from rig.log.state import _Invalid

_STR = h5py.string_dtype("utf-8")
_NP = {"f8": np.float64, "i8": np.int64, "i1": np.int8, "str": object}


def group_name(name: str) -> str:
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
        g = self.f["tests"][group_name(test_id)]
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

    def apply_many(self, recs: Sequence[Record]) -> None:
        """Apply records in order; runs of sample blocks become one append per column."""
        run: list[Record] = []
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

    def apply(self, rec: Record) -> None:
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
                dst = f"attempts/{group_name(h['test_id'])}@{int(g.attrs['attempt'])}"
                f.move(g.name, dst)
            self._cur = None
            self._cols, self._models = {}, {}
        elif k == "close":
            f.attrs["writer_open"] = 0
        else:  # pragma: no cover - the state machine rejects unknown kinds first
            raise _Invalid(f"unknown record kind {k!r}")

    def _start(self, h: Mapping[str, Any]) -> None:
        g = self.f["tests"].create_group(group_name(h["test_id"]))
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

    def _blocks(self, recs: Sequence[Record]) -> None:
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
                    group_name(str(model)), shape=(n, len(names)), maxshape=(None, len(names)),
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


