"""The characterisation report: the paper's figures and tables from a campaign or recordings.

:func:`build_report` turns an identification set (a campaign log written by ``rig run``, a folder
of recording CSVs, or one recording) and optionally a validation set into a folder with PNG
figures, ``report.md``, ``report.html`` (the same content, linking the PNGs) and ``report.json``
(the numbers and the list of files). What it draws, after Snyder, Kamath and Wereley (2001):

========================  ==========================================================================
paper                     here
========================  ==========================================================================
Fig. 2                    measured F-x and F-v cycles for chosen currents at one frequency
Fig. 3, Fig. 4            Ceq, K' and K'' against current, one line per tested frequency
Figs. 8, 9                fitted hysteretic biviscous and NVEP parameters against current
Figs. 10-13               model reconstructions against the measured cycles for chosen tests
Figs. 14, 15              damping and force error per model, zero field and field apart, +- 1 sd
Figs. 16-19               validation: parameters interpolated over current x frequency, predicted
                          cycles against measured, prediction errors
Table 3                   the time per fit of every model, measured on this machine
-                         the campaign record of a log: configs, events, trips, lost frames,
                          temperatures
========================  ==========================================================================

The numbers are those of ``rig fit`` on the same data: the same pipeline
(:func:`rig.analysis.pipeline.analyse_recording`), the same parameter maps and predictions
(:mod:`rig.analysis.maps`). A figure that cannot be drawn (no validation set, currents unknown,
a single frequency, ...) is listed under "Not drawn" with the reason instead of being dropped.

Figures are drawn with matplotlib's object API on the Agg canvas (no pyplot, no display).
"""

from __future__ import annotations

import html
import json
import math
import os
import platform
import re
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from rig.analysis.fitting import FitData, FitResult, fit_model
from rig.analysis.maps import ParameterMap, Prediction, predict_test
from rig.analysis.models import MODELS, Motion
from rig.analysis.pipeline import (
    ALL_MODELS,
    TestAnalysis,
    analyse_recording,
    fit_test,
    middle_cycle,
    prepare_test,
)
from rig.core.errors import AnalysisError, InputError, RecordingError
from rig.core.records import EventRecord
from rig.live import FAULT_KINDS, TRIP_KINDS  # the event kinds the live view marks as trips
from rig.log import ConfigSnapshot, TestView, open_log
from rig.recording import Recording

Array = np.ndarray

# ----------------------------------------------------------------------------- constants

#: Sections of every report, in order (each is a level-2 heading of report.md).
SECTIONS = (
    "Summary",
    "Measured hysteresis cycles (Fig. 2)",
    "Equivalent viscous damping (Fig. 3)",
    "Complex stiffness (Fig. 4)",
    "Identified parameters (Figs. 8, 9)",
    "Model reconstructions (Figs. 10-13)",
    "Identification errors (Figs. 14, 15)",
    "Fitting cost (Table 3)",
    "Validation (Figs. 16-19)",
    "Campaign record",
    "Not drawn",
)

MODEL_FIGURE = {"bingham": "10", "biviscous": "11", "hysteretic_biviscous": "12", "nvep": "13",
                "bouc_wen": "13b"}
# A damping error below this (a fraction: 0.01 %) for every test and model is numerical noise
# of the energy balance, not a result: its bar chart (Figs. 14, 18) is not drawn.
NOISE_DAMPING_ERROR = 1e-4
SHORT = {"bingham": "Bingham", "biviscous": "biviscous", "hysteretic_biviscous": "hyst. biviscous",
         "nvep": "NVEP", "bouc_wen": "Bouc-Wen"}
MODEL_COLOR = {"bingham": "tab:blue", "biviscous": "tab:orange",
               "hysteretic_biviscous": "tab:green", "nvep": "tab:red", "bouc_wen": "tab:purple"}
PAPER_FREQUENCY_HZ = 2.0  # the paper's Figs. 2, 10-13 and Table 3 are at 2.00 Hz
ZERO_FIELD_A = 0.01  # |I| below this is the zero-field (Newtonian) case
CURRENT_TOL_A = 0.025  # a requested current matches a test within this

# display scale and unit of each SI parameter unit in the figures
_DISPLAY: dict[str, tuple[float, str]] = {
    "N s/m": (1e-3, "kN s/m"), "N/m": (1e-3, "kN/m"), "m/s": (1e3, "mm/s"), "N": (1.0, "N"),
    "1/m^2": (1e-6, "1/mm²"), "m": (1e3, "mm"), "1": (1.0, "-"),
}
_PARAM_NAME: dict[str, str] = {
    "Fy": "yield force $F_y$", "Cpo": "postyield damping $C_{po}$",
    "Cpr": "preyield damping $C_{pr}$", "v0": "zero-force velocity $v_0$",
    "Kve": "preyield stiffness $K_{ve}$", "Cve": "preyield damping $C_{ve}$",
    "Cvi": "postyield damping $C_{vi}$", "Fc": "yield force $F_c$",
    "vy": "yield velocity $v_y$", "eps_y": r"yield smoothing $\epsilon_y$",
    "eps_c": r"Coulomb smoothing $\epsilon_c$",
}


# ----------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class LoggedTest:
    """One test of a campaign log as the campaign record shows it."""

    test_id: str
    status: str
    attempt: int
    current_a: float
    frequency_hz: float
    amplitude_m: float
    n_samples: int
    n_cycles: int
    n_fits: int
    lost_frames: int
    crc_errors: int
    temperature_c: tuple[float, float, float] | None  # mean, min, max over the raw samples
    n_events: int
    online_ceq: float | None = None  # mean Ceq of the on-line per-cycle fits in the log


@dataclass(frozen=True)
class CampaignRecord:
    """What a campaign log says about how the campaign went."""

    path: str
    config: ConfigSnapshot
    tests: tuple[LoggedTest, ...]  # complete tests, in run order
    incomplete: tuple[LoggedTest, ...]  # cut short (in /tests) and discarded attempts
    events: tuple[EventRecord, ...]  # campaign and test events, by wall time


@dataclass(frozen=True)
class DataSet:
    """Recordings to analyse, from a log or from files."""

    path: str
    kind: str  # "log" or "recordings"
    recordings: tuple[Recording, ...]
    unreadable: tuple[tuple[str, str], ...]  # (source, reason) of files that could not be read
    record: CampaignRecord | None = None


