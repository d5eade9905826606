"""The writer of a campaign log: :class:`CampaignLog` (create, resume, append, commit, close)."""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

import rig
from rig.core.errors import LogError
from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock
from rig.core.sink import SpecLike
from rig.log.h5view import _H5View
from rig.log.journal import (
    _BLOCK_FIELDS,
    CHANNELS,
    FILE_MAGIC,
    FORMAT,
    FORMAT_VERSION,
    Array,
    Record,
    _dumps,
    _event_json,
    _fit_json,
    encode,
)
from rig.log.recovery import (
    _check_target,
    _datasync,
    _fsync_dir,
    _h5_matches,
    _lock,
    _rebuild,
    _remove_stale_creations,
    _save_torn_tail,
    _scan,
    _write_all,
    journal_path,
)
from rig.log.state import _Invalid, _State
from rig.log.types import ConfigSnapshot, CycleSpan, DiscardedAttempt, ResumeInfo, TestSetpoint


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
        self._pending: list[Record] = []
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
            Record("campaign", {
                "format": FORMAT, "format_version": FORMAT_VERSION,
                "created_utc": datetime.fromtimestamp(wall_clock(), UTC).isoformat(),
                "rig_version": rig.__version__,
                "campaign_config": campaign_config, "campaign_format": campaign_format,
                "rig_config": rig_config, "rig_format": rig_format,
                "meta": json.loads(_dumps(dict(meta or {}))),
            }, {}),
            Record("session", {"mode": "create", "pid": os.getpid(), "t_wall": wall_clock()}, {}),
        ]
        for r in recs:
            state.advance(r)
        try:
            _write_all(jfd, FILE_MAGIC + b"".join(encode(r) for r in recs))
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
            recs: list[Record] = []
            discarded: list[DiscardedAttempt] = []
            if state.current is not None:
                st = state.tests[state.current]
                discarded.append(DiscardedAttempt(st.test_id, st.attempt, st.n_samples,
                                                  st.n_cycles, st.n_fits))
                recs.append(Record("abort", {
                    "test_id": st.test_id, "t_wall": wall_clock(),
                    "reason": "interrupted (found in progress on resume); to be re-run",
                }, {}))
            recs.append(Record("session", {"mode": "resume", "pid": os.getpid(),
                                         "t_wall": wall_clock(), "rebuilt": rebuilt,
                                         "torn_bytes": scan.size - scan.good_end}, {}))
            for r in recs:
                state.advance(r)
            _write_all(jfd, b"".join(encode(r) for r in recs))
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

    def _add(self, rec: Record, commit: bool) -> None:
        if self._jfd is None:
            raise LogError(f"{self.path}: log is closed")
        if self._broken is not None:
            raise LogError(f"{self.path}: log unusable after an earlier failure: {self._broken}")
        try:
            self._state.advance(rec)
        except _Invalid as err:
            raise LogError(f"{self.path}: {err}") from None
        self._pending.append(rec)
        self._frames.append(encode(rec))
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
            rec = Record("test_start", {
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
            rec = Record("block", {"test_id": tid, "seq0": int(block.seq0),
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
            rec = Record("cycle", {"test_id": cycle.test_id, "index": span.index,
                                 "start": start, "end": end, "t_start": span.t_start,
                                 "t_end": span.t_end, "frequency_Hz": span.frequency_hz,
                                 "current_A": span.current_a}, {})
            self._add(rec, commit=True)
            return span

    def add_fit(self, fit: FitRecord) -> None:
        """Record the fits of one cycle of the test in progress."""
        with self._lock:
            self._add(Record("fit", {"fit": _fit_json(fit)}, {}), commit=True)

    def add_event(self, event: EventRecord) -> None:
        """Record an event: in the test's group when it names the test in progress, else root."""
        with self._lock:
            scope = "test" if (event.test_id is not None
                               and event.test_id == self._state.current) else "campaign"
            self._add(Record("event", {"scope": scope, "event": _event_json(event)}, {}),
                      commit=True)

    def end_test(self, test_id: str, completed: bool, reason: str = "") -> None:
        """End the test in progress; ``completed`` marks it whole (it needs one cycle at least).

        An incomplete test moves to ``/attempts`` and will be re-run by a resumed campaign.
        """
        with self._lock:
            self._add(Record("test_end", {"test_id": test_id, "completed": bool(completed),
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
                    close = Record("close", {"t_wall": self._wall()}, {})
                    self._state.advance(close)
                    self._view.apply(close)
                    self._f.close()
                    _write_all(self._jfd, encode(close))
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


