"""The recording CSV format: the exchange format for real and simulated tests alike.

A recording is a text file (see ``docs/recording-format.md``)::

    # frequency_Hz = 2.0
    # current_A = 0.4
    t_s,x_mm,F_N,I_A
    0.0000,0.012,-3.1,0.401
    ...

Optional leading ``# key = value`` metadata lines, one header row of unit-suffixed column names,
then comma-separated numbers. Everything is converted to SI on load; unknown metadata keys and
extra columns are kept.
"""

from __future__ import annotations

import io
import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rig.core.errors import RecordingError
from rig.core.files import replace_atomically

Array = np.ndarray

# column base name -> {unit suffix: factor to SI}
UNITS: dict[str, dict[str, float]] = {
    "t": {"s": 1.0, "ms": 1e-3},
    "x": {"m": 1.0, "mm": 1e-3, "in": 0.0254},
    "F": {"N": 1.0, "kN": 1e3, "lbf": 4.4482216152605},
    "v": {"m_s": 1.0, "mm_s": 1e-3, "in_s": 0.0254},
    "I": {"A": 1.0, "mA": 1e-3},
    "T": {"C": 1.0},
}
REQUIRED = ("t", "x", "F")
_META = re.compile(r"^#\s*([A-Za-z_][\w.\-]*)\s*=\s*(.*?)\s*$")


@dataclass(frozen=True)
class Recording:
    """One test as recorded: SI channels plus metadata.

    ``v``, ``I`` and ``T`` are ``None`` when the file has no such column (or it is all ``nan``);
    ``extra`` holds every other column under its original name, unconverted.
    """

    source: str
    t: Array
    x: Array
    F: Array
    v: Array | None = None
    I: Array | None = None  # noqa: E741 - the paper's symbol for current
    T: Array | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    extra: Mapping[str, Array] = field(default_factory=dict)
    columns: tuple[str, ...] = ()

    @property
    def sample_rate_hz(self) -> float:
        """Median sample rate of the time column."""
        return float(1.0 / np.median(np.diff(self.t)))

    def meta_float(self, key: str) -> float | None:
        """A metadata value as a float, or None when absent or ``nan``."""
        val = self.metadata.get(key)
        if val is None:
            return None
        try:
            f = float(val)
        except (TypeError, ValueError):
            return None
        return None if math.isnan(f) else f


def _parse_value(text: str) -> Any:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def parse_column(name: str) -> tuple[str, float] | None:
    """Split ``x_mm`` into (``x``, factor to SI); None for a column that is not a known channel."""
    base, _, unit = name.partition("_")
    if base in UNITS and unit in UNITS[base]:
        return base, UNITS[base][unit]
    return None


def _check_known_unit(source: str, name: str) -> None:
    base, sep, unit = name.partition("_")
    if base in UNITS and sep and unit not in UNITS[base]:
        known = ", ".join(f"{base}_{u}" for u in UNITS[base])
        raise RecordingError(
            source, f"column '{name}' has unknown unit '{unit}' (expected {known})"
        )