def is_log(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a campaign log (an HDF5 file) rather than recordings."""
    import h5py

    from rig.export import HDF5_FORMAT

    p = Path(path)
    if not p.is_file():
        return False
    if not h5py.is_hdf5(p):
        # a file named like a log (*.h5) is read as one, so an empty or broken log says so
        return p.suffix.lower() in (".h5", ".hdf5")
    try:
        with h5py.File(p, "r") as f:
            return bool(f.attrs.get("format") != HDF5_FORMAT)  # an export is recordings
    except OSError:
        return True  # damaged: let the log reader say what is wrong


def _finite_or_none(a: Array | None) -> Array | None:
    if a is None or not np.any(np.isfinite(a)):
        return None
    return a


def _logged(view: TestView) -> LoggedTest:
    raw = view.raw()
    temp = None
    if raw.T_C is not None and np.any(np.isfinite(raw.T_C)):
        temp = (float(np.nanmean(raw.T_C)), float(np.nanmin(raw.T_C)), float(np.nanmax(raw.T_C)))
    blocks = view.blocks()
    sp = view.setpoint
    fits = view.fits()
    ceqs = [f.Ceq_Ns_m for f in fits if math.isfinite(f.Ceq_Ns_m)]
    return LoggedTest(
        test_id=view.test_id, status=view.status, attempt=view.attempt, current_a=sp.current_a,
        frequency_hz=sp.frequency_hz, amplitude_m=sp.amplitude_m, n_samples=len(raw),
        n_cycles=len(view.cycles()), n_fits=len(fits),
        lost_frames=int(np.sum(blocks.lost_frames)), crc_errors=int(np.sum(blocks.crc_errors)),
        temperature_c=temp, n_events=len(view.events()),
        online_ceq=statistics.fmean(ceqs) if ceqs else None,
    )


def load_log(path: str | os.PathLike[str]) -> DataSet:
    """The complete tests of a campaign log as recordings, plus the campaign record."""
    from rig.export import recording_of

    recs: list[Recording] = []
    with open_log(path) as reader:
        reader.check_intact()
        views = reader.tests(include_incomplete=True)
        complete = [v for v in views if v.complete]
        for k, v in enumerate(complete):
            ex = recording_of(v, k + 1)
            ch = ex.channels
            recs.append(Recording(
                source=f"{path}:{v.test_id}", t=ex.t, x=ch["x_m"], F=ch["F_N"],
                I=_finite_or_none(ch.get("I_A")), T=_finite_or_none(ch.get("T_C")),
                metadata=dict(ex.metadata), columns=("t_s", *ch),
            ))
        events = list(reader.events())
        for v in [*views, *reader.attempts()]:
            events.extend(v.events())
        record = CampaignRecord(
            path=str(path), config=reader.config,
            tests=tuple(_logged(v) for v in complete),
            incomplete=tuple(_logged(v) for v in [*(v for v in views if not v.complete),
                                                   *reader.attempts()]),
            events=tuple(sorted(events, key=lambda e: e.t_wall)),
        )
    if not recs:
        raise InputError(f"{path}: the campaign log holds no complete test")
    return DataSet(str(path), "log", tuple(recs), (), record)


def load_data(path: str | os.PathLike[str]) -> DataSet:
    """Load a campaign log, a folder of recordings or one recording file.

    Files of a folder that cannot be read are listed in ``unreadable``; a file named on its own
    that cannot be read is an error.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{path}: no such file or folder")
    if is_log(p):
        return load_log(p)
    from rig.inputs import read_inputs

    inputs = read_inputs([p])
    bad = tuple((s["source"], s["reason"]) for s in inputs.skipped)
    return DataSet(str(path), "recordings", tuple(inputs.recordings), bad)


def analyse_data(
    data: DataSet, models: Sequence[str], offset: bool = True, fit: bool = True,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[TestAnalysis], list[tuple[str, str]]]:
    """Analyse (and fit, unless ``fit`` is false) every recording as ``rig fit`` does.

    Returns the tests and the (source, reason) of every recording that is not a sinusoidal test.
    A single file named on its own that is not one is an error.
    """
    tests: list[TestAnalysis] = []
    skipped = list(data.unreadable)
    single = (data.kind == "recordings" and not Path(data.path).is_dir()
              and len(data.recordings) == 1)
    for k, rec in enumerate(data.recordings):
        if progress is not None:
            progress(f"{'fitting' if fit else 'preparing'} {k + 1}/{len(data.recordings)}: "
                     f"{Path(rec.source).name}")
        try:
            tests.append(analyse_recording(rec, models, offset) if fit else prepare_test(rec))
        except RecordingError as err:
            if single:
                raise
            skipped.append((rec.source, err.problem))
    return tests, skipped


def _fit_one(task: tuple[int, TestAnalysis, tuple[str, ...], bool]) -> TestAnalysis:
    _, t, models, offset = task
    return fit_test(t, models, offset)


def fit_tests(
    prepared: Sequence[TestAnalysis], models: Sequence[str], offset: bool = True,
    workers: int | None = None, progress: Callable[[str], None] | None = None,
) -> list[TestAnalysis]:
    """Fit prepared tests on the executor of ``rig fit`` (:mod:`rig.executor`), in their order.

    ``workers`` as ``rig fit --workers`` (default: the cores, a pool from 8 tests on); the
    results are the serial ones whatever the number of workers.
    """
    from rig.executor import make_executor

    say = progress or (lambda _msg: None)
    done: dict[int, TestAnalysis] = {}
    tasks = ((k, t, tuple(models), offset) for k, t in enumerate(prepared))
    with make_executor(workers, tests=len(prepared)) as ex:
        for task, res, err in ex.run(_fit_one, tasks):
            if err is not None or res is None:
                raise err or RuntimeError("no result")
            done[task[0]] = res
            say(f"fitted {len(done)}/{len(prepared)}: {test_name(res)}")
    return [done[k] for k in range(len(prepared))]


# ----------------------------------------------------------------------------- grouping


def test_name(t: TestAnalysis) -> str:
    """Short name of a test: its file name, or its name within a log (``LOG:test_id``)."""
    p = Path(t.source)
    if p.is_file() or ":" not in t.source:
        return p.name
    return t.source.rsplit(":", 1)[-1]


def condition_current(t: TestAnalysis) -> float | None:
    """The applied current of a test's condition: the setpoint/nominal value, else the measured."""
    val = t.metadata.get("current_A")
    try:
        f = float(val) if val is not None else math.nan
    except (TypeError, ValueError):
        f = math.nan
    return f if math.isfinite(f) else t.current_a


def condition_frequency(t: TestAnalysis) -> float:
    """The frequency of a test's condition: the nominal value when known, else the measured."""
    return t.frequency_nominal_hz if t.frequency_nominal_hz is not None else t.frequency_hz


def condition_amplitude(t: TestAnalysis) -> float:
    """The displacement amplitude of a test's condition [m]: nominal when known, else measured."""
    return t.amplitude_nominal_m if t.amplitude_nominal_m is not None else t.amplitude_m


def is_zero_field(t: TestAnalysis) -> bool:
    """Zero applied current (the paper's Newtonian case); False when the current is unknown."""
    c = condition_current(t)
    return c is not None and abs(c) < ZERO_FIELD_A


def _clusters(values: Sequence[float], rtol: float) -> list[list[int]]:
    """Indices of ``values`` grouped where sorted neighbours lie within ``rtol`` of each other."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    groups: list[list[int]] = []
    for i in order:
        if groups and abs(values[i] - values[groups[-1][0]]) <= rtol * abs(values[groups[-1][0]]):
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups


def frequency_groups(tests: Sequence[TestAnalysis]) -> list[tuple[float, list[TestAnalysis]]]:
    """Tests grouped by condition frequency (within 1 %), lowest first."""
    fs = [condition_frequency(t) for t in tests]
    out = []
    for g in _clusters(fs, 0.01):
        out.append((float(statistics.median(fs[i] for i in g)), [tests[i] for i in g]))
    return out


def fmt_hz(f: float) -> str:
    """A frequency as the campaign files write it: 2.00, 1.125, 0.10."""
    s = f"{f:.4f}".rstrip("0")
    whole, _, frac = s.partition(".")
    return f"{whole}.{frac.ljust(2, '0')}"


def fmt_a(c: float | None) -> str:
    """A current for labels: 0.20 A (unknown: '?')."""
    return "?" if c is None else f"{c:.2f}"


def _variant(t: TestAnalysis) -> str:
    kind = str(t.metadata.get("kind", "")).strip()
    return kind.split()[0] if kind else ""


@dataclass(frozen=True)
class Series:
    """Tests of one frequency (and amplitude, and recording kind) with known currents."""

    label: str
    frequency_hz: float
    tests: tuple[TestAnalysis, ...]  # by current
    copy: int = 0  # 0 for the first recording of a condition, 1, 2.. for further copies

    @property
    def linestyle(self) -> str:
        """Solid for the first copy of a condition, then dashed, dotted, dash-dotted."""
        return ("-", "--", ":", "-.")[self.copy % 4]


def current_series(tests: Sequence[TestAnalysis]) -> list[Series]:
    """Tests with a known current as series against current, one per tested condition.

    A series is one frequency; when the amplitudes differ it is one frequency and amplitude; when
    a series would hold two tests at the same current (the same condition recorded twice, e.g. a
    raw and a filtered copy), the copies become separate series, named by their recording ``kind``
    or numbered.
    """
    known = [t for t in tests if condition_current(t) is not None]
    if not known:
        return []
    amps = [condition_amplitude(t) for t in known]
    several_amps = len(_clusters(amps, 0.05)) > 1
    out: list[Series] = []
    for f, group in frequency_groups(known):
        gamps = [condition_amplitude(t) for t in group]
        for ag in _clusters(gamps, 0.05):
            sub = [group[i] for i in ag]
            label = f"{fmt_hz(f)} Hz"
            if several_amps:
                label += f", {1e3 * statistics.median(gamps[i] for i in ag):.3g} mm"
            parts = _split_duplicates(sub)
            for k, (name, part) in enumerate(parts):
                lab = label + (f" ({name})" if name else "")
                part.sort(key=lambda t: condition_current(t) or 0.0)
                out.append(Series(lab, f, tuple(part), k))
    return out


def _split_duplicates(tests: list[TestAnalysis]) -> list[tuple[str, list[TestAnalysis]]]:
    def key(t: TestAnalysis) -> str:
        return f"{condition_current(t):.3f}"

    keys = [key(t) for t in tests]
    if len(set(keys)) == len(keys):
        return [("", list(tests))]
    variants = sorted({_variant(t) for t in tests})
    by_var = {v: [t for t in tests if _variant(t) == v] for v in variants}
    if len(variants) > 1 and all(len({key(t) for t in g}) == len(g) for g in by_var.values()):
        return [(v, g) for v, g in by_var.items()]
    out: list[tuple[str, list[TestAnalysis]]] = []
    for t in tests:
        for _, part in out:
            if key(t) not in {key(u) for u in part}:
                part.append(t)
                break
        else:
            out.append((f"#{len(out) + 1}", [t]))
    if out:
        out[0] = ("", out[0][1])
    return out


def _spread(values: Sequence[float], n: int) -> list[float]:
    """Spread ``n`` values evenly over a sorted list (all of them when there are at most n)."""
    if len(values) <= n:
        return list(values)
    idx = sorted({round(float(i)) for i in np.linspace(0, len(values) - 1, n)})
    return [values[i] for i in idx]


@dataclass(frozen=True)
class Choice:
    """Tests chosen for a cycle figure, with what could not be matched."""

    frequency_hz: float
    tests: tuple[TestAnalysis, ...]
    notes: tuple[str, ...]


def choose_tests(
    tests: Sequence[TestAnalysis], frequency_hz: float, currents: Sequence[float] | None,
    default: Callable[[list[float]], list[float]], n_unknown: int = 3,
) -> Choice:
    """Tests at the frequency group nearest ``frequency_hz`` and the requested currents.

    Without requested currents ``default`` picks from the sorted distinct tested currents. When no
    test of the group has a known current, up to ``n_unknown`` tests are taken in order.
    """
    groups = frequency_groups(tests)
    f, group = min(groups, key=lambda g: abs(math.log(g[0] / frequency_hz)))
    notes: list[str] = []
    known = [t for t in group if condition_current(t) is not None]
    if not known:
        return Choice(f, tuple(group[:n_unknown]), ("currents unknown: tests shown by name",))
    by_current: dict[float, TestAnalysis] = {}
    for t in known:
        c = condition_current(t)
        assert c is not None
        if not any(abs(c - k) < 1e-6 for k in by_current):
            by_current[c] = t
    tested = sorted(by_current)
    if currents is None:
        wanted = default(tested)
        return Choice(f, tuple(by_current[c] for c in wanted), tuple(notes))
    chosen: list[TestAnalysis] = []
    for c in currents:
        near = min(tested, key=lambda k: abs(k - c))
        if abs(near - c) <= CURRENT_TOL_A:
            if by_current[near] not in chosen:
                chosen.append(by_current[near])
        else:
            notes.append(f"{c:g} A: not tested at {fmt_hz(f)} Hz (tested: "
                         f"{', '.join(f'{k:.2f}' for k in tested)} A)")
    return Choice(f, tuple(chosen), tuple(notes))


def default_all(tested: list[float]) -> list[float]:
    """Fig. 2: every tested current, at most six spread over the range."""
    return _spread(tested, 6)


def default_low_high(tested: list[float]) -> list[float]:
    """Figs. 10-13: the lowest non-zero and the highest current (the paper's 0.2 and 1.0 A)."""
    nz = [c for c in tested if abs(c) >= ZERO_FIELD_A]
    return sorted({nz[0], nz[-1]}) if nz else tested[:1]


def default_three(tested: list[float]) -> list[float]:
    """Table 3 and Figs. 16-17: three currents, low, middle and high, non-zero when possible."""
    nz = [c for c in tested if abs(c) >= ZERO_FIELD_A]
    if len(nz) >= 4:  # the paper: 0.3, 0.5, 0.9 of 0.1-0.9 A; 0.2, 0.6, 1.0 of 0.2-1.0 A
        idx = sorted({round(float(i)) for i in np.linspace(1, len(nz) - 1, 3)})
        if nz[0] >= 0.15 and len(nz) == 5:
            idx = [0, 2, 4]
        return [nz[i] for i in idx]
    return nz if len(nz) == 3 else _spread(tested, 3)


# ----------------------------------------------------------------------------- the document


@dataclass
class Block:
    """One element of the report: heading, paragraph, table, figure, preformatted or missing."""

    kind: str
    text: str = ""
    level: int = 2
    header: tuple[str, ...] = ()
    rows: tuple[tuple[str, ...], ...] = ()
    image: str = ""


@dataclass(frozen=True)
class NotDrawn:
    """A figure or table that the data do not allow, and why."""

    section: str
    what: str
    reason: str


class Document:
    """The report as blocks, rendered to Markdown and to HTML from the same content."""

    def __init__(self, title: str) -> None:
        self.title = title
        self.blocks: list[Block] = []
        self.not_drawn: list[NotDrawn] = []
        self.figures: list[tuple[str, str]] = []  # (file, caption)
        self._section = ""

    def section(self, title: str) -> None:
        """Start one of :data:`SECTIONS`."""
        self._section = title
        self.blocks.append(Block("heading", title, 2))

    def heading(self, text: str, level: int = 3) -> None:
        """A sub-heading."""
        self.blocks.append(Block("heading", text, level))

    def para(self, text: str) -> None:
        """A paragraph (``code`` and **bold** are the only inline markup)."""
        self.blocks.append(Block("para", text))

    def table(
        self, header: Sequence[str], rows: Sequence[Sequence[str]], caption: str = ""
    ) -> None:
        """A table of already formatted cells."""
        if caption:
            self.blocks.append(Block("para", f"**{caption}**"))
        self.blocks.append(Block("table", header=tuple(header),
                                 rows=tuple(tuple(r) for r in rows)))

    def figure(self, image: str, caption: str) -> None:
        """A figure file in the report folder."""
        self.figures.append((image, caption))
        self.blocks.append(Block("figure", caption, image=image))

    def pre(self, text: str) -> None:
        """Preformatted text (configuration files)."""
        self.blocks.append(Block("pre", text))

    def missing(self, what: str, reason: str) -> None:
        """A figure or table that is not drawn, with the reason, here and under "Not drawn"."""
        self.not_drawn.append(NotDrawn(self._section, what, reason))
        self.blocks.append(Block("missing", f"{what}: {reason}"))

    # -- rendering

    def markdown(self) -> str:
        """The report as Markdown."""
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if b.kind == "heading":
                out += ["#" * b.level + " " + b.text, ""]
            elif b.kind == "para":
                out += [b.text, ""]
            elif b.kind == "missing":
                out += [f"> **Not drawn:** {b.text}", ""]
            elif b.kind == "figure":
                out += [f"![{_md_cell(b.text)}]({b.image})", "", f"*{b.text}*", ""]
            elif b.kind == "pre":
                out += ["```", b.text.rstrip("\n"), "```", ""]
            elif b.kind == "table":
                out.append("| " + " | ".join(_md_cell(h) for h in b.header) + " |")
                out.append("|" + "---|" * len(b.header))
                out += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b.rows]
                out.append("")
        return "\n".join(out).rstrip("\n") + "\n"

    def html(self) -> str:
        """The report as a self-contained HTML page (the figures are linked PNGs beside it)."""
        body: list[str] = [f"<h1>{html.escape(self.title)}</h1>"]
        for b in self.blocks:
            if b.kind == "heading":
                anchor = re.sub(r"[^a-z0-9]+", "-", b.text.lower()).strip("-")
                body.append(f'<h{b.level} id="{anchor}">{html.escape(b.text)}</h{b.level}>')
            elif b.kind == "para":
                body.append(f"<p>{_inline_html(b.text)}</p>")
            elif b.kind == "missing":
                body.append(f'<p class="missing"><strong>Not drawn:</strong> '
                            f"{_inline_html(b.text)}</p>")
            elif b.kind == "figure":
                body.append(f'<figure><img src="{html.escape(b.image)}" alt="'
                            f'{html.escape(b.text)}"><figcaption>{_inline_html(b.text)}'
                            "</figcaption></figure>")
            elif b.kind == "pre":
                body.append(f"<pre>{html.escape(b.text)}</pre>")
            elif b.kind == "table":
                head = "".join(f"<th>{html.escape(h)}</th>" for h in b.header)
                rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r)
                               + "</tr>" for r in b.rows)
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        return (
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n"
        )


