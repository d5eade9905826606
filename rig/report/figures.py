"""The report's figures: matplotlib's object API on the Agg canvas (no pyplot, no display)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from rig.analysis.maps import ParameterMap, Prediction
from rig.analysis.models import MODELS, Motion
from rig.analysis.pipeline import (
    TestAnalysis,
    middle_cycle,
)
from rig.core.files import replace_atomically
from rig.report.constants import _DISPLAY, ZERO_FIELD_A, Array
from rig.report.data import test_name
from rig.report.document import mean_sd, short
from rig.report.select import Choice, Series, condition_current, fmt_hz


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
        replace_atomically(self.out / name, lambda tmp: fig.savefig(tmp, format="png"))
        self.files.append(name)
        return name

    def text(self, name: str, text: str) -> None:
        """Write a text file atomically."""
        replace_atomically(self.out / name, lambda tmp: tmp.write_text(text, encoding="utf-8"))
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
        ax.set_ylabel(f"{MODELS[model].labels.get(p, p)} [{unit}]", fontsize=10)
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
    colors = {m: MODELS[m].color if m in MODELS else "0.5" for m in models}
    bw = 0.8 / max(1, len(models))
    for ax, (ptitle, cats, data) in zip(axes, panels, strict=True):
        xs = np.arange(len(cats))
        for k, m in enumerate(models):
            ms = [mean_sd(v) for v in data[m]]
            mu = 100 * np.array([a for a, _ in ms])
            sd = 100 * np.array([b for _, b in ms])
            ax.bar(xs + (k - (len(models) - 1) / 2) * bw, mu, bw * 0.92, yerr=sd, capsize=3,
                   color=colors[m], label=short(m), error_kw={"lw": 1})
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
        ax.set_ylabel(f"{MODELS[model].labels.get(p, p)} [{unit}]", fontsize=10)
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


