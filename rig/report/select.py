"""Which tests a figure shows: grouping by frequency and current, and the choice of tests."""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from rig.analysis.pipeline import (
    TestAnalysis,
)
from rig.report.constants import CURRENT_TOL_A, ZERO_FIELD_A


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