def read_recording(path: str | os.PathLike[str], text: str | None = None) -> Recording:
    """Read one recording CSV; raises :class:`RecordingError` naming the file and the problem."""
    source = str(path)
    if text is None:
        try:
            raw = Path(path).read_bytes()
            if b"\0" in raw[:4096]:
                raise RecordingError(source, "is a binary file, not a recording CSV")
            text = raw.decode("utf-8")
        except FileNotFoundError:
            raise RecordingError(source, "no such file") from None
        except (OSError, UnicodeDecodeError) as err:
            raise RecordingError(source, f"cannot be read as text ({err})") from err
    text = text.removeprefix("\ufeff")  # a UTF-8 byte-order mark (spreadsheet exports)
    metadata: dict[str, Any] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines) and (lines[i].startswith("#") or not lines[i].strip()):
        m = _META.match(lines[i])
        if m:
            metadata[m.group(1)] = _parse_value(m.group(2))
        i += 1
    if i >= len(lines):
        raise RecordingError(source, "empty file" if not text.strip() else
                             "no header row (expected e.g. 't_s,x_mm,F_N')")
    if ";" in lines[i] and "," not in lines[i]:
        raise RecordingError(source, f"header {lines[i][:60]!r} is separated by ';'; a "
                             "recording CSV separates columns with ','")
    header = [h.strip() for h in lines[i].split(",")]
    if len(set(header)) != len(header):
        raise RecordingError(source, f"duplicate column names in header {header}")
    for h in header:
        _check_known_unit(source, h)
    found: dict[str, tuple[int, float]] = {}
    for j, h in enumerate(header):
        pc = parse_column(h)
        if pc is not None:
            if pc[0] in found:
                raise RecordingError(source, f"two columns for channel '{pc[0]}' ({h} and another)")
            found[pc[0]] = (j, pc[1])
    missing = [c for c in REQUIRED if c not in found]
    if missing:
        want = {"t": "t_s", "x": "x_m, x_mm or x_in", "F": "F_N, F_kN or F_lbf"}
        raise RecordingError(
            source,
            "missing column " + " and ".join(f"'{want[c]}'" for c in missing)
            + f" (header is {','.join(header)})",
        )
    body = "\n".join(ln for ln in lines[i + 1:] if ln.strip() and not ln.startswith("#"))
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=float)
    except ValueError as err:
        raise RecordingError(source, f"malformed numbers: {err}") from None
    if data.size == 0:
        raise RecordingError(source, "no data rows")
    if data.shape[1] != len(header):
        raise RecordingError(
            source, f"rows have {data.shape[1]} values but the header has {len(header)} columns"
        )

    def channel(base: str) -> Array | None:
        if base not in found:
            return None
        j, k = found[base]
        col = data[:, j] * k
        return None if np.all(np.isnan(col)) else col

    t, x, F = (channel(c) for c in REQUIRED)
    for base, arr in zip(REQUIRED, (t, x, F), strict=True):
        if arr is None or np.any(~np.isfinite(arr)):
            bad = np.flatnonzero(~np.isfinite(data[:, found[base][0]]))
            raise RecordingError(
                source,
                f"column '{header[found[base][0]]}' has non-finite values "
                f"(first at data row {int(bad[0]) + 1}); required channels must be complete",
            )
    assert t is not None and x is not None and F is not None
    if len(t) < 4:
        raise RecordingError(source, f"{len(t)} data rows; a recording needs at least 4")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise RecordingError(source, f"time column '{header[found['t'][0]]}' must be strictly "
                             f"increasing (data rows {k + 1} and {k + 2})")
    for base, arr in (("t", t), ("x", x), ("F", F), ("v", channel("v")), ("I", channel("I")),
                      ("T", channel("T"))):
        if arr is not None:
            _check_physical(source, header[found[base][0]], base, arr)
    if float(np.min(steps)) < MIN_SAMPLE_INTERVAL_S:
        raise RecordingError(source, f"column '{header[found['t'][0]]}': samples "
                             f"{float(np.min(steps)):.3g} s apart, closer than the "
                             f"{MIN_SAMPLE_INTERVAL_S:g} s (10 MHz) any damper DAQ records")
    extra = {h: data[:, j] for j, h in enumerate(header) if parse_column(h) is None}
    return Recording(
        source=source, t=t, x=x, F=F, v=channel("v"), I=channel("I"), T=channel("T"),
        metadata=metadata, extra=extra, columns=tuple(header),
    )


#: What a damper test can physically record, in SI (per channel base name): a value beyond
#: these is a unit or scaling mistake (x in micrometres read as mm, a factor 1e300), refused
#: with the file and column rather than fitted into pages of warnings.
PHYSICAL_RANGE: dict[str, tuple[float, float, str]] = {
    "t": (-1e9, 1e9, "|t| <= 1e9 s"),
    "x": (-10.0, 10.0, "|x| <= 10 m"),
    "F": (-1e7, 1e7, "|F| <= 10 MN"),
    "v": (-1e3, 1e3, "|v| <= 1000 m/s"),
    "I": (-1e3, 1e3, "|I| <= 1000 A"),
    "T": (-273.15, 2000.0, "-273.15 <= T <= 2000 °C"),
}
MIN_SAMPLE_INTERVAL_S = 1e-7


