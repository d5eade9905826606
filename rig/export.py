"""Export a campaign log for offline fitting: recording CSVs, MATLAB .mat files, or one HDF5 file.

Each complete test of the log becomes one recording (``--span cycles``, the default: from the
first recorded cycle's first sample to the last one's last sample; ``--span all``: every raw
sample of the test) with the metadata ``test_id, run_index, frequency_Hz, current_A,
amplitude_mm, temperature_C, n_cycles`` and the channels ``t_s, x_m, F_N, I_A, T_C`` (current and
temperature only when the log has them). ``run_index`` counts the exported tests from 1 in the
order they ran.

* ``csv``: ``DIR/NNN_<test_id>.csv`` in the recording format (:func:`rig.recording.write_recording`,
  9 significant digits, so every number comes back within 5e-9 of itself, relative), plus
  ``DIR/index.csv`` (one row per test; ``rig fit DIR`` skips it).
* ``mat``: ``DIR/NNN_<test_id>.mat`` (:func:`scipy.io.savemat`) with the channels as float64
  column vectors, the metadata as scalars and ``cycle_start``/``cycle_end`` (0-based sample
  indices into the exported arrays, end exclusive: in MATLAB cycle ``k`` is
  ``cycle_start(k)+1 : cycle_end(k)``), a struct ``units`` naming the unit of every variable
  (``units.x_m = 'm'``) and a text ``description`` saying all this, plus ``DIR/index.csv``.
  Bit-exact.
* ``hdf5``: one file ``DIR/<log stem>.recordings.h5`` with a group per test holding the channels
  as datasets and the metadata as attributes; :func:`read_hdf5_recordings` loads it back as
  :class:`rig.recording.Recording` objects. Bit-exact.

Nothing is ever overwritten unless asked (``overwrite``/``--force``): every target is checked
before the first byte is written, files are written to a temporary name and renamed, and every
written file is read back and compared before the export reports success.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from rig.core.errors import InputError, RecordingError, RigError
from rig.core.files import replace_atomically
from rig.log import TestView, open_log
from rig.recording import Recording, read_recording, write_recording

Array = np.ndarray

FORMATS = ("csv", "mat", "hdf5")
SPANS = ("cycles", "all")
HDF5_FORMAT = "rig-recordings"
CSV_RTOL = 5e-9  # 9 significant digits
_CHANNELS = (("x_m", "x_m"), ("F_N", "F_N"), ("I_A", "I_A"), ("T_C", "T_C"))


@dataclass(frozen=True)
class ExportedTest:
    """One test as exported: where it went and what it holds."""

    test_id: str
    run_index: int
    path: Path
    n_samples: int
    n_cycles: int
    t: Array
    channels: Mapping[str, Array]
    metadata: Mapping[str, Any]
    cycle_start: Array
    cycle_end: Array


def safe_name(text: str) -> str:
    """A file-name-safe form of a test id (letters, digits, ``.``, ``_``, ``-``)."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._")
    return s or "test"


def recording_of(view: TestView, run_index: int, span: str = "cycles") -> ExportedTest:
    """The recording of one logged test (arrays, metadata and cycle bounds); no file I/O."""
    if span not in SPANS:
        raise InputError(f"--span: {span!r} is not one of {', '.join(SPANS)}")
    raw = view.raw()
    cycles = view.cycles()
    a, b = 0, len(raw)
    if span == "cycles" and cycles:
        a = min(c.start for c in cycles)
        b = max(c.end for c in cycles)
    part = raw.slice(a, b)
    channels = {col: getattr(part, attr) for col, attr in _CHANNELS
                if getattr(part, attr) is not None}
    T = part.T_C
    temp = float(np.nanmean(T)) if T is not None and np.any(np.isfinite(T)) else math.nan
    sp = view.setpoint
    metadata: dict[str, Any] = {
        "test_id": sp.test_id,
        "run_index": run_index,
        "frequency_Hz": sp.frequency_hz,
        "current_A": sp.current_a,
        "amplitude_mm": sp.amplitude_m * 1e3,
        "temperature_C": temp,
        "n_cycles": len(cycles),
    }
    if not view.complete:
        metadata["status"] = view.status
        metadata["attempt"] = view.attempt
    return ExportedTest(
        test_id=sp.test_id, run_index=run_index, path=Path(), n_samples=len(part),
        n_cycles=len(cycles), t=part.t, channels=channels, metadata=metadata,
        cycle_start=np.array([c.start - a for c in cycles], dtype=np.int64),
        cycle_end=np.array([c.end - a for c in cycles], dtype=np.int64),
    )