_CSS = (
    "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.85em}"
    "th,td{border:1px solid #bbb;padding:2px 6px;text-align:right}"
    "th{background:#eee}td:first-child{text-align:left}"
    "figure{margin:1em 0}img{max-width:100%}figcaption{font-style:italic;color:#444}"
    "pre{background:#f4f4f4;padding:0.6em;overflow-x:auto;font-size:0.85em}"
    ".missing{background:#fff3cd;border-left:4px solid #e0a800;padding:0.4em 0.8em}"
)


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _inline_html(text: str) -> str:
    s = html.escape(text)
    s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", s)


# ----------------------------------------------------------------------------- formatting


def num(x: float | None, sig: int = 6) -> str:
    """A number to ``sig`` significant digits; '-' for None or nan."""
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.{sig}g}"


def setpoint_decimals(values: Sequence[Any], lo: int = 2, hi: int = 4) -> int:
    """Decimals that write every nominal setpoint in ``values`` exactly (``lo``..``hi``).

    ``[0.0, 0.2, 1.0]`` gives 2 (``lo``), ``[1.0, 1.25, 1.125]`` gives 3; values that are not
    finite numbers are passed over, and none at all gives ``hi``.
    """
    vals = [float(v) for v in values
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]
    if not vals:
        return hi
    for dec in range(lo, hi + 1):
        if all(abs(v - round(v, dec)) <= 1e-9 * max(1.0, abs(v)) for v in vals):
            return dec
    return hi


def fixed(x: float | None, decimals: int) -> str:
    """A measured value rounded to a setpoint's resolution; '-' for None or nan.

    ``0.999999`` Hz -> ``1.00``, ``3.67e-06`` A -> ``0.00`` (never ``-0.00``).
    """
    if x is None or not math.isfinite(x):
        return "-"
    v = round(float(x), decimals)
    return f"{(v if v != 0 else 0.0):.{decimals}f}"


def pct(x: float | None, sig: int = 4) -> str:
    """A fraction as a percentage to ``sig`` significant digits (no % sign); '-' for None/nan."""
    if x is None or not math.isfinite(x):
        return "-"
    return f"{100.0 * x:.{sig}g}"


def ms(seconds: float) -> str:
    """A time in milliseconds, three significant digits, never in exponent form."""
    x = 1e3 * seconds
    if not math.isfinite(x):
        return "-"
    if x >= 100:
        return f"{x:.0f}"
    return f"{x:.3g}" if x >= 0.001 else f"{x:.4f}"


def mean_sd(vals: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single value) of the finite values."""
    v = [x for x in vals if math.isfinite(x)]
    if not v:
        return math.nan, math.nan
    return statistics.fmean(v), (statistics.stdev(v) if len(v) > 1 else 0.0)


# ----------------------------------------------------------------------------- figures


def _force_scale(*arrays: Array) -> tuple[float, str]:
    peak = max((float(np.max(np.abs(a))) for a in arrays if len(a)), default=0.0)
    return (1e-3, "kN") if peak >= 2000.0 else (1.0, "N")


def _colors(n: int, cmap: str = "viridis", hi: float = 0.9) -> list[Any]:
    cm = colormaps[cmap]
    return [cm(x) for x in (np.linspace(0.0, hi, n) if n > 1 else [0.0])]


def _plot_loops(axd: Any, axv: Any, lab: str, m: Motion, F: Array, Fhat: Array, col: Any,
                fs: float, kind: str) -> None:
    """Measured (markers) and model (line) cycles, force against displacement and velocity."""
    x, v, Fm = _closed(m, F)
    _, _, Fh = _closed(m, Fhat)
    step = max(1, len(x) // 90)
    for ax, u in ((axd, 1e3 * x), (axv, v)):
        ax.plot(u[::step], fs * Fm[::step], "o", ms=3.2, mfc="none", color=col, alpha=0.8,
                label=f"{lab} measured")
        ax.plot(u, fs * Fh, "-", lw=1.8, color=col, label=f"{lab} {kind}")


def _label_loop_axes(axd: Any, axv: Any, fu: str) -> None:
    """Axis labels, titles and legend of a force-displacement / force-velocity pair."""
    axd.set_xlabel("displacement x [mm]", fontsize=11)
    axv.set_xlabel("velocity v [m/s]", fontsize=11)
    for ax, title in ((axd, "a) force vs displacement"), (axv, "b) force vs velocity")):
        ax.set_ylabel(f"force F [{fu}]", fontsize=11)
        ax.set_title(title, fontsize=11, loc="left")
        _style(ax)
    axv.legend(fontsize=9, loc="best")


def _closed(m: Motion, F: Array) -> tuple[Array, Array, Array]:
    """The x [m], v [m/s] and F of one cycle with the loop closed (first sample repeated)."""
    return (np.append(m.x, m.x[0]), np.append(m.v, m.v[0]), np.append(F, F[0]))


def _new_figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), dpi=100, layout="constrained")
    return fig


def _style(ax: Axes) -> None:
    ax.grid(True, alpha=0.3)
    ax.tick_params(labelsize=10)
    if ax.get_yscale() == "linear":
        ax.ticklabel_format(axis="y", useOffset=False)


class Writer:
    """Saves figures into the report folder and remembers which files it wrote."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.files: list[str] = []

    def save(self, fig: Figure, name: str) -> str:
        """Write ``fig`` as ``name`` (PNG) atomically; returns the file name."""
        path = self.out / name
        tmp = path.with_name(path.stem + ".tmp.png")
        try:
            fig.savefig(tmp, format="png")
            os.replace(tmp, path)
        except OSError as err:
            tmp.unlink(missing_ok=True)
            raise InputError(f"{path}: cannot be written ({err.strerror or err})") from None
        self.files.append(name)
        return name

    def text(self, name: str, text: str) -> None:
        """Write a text file atomically."""
        path = self.out / name
        tmp = path.with_name(path.name + ".tmp")
        try:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, path)
        except OSError as err:
            tmp.unlink(missing_ok=True)
            raise InputError(f"{path}: cannot be written ({err.strerror or err})") from None
        self.files.append(name)


def _fig_title(number: str, text: str) -> str:
    """A figure's title, capitalised: ``Fig. N: Text`` (numbered as its caption) or ``Text``."""
    text = text[:1].upper() + text[1:]
    return f"Fig. {number}: {text}" if number else text


def _label(t: TestAnalysis) -> str:
    c = condition_current(t)
    return f"{c:.2f} A" if c is not None else test_name(t)


