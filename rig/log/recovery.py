"""Recovery: scan and check a journal, rebuild the HDF5 file from it, cut a torn tail off.

Nothing is ever deleted: a torn tail is copied aside (``LOG.journal.torn-N``) before it is cut,
a rebuild goes to a temporary file that atomically replaces the log, and :func:`drop_journal`
removes the journal only once the HDF5 file has been checked against it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO, NamedTuple

import h5py

from rig.core.errors import LogError
from rig.log.h5view import _H5View, damaged_datasets, group_name
from rig.log.journal import (
    FILE_MAGIC,
    FORMAT,
    JOURNAL_SUFFIX,
    Record,
    read_frames,
    valid_frames_after,
)
from rig.log.state import _Invalid, _State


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



def _scan(fh: BinaryIO, source: Path, sink: Callable[[Record], None] | None = None) -> _Scan:
    state = _State()
    good_end = len(FILE_MAGIC)
    for end, rec in read_frames(fh, source):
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
        after = valid_frames_after(fh, good_end, size)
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
            if set(tests) != {group_name(t) for t in scan.state.tests}:
                return False
            for tid, st in scan.state.tests.items():
                g = tests[group_name(tid)]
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
            batch: list[Record] = []
            for end, rec in read_frames(fh, jpath):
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