def _same(a: Array, b: Array, rtol: float) -> bool:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return False
    if rtol == 0.0:
        return bool(np.array_equal(a.view(np.uint64), np.ascontiguousarray(b).view(np.uint64)))
    both_nan = np.isnan(a) & np.isnan(b)
    close = np.abs(a - b) <= rtol * np.abs(a) * (1 + 1e-9)
    return bool(np.all(both_nan | close))


def _verify(path: Path, want: ExportedTest, got: Mapping[str, Array], rtol: float) -> None:
    for name, arr in {"t_s": want.t, **want.channels}.items():
        if name not in got or not _same(arr, got[name], rtol):
            raise RigError(f"{path}: read-back check failed on column {name}")


def _write_csv(item: ExportedTest, path: Path, overwrite: bool) -> None:
    write_recording(path, item.t, item.channels, item.metadata, overwrite=overwrite)
    try:
        rec = read_recording(path)
    except RecordingError as err:
        raise RigError(f"{path}: written file does not load back ({err})") from err
    got = {"t_s": rec.t, "x_m": rec.x, "F_N": rec.F}
    if rec.I is not None:
        got["I_A"] = rec.I
    if rec.T is not None:
        got["T_C"] = rec.T
    _verify(path, item, got, CSV_RTOL)


# The unit of every variable a .mat export can hold (its name carries it as a suffix too).
MAT_UNITS: Mapping[str, str] = {
    "t_s": "s", "x_m": "m", "F_N": "N", "I_A": "A", "T_C": "degC",
    "test_id": "text", "run_index": "1 (position in run order, from 1)",
    "frequency_Hz": "Hz", "current_A": "A", "amplitude_mm": "mm", "temperature_C": "degC",
    "n_cycles": "1", "status": "text", "attempt": "1",
    "cycle_start": "sample index, 0-based (MATLAB: cycle_start(k)+1 is the first sample)",
    "cycle_end": "sample index, 0-based, exclusive (MATLAB: cycle_end(k) is the last sample)",
}
MAT_DESCRIPTION = (
    "rig export of one test of a campaign log. Channels t_s [s], x_m [m], F_N [N] and, when "
    "logged, I_A [A], T_C [degC] are column vectors of equal length; frequency_Hz, current_A "
    "and amplitude_mm are the nominal setpoints. units.<name> gives the unit of each variable. "
    "cycle_start and cycle_end are 0-based sample indices, end exclusive: recorded cycle k "
    "spans t_s(cycle_start(k)+1 : cycle_end(k)) in MATLAB."
)


def _write_mat(item: ExportedTest, path: Path) -> None:
    from scipy.io import loadmat, savemat

    data: dict[str, Any] = {"t_s": item.t, **item.channels}
    for k, v in item.metadata.items():
        data[k] = v
    data["cycle_start"] = item.cycle_start
    data["cycle_end"] = item.cycle_end
    data["units"] = {k: MAT_UNITS[k] for k in data if k in MAT_UNITS}
    data["description"] = MAT_DESCRIPTION
    replace_atomically(path, lambda tmp: savemat(tmp, data, oned_as="column", do_compression=False))
    back = loadmat(path)
    _verify(path, item, {k: np.ravel(back[k]) for k in back if not k.startswith("__")}, 0.0)


def _write_index(items: list[ExportedTest], path: Path) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["run_index", "test_id", "file", "frequency_Hz", "current_A", "amplitude_mm",
                "temperature_C", "n_cycles", "n_samples"])
    for it in items:
        m = it.metadata
        w.writerow([it.run_index, it.test_id, it.path.name, repr(m["frequency_Hz"]),
                    repr(m["current_A"]), repr(m["amplitude_mm"]), repr(m["temperature_C"]),
                    it.n_cycles, it.n_samples])
    replace_atomically(path, lambda tmp: tmp.write_text(buf.getvalue(), encoding="utf-8"))