def figure_cycles(choice: Choice, number: str = "") -> Figure:
    """Fig. 2: measured force vs displacement and force vs velocity, one cycle per test."""
    fig = _new_figure(11, 4.6)
    axd, axv = fig.subplots(1, 2)
    cycles = [middle_cycle(t) for t in choice.tests]
    fs, fu = _force_scale(*(F for _, F in cycles))
    known = all(condition_current(t) is not None for t in choice.tests)
    colors = _colors(len(cycles), "plasma", 0.85) if known else _colors(len(cycles), "tab10", 0.9)
    for t, (m, F), col in zip(choice.tests, cycles, colors, strict=True):
        x, v, Fc = _closed(m, F)
        axd.plot(1e3 * x, fs * Fc, color=col, lw=1.8, label=_label(t))
        axv.plot(v, fs * Fc, color=col, lw=1.8, label=_label(t))
    axd.set_xlabel("displacement x [mm]", fontsize=11)
    axv.set_xlabel("velocity v [m/s]", fontsize=11)
    for ax, title in ((axd, "a) force vs displacement"), (axv, "b) force vs velocity")):
        ax.set_ylabel(f"force F [{fu}]", fontsize=11)
        ax.set_title(title, fontsize=11, loc="left")
        ax.axhline(0, color="k", lw=0.5)
        ax.axvline(0, color="k", lw=0.5)
        _style(ax)
    axv.legend(fontsize=9, title="current" if known else None, loc="best")
    fig.suptitle(_fig_title(number, f"Measured hysteresis cycles at "
                                    f"{fmt_hz(choice.frequency_hz)} Hz"), fontsize=12)
    return fig


def _series_axes(
    ax: Axes, series: Sequence[Series], value: Callable[[TestAnalysis], float | None],
    scale: float, mark_failed: Callable[[TestAnalysis], bool] | None = None,
) -> None:
    colors = _colors(len(series))
    for s, col in zip(series, colors, strict=True):
        pts = [(condition_current(t), value(t), t) for t in s.tests]
        pts = [(c, y, t) for c, y, t in pts if c is not None and y is not None and math.isfinite(y)]
        if not pts:
            continue
        cs = np.array([p[0] for p in pts], dtype=float)
        ys = scale * np.array([p[1] for p in pts], dtype=float)
        ax.plot(cs, ys, s.linestyle, color=col, lw=1.4, label=s.label)
        ok = np.array([not (mark_failed and mark_failed(p[2])) for p in pts])
        ax.plot(cs[ok], ys[ok], "o", color=col, ms=4.5)
        if not ok.all():
            ax.plot(cs[~ok], ys[~ok], "x", color=col, ms=7, mew=1.6)
    ax.set_xlabel("current I [A]", fontsize=11)
    _style(ax)


def _maybe_log(ax: Axes, values: Sequence[float]) -> None:
    """A log axis when every value is positive and they span more than a factor of 30."""
    v = [x for x in values if math.isfinite(x)]
    if v and min(v) > 0 and max(v) / min(v) > 30:
        ax.set_yscale("log")


def _legend_right(fig: Figure, ax: Axes, title: str) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside right upper", fontsize=9, title=title,
                   title_fontsize=9)


def _legend_height(n: int) -> float:
    """Figure height [in] a legend of ``n`` entries below the axes takes."""
    ncol = min(n, 4 if n > 5 else 5)
    return 0.45 + 0.2 * math.ceil(n / max(1, ncol))


def _legend_below(fig: Figure, ax: Axes, title: str) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", fontsize=9, title=title,
                   title_fontsize=9, ncol=min(len(handles), 4 if len(handles) > 5 else 5))


def figure_ceq(series: Sequence[Series], number: str = "") -> Figure:
    """Fig. 3: equivalent viscous damping against current, one line per frequency."""
    fig = _new_figure(8.5, 5.0)
    ax = fig.subplots()
    vals = [t.linear.Ceq_Ns_m for s in series for t in s.tests]
    scale, unit = (1e-3, "kN s/m") if max(map(abs, vals)) >= 1e3 else (1.0, "N s/m")
    _series_axes(ax, series, lambda t: t.linear.Ceq_Ns_m, scale)
    _maybe_log(ax, vals)
    ax.set_ylabel(f"equivalent damping $C_{{eq}}$ [{unit}]", fontsize=11)
    fig.suptitle(_fig_title(number, "Equivalent viscous damping vs current"), fontsize=12)
    _legend_right(fig, ax, "frequency")
    return fig


def figure_stiffness(series: Sequence[Series], number: str = "") -> Figure:
    """Fig. 4: storage stiffness K' and loss stiffness K'' against current."""
    fig = _new_figure(12, 4.6 + _legend_height(len(series)))
    a1, a2 = fig.subplots(1, 2)
    for ax, get, title, sym in (
        (a1, lambda t: t.linear.Kstorage_N_m, "a) storage stiffness", "K'"),
        (a2, lambda t: t.linear.Kloss_N_m, "b) loss stiffness", "K''"),
    ):
        _series_axes(ax, series, get, 1e-3)
        _maybe_log(ax, [v for s in series for t in s.tests if (v := get(t)) is not None])
        ax.set_ylabel(f"{sym} [kN/m]", fontsize=11)
        ax.set_title(title, fontsize=11, loc="left")
    _legend_below(fig, a1, "frequency")
    fig.suptitle(_fig_title(number, "Complex stiffness vs current"), fontsize=12)
    return fig


def figure_parameters(series: Sequence[Series], model: str, number: str = "") -> Figure:
    """Figs. 8 and 9: the identified parameters of a model against current."""
    spec = MODELS[model]
    names = [p for p in spec.params if model != "bouc_wen" or p not in ("A", "n", "x0")]
    ncol = 2 if len(names) <= 4 else 4
    nrow = math.ceil(len(names) / ncol)
    fig = _new_figure(5.2 * ncol if ncol == 2 else 3.9 * ncol,
                      3.3 * nrow + 0.6 + _legend_height(len(series)))
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    for ax, p in zip(axes, names, strict=False):
        scale, unit = _DISPLAY.get(spec.units[p], (1.0, spec.units[p]))

        def value(t: TestAnalysis, p: str = p) -> float | None:
            return t.fits[model].params[p] if model in t.fits else None

        def failed(t: TestAnalysis) -> bool:
            return model in t.fits and not t.fits[model].converged

        _series_axes(ax, series, value, scale, failed)
        ax.set_ylabel(f"{_PARAM_NAME.get(p, p)} [{unit}]", fontsize=10)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    _legend_below(fig, axes[0], "frequency")
    n_bad = sum(model in t.fits and not t.fits[model].converged for s in series for t in s.tests)
    fig.suptitle(_fig_title(number, f"Identified parameters: {spec.title}")
                 + ("   (x: fit not converged)" if n_bad else ""), fontsize=12)
    return fig


def figure_reconstruction(choice: Choice, model: str, number: str = "") -> Figure:
    """Figs. 10-13: a model's reconstructed cycles against the measured ones."""
    fig = _new_figure(11, 4.6)
    axd, axv = fig.subplots(1, 2)
    cycles = [middle_cycle(t) for t in choice.tests]
    fs, fu = _force_scale(*(F for _, F in cycles))
    colors = _colors(len(cycles), "plasma", 0.8)
    for t, (m, F), col in zip(choice.tests, cycles, colors, strict=True):
        Fhat = t.fits[model].predict(m)
        _plot_loops(axd, axv, _label(t), m, F, Fhat, col, fs, "model")
    _label_loop_axes(axd, axv, fu)
    fig.suptitle(_fig_title(number, f"{MODELS[model].title}: reconstruction at "
                                    f"{fmt_hz(choice.frequency_hz)} Hz"), fontsize=12)
    return fig


@dataclass(frozen=True)
class ErrorGroups:
    """Error values per model in the zero-field, per-current field and unknown-current groups."""

    zero: dict[str, list[float]]
    field: dict[float, dict[str, list[float]]]  # condition current -> model -> values
    field_counts: dict[float, int]  # tests per field current
    unknown: dict[str, list[float]]
    n_zero: int
    n_field: int
    n_unknown: int

    def field_all(self, model: str) -> list[float]:
        """Every field-case value of a model."""
        return [v for d in self.field.values() for v in d.get(model, [])]


def error_groups(
    items: Sequence[tuple[TestAnalysis, Mapping[str, float]]], models: Sequence[str]
) -> ErrorGroups:
    """Group per-test error values (test, model -> value) by field case."""
    zero: dict[str, list[float]] = {m: [] for m in models}
    unknown: dict[str, list[float]] = {m: [] for m in models}
    field_: dict[float, dict[str, list[float]]] = {}
    counts: dict[float, int] = {}
    nz = nf = nu = 0
    for t, vals in items:
        c = condition_current(t)
        if c is None:
            target, nu = unknown, nu + 1
        elif abs(c) < ZERO_FIELD_A:
            target, nz = zero, nz + 1
        else:
            key = round(c, 3)
            target = field_.setdefault(key, {m: [] for m in models})
            counts[key] = counts.get(key, 0) + 1
            nf += 1
        for m in models:
            if m in vals and math.isfinite(vals[m]):
                target[m].append(vals[m])
    return ErrorGroups(zero, dict(sorted(field_.items())), counts, unknown, nz, nf, nu)


def figure_errors(groups: ErrorGroups, models: Sequence[str], what: str, title: str) -> Figure:
    """Figs. 14, 15, 18, 19: mean error per model (bars) +- one standard deviation."""
    panels: list[tuple[str, list[str], dict[str, list[list[float]]]]] = []
    if groups.n_zero:
        panels.append((f"a) zero field (n = {groups.n_zero})", ["I = 0"],
                       {m: [groups.zero[m]] for m in models}))
    if groups.n_field:
        cur = list(groups.field)
        panels.append((f"{'b' if groups.n_zero else 'a'}) applied field (n = {groups.n_field})",
                       [f"{c:.2f} A" for c in cur],
                       {m: [groups.field[c][m] for c in cur] for m in models}))
    if groups.n_unknown:
        panels.append((f"current unknown (n = {groups.n_unknown})", ["all tests"],
                       {m: [groups.unknown[m]] for m in models}))
    widths = [max(1.6, 0.9 + 0.55 * len(p[1]) * max(1, len(models)) / 2.5) for p in panels]
    fig = _new_figure(min(15.0, max(8.5, 1.5 + sum(widths) * 1.1)), 4.6)
    axes = np.atleast_1d(fig.subplots(1, len(panels), width_ratios=widths)).ravel()
    colors = {m: MODEL_COLOR.get(m, "0.5") for m in models}
    bw = 0.8 / max(1, len(models))
    for ax, (ptitle, cats, data) in zip(axes, panels, strict=True):
        xs = np.arange(len(cats))
        for k, m in enumerate(models):
            ms = [mean_sd(v) for v in data[m]]
            mu = 100 * np.array([a for a, _ in ms])
            sd = 100 * np.array([b for _, b in ms])
            ax.bar(xs + (k - (len(models) - 1) / 2) * bw, mu, bw * 0.92, yerr=sd, capsize=3,
                   color=colors[m], label=SHORT.get(m, m), error_kw={"lw": 1})
        ax.set_xticks(xs, cats, fontsize=10)
        ax.set_title(ptitle, fontsize=11, loc="left")
        ax.set_ylabel(f"{what} [%]", fontsize=11)
        ax.set_ylim(bottom=0)
        _style(ax)
        ax.grid(False, axis="x")
    _legend_right(fig, axes[-1], "model")
    fig.suptitle(title + "  (bars: mean, whiskers: ±1 sd)", fontsize=12)
    return fig


