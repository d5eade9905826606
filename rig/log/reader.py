"""The reader of a campaign log: :func:`open_log` gives a :class:`LogReader` of TestViews."""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path

import h5py
import numpy as np

from rig.core.errors import LogError
from rig.core.records import EventRecord, FitRecord
from rig.log.h5view import _BLOCK_INT, _CYCLE_F, _CYCLE_INT, group_name
from rig.log.journal import FORMAT, FORMAT_VERSION, Array, _event_from_json, _fit_from_json
from rig.log.recovery import _h5_matches, _lock, _rebuild, _scan, damaged_tests, journal_path
from rig.log.types import BlockTable, ConfigSnapshot, CycleSpan, RawData, TestSetpoint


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
        name = group_name(model)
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
        name = group_name(test_id)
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
        # shared: readers exclude a writer (it holds the lock exclusively), not each other; two
        # workers of `rig fit --workers 2` reading two tests of one log at once both get in
        _lock(lock_fd, jpath, exclusive=False)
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