def _write_hdf5(items: list[ExportedTest], path: Path, source: Path) -> None:
    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = HDF5_FORMAT
            f.attrs["format_version"] = 1
            f.attrs["source_log"] = str(source)
            for it in items:
                g = f.create_group(f"{it.run_index:03d}_{safe_name(it.test_id)}")
                for k, v in it.metadata.items():
                    g.attrs[k] = v
                g.create_dataset("t_s", data=it.t)
                for k, arr in it.channels.items():
                    g.create_dataset(k, data=arr)
                g.create_dataset("cycle_start", data=it.cycle_start)
                g.create_dataset("cycle_end", data=it.cycle_end)

    replace_atomically(path, write)
    back = {r.metadata["run_index"]: r for r in read_hdf5_recordings(path)}
    for it in items:
        r = back[it.run_index]
        got = {"t_s": r.t, "x_m": r.x, "F_N": r.F}
        if r.I is not None:
            got["I_A"] = r.I
        if r.T is not None:
            got["T_C"] = r.T
        _verify(path, it, got, 0.0)


def read_hdf5_recordings(path: str | os.PathLike[str]) -> list[Recording]:
    """Load an exported ``.recordings.h5`` file as recordings, in run order."""
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise RecordingError(str(path), f"not a readable HDF5 file ({err})") from None
    with f:
        if f.attrs.get("format") != HDF5_FORMAT:
            raise RecordingError(str(path), f"not a rig recordings file (format={HDF5_FORMAT!r})")
        return [hdf5_member(f, path, name) for name in sorted(f)]


def hdf5_member(f: h5py.File, path: Path, name: str) -> Recording:
    """One recording (group ``name``) of an open export file."""
    if name not in f:
        raise RecordingError(f"{path}:{name}", "no such recording in the file")
    g = f[name]
    meta = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in g.attrs.items()}

    def opt(key: str) -> Array | None:
        return np.asarray(g[key][()]) if key in g else None

    try:
        t, x, F = (np.asarray(g[k][()]) for k in ("t_s", "x_m", "F_N"))
    except KeyError as err:
        raise RecordingError(f"{path}:{name}", f"missing dataset ({err})") from None
    cols = tuple(k for k in ("t_s", "x_m", "F_N", "I_A", "T_C") if k in g)
    return Recording(source=f"{path}:{name}", t=t, x=x, F=F, I=opt("I_A"), T=opt("T_C"),
                     metadata=meta, columns=cols)


def export_log(
    log: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    fmt: str = "csv",
    *,
    span: str = "cycles",
    overwrite: bool = False,
    include_incomplete: bool = False,
    notes: list[str] | None = None,
) -> list[ExportedTest]:
    """Export the complete tests of a campaign log (and, optionally, incomplete attempts).

    Returns what was written, one entry per test, with ``path`` set. Refuses (InputError naming
    the file) to replace an existing file unless ``overwrite``, and a log whose data fail
    their checksums (naming the tests). ``notes`` receives what the reader had to say (data read
    from the journal because the HDF5 file was stale or damaged).
    """
    if fmt not in FORMATS:
        raise InputError(f"--format: {fmt!r} is not one of {', '.join(FORMATS)}")
    log = Path(log)
    from rig.core.files import check_output

    out = check_output(out_dir, "--out", folder=True)
    with open_log(log) as reader:
        reader.check_intact()
        if reader.note and notes is not None:
            notes.append(reader.note)
        views = reader.tests()
        if include_incomplete:
            views = sorted([*views, *reader.attempts()], key=lambda v: v.seq)
        items = [recording_of(v, i + 1, span) for i, v in enumerate(views)]
    if not items:
        raise InputError(f"{log}: holds no complete test to export")
    ext = {"csv": ".csv", "mat": ".mat"}.get(fmt)
    if ext is not None:
        items = [_with_path(it, out / f"{it.run_index:03d}_{safe_name(it.test_id)}{ext}")
                 for it in items]
        targets = [it.path for it in items] + [out / "index.csv"]
    else:
        target = out / f"{log.stem}.recordings.h5"
        items = [_with_path(it, target) for it in items]
        targets = [target]
    if not overwrite:
        for p in targets:
            if p.exists():
                raise InputError(
                    f"{p}: already exists; refusing to overwrite (use --force to replace)"
                )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{out}: cannot create the folder ({err.strerror})") from err
    if fmt == "hdf5":
        _write_hdf5(items, targets[0], log)
        return items
    for it in items:
        if fmt == "csv":
            _write_csv(it, it.path, overwrite)
        else:
            _write_mat(it, it.path)
    _write_index(items, out / "index.csv")
    return items


def _with_path(item: ExportedTest, path: Path) -> ExportedTest:
    return ExportedTest(**{**item.__dict__, "path": path})

