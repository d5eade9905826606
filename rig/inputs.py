"""Every input the analysis commands read recordings from: one rule for fit, report and diagnose.

A ``PATH`` given to ``rig fit``, ``rig report`` or ``rig diagnose`` is one of

* a recording CSV (``docs/recording-format.md``);
* a campaign log written by ``rig run`` (HDF5): its complete tests, in run order;
* an export written by ``rig export``: a ``.h5`` recordings file (every test) or a ``.mat``
  file (one test);
* a folder holding any of those (not its sub-folders, unless ``recursive``: ``rig fit`` walks
  a whole archive of nested folders).

:func:`iter_sources` lists them lazily as small references (:class:`Source`: a file, or one
test inside a log or export) without reading any arrays; :func:`read_source` reads one where it
runs (a worker process or a Dask worker); :func:`read_inputs` does both for every source.

Files are told apart by their content (the HDF5 signature, the MAT-file header, text), never by
their suffix alone. A file named on its own that cannot be read is an error naming it and the
formats rig reads; a file found in a folder that cannot be read is skipped, with its reason, and
the caller lists it (:attr:`Inputs.skipped`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rig.core.errors import RecordingError
from rig.recording import Recording, read_recording, recording_paths

__all__ = ["FORMATS", "Inputs", "Skipped", "Source", "file_kind", "is_campaign_log",
           "iter_sources", "read_inputs", "read_source"]

#: what rig reads, for error messages
FORMATS = ("recording CSV files, campaign logs of 'rig run' (.h5) and exports of 'rig export' "
           "(.csv, .h5, .mat)")

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_MAT_MAGIC = b"MATLAB 5.0 MAT-file"


@dataclass
class Inputs:
    """The recordings found, and what was passed over (``{"source": ..., "reason": ...}``)."""

    recordings: list[Recording] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    explicit: set[str] = field(default_factory=set)  # sources of files named on their own

    def skip(self, source: str, reason: str) -> None:
        """Pass over a file found in a folder."""
        self.skipped.append({"source": source, "reason": reason})


def file_kind(path: Path) -> str:
    """``"hdf5"``, ``"mat"``, ``"text"`` or ``"binary"``, from the first bytes of the file."""
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError as err:
        raise RecordingError(str(path), f"cannot be read ({err.strerror or err})") from None
    if head.startswith(_HDF5_MAGIC):
        return "hdf5"
    if head.startswith(_MAT_MAGIC):
        return "mat"
    if b"\x00" in head:
        return "binary"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as err:
        if err.start < len(head) - 4:  # not just a character cut at the end of the read
            return "binary"
    return "text"


def _finite_or_none(a: np.ndarray | None) -> np.ndarray | None:
    if a is None or not np.any(np.isfinite(a)):
        return None
    return a


def _mat_recording(path: Path) -> Recording:
    """One test exported by ``rig export --format mat``."""
    from scipy.io import loadmat

    try:
        m = loadmat(path, squeeze_me=True)
    except Exception as err:  # scipy raises several kinds for a damaged file
        raise RecordingError(str(path), f"not a readable MAT-file ({err})") from None
    missing = [k for k in ("t_s", "x_m", "F_N") if k not in m]
    if missing:
        raise RecordingError(str(path), "not a rig export: MAT-file without variable(s) "
                                        + ", ".join(missing))

    def arr(key: str) -> np.ndarray | None:
        if key not in m:
            return None
        a = np.atleast_1d(np.asarray(m[key], dtype=float)).ravel()
        return a if np.any(np.isfinite(a)) else None

    t, x, F = (np.atleast_1d(np.asarray(m[k], dtype=float)).ravel()
               for k in ("t_s", "x_m", "F_N"))
    if not (len(t) == len(x) == len(F)) or len(t) < 4:
        raise RecordingError(str(path), "t_s, x_m and F_N must be vectors of one length (>= 4)")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x)) and np.all(np.isfinite(F))):
        raise RecordingError(str(path), "t_s, x_m and F_N must be finite")
    if np.any(np.diff(t) <= 0):
        raise RecordingError(str(path), "time 't_s' must be strictly increasing")
    meta: dict[str, Any] = {}
    for k, v in m.items():
        if k.startswith("__") or k in ("t_s", "x_m", "F_N", "I_A", "T_C"):
            continue
        if k in ("units", "description"):
            continue  # the export's own documentation of its variables
        a = np.asarray(v)
        if a.ndim == 0 and isinstance(a.item(), int | float | str | bool):
            meta[k] = a.item()
        elif k in ("cycle_start", "cycle_end"):
            meta[k] = np.atleast_1d(a).astype(np.int64)
    cols = tuple(k for k in ("t_s", "x_m", "F_N", "I_A", "T_C") if k in m)
    return Recording(source=str(path), t=t, x=x, F=F, I=arr("I_A"), T=arr("T_C"),
                     metadata=meta, columns=cols)


@dataclass(frozen=True)
class Source:
    """One recording to read, by reference: a file, or one test inside a campaign log or export.

    A source is small and picklable: a task carries it to a worker, which reads the recording
    where it runs (:func:`read_source`). ``label`` is the ``source`` the recording will have.
    """

    label: str
    path: str
    kind: str  # "csv", "mat", "export" (a member of a rig export .h5) or "log" (a logged test)
    member: str | None = None  # the export's group name, or the logged test's id
    run_index: int = 0  # position of a logged test in its log (1-based, as rig export numbers)
    named: bool = False  # the file was named on its own: failing to read it is an error
    explicit: bool = False  # ... and it holds this one recording: failing to analyse it too
    recover: bool = False  # a log with its journal: read through the log reader (its recovery)


@dataclass(frozen=True)
class Skipped:
    """A file passed over while listing a folder, with the reason."""

    source: str
    reason: str


def _hdf5_sources(path: Path, named: bool) -> list[Source]:
    """The tests of a campaign log, or the recordings of an export (names only, no arrays)."""
    import h5py

    from rig.core.errors import LogError
    from rig.export import HDF5_FORMAT
    from rig.log import open_log

    if _hdf5_format(path) == HDF5_FORMAT:
        with h5py.File(path, "r") as f:
            return [Source(f"{path}:{name}", str(path), "export", name, named=named)
                    for name in sorted(f)]
    from rig.log import journal_path

    # with its journal beside it the log may be stale (a crash): every test is then read
    # through the log reader, which reads the journal's copies; without one the file is final
    through_reader = journal_path(path).exists()
    out = []
    try:
        with open_log(path) as log:  # checks the journal (and recovers a crashed log) once
            log.check_intact()  # damaged tests named, never analysed silently
            for k, view in enumerate(log.tests(), start=1):
                tid = view.setpoint.test_id
                out.append(Source(f"{path}:{tid}", str(path), "log", tid, k, named=named,
                                  recover=through_reader))
    except LogError as err:
        why = str(err).removeprefix(f"{path}: ")
        raise RecordingError(str(path), f"campaign log not read: {why}") from None
    return out


def _hdf5_format(path: Path) -> Any:
    """The ``format`` attribute of an HDF5 file (an export's is ``rig.export.HDF5_FORMAT``)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("format")
    except OSError as err:
        raise RecordingError(str(path), f"not a readable HDF5 file ({err})") from None


def is_campaign_log(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a campaign log of ``rig run`` (HDF5, not an export of ``rig export``).

    A damaged HDF5 file is not one: reading it says what is wrong.
    """
    from rig.export import HDF5_FORMAT

    p = Path(path)
    if not p.is_file() or file_kind(p) != "hdf5":
        return False
    try:
        return bool(_hdf5_format(p) != HDF5_FORMAT)
    except RecordingError:
        return False


def _file_sources(path: Path, named: bool) -> list[Source]:
    kind = file_kind(path)
    if kind == "hdf5":
        return _hdf5_sources(path, named)
    if path.suffix.lower() in (".h5", ".hdf5"):  # named as a log or export: say what is wrong
        what = "empty" if path.stat().st_size == 0 else "no HDF5 signature"
        raise RecordingError(str(path), f"not a readable HDF5 file ({what})")
    if kind == "binary":
        raise RecordingError(str(path), f"not a file rig reads (rig reads {FORMATS})")
    return [Source(str(path), str(path), "mat" if kind == "mat" else "csv",
                   named=named, explicit=named)]


def _folder_sources(p: Path) -> Iterator[Source | Skipped]:
    """One folder's own files (not its sub-folders), in the order rig reads them."""
    csvs: list[Path] = []
    passed_over: list[dict[str, str]] = []  # the folder's other *.csv files, with the reason
    try:
        csvs = recording_paths([p], passed_over)
    except RecordingError:
        pass  # no recording CSV in the folder: it may hold logs or exports
    for f in csvs:
        yield Source(str(f), str(f), "csv")
    for s in passed_over:
        yield Skipped(s["source"], s["reason"])
    for f in sorted(p.iterdir()):
        if not f.is_file() or f.suffix.lower() not in (".h5", ".hdf5", ".mat"):
            continue  # a log's journal, notes, figures: not recordings
        try:
            yield from _file_sources(f, named=False)
        except RecordingError as err:
            yield Skipped(str(f), err.problem)


def iter_sources(
    paths: Iterable[str | os.PathLike[str]], recursive: bool = False
) -> Iterator[Source | Skipped]:
    """Every recording named by files and folders, lazily, as references (no arrays read).

    With ``recursive`` a folder's sub-folders are walked too (after its own files, in name
    order; hidden folders and symbolic-link loops are passed over): a lab's whole archive is
    listed one folder at a time, so memory does not grow with the archive.
    """
    for p in map(Path, paths):
        if not p.exists():
            raise RecordingError(str(p), "no such file or folder")
        if not p.is_dir():
            yield from _file_sources(p, named=True)
            continue
        found = 0
        seen: set[str] = set()
        stack = [p]
        while stack:
            d = stack.pop()
            real = os.path.realpath(d)
            if real in seen:
                continue
            seen.add(real)
            for item in _folder_sources(d):
                found += 1
                yield item
            if recursive:
                subs = sorted((c for c in d.iterdir() if c.is_dir() and not c.name.startswith(".")),
                              reverse=True)
                stack.extend(subs)  # popped in name order
        if not found:
            raise RecordingError(str(p), f"folder holds nothing rig reads ({FORMATS})")


def read_source(src: Source) -> Recording:
    """Read one recording where this runs (RecordingError naming it when it cannot)."""
    path = Path(src.path)
    if src.kind == "csv":
        return read_recording(path)
    if src.kind == "mat":
        return _mat_recording(path)
    if src.kind == "export":
        return _export_member(path, str(src.member))
    if src.kind == "log":
        return _logged_member(src) if src.recover else _log_member(src)
    raise ValueError(f"unknown source kind {src.kind!r}")


def _export_member(path: Path, name: str) -> Recording:
    import h5py

    from rig.export import hdf5_member

    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise RecordingError(str(path), f"not a readable HDF5 file ({err})") from None
    with f:
        return hdf5_member(f, path, name)


def _log_member(src: Source) -> Recording:
    """One complete test of a campaign log (the journal was checked when it was listed)."""
    import h5py

    from rig.export import recording_of
    from rig.log import TestView
    from rig.log.h5view import group_name

    path = Path(src.path)
    try:
        with h5py.File(path, "r") as f:
            view = TestView(f["tests"][group_name(str(src.member))], path)
            return _as_recording(f"{path}:{view.setpoint.test_id}", recording_of(view,
                                                                                   src.run_index))
    except (OSError, KeyError, ValueError) as err:
        raise RecordingError(src.label, f"not a readable test of a campaign log ({err})") from None


def _logged_member(src: Source) -> Recording:
    """One complete test of a log with its journal, through the log reader (its recovery)."""
    from rig.core.errors import LogError
    from rig.export import recording_of
    from rig.log import open_log

    try:
        with open_log(src.path) as log:
            for k, view in enumerate(log.tests(), start=1):
                if view.setpoint.test_id == src.member:
                    return _as_recording(f"{src.path}:{view.setpoint.test_id}",
                                         recording_of(view, k))
    except LogError as err:
        raise RecordingError(src.label, f"campaign log not read: {err}") from None
    raise RecordingError(src.label, "no such complete test in the campaign log")


def _as_recording(source: str, item: Any) -> Recording:
    ch = item.channels
    meta = dict(item.metadata)
    meta["cycle_start"] = item.cycle_start
    meta["cycle_end"] = item.cycle_end
    return Recording(source=source, t=item.t, x=ch["x_m"], F=ch["F_N"],
                     I=_finite_or_none(ch.get("I_A")), T=_finite_or_none(ch.get("T_C")),
                     metadata=meta, columns=("t_s", *ch))


def read_inputs(paths: Iterable[str | os.PathLike[str]], recursive: bool = False) -> Inputs:
    """Read every recording named by files and folders (see the module docstring)."""
    out = Inputs()
    for item in iter_sources(paths, recursive):
        if isinstance(item, Skipped):
            out.skip(item.source, item.reason)
            continue
        try:
            rec = read_source(item)
        except RecordingError as err:
            if item.named:
                raise
            out.skip(item.label, err.problem)
            continue
        out.recordings.append(rec)
        if item.explicit:
            out.explicit.add(rec.source)
    return out
