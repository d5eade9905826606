"""``rig diagnose`` output: the JSON report, a Markdown summary and PNG figures.

``--report DIR`` writes

* ``summary.md``: baseline, effects (parameters, evidence, errors), final, not identifiable;
* ``residual_phase.png``: the residual's RMS over the cycle phase (bins of the phase angle of
  the displacement), before and after, one line per current level;
* ``residual_harmonics.png``: each harmonic class's share of the baseline's residual energy,
  before and after, on a log axis bounded below at 0.01 % (smaller shares are marked);
* ``loops.png``: force against displacement and against velocity for representative tests
  (lowest, middle and highest current at the middle frequency), measured, baseline and final;
* ``steps.png``: the current-step tests (when there are any), measured, baseline and final.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rig.core.errors import InputError
from rig.core.files import json_safe, write_text_atomic
from rig.diagnose.run import Diagnosis

Array = np.ndarray


HARMONIC_FLOOR_PCT = 0.01  # the harmonic figure's log axis starts here [% of the residual]


def write_text(path: str | Path, text: str, force: bool) -> None:
    """Write a file atomically; refuse to overwrite unless ``force``."""
    write_text_atomic(path, text, force)


def json_text(d: Diagnosis) -> str:
    """The JSON report."""
    return json.dumps(json_safe(d.to_json()), indent=2) + "\n"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def _compact(v: Any) -> str:
    """A parameter value for the terminal: numbers to four digits, inside lists and tables too."""
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_compact(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_compact(x) for x in v) + "]"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _params(p: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {_compact(v)}" for k, v in p.items())


def _value(v: Any) -> str:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    return f"{v:.4g}"


def _effects_table(effects: Sequence[dict[str, Any]]) -> list[str]:
    """The accepted effects: one row per parameter, then one row of evidence per effect."""
    lines = ["| effect | parameter | value | bootstrap 90 % interval |", "|---|---|---|---|"]
    for e in effects:
        boot = e.get("evidence", {}).get("bootstrap", {}).get("interval_90", {})
        for k, v in e["parameters"].items():
            # a mapping of terms (the open-world term's terms_N): one row per term
            rows = ([(f"{k}: {t}", tv, boot.get(t)) for t, tv in v.items()]
                    if isinstance(v, dict) else [(k, v, boot.get(k))])
            for name, val, iv in rows:
                ivs = f"{iv[0]:.4g} to {iv[1]:.4g}" if iv is not None and len(iv) == 2 else "-"
                lines.append(f"| {e['name']} | {name} | {_value(val)} | {ivs} |")
    lines += ["", "| effect | dBIC | effective samples | force error after | validation force "
              "error after | where it acts |", "|---|---|---|---|---|---|"]
    for e in effects:
        ev = e.get("evidence", {})
        where = str(e.get("where", {}).get("summary", "")).replace("|", "/")
        lines.append(f"| {e['name']} | {ev.get('delta_bic', float('nan')):.1f} | "
                     f"{ev.get('effective_samples', float('nan')):.0f} | "
                     f"{_pct(e.get('force_error'))} | {_pct(e.get('validation_force_error'))} | "
                     f"{where or '-'} |")
    described = [f"* {e['name']}: {e['description']}" for e in effects if e.get("description")]
    return [*lines, "", *([*described, ""] if described else [])]


def _floor_line(part: dict[str, Any], label: str) -> str:
    """The noise floor of a model: the residual that repeats from cycle to cycle and the rest."""
    return (f"Noise floor ({label}, phase-averaged over the steady cycles): repeatable "
            f"{_pct(part.get('repeatable_force_error'))}, non-repeatable "
            f"{_pct(part.get('non_repeatable_force_error'))} of the peak force.")


def markdown(d: Diagnosis, command: str = "") -> str:
    """A short Markdown summary."""
    b, f = d.baseline, d.final
    lines = ["# rig diagnose", ""]
    if command:
        lines += [f"`{command}`", ""]
    lines += [
        f"Tests: {b['tests']} ({b['steady_tests']} steady, {b['step_tests']} current steps).",
        "",
        "| model | force error (eq 27) | validation force error | validation prediction |",
        "|---|---|---|---|",
        f"| baseline: {b['model']} | {_pct(b['force_error'])} | "
        f"{_pct(b['validation_force_error'])} | {_pct(b['validation_prediction_error'])} |",
    ]
    for e in d.effects:
        lines.append(f"| + {e['name']} | {_pct(e['force_error'])} | "
                     f"{_pct(e['validation_force_error'])} | "
                     f"{_pct(e.get('validation_prediction_error'))} |")
    lines += [f"| final | {_pct(f['force_error'])} | {_pct(f['validation_force_error'])} | "
              f"{_pct(f['validation_prediction_error'])} |", ""]
    lines += [_floor_line(b, "baseline"), _floor_line(f, "final"), ""]
    if d.located:
        lines += ["## Where the baseline misses", "", d.located.get("summary", ""), ""]
    lines += ["## Effects found", ""]
    if not d.effects:
        lines += ["None: no candidate met every criterion (information criterion on effective "
                  "samples, held-out tests, bounds, bootstrap stability).", ""]
    else:
        lines += _effects_table(d.effects)
    if d.not_identifiable:
        lines += ["## Not identifiable from these data", ""]
        for n in d.not_identifiable:
            lines.append(f"* {n['effect']}: {n['reason']}")
        lines.append("")
    if d.rejected:
        lines += ["## Tried and rejected", ""]
        for r in d.rejected:
            lines.append(f"* {r['name']} ({_params(r['parameters'])}): {'; '.join(r['reasons'])}")
        lines.append("")
    if d.located_after:
        lines += ["## What is left", "", d.located_after.get("summary", ""), ""]
    return "\n".join(lines)


def _phase_bins(d: Diagnosis, after: bool, nb: int = 36) -> dict[float, Array]:
    st = d.end if after else d.start
    out: dict[float, list[Array]] = {}
    if st is None:
        return {}
    for c, e in zip(st.cases, st.evals, strict=True):
        r = c.F - e.Fhat
        w = c.omega
        th = np.mod(np.arctan2(-c.v / w, c.x), 2 * math.pi)
        idx = np.minimum((th / (2 * math.pi) * nb).astype(int), nb - 1)
        e2 = np.bincount(idx, weights=r * r, minlength=nb)
        cnt = np.maximum(np.bincount(idx, minlength=nb), 1)
        out.setdefault(round(abs(c.current_a or 0.0), 2), []).append(np.sqrt(e2 / cnt))
    return {k: np.mean(v, axis=0) for k, v in out.items()}


def figures(d: Diagnosis, out: Path) -> list[str]:
    """Write the PNG figures; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    if d.start is not None and d.start.cases:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for ax, after, title in ((axes[0], False, "baseline"), (axes[1], True, "final model")):
            for cur, rms in sorted(_phase_bins(d, after).items()):
                ph = (np.arange(len(rms)) + 0.5) * 360 / len(rms)
                ax.plot(ph, rms, label=f"{cur:g} A")
            ax.set_title(f"Residual RMS over the cycle: {title}")
            ax.set_xlabel("phase of the displacement [deg] (0: top of the stroke)")
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("RMS residual [N]")
        axes[1].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "residual_phase.png", dpi=110)
        plt.close(fig)
        names.append("residual_phase.png")
        keys = ["offset", "fundamental_x", "fundamental_v", "even", "odd_higher", "unstructured"]
        fig, ax = plt.subplots(figsize=(8, 4))
        xs = np.arange(len(keys))
        # shares of the baseline's residual energy, on a log axis bounded below at 0.01 %:
        # smaller shares are numerical dust (an offset of 1e-12 N^2), marked '<0.01 %'
        ref = float(d.located["energy_N2"]) if d.located else 0.0
        for k, (loc, lab) in enumerate(((d.located, "baseline"), (d.located_after, "final"))):
            if not loc or not ref > 0:
                continue
            share = np.array([100.0 * loc["harmonic"][q] * loc["energy_N2"] / ref for q in keys])
            xk = xs + 0.4 * k - 0.2
            ax.bar(xk, np.maximum(share, HARMONIC_FLOOR_PCT), 0.4, label=lab,
                   color=("tab:blue", "tab:orange")[k])
            for x, v in zip(xk, share, strict=True):
                if v < HARMONIC_FLOOR_PCT:
                    ax.text(x, HARMONIC_FLOOR_PCT * 1.3, "<0.01 %", ha="center", fontsize=7,
                            rotation=90, va="bottom")
        ax.set_xticks(xs, ["offset", "1st, in phase\nwith x", "1st, in phase\nwith v", "even",
                           "odd >= 3", "unstructured"])
        ax.set_yscale("log")
        ax.set_ylim(HARMONIC_FLOOR_PCT, 200.0)
        ax.set_ylabel("share of the baseline residual energy [%]")
        ax.set_title("Residual by harmonic: baseline and final model")
        ax.grid(alpha=0.3, axis="y")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "residual_harmonics.png", dpi=110)
        plt.close(fig)
        names.append("residual_harmonics.png")
        # representative loops
        cases = d.start.cases
        fs = sorted({round(c.frequency_hz, 2) for c in cases})
        fmid = fs[len(fs) // 2]
        at = [i for i, c in enumerate(cases) if round(c.frequency_hz, 2) == fmid]
        at.sort(key=lambda i: cases[i].current_a or 0.0)
        pick = sorted({at[0], at[len(at) // 2], at[-1]}) if at else []
        if pick and d.end is not None:
            fig, axes = plt.subplots(2, len(pick), figsize=(4 * len(pick), 7), squeeze=False)
            for j, i in enumerate(pick):
                c = cases[i]
                for row, xk, lab in ((0, c.x * 1e3, "x [mm]"), (1, c.v, "v [m/s]")):
                    ax = axes[row][j]
                    ax.plot(xk, c.F, ".", ms=1.5, color="0.5", label="recording")
                    ax.plot(xk, d.start.evals[i].Fhat, "-", lw=0.8, label="baseline")
                    ax.plot(xk, d.end.evals[i].Fhat, "-", lw=0.8, label="final")
                    ax.set_xlabel(lab)
                    ax.grid(alpha=0.3)
                axes[0][j].set_title(f"{abs(c.current_a or 0.0):.2f} A, {c.frequency_hz:.3g} Hz")
            axes[0][0].set_ylabel("F [N]")
            axes[1][0].set_ylabel("F [N]")
            axes[0][0].legend(fontsize=8)
            fig.tight_layout()
            fig.savefig(out / "loops.png", dpi=110)
            plt.close(fig)
            names.append("loops.png")
    if d.step_cases:
        fig, axes = plt.subplots(len(d.step_cases), 1, figsize=(9, 3 * len(d.step_cases)),
                                 squeeze=False)
        for k, c in enumerate(d.step_cases):
            ax = axes[k][0]
            n = min(c.n, int(0.3 / c.dt))
            ax.plot(c.t[:n], c.F[:n], ".", ms=2, color="0.5", label="recording")
            if k < len(d.step_before):
                ax.plot(c.t[:n], d.step_before[k][:n], lw=0.8, label="field follows the coil")
            if d.lag_ms is not None and k < len(d.step_after):
                ax.plot(c.t[:n], d.step_after[k][:n], lw=0.8,
                        label=f"field lag {d.lag_ms:.1f} ms")
            ax.set_title(Path(c.source).name)
            ax.set_ylabel("F [N]")
            ax.grid(alpha=0.3)
        axes[-1][0].set_xlabel("t [s]")
        axes[0][0].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "steps.png", dpi=110)
        plt.close(fig)
        names.append("steps.png")
    return names


def write_report(d: Diagnosis, out_dir: str | Path, command: str, force: bool) -> list[Path]:
    """Write the Markdown summary and the figures into ``out_dir``."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out_dir}: exists and is not a folder")
    target = out / "summary.md"
    if target.exists() and not force:
        raise InputError(f"{target}: already exists (use --force to overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    names = figures(d, out)
    md = markdown(d, command)
    if names:
        md += "\n## Figures\n\n" + "\n".join(f"![{n}]({n})" for n in names) + "\n"
    write_text(target, md, True)
    return [target, *(out / n for n in names)]


def table(d: Diagnosis) -> Sequence[str]:
    """Lines for the terminal."""
    b, f = d.baseline, d.final
    lines = [f"baseline ({b['model']}): force error {_pct(b['force_error'])}, validation "
             f"{_pct(b['validation_force_error'])}"]
    lines.append("  " + _floor_line(b, "baseline"))
    if d.located:
        lines.append(f"  residual: {d.located.get('summary', '')}")
    for e in d.effects:
        lines.append(f"+ {e['name']}: {_params(e['parameters'])}; force error "
                     f"{_pct(e['force_error'])}, validation {_pct(e['validation_force_error'])}")
        if e.get("description"):
            lines.append(f"  {e['description']}")
    if not d.effects:
        lines.append("no effect met every criterion")
    lines.append(f"final: force error {_pct(f['force_error'])}, validation "
                 f"{_pct(f['validation_force_error'])}")
    lines.append("  " + _floor_line(f, "final"))
    for n in d.not_identifiable:
        lines.append(f"not identifiable: {n['effect']}: {n['reason']}")
    return lines