def figure_interpolated(
    model: str, pmap: ParameterMap, series: Sequence[Series],
    preds: Sequence[Prediction],
) -> Figure:
    """Validation: identified parameters (lines) and those interpolated to the validation tests."""
    spec = MODELS[model]
    names = list(spec.params)
    ncol = 2 if len(names) <= 4 else 4
    nrow = math.ceil(len(names) / ncol)
    fig = _new_figure(5.2 * ncol if ncol == 2 else 3.9 * ncol, 3.3 * nrow + 0.6)
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    fr = [s.frequency_hz for s in series] + [p.frequency_hz for p in preds]
    norm = Normalize(min(fr), max(fr) if max(fr) > min(fr) else min(fr) + 1.0)
    cm = colormaps["viridis"]
    for ax, p in zip(axes, names, strict=False):
        scale, unit = _DISPLAY.get(spec.units[p], (1.0, spec.units[p]))
        for s in series:
            pts = [(condition_current(t), t.fits[model].params[p]) for t in s.tests
                   if model in t.fits and t.fits[model].converged]
            if pts:
                ax.plot([a for a, _ in pts], [scale * b for _, b in pts], "-", lw=1.0,
                        color=cm(norm(s.frequency_hz)), alpha=0.55)
        ax.scatter([q.current_a for q in preds], [scale * q.params[p] for q in preds],
                   c=[cm(norm(q.frequency_hz)) for q in preds], marker="D", s=30,
                   edgecolors="k", linewidths=0.6, zorder=3)
        ax.set_xlabel("current I [A]", fontsize=11)
        ax.set_ylabel(f"{_PARAM_NAME.get(p, p)} [{unit}]", fontsize=10)
        _style(ax)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    sm = colormaps["viridis"]
    from matplotlib.cm import ScalarMappable

    fig.colorbar(ScalarMappable(norm=norm, cmap=sm), ax=list(axes[:len(names)]),
                 label="frequency [Hz]", shrink=0.8)
    fig.suptitle(_fig_title("", f"{spec.title}: identified (lines) and interpolated to the "
                            "validation tests (diamonds)"), fontsize=12)
    return fig


def figure_prediction(
    model: str, choice: Choice, preds: Mapping[str, Prediction], frequency_hz: float,
    number: str = "",
) -> Figure:
    """Figs. 16, 17: cycles predicted from interpolated parameters against the measured ones."""
    fig = _new_figure(11, 4.6)
    axd, axv = fig.subplots(1, 2)
    cycles = [middle_cycle(t) for t in choice.tests]
    fs, fu = _force_scale(*(F for _, F in cycles))
    colors = _colors(len(cycles), "plasma", 0.8)
    for t, (m, F), col in zip(choice.tests, cycles, colors, strict=True):
        p = preds[t.source]
        full = MODELS[model].force(t.motion, p.params)
        tare = float(np.mean(t.F) - np.mean(full))  # as predict_test re-tares
        Fhat = MODELS[model].force(m, p.params) + tare
        _plot_loops(axd, axv, _label(t), m, F, Fhat, col, fs, "predicted")
    _label_loop_axes(axd, axv, fu)
    fig.suptitle(_fig_title(number, f"{MODELS[model].title}: predicted vs measured at "
                                    f"{fmt_hz(frequency_hz)} Hz (validation)"), fontsize=12)
    return fig


def figure_temperature(
    labels: Sequence[str], temps: Sequence[tuple[float, float, float] | None], source: str
) -> Figure:
    """Mean temperature of each test in run order (min-max bars when the log has the samples)."""
    fig = _new_figure(10, 4.0)
    ax = fig.subplots()
    idx = [i for i, tt in enumerate(temps) if tt is not None]
    mean = np.array([temps[i][0] for i in idx])  # type: ignore[index]
    lo = np.array([temps[i][1] for i in idx])  # type: ignore[index]
    hi = np.array([temps[i][2] for i in idx])  # type: ignore[index]
    ax.errorbar(np.array(idx) + 1, mean, yerr=[mean - lo, hi - mean], fmt="o-", ms=3.5, lw=1.0,
                capsize=2, color="tab:red", ecolor="0.6")
    ax.set_xlabel("test in run order", fontsize=11)
    if len(labels) <= 24:
        ax.set_xticks(np.arange(len(labels)) + 1, list(labels), rotation=45, ha="right",
                      fontsize=8)
    ax.set_ylabel("damper temperature T [°C]", fontsize=11)
    fig.suptitle(_fig_title("", f"damper temperature over the campaign ({source})"),
                 fontsize=12)
    _style(ax)
    if len(mean):  # at least 1 degC of axis, so sensor noise does not look like drift
        mid = 0.5 * (float(np.min(lo)) + float(np.max(hi)))
        half = max(0.5, 0.55 * (float(np.max(hi)) - float(np.min(lo))))
        ax.set_ylim(mid - half, mid + half)
    return fig


# ----------------------------------------------------------------------------- validation


@dataclass
class ValidationStudy:
    """The validation set predicted from the identification set's parameter maps (section XI)."""

    path: str
    tests: list[TestAnalysis]
    skipped: list[tuple[str, str]]
    maps: dict[str, ParameterMap] = field(default_factory=dict)
    map_errors: dict[str, str] = field(default_factory=dict)
    predictions: dict[str, list[Prediction]] = field(default_factory=dict)
    failures: dict[str, list[tuple[str, str]]] = field(default_factory=dict)


def validation_study(
    ident: Sequence[TestAnalysis], val: DataSet, models: Sequence[str],
    progress: Callable[[str], None] | None = None,
) -> ValidationStudy:
    """Predict every validation test with every interpolable model, as ``rig fit --validate``."""
    tests, skipped = analyse_data(val, (), fit=False, progress=progress)
    study = ValidationStudy(val.path, tests, skipped)
    for model in models:
        if model == "bouc_wen":
            study.map_errors[model] = ("per-test Bouc-Wen parameters are not smooth enough in "
                                       "current and frequency to interpolate (as rig fit)")
            continue
        try:
            pmap = ParameterMap.from_tests(ident, model)
        except AnalysisError as err:
            study.map_errors[model] = str(err)
            continue
        study.maps[model] = pmap
        preds: list[Prediction] = []
        fails: list[tuple[str, str]] = []
        for t in tests:
            try:
                preds.append(predict_test(pmap, t))
            except AnalysisError as err:
                fails.append((t.source, str(err)))
            except Exception as err:  # scipy's Qhull refuses a degenerate (1-D) set of points
                if type(err).__name__ != "QhullError":
                    raise
                fails.append((t.source, "the identified conditions do not span current x "
                                        "frequency (a single frequency or a single current)"))
        study.predictions[model] = preds
        study.failures[model] = fails
    return study


# ----------------------------------------------------------------------------- Table 3


@dataclass(frozen=True)
class Timing:
    """Time per fit of one model on one test: best of the repeats, wall and CPU."""

    model: str
    test: str
    current_a: float | None
    wall_s: float
    cpu_s: float
    nfev: int
    n_samples: int
    repeats: int
    same_result: bool  # the re-fit reproduced the report's parameters


def _fit_data(t: TestAnalysis, model: str) -> FitData:
    """The data :func:`rig.analysis.pipeline.fit_test` fits ``model`` to."""
    X0 = t.linear.amplitude_m
    if model == "bouc_wen" and len(t.cycles) > 1:
        m1, F1 = middle_cycle(t)
        return FitData.build(m1, F1, t.frequency_hz, X0)
    return FitData.build(t.motion, t.F, t.frequency_hz, X0)


def time_fits(
    tests: Sequence[TestAnalysis], models: Sequence[str], offset: bool, repeats: int
) -> list[Timing]:
    """Re-run every model's fit on each test ``repeats`` times and keep the fastest run.

    NVEP and Bouc-Wen start from the test's hysteretic biviscous fit, as in the pipeline; the
    time of that seed fit is not included.
    """
    out = []
    for t in tests:
        hbv = t.fits.get("hysteretic_biviscous")
        for m in models:
            data = _fit_data(t, m)
            wall = cpu = math.inf
            res: FitResult | None = None
            for _ in range(max(1, repeats)):
                w0, c0 = time.perf_counter(), time.process_time()
                res = fit_model(m, data, offset, hbv)
                wall = min(wall, time.perf_counter() - w0)
                cpu = min(cpu, time.process_time() - c0)
            assert res is not None
            same = all(math.isclose(res.params[k], v, rel_tol=1e-9, abs_tol=1e-12)
                       for k, v in t.fits[m].params.items())
            out.append(Timing(m, test_name(t), condition_current(t), wall, cpu, res.nfev,
                              data.F.size, max(1, repeats), same))
    return out


