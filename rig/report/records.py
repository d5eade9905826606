"""Report figures beyond the sine: measured vs predicted force of records, the F-v curve.

* :func:`figure_record_prediction`: a non-periodic record's measured force and the force
  predicted by each model over time (the whole scored span above, a 2 s zoom around the peak
  force below), with force error (eq 27) and correlation in the legend;
* :func:`force_velocity_points` / :func:`figure_force_velocity`: the damper engineer's
  force-velocity curve, peak force against peak velocity per current, from sine tests (the
  peak of |F| over the steady cycles against 2 pi f X0);
* :func:`write_prediction_report`: the figures and a ``predict.md`` for ``rig predict --report``.

Drawn with matplotlib's object API on the Agg canvas, like :mod:`rig.report.figures`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from rig.analysis.timedomain import RecordPrediction, TimeRecord
from rig.core.files import replace_atomically

if TYPE_CHECKING:
    from rig.report.sections import Page, ReportInput

Array = np.ndarray

_ZOOM_S = 2.0


def figure_record_prediction(rec: TimeRecord, preds: Sequence[RecordPrediction]) -> Figure:
    """Measured and predicted force over the record (top) and a zoom around the peak (bottom)."""
    fig = Figure(figsize=(10.0, 6.0), layout="constrained")
    top, bot = fig.subplots(2, 1)
    t, F, m = rec.t, rec.F, rec.mask
    scale, unit = (1e3, "kN") if float(np.max(np.abs(F))) >= 2e3 else (1.0, "N")
    Fm = np.where(m, F, np.nan) / scale
    k = int(np.nanargmax(np.abs(Fm)))
    lo = max(float(t[0]), float(t[k]) - _ZOOM_S / 2)
    hi = min(float(t[-1]), lo + _ZOOM_S)
    z = (t >= lo) & (t <= hi)
    tab = colormaps["tab10"]
    cols = [tab(i) for i in range(10)]
    for ax, sel in ((top, np.ones_like(m)), (bot, z)):
        ax.plot(t[sel], Fm[sel], color="0.3", lw=0.8 if ax is bot else 0.4, label="measured")
        for i, p in enumerate(preds):
            ax.plot(t[sel], p.Fhat[sel] / scale, color=cols[(i + 1) % 10], lw=0.8,
                    alpha=0.85, label=f"{p.model}: error {100 * p.force_error:.1f} %, "
                    f"r = {p.correlation:.3f}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"force [{unit}]")
        ax.grid(True, lw=0.3, alpha=0.5)
    top.axvspan(lo, hi, color="0.85", zorder=0)
    if np.any(~m):
        top.plot(t[~m], F[~m] / scale, "x", color="red", ms=3, label="left out (saturated)")
    top.legend(fontsize=7, loc="upper right")
    top.set_title(f"{Path(rec.source).name}: measured vs predicted force", fontsize=10)
    bot.set_title(f"zoom {lo:.2f}-{hi:.2f} s", fontsize=9)
    return fig


def force_velocity_points(tests: Sequence[Any]) -> list[dict[str, float | None]]:
    """Peak force vs peak velocity per test (sine tests: |F| peak over the steady cycles)."""
    out: list[dict[str, float | None]] = []
    for t in tests:
        v_pk = 2.0 * math.pi * t.frequency_hz * t.amplitude_m
        # half the peak-to-peak force: the tare is not damper force
        out.append({"current_A": t.current_setpoint_a, "frequency_Hz": t.frequency_hz,
                    "peak_velocity_m_s": v_pk, "peak_force_N": t.peak_force_n})
    return out


def force_velocity_markdown(points: Sequence[dict[str, float | None]]) -> str:
    """The F-v table of ``rig fit --summary``: one row per current, sorted by velocity."""
    by: dict[float | None, list[dict[str, float | None]]] = {}
    for p in points:
        c = p["current_A"]
        by.setdefault(None if c is None else round(float(c), 3), []).append(p)
    lines = ["| current [A] | peak velocity [m/s] : peak force [N] |", "|---|---|"]
    for c in sorted(by, key=lambda k: -1.0 if k is None else k):
        pts = sorted(by[c], key=lambda p: float(p["peak_velocity_m_s"] or 0.0))
        cells = ", ".join(f"{float(p['peak_velocity_m_s'] or 0):.3g} : "
                          f"{float(p['peak_force_N'] or 0):.0f}" for p in pts)
        lines.append(f"| {'unknown' if c is None else f'{c:g}'} | {cells} |")
    return "\n".join(lines)


def figure_force_velocity(points: Sequence[dict[str, float | None]]) -> Figure:
    """Peak force against peak velocity, one line per current."""
    fig = Figure(figsize=(7.6, 4.6), layout="constrained")
    ax = fig.subplots()
    by: dict[float | None, list[dict[str, float | None]]] = {}
    for p in points:
        c = p["current_A"]
        by.setdefault(None if c is None else round(float(c), 3), []).append(p)
    keys = sorted(by, key=lambda k: -1.0 if k is None else k)
    cmap = colormaps["viridis"]
    for i, c in enumerate(keys):
        pts = sorted(by[c], key=lambda p: float(p["peak_velocity_m_s"] or 0.0))
        v = [float(p["peak_velocity_m_s"] or 0.0) for p in pts]
        f = [float(p["peak_force_N"] or 0.0) for p in pts]
        ax.plot(v, f, "o-", ms=4, color=cmap(0.9 * i / max(len(keys) - 1, 1)),
                label="unknown" if c is None else f"{c:g} A")
    ax.set_xlabel("peak velocity [m/s]")
    ax.set_ylabel("peak force [N]")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(title="current", fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Force-velocity curve (peak force vs peak velocity)", fontsize=10)
    return fig


def save_figure(fig: Figure, path: Path) -> None:
    """Write a PNG atomically."""
    replace_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))


def write_prediction_report(out: Path, recs: Sequence[TimeRecord],
                            preds: Sequence[RecordPrediction], model_file: str) -> list[str]:
    """One figure per record and a ``predict.md`` table; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    lines = [f"# Predictions from `{model_file}`", "",
             "| record | model | force error (eq 27) | correlation | parameters from |",
             "|---|---|---|---|---|"]
    for k, rec in enumerate(recs):
        mine = [p for p in preds if p.source == rec.source]
        if not mine:
            continue
        name = f"predict{k + 1:02d}_{Path(rec.source).stem}.png"
        save_figure(figure_record_prediction(rec, mine), out / name)
        files.append(name)
        for p in mine:
            lines.append(f"| {Path(rec.source).name} | {p.model} | {100 * p.force_error:.1f} % "
                         f"| {p.correlation:.3f} | {p.origin} |")
        lines += ["", f"![{Path(rec.source).name}]({name})", ""]
    text = "\n".join(lines) + "\n"
    replace_atomically(out / "predict.md", lambda tmp: tmp.write_text(text, encoding="utf-8"))
    files.append("predict.md")
    return files