def _check_physical(source: str, column: str, base: str, arr: Array) -> None:
    lo, hi, text = PHYSICAL_RANGE[base]
    finite = np.isfinite(arr)
    bad = np.flatnonzero(finite & ((arr < lo) | (arr > hi)))
    if len(bad):
        k = int(bad[0])
        raise RecordingError(source, f"column '{column}': value {float(arr[k]):.4g} (SI) at data "
                             f"row {k + 1} is outside the physical range {text}; check the "
                             "column's unit and scale")


def _is_recording(path: Path) -> bool:
    try:
        with path.open(encoding="utf-8-sig") as fh:
            for line in fh:
                if line.startswith("#") or not line.strip():
                    continue
                cols = [c.strip() for c in line.split(",")]
                return any(c.startswith("t_") for c in cols) and any(
                    parse_column(c) is not None and c.startswith(("x_", "F_")) for c in cols
                )
    except (OSError, UnicodeDecodeError):
        return False
    return False


def recording_paths(paths: Iterable[str | os.PathLike[str]],
                    skipped: list[dict[str, str]] | None = None) -> list[Path]:
    """Expand files and folders into recording files.

    A folder contributes every ``*.csv`` whose header names a time and a displacement or force
    column (so an ``index.csv`` beside the recordings is passed over), in ``run_index`` order when
    every file has one, else in file-name order. The other ``*.csv`` files of a folder are
    listed in ``skipped``, except ``index.csv`` (the exporter's table of contents).
    """
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files = []
            for f in sorted(p.glob("*.csv")):
                if _is_recording(f):
                    files.append(f)
                elif skipped is not None and f.name != "index.csv":
                    skipped.append({"source": str(f), "reason": _why_not(f)})
            if not files:
                raise RecordingError(str(p), "folder holds no recording CSV files")
            idx = [_run_index(f) for f in files]
            if all(i is not None for i in idx):
                order = sorted(range(len(files)), key=lambda k: float(idx[k] or 0.0))
                files = [files[k] for k in order]
            out.extend(files)
        elif p.exists():
            out.append(p)
        else:
            raise RecordingError(str(p), "no such file or folder")
    return out


def _why_not(path: Path) -> str:
    """Why a CSV of a folder is not taken as a recording (for the skipped list)."""
    try:
        read_recording(path)
    except RecordingError as err:
        return err.problem
    return "its header names no time and displacement or force column"


def _run_index(path: Path) -> float | None:
    with path.open(encoding="utf-8-sig") as fh:
        for line in fh:
            if not line.startswith("#"):
                return None
            m = _META.match(line)
            if m and m.group(1) == "run_index":
                try:
                    return float(m.group(2))
                except ValueError:
                    return None
    return None


def read_recordings(paths: Iterable[str | os.PathLike[str]]) -> list[Recording]:
    """Read every recording named by files and folders (see :func:`recording_paths`)."""
    return [read_recording(p) for p in recording_paths(paths)]


def _fmt_meta(v: Any) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v).replace("\r", " ").replace("\n", " ")


def format_recording(
    t: Array,
    channels: Mapping[str, Array],
    metadata: Mapping[str, Any] | None = None,
    precision: int = 9,
) -> str:
    """Render a recording as text. ``channels`` maps unit-suffixed column names to arrays."""
    lines = [f"# {k} = {_fmt_meta(v)}" for k, v in (metadata or {}).items()]
    names = ["t_s", *channels]
    lines.append(",".join(names))
    cols = [np.asarray(t, dtype=float), *(np.asarray(c, dtype=float) for c in channels.values())]
    table = np.column_stack(cols)
    buf = io.StringIO()
    np.savetxt(buf, table, delimiter=",", fmt=f"%.{precision}g")
    return "\n".join(lines) + "\n" + buf.getvalue()


def write_recording(
    path: str | os.PathLike[str],
    t: Array,
    channels: Mapping[str, Array],
    metadata: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a recording CSV atomically (temporary file, then rename); never half-written.

    An existing file is never replaced unless ``overwrite`` is true.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise RecordingError(str(path), "already exists (refusing to overwrite)")
    text = format_recording(t, channels, metadata)
    return replace_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