def machine() -> str:
    """One line naming this machine's CPU, cores and software."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}, numpy {np.__version__}")


# ----------------------------------------------------------------------------- the report


@dataclass(frozen=True)
class ReportResult:
    """What :func:`build_report` wrote."""

    out: Path
    files: tuple[str, ...]
    figures: tuple[str, ...]
    not_drawn: tuple[NotDrawn, ...]
    n_tests: int
    n_validation: int


def parse_currents(text: str) -> tuple[float, ...]:
    """The ``--currents`` option: comma-separated amperes, each finite and >= 0."""
    out = []
    for part in text.split(","):
        s = part.strip()
        if not s:
            continue
        try:
            c = float(s)
        except ValueError:
            raise InputError(f"--currents: {s!r} is not a number of amperes "
                             "(expected e.g. 0.2,1.0)") from None
        if not math.isfinite(c) or c < 0:
            raise InputError(f"--currents: {s!r} must be a finite current >= 0 A")
        out.append(c)
    if not out:
        raise InputError("--currents: no current given (expected e.g. 0.2,1.0)")
    return tuple(out)


MANIFEST = "report.json"


def prepare_output(out: Path, force: bool) -> None:
    """Refuse an output folder that already holds files unless ``force``; create it.

    With ``force``, the files a previous report listed in its ``report.json`` are removed first
    (so no stale figure survives); other files are left alone.
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    if out.is_dir():
        present = sorted(p.name for p in out.iterdir())
        if present and not force:
            raise InputError(f"{out}: folder already holds {len(present)} file(s) "
                             f"(e.g. {present[0]}); use --force to overwrite")
        man = out / MANIFEST
        if force and man.is_file():
            try:
                old = json.loads(man.read_text(encoding="utf-8")).get("files", [])
            except (OSError, ValueError, AttributeError):
                old = []
            for name in old:
                if isinstance(name, str) and "/" not in name and name not in ("", ".", ".."):
                    (out / name).unlink(missing_ok=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{out}: cannot create the folder ({err.strerror})") from None


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    return obj


def build_report(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    validate: str | os.PathLike[str] | None = None,
    models: Sequence[str] = ALL_MODELS,
    frequency_hz: float | None = None,
    currents: Sequence[float] | None = None,
    force: bool = False,
    offset: bool = True,
    timing_repeats: int = 3,
    progress: Callable[[str], None] | None = None,
    workers: int | None = None,
) -> ReportResult:
    """Analyse ``path`` (and ``validate``) and write the report into the folder ``out``."""
    models = tuple(models)
    bad = [m for m in models if m not in MODELS]
    if bad or not models:
        raise InputError(f"models: unknown {', '.join(map(repr, bad)) or '(none)'} "
                         f"(expected some of {', '.join(MODELS)})")
    if frequency_hz is not None and not (math.isfinite(frequency_hz) and frequency_hz > 0):
        raise InputError(f"--frequency: expected a positive number of hertz, got {frequency_hz}")
    outp = Path(out)
    src = Path(path)
    if not src.exists():
        raise InputError(f"{path}: no such file or folder")
    if validate is not None and not Path(validate).exists():
        raise InputError(f"{validate}: no such file or folder (--validate)")
    from rig.files import check_output

    check_output(outp, "--out", folder=True)
    if outp.is_dir() and any(outp.iterdir()) and not force:
        prepare_output(outp, force)  # refuses, naming a file already there
    say = progress or (lambda _msg: None)

    say(f"reading {path}")
    data = load_data(src)
    prepared, skipped = analyse_data(data, models, offset, fit=False)
    if not prepared:
        reasons = "; ".join(f"{Path(s).name}: {r}" for s, r in skipped[:2])
        raise InputError(f"{path}: no sinusoidal test could be analysed ({reasons})")
    prepare_output(outp, force)  # the folder appears only once the input has been read
    f_req = frequency_hz if frequency_hz is not None else PAPER_FREQUENCY_HZ
    if frequency_hz is not None:
        groups = [g for g, _ in frequency_groups(prepared)]
        near = min(groups, key=lambda g: abs(math.log(g / frequency_hz)))
        if abs(near - frequency_hz) > 0.05 * frequency_hz:
            raise InputError(f"--frequency {frequency_hz:g}: no identification test near "
                             f"{frequency_hz:g} Hz (tested: "
                             f"{', '.join(fmt_hz(g) for g in groups)} Hz)")
    tests = fit_tests(prepared, models, offset, workers, say)
    study = None
    if validate is not None:
        say(f"reading {validate}")
        study = validation_study(tests, load_data(validate), models, progress=say)

    writer = Writer(outp)
    title = f"Damper characterisation report: {src.name}"
    doc = Document(title)
    ctx = _Context(doc, writer, tests, skipped, data, study, models, f_req,
                   frequency_hz is not None, tuple(currents) if currents else None, offset,
                   timing_repeats, say)
    ctx.write_all()
    writer.text("report.md", doc.markdown())
    writer.text("report.html", doc.html())
    manifest = {
        "title": title, "source": str(path), "validation_source": str(validate) if validate
        else None, "models": list(models), "frequency_Hz": ctx.choice_freq,
        "files": [*writer.files, MANIFEST],
        "figures": [{"file": f, "caption": c} for f, c in doc.figures],
        "not_drawn": [{"section": n.section, "what": n.what, "reason": n.reason}
                      for n in doc.not_drawn],
        "tests": [t.to_json() for t in tests],
        "skipped": [{"source": s, "reason": r} for s, r in skipped],
        "validation": ctx.validation_json(),
        "validation_records": getattr(ctx, "records_json", None),
        "table3": [t.__dict__ for t in ctx.timings],
    }
    writer.text(MANIFEST, json.dumps(_json_safe(manifest), indent=1) + "\n")
    return ReportResult(outp, tuple(writer.files), tuple(f for f, _ in doc.figures),
                        tuple(doc.not_drawn), len(tests), len(study.tests) if study else 0)


class _Context:
    """Writes every section of one report."""

    def __init__(
        self, doc: Document, writer: Writer, tests: list[TestAnalysis],
        skipped: list[tuple[str, str]], data: DataSet, study: ValidationStudy | None,
        models: tuple[str, ...], frequency_hz: float, frequency_given: bool,
        currents: tuple[float, ...] | None, offset: bool, repeats: int,
        say: Callable[[str], None],
    ) -> None:
        self.doc, self.w, self.tests, self.skipped = doc, writer, tests, skipped
        self.data, self.study, self.models = data, study, models
        self.f_req, self.f_given, self.currents = frequency_hz, frequency_given, currents
        self.offset, self.repeats, self.say = offset, repeats, say
        self.series = current_series(tests)
        self.n_known = sum(condition_current(t) is not None for t in tests)
        self.choice_freq = min((g for g, _ in frequency_groups(tests)),
                               key=lambda g: abs(math.log(g / frequency_hz)))
        self.timings: list[Timing] = []
        # measured frequency and current are printed to the resolution of the nominal
        # setpoints (0.999999 Hz is 1.00 Hz, 3.67e-06 A is 0.00 A): the rest is noise
        every = [*tests, *(study.tests if study is not None else ())]
        self.f_dec = setpoint_decimals([t.metadata.get("frequency_Hz") for t in every])
        self.i_dec = setpoint_decimals([t.metadata.get("current_A") for t in every], hi=3)

    def f_txt(self, f: float | None) -> str:
        """A measured frequency [Hz] at the setpoints' resolution."""
        return fixed(f, self.f_dec)

    def i_txt(self, i: float | None) -> str:
        """A measured current [A] at the setpoints' resolution."""
        return fixed(i, self.i_dec)

    def _save(self, fig: Figure, name: str, caption: str) -> None:
        self.doc.figure(self.w.save(fig, name), caption)

    def write_all(self) -> None:
        """Every section in order."""
        self.summary()
        self.cycles()
        self.ceq()
        self.stiffness()
        self.parameters()
        self.reconstructions()
        self.errors()
        self.table3()
        self.validation()
        self.campaign()
        self.not_drawn()

    # -- sections

    def summary(self) -> None:
        d = self.doc
        d.section(SECTIONS[0])
        what = ("a campaign log" if self.data.kind == "log" else
                "a folder of recordings" if Path(self.data.path).is_dir() else "a recording")
        d.para(f"Identification set: `{self.data.path}` ({what}): {len(self.tests)} sinusoidal "
               f"test(s) analysed, {len(self.skipped)} file(s) or test(s) skipped.")
        if self.study is not None:
            d.para(f"Validation set: `{self.study.path}`: {len(self.study.tests)} sinusoidal "
                   f"test(s), {len(self.study.skipped)} skipped.")
        d.para(f"Models: {', '.join(MODELS[m].title for m in self.models)}. Force offset "
               f"{'fitted as a nuisance parameter' if self.offset else 'not fitted'}. "
               f"Frequency of the cycle figures and Table 3: {fmt_hz(self.choice_freq)} Hz "
               + ("(--frequency)." if self.f_given else
                  "(the tested frequency nearest the paper's 2.00 Hz; choose with --frequency)."))
        srcs = {t.current_source for t in self.tests}
        if "unknown" in srcs:
            d.para(f"The current is unknown for {sum(t.current_a is None for t in self.tests)} "
                   "test(s) (no I_A channel and no current_A metadata).")
        d.para(f"Made by rig {_rig_version()} on {time.strftime('%Y-%m-%d %H:%M:%S %Z')}.")
        rows = []
        for t in self.tests:
            lin = t.linear
            rows.append((test_name(t), self.f_txt(t.frequency_hz), self.i_txt(t.current_a),
                         num(1e3 * t.amplitude_m, 5), str(len(t.cycles)), num(t.temperature_c, 4),
                         num(lin.energy_J), num(lin.Ceq_Ns_m), num(lin.Kstorage_N_m),
                         num(lin.Kloss_N_m)))
        d.table(("test", "f [Hz]", "I [A]", "X0 [mm]", "cycles", "T [°C]", "E [J]",
                 "Ceq [N s/m]", "K' [N/m]", "K'' [N/m]"), rows,
                "Tests: measured frequency, current and amplitude; energy per cycle (eq 2), Ceq "
                "(eq 3), K' and K'' (eq 7) over the steady cycles")
        if self.skipped:
            d.table(("skipped", "reason"), [(Path(s).name, r) for s, r in self.skipped],
                    "Files or tests that are not sinusoidal tests")

    def cycles(self) -> None:
        d = self.doc
        d.section(SECTIONS[1])
        ch = choose_tests(self.tests, self.f_req, self.currents, default_all, 4)
        for n in ch.notes:
            d.para(n)
        if not ch.tests:
            d.missing("Fig. 2", f"none of the requested currents was tested at "
                      f"{fmt_hz(ch.frequency_hz)} Hz")
            from rig.report_records import add_force_velocity

            add_force_velocity(self)  # issue 14: the F-v curve
            return
        self._save(figure_cycles(ch, "2"), "fig02_cycles.png",
                   f"Fig. 2: measured hysteresis cycles (middle steady cycle) at "
                   f"{fmt_hz(ch.frequency_hz)} Hz for "
                   + ", ".join(_label(t) for t in ch.tests) + ".")
        from rig.report_records import add_force_velocity

        add_force_velocity(self)  # issue 14: the F-v curve

    def _need_currents(self, what: str) -> bool:
        if self.series:
            return True
        self.doc.missing(what, f"the current is unknown for all {len(self.tests)} tests (no I_A "
                               "channel and no current_A metadata), so nothing can be drawn "
                               "against current")
        return False

    def _left_out(self) -> None:
        n = len(self.tests) - self.n_known
        if n and self.series:
            self.doc.para(f"{n} test(s) with an unknown current are left out of the figures "
                          "against current.")

    def ceq(self) -> None:
        self.doc.section(SECTIONS[2])
        if not self._need_currents("Fig. 3"):
            return
        self._left_out()
        if len(self.series) == 1:
            self.doc.para("A single frequency was tested, so Fig. 3 has one line.")
        self._save(figure_ceq(self.series, "3"), "fig03_ceq.png",
                   "Fig. 3: equivalent viscous damping Ceq = E / (pi Omega X0^2) vs applied "
                   "current, one line per tested frequency (numbers in the Summary table).")

    def stiffness(self) -> None:
        self.doc.section(SECTIONS[3])
        if not self._need_currents("Fig. 4"):
            return
        self._left_out()
        self._save(figure_stiffness(self.series, "4"), "fig04_stiffness.png",
                   "Fig. 4: storage stiffness K' and loss stiffness K'' (eq 7) vs applied "
                   "current, one line per tested frequency.")

    def parameters(self) -> None:
        d = self.doc
        d.section(SECTIONS[4])
        for model, fig_no in (("hysteretic_biviscous", "Fig. 8"), ("nvep", "Fig. 9")):
            if model not in self.models:
                d.missing(fig_no, f"model '{model}' not selected (--models)")
            elif self._need_currents(fig_no):
                bad = sum(not t.fits[model].converged for t in self.tests)
                self._save(figure_parameters(self.series, model, fig_no.removeprefix("Fig. ")),
                           f"fig{fig_no[-1]:0>2}_{model}_parameters.png",
                           f"{fig_no}: identified {MODELS[model].title} parameters vs current, "
                           "one line per tested frequency"
                           + (f"; x marks the {bad} fit(s) that did not converge." if bad
                              else "."))
        for model in self.models:
            spec = MODELS[model]
            rows = []
            for t in self.tests:
                r = t.fits[model]
                rows.append((test_name(t), self.f_txt(t.frequency_hz), self.i_txt(t.current_a),
                             *(num(r.params[p], 6) for p in spec.params), num(r.offset_N, 6),
                             pct(r.force_error), pct(r.damping_error),
                             "yes" if r.converged else "no"))
            d.table(("test", "f [Hz]", "I [A]",
                     *(f"{p} [{spec.units[p]}]" for p in spec.params), "offset [N]",
                     "force error [%]", "damping error [%]", "converged"), rows,
                    f"Identified parameters, {spec.title} (SI units)")

    def reconstructions(self) -> None:
        d = self.doc
        d.section(SECTIONS[5])
        ch = choose_tests(self.tests, self.f_req, self.currents, default_low_high, 2)
        for n in ch.notes:
            d.para(n)
        for model in self.models:
            fig_no = f"Fig. {MODEL_FIGURE[model]}"
            if not ch.tests:
                d.missing(fig_no, "none of the requested currents was tested at "
                          f"{fmt_hz(ch.frequency_hz)} Hz")
                continue
            self._save(figure_reconstruction(ch, model, MODEL_FIGURE[model]),
                       f"fig{MODEL_FIGURE[model]:0>2}_{model}_reconstruction.png",
                       f"{fig_no}: {MODELS[model].title} reconstructions (lines) with the "
                       f"measured middle steady cycle (circles), {fmt_hz(ch.frequency_hz)} Hz, "
                       + ", ".join(_label(t) for t in ch.tests) + ".")
        for m in ALL_MODELS:
            if m not in self.models and m != "bouc_wen":
                d.missing(f"Fig. {MODEL_FIGURE[m]}", f"model '{m}' not selected (--models)")

    def _error_section(
        self, items: Sequence[tuple[TestAnalysis, Mapping[str, float]]],
        dmg: Sequence[tuple[TestAnalysis, Mapping[str, float]]], models: Sequence[str],
        figs: tuple[str, str], names: tuple[str, str], label: str,
    ) -> None:
        d = self.doc
        for vals, fig_no, fname, what in ((dmg, figs[0], names[0], "damping error"),
                                          (items, figs[1], names[1], "force error")):
            g = error_groups(vals, models)
            top = max((abs(v) for _, e in vals for v in e.values() if math.isfinite(v)),
                      default=math.nan)
            if what == "damping error" and top < NOISE_DAMPING_ERROR:
                d.missing(fig_no, f"every {label.lower()} damping error is below "
                          f"{100 * NOISE_DAMPING_ERROR:g} % (largest {100 * top:.2g} %): a "
                          "converged least-squares fit reproduces the measured dissipated "
                          "energy, so bars would only show numerical noise; the values are in "
                          "the tables")
                continue
            self._save(figure_errors(g, models, what, f"{fig_no}: {label} {what}"), fname,
                       f"{fig_no}: mean {what} per model on the {label.lower()} set, zero "
                       "field and applied field apart, whiskers one standard deviation.")
            if not g.n_zero and not g.n_field:
                d.missing(f"{fig_no}a, {fig_no}b", "zero field and applied field cannot be told "
                          f"apart: the current is unknown for all {g.n_unknown} tests (their "
                          "errors are shown together as 'current unknown')")
            elif not g.n_zero:
                d.missing(f"{fig_no}a", f"no zero-field test (I = 0) in the {label.lower()} set")
            elif not g.n_field:
                d.missing(f"{fig_no}b", f"no test with an applied field in the {label.lower()} "
                          "set" + (" whose current is known" if g.n_unknown else ""))
        rows = []
        for what, vals in (("force error", items), ("damping error", dmg)):
            g = error_groups(vals, models)
            groups: list[tuple[str, int, dict[str, list[float]]]] = []
            if g.n_zero:
                groups.append(("zero field (I = 0)", g.n_zero, g.zero))
            if g.n_field:
                groups.append(("field (I > 0)", g.n_field,
                               {m: g.field_all(m) for m in models}))
                for c, per in g.field.items():
                    groups.append((f"I = {c:.2f} A", g.field_counts[c], per))
            if g.n_unknown:
                groups.append(("current unknown", g.n_unknown, g.unknown))
            for gname, n, per_model in groups:
                cells = []
                for m in models:
                    mu, sd = mean_sd(per_model[m])
                    cells.append(f"{pct(mu)} ({pct(sd)})")
                rows.append((f"{gname}, {what}", str(n), *cells))
        d.table(("tests", "n", *(SHORT.get(m, m) for m in models)), rows,
                f"{label} errors per model: mean (sd) in %, eq (27) force error and "
                "equivalent-damping error")

    def errors(self) -> None:
        d = self.doc
        d.section(SECTIONS[6])
        force = [(t, {m: t.fits[m].force_error for m in self.models}) for t in self.tests]
        damp = [(t, {m: t.fits[m].damping_error for m in self.models}) for t in self.tests]
        self._error_section(force, damp, self.models, ("Fig. 14", "Fig. 15"),
                            ("fig14_damping_error.png", "fig15_force_error.png"),
                            "Identification")
        rows = [(test_name(t), self.f_txt(t.frequency_hz), self.i_txt(t.current_a),
                 *(pct(t.fits[m].force_error) for m in self.models)) for t in self.tests]
        d.table(("test", "f [Hz]", "I [A]", *(f"{SHORT.get(m, m)} [%]" for m in self.models)),
                rows, "Force error of eq (27) per test and model")

    def table3(self) -> None:
        d = self.doc
        d.section(SECTIONS[7])
        ch = choose_tests(self.tests, self.f_req, self.currents, default_three, 3)
        if not ch.tests:
            d.missing("Table 3", "none of the requested currents was tested at "
                      f"{fmt_hz(ch.frequency_hz)} Hz")
            return
        self.say("timing the fits (Table 3)")
        self.timings = time_fits(ch.tests, self.models, self.offset, self.repeats)
        hdr = ["model"] + [f"{_label(t)} [ms]" for t in ch.tests] + [
            "evaluations", f"all {len(self.tests)} tests: median (max) [ms]", "vs hyst. biviscous"]
        base = {t.test: t.wall_s for t in self.timings if t.model == "hysteretic_biviscous"}
        rows = []
        for m in self.models:
            tm = [t for t in self.timings if t.model == m]
            alltimes = [t.fits[m].time_s for t in self.tests]
            ratio = [t.wall_s / base[t.test] for t in tm if base.get(t.test)]
            rows.append((SHORT.get(m, m),
                         *(f"{ms(t.wall_s)} (cpu {ms(t.cpu_s)})" for t in tm),
                         " / ".join(str(t.nfev) for t in tm),
                         f"{ms(statistics.median(alltimes))} ({ms(max(alltimes))})",
                         f"{ms(statistics.fmean(ratio) / 1e3)}x" if ratio else "-"))
        d.table(hdr, rows, f"Table 3: time per fit at {fmt_hz(ch.frequency_hz)} Hz, best of "
                f"{max(1, self.repeats)} run(s), wall (CPU) in ms; evaluations = model "
                "evaluations of the final fit")
        d.para(f"Measured on this machine: {machine()}. Samples per fit: "
               + ", ".join(f"{SHORT.get(t.model, t.model)} {t.n_samples}"
                           for t in self.timings[:len(self.models)])
               + ". NVEP and Bouc-Wen start from the test's hysteretic biviscous fit, whose time "
               "is not included; Bouc-Wen is fitted to the middle steady cycle only. The 'all "
               "tests' column is the single timed run of the report's own fits (it includes "
               "one-off start-up costs).")
        if not all(t.same_result for t in self.timings):
            d.para("**Warning:** a timed re-fit did not reproduce the report's parameters.")
        for n in ch.notes:
            d.para(n)

    def validation(self) -> None:
        d = self.doc
        d.section(SECTIONS[8])
        st = self.study
        figs = ("Figs. 16-17 (predicted cycles)", "Figs. 18-19 (prediction errors)",
                "interpolated parameters")
        from rig.report_records import add_record_predictions

        add_record_predictions(self)  # issue 14: non-periodic validation records
        if st is None:
            for f in figs:
                d.missing(f, "no validation set given (--validate PATH)")
            return
        if not st.tests:
            reason = (f"none of the {len(st.skipped)} file(s) of {st.path} is a sinusoidal test"
                      + (f" ({Path(st.skipped[0][0]).name}: {st.skipped[0][1]})"
                         if st.skipped else ""))
            for f in figs:
                d.missing(f, reason)
            return
        d.para(f"The identification parameters are interpolated linearly over current x "
               f"frequency (a Delaunay triangulation, as MATLAB's 2-D interpolation in the "
               f"paper) to each validation test's measured current and frequency; the "
               f"predicted force is re-tared to the measured mean. {len(st.tests)} "
               f"validation test(s).")
        for m, err in st.map_errors.items():
            if m == "bouc_wen":
                d.para(f"Bouc-Wen is not validated: {err}.")
            else:
                d.missing(f"validation of {SHORT.get(m, m)}", err)
        predicted = [m for m in self.models if st.predictions.get(m)]
        for m in self.models:
            if m in st.failures and st.failures[m] and not st.predictions.get(m):
                d.missing(f"validation of {SHORT.get(m, m)}",
                          f"no validation test could be predicted ({st.failures[m][0][1]})")
        if not predicted:
            return
        fails = {s for m in predicted for s, _ in st.failures[m]}
        if fails:
            d.para(f"{len(fails)} validation test(s) could not be predicted: "
                   + "; ".join(sorted({r for m in predicted for _, r in st.failures[m]}))[:600])
        # interpolated parameters
        for m in ("hysteretic_biviscous", "nvep"):
            if m in predicted:
                self._save(figure_interpolated(m, st.maps[m], self.series, st.predictions[m]),
                           f"fig16p_{m}_interpolated.png",
                           f"Parameters of the {MODELS[m].title} model identified (lines, by "
                           "frequency) and interpolated to the validation conditions "
                           "(diamonds).")
        # predicted cycles
        pred_tests = [t for t in st.tests if all(
            any(p.source == t.source for p in st.predictions[m]) for m in predicted)]
        vf = self.f_req if self.f_given else self.choice_freq
        ch = (choose_tests(pred_tests, vf, self.currents, default_three, 3) if pred_tests
              else None)
        for m, no in (("hysteretic_biviscous", "16"), ("nvep", "17")):
            if m not in predicted:
                if m not in self.models:
                    d.missing(f"Fig. {no}", f"model '{m}' not selected (--models)")
                continue
            if ch is None or not ch.tests:
                d.missing(f"Fig. {no}", "no predicted validation test at the chosen currents")
                continue
            by_src = {p.source: p for p in st.predictions[m]}
            self._save(figure_prediction(m, ch, by_src, ch.frequency_hz, no),
                       f"fig{no}_{m}_prediction.png",
                       f"Fig. {no}: {MODELS[m].title} cycles predicted from interpolated "
                       f"parameters (lines) and measured (circles), {fmt_hz(ch.frequency_hz)} "
                       "Hz, " + ", ".join(_label(t) for t in ch.tests) + ".")
        if ch is not None:
            for n in ch.notes:
                d.para(n)
        # errors
        by = {t.source: t for t in st.tests}
        force: dict[str, dict[str, float]] = {}
        damp: dict[str, dict[str, float]] = {}
        for m in predicted:
            for p in st.predictions[m]:
                force.setdefault(p.source, {})[m] = p.force_error
                damp.setdefault(p.source, {})[m] = p.damping_error
        self._error_section([(by[s], v) for s, v in force.items()],
                            [(by[s], v) for s, v in damp.items()], predicted,
                            ("Fig. 18", "Fig. 19"),
                            ("fig18_prediction_damping_error.png",
                             "fig19_prediction_force_error.png"), "Validation")
        rows = []
        for t in st.tests:
            if t.source not in force:
                continue
            rows.append((test_name(t), self.f_txt(t.frequency_hz), self.i_txt(t.current_a),
                         num(t.linear.Ceq_Ns_m),
                         *(pct(force[t.source].get(m)) for m in predicted),
                         *(pct(damp[t.source].get(m)) for m in predicted)))
        d.table(("test", "f [Hz]", "I [A]", "Ceq [N s/m]",
                 *(f"{SHORT.get(m, m)} force error [%]" for m in predicted),
                 *(f"{SHORT.get(m, m)} damping error [%]" for m in predicted)), rows,
                "Prediction errors per validation test")
        for m in predicted:
            spec = MODELS[m]
            d.table(("test", "f [Hz]", "I [A]", *(f"{p} [{spec.units[p]}]" for p in spec.params)),
                    [(test_name(by[p.source]), self.f_txt(p.frequency_hz),
                      self.i_txt(p.current_a), *(num(p.params[k]) for k in spec.params))
                     for p in st.predictions[m]],
                    f"Interpolated parameters, {spec.title}")

    def validation_json(self) -> dict[str, Any] | None:
        """The validation numbers in the shape of ``rig fit --json``'s ``validation``."""
        st = self.study
        if st is None:
            return None
        out: dict[str, Any] = {}
        for m in self.models:
            if m in st.map_errors:
                out[m] = {"error": st.map_errors[m]}
                continue
            preds = st.predictions.get(m, [])
            ok = [p.force_error for p in preds]
            out[m] = {"tests": [p.to_json() for p in preds]
                      + [{"source": s, "error": r} for s, r in st.failures.get(m, [])],
                      "mean_force_error": sum(ok) / len(ok) if ok else None}
        return out

    def campaign(self) -> None:
        d = self.doc
        d.section(SECTIONS[9])
        rec = self.data.record
        if rec is None:
            d.missing("campaign record", f"{self.data.path} is recordings, not a campaign log: "
                      "no rig or campaign config, events, interlock trips or lost-frame counts "
                      "were recorded with them")
            temps = [None if t.temperature_c is None else
                     (t.temperature_c, t.temperature_c, t.temperature_c) for t in self.tests]
            if any(x is not None for x in temps):
                self._save(figure_temperature([test_name(t) for t in self.tests], temps,
                                              "recordings"), "campaign_temperature.png",
                           "Mean damper temperature of each recording, in the order analysed.")
                d.table(("test", "T mean [°C]"), [(test_name(t), num(t.temperature_c, 5))
                                                  for t in self.tests if t.temperature_c
                                                  is not None], "Temperatures")
            else:
                d.missing("temperatures", "the recordings hold no temperature (no T_C channel "
                          "and no temperature_C metadata)")
            return
        cfg = rec.config
        d.para(f"Campaign log `{rec.path}`, created {cfg.created_utc} by rig {cfg.rig_version}; "
               f"{len(rec.tests)} complete test(s), {len(rec.incomplete)} incomplete or discarded "
               "attempt(s).")
        if cfg.meta:
            text = {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in cfg.meta.items()}
            long = {k for k, v in text.items() if len(v) > 100}
            d.table(("key", "value"), [(k, "(below)" if k in long else v)
                                       for k, v in text.items()], "Campaign metadata")
            for k in sorted(long):
                v = cfg.meta[k]
                d.para(f"**{k}**")
                d.pre(json.dumps(v, indent=1) if not isinstance(v, str) else v)
        d.heading("Campaign config")
        if cfg.campaign_config.strip():
            d.pre(cfg.campaign_config)
        else:
            d.missing("campaign config", "the log holds no campaign config text")
        d.heading("Rig config")
        if cfg.rig_config.strip():
            d.pre(cfg.rig_config)
        else:
            d.missing("rig config", "the log holds no rig config text")
        d.heading("Tests")
        all_tests = [*rec.tests, *rec.incomplete]

        def temp_cells(lt: LoggedTest) -> tuple[str, str, str]:
            if lt.temperature_c is None:
                return ("-", "-", "-")
            return tuple(num(v, 4) for v in lt.temperature_c)  # type: ignore[return-value]

        offline = {t.source.rsplit(":", 1)[-1]: t.linear.Ceq_Ns_m for t in self.tests}
        d.table(("test", "status", "attempt", "I set [A]", "f set [Hz]", "X set [mm]",
                 "samples", "cycles", "fits", "events", "lost frames", "CRC errors",
                 "T mean [°C]", "T min [°C]", "T max [°C]", "on-line Ceq [N s/m]",
                 "report Ceq [N s/m]"),
                [(lt.test_id, lt.status, str(lt.attempt), num(lt.current_a), num(lt.frequency_hz),
                  num(1e3 * lt.amplitude_m, 5), str(lt.n_samples), str(lt.n_cycles),
                  str(lt.n_fits), str(lt.n_events), str(lt.lost_frames), str(lt.crc_errors),
                  *temp_cells(lt), num(lt.online_ceq), num(offline.get(lt.test_id)))
                 for lt in all_tests],
                "Logged tests (complete first, then incomplete attempts); on-line Ceq is the "
                "mean of the per-cycle fits the campaign logged, report Ceq the report's own")
        lost = sum(lt.lost_frames for lt in all_tests)
        crc = sum(lt.crc_errors for lt in all_tests)
        trips = [e for e in rec.events if e.kind in TRIP_KINDS]
        faults = [e for e in rec.events if e.kind in FAULT_KINDS]
        d.para(f"Lost frames: {lost} in total ({crc} CRC errors). Interlock trips: {len(trips)}. "
               f"Faults: {len(faults)}. Events: {len(rec.events)}.")
        d.heading("Events")
        if rec.events:
            t0 = rec.events[0].t_wall
            d.table(("t [s]", "kind", "test", "message"),
                    [(f"{e.t_wall - t0:.1f}", ("TRIP " if e.kind in TRIP_KINDS else "") + e.kind,
                      e.test_id or "-", e.message) for e in rec.events],
                    "Events and interlock trips (time from the first event)")
        else:
            d.para("No events were logged.")
        temps = [lt.temperature_c for lt in all_tests]
        if any(x is not None for x in temps):
            self._save(figure_temperature([lt.test_id for lt in all_tests], temps, "log"),
                       "campaign_temperature.png",
                       "Damper temperature of each logged test (mean, min-max bars), complete "
                       "tests in run order then incomplete attempts.")
        else:
            d.missing("temperatures", "the log holds no temperature channel (T_C)")

    def not_drawn(self) -> None:
        d = self.doc
        d.section(SECTIONS[10])
        items = list(d.not_drawn)
        if not items:
            d.para("Every figure was drawn.")
            return
        d.table(("section", "figure", "reason"), [(n.section, n.what, n.reason) for n in items],
                "Figures and tables the data did not allow")


def _rig_version() -> str:
    import rig

    return str(getattr(rig, "__version__", "?"))


__all__ = [
    "SECTIONS", "CampaignRecord", "DataSet", "Document", "ReportResult", "build_report",
    "choose_tests", "current_series", "error_groups", "frequency_groups", "load_data",
    "parse_currents", "time_fits", "validation_study",
]