# ----------------------------------------------------------------------------- report sections
# Called by rig.report's section writers with their context (duck-typed: ``tests``, ``doc``,
# ``study``, ``models``, ``offset``, ``_save``), so the report gains these figures without
# this module reaching into the report's internals beyond them.


def add_force_velocity(r: ReportInput, page: Page) -> None:
    """The F-v figure (peak force vs peak velocity per current) from the sine tests."""
    pts = force_velocity_points(r.tests)
    if len(pts) < 2:
        page.doc.missing("force-velocity curve", "fewer than 2 sinusoidal tests")
        return
    page.save(figure_force_velocity(pts), "fig02fv_force_velocity.png",
              "Force-velocity curve: peak force (half the peak-to-peak force over the steady "
              "cycles) against peak velocity (2 pi f X0), one line per current.")


def add_record_predictions(r: ReportInput, page: Page) -> None:
    """Non-periodic validation records predicted from the sine tests (measured vs predicted)."""
    from rig.analysis.records import load_record, predict_records, predictions_json
    from rig.core.errors import RecordingError

    page.records_json = None
    st = r.study
    if st is None:
        return
    recs = []
    for src, _ in st.skipped:
        if not Path(src).is_file():
            continue
        try:
            recs.append(load_record(src))
        except RecordingError as err:
            page.doc.para(f"Validation file `{Path(src).name}` is neither a sinusoidal test nor a "
                         f"record that can be predicted: {err.problem}.")
    if not recs:
        return
    import json

    from rig.core.files import json_safe

    doc = json.loads(json.dumps(json_safe({"tests": [t.to_json() for t in r.tests]})))
    preds, errors = predict_records(doc, recs, r.models, r.offset)
    page.records_json = predictions_json(preds, errors)
    page.doc.para(f"{len(recs)} validation record(s) are not periodic (random, chirp or "
                 "earthquake motion): they are predicted in the time domain from the sine "
                 "tests, the paper's models from their parameter maps at the record's current "
                 "and dominant frequency, Bouc-Wen from the sine tests at the nearest frequency "
                 "interpolated in current; a constant force offset is fitted. Force error (eq "
                 "27) and correlation over the scored samples.")
    rows = [(Path(p.source).name, p.model, f"{100 * p.force_error:.1f} %",
             f"{p.correlation:.3f}", p.origin) for p in preds]
    if rows:
        page.doc.table(("record", "model", "force error", "correlation", "parameters from"),
                      rows, "Predicted non-periodic validation records")
    for k, rec in enumerate(recs):
        mine = [p for p in preds if p.source == rec.source]
        if not mine:
            page.doc.missing(f"prediction of {Path(rec.source).name}",
                            "; ".join(e["error"] for e in errors
                                      if e["source"] == rec.source)[:300] or "no model applies")
            continue
        page.save(figure_record_prediction(rec, mine), f"fig19r_{k + 1:02d}_record.png",
                  f"{Path(rec.source).name}: measured force (grey) and predicted from the sine "
                  "tests, over the record (above) and a 2 s zoom around the peak force (below).")
