"""Where does a residual live? Decomposition by test, by phase of the cycle, by harmonic, in time.

:func:`locate` takes per-test residuals (recording minus model, or a model change) and splits
their energy (sum of squares) into shares:

* **by test**: each test's share, and the rank correlation of the per-test RMS with the current,
  the frequency and the run order;
* **by phase**: near the reversals (|v| below the test's yield velocity: the preyield region)
  against the postyield stroke; compression (v > 0) against extension; the middle, inner and
  outer thirds of the stroke;
* **by harmonic** (a least-squares Fourier series of the drive frequency per test): the offset,
  the fundamental in phase with the displacement and with the velocity, the even harmonics, the
  odd harmonics from the 3rd up, and what no harmonic holds (noise, drift);
* **in time**: the share of the first and last thirds of each test, and the RMS trend over the
  run order.

Shares are fractions of the total energy; :func:`describe` puts the largest into words.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from rig.diagnose.cases import Case

Array = np.ndarray


def _harmonics(case: Case, r: Array, K: int) -> dict[str, float]:
    """Energy of r in the offset, fundamental (x- and v-phase), even and odd harmonics.

    The steady window spans whole cycles, so the harmonics are (nearly) orthogonal: the
    coefficients are plain projections (no least-squares solve).
    """
    t = case.t
    n = len(t)
    ph = np.outer(t, np.arange(1, K + 1) * case.omega)
    C, S = np.cos(ph), np.sin(ph)
    a = (2.0 / n) * (C.T @ r)
    b = (2.0 / n) * (S.T @ r)
    energy = 0.25 * n * (a * a + b * b) * 2.0  # n/2 (a^2 + b^2) per harmonic
    mean = float(np.mean(r))
    out = {"offset": n * mean * mean}
    # the fundamental split into the parts in phase with x and with v
    ax, bx = (2.0 / n) * float(C[:, 0] @ case.x), (2.0 / n) * float(S[:, 0] @ case.x)
    nx = math.hypot(ax, bx) or 1.0
    along = (a[0] * ax + b[0] * bx) / nx
    out["fundamental_x"] = 0.5 * n * along * along
    out["fundamental_v"] = max(float(energy[0]) - out["fundamental_x"], 0.0)
    k = np.arange(1, K + 1)
    out["even"] = float(energy[(k % 2 == 0)].sum())
    out["odd_higher"] = float(energy[(k % 2 == 1) & (k > 1)].sum())
    out["unstructured"] = max(float(r @ r) - sum(out.values()), 0.0)
    return out


def _rank(a: Sequence[float], b: Sequence[float]) -> float | None:
    a_, b_ = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a_) & np.isfinite(b_)
    if ok.sum() < 4 or np.ptp(a_[ok]) == 0 or np.ptp(b_[ok]) == 0:
        return None
    rho = spearmanr(a_[ok], b_[ok]).statistic
    return float(rho) if np.isfinite(rho) else None


def locate(cases: Sequence[Case], resid: Sequence[Array], harmonics: int = 25) -> dict[str, Any]:
    """Shares of the residual energy by test, phase, harmonic and time (see the module)."""
    total = float(sum(float(r @ r) for r in resid))
    if total <= 0:
        total = 1e-300
    phase = {"preyield": 0.0, "postyield": 0.0, "compression": 0.0, "extension": 0.0,
             "stroke_middle": 0.0, "stroke_inner": 0.0, "stroke_ends": 0.0}
    harm = {"offset": 0.0, "fundamental_x": 0.0, "fundamental_v": 0.0, "even": 0.0,
            "odd_higher": 0.0, "unstructured": 0.0}
    early = late = 0.0
    noise = 0.0
    per_test: list[dict[str, Any]] = []
    for case, r in zip(cases, resid, strict=True):
        e2 = r * r
        vy = math.exp(float(case.q0[4]))
        pre = np.abs(case.v) < vy
        phase["preyield"] += float(e2[pre].sum())
        phase["postyield"] += float(e2[~pre].sum())
        phase["compression"] += float(e2[case.v > 0].sum())
        phase["extension"] += float(e2[case.v <= 0].sum())
        X = float(np.max(np.abs(case.x))) or 1.0
        u = np.abs(case.x) / X
        phase["stroke_middle"] += float(e2[u < 1 / 3].sum())
        phase["stroke_inner"] += float(e2[(u >= 1 / 3) & (u < 2 / 3)].sum())
        phase["stroke_ends"] += float(e2[u >= 2 / 3].sum())
        spc = 1.0 / (case.frequency_hz * case.dt)
        K = int(max(1, min(harmonics, spc // 4)))
        for k, v in _harmonics(case, r, K).items():
            harm[k] += v
        third = max(1, case.n // 3)
        early += float(e2[:third].sum())
        late += float(e2[-third:].sum())
        noise += case.n * case.noise_n**2
        per_test.append({"source": case.source, "current_A": case.current_a,
                         "frequency_Hz": case.frequency_hz, "run_index": case.run_index,
                         "share": float(e2.sum()) / total,
                         "rms_N": math.sqrt(float(e2.mean()))})
    rms = [float(p["rms_N"]) for p in per_test]
    trend = {
        "current": _rank([c.current_a if c.current_a is not None else math.nan for c in cases],
                         rms),
        "frequency": _rank([c.frequency_hz for c in cases], rms),
        "run_order": _rank([c.run_index if c.run_index is not None else math.nan for c in cases],
                           rms),
    }
    top = sorted(per_test, key=lambda p: -float(p["share"]))[:5]
    return {
        "energy_N2": total,
        "noise_share": min(noise / total, 1.0),
        "phase": {k: v / total for k, v in phase.items()},
        "harmonic": {k: v / total for k, v in harm.items()},
        "time": {"first_third": early / total, "last_third": late / total},
        "rank_correlation": trend,
        "tests": top,
    }


_PHASE_WORDS = {
    "preyield": "near the reversals (preyield)",
    "postyield": "on the postyield stroke",
}
_HARM_WORDS = {
    "offset": "a constant offset",
    "fundamental_x": "the fundamental in phase with the displacement (a stiffness)",
    "fundamental_v": "the fundamental in phase with the velocity (a damping)",
    "even": "even harmonics (compression and extension differ)",
    "odd_higher": "odd higher harmonics (the shape of the yield)",
    "unstructured": "no harmonic (noise or slow drift)",
}


def describe(loc: dict[str, Any]) -> str:
    """One or two sentences naming where most of the energy is."""
    h = loc["harmonic"]
    ph = loc["phase"]
    parts = []
    hk = max(h, key=lambda k: h[k])
    parts.append(f"{100 * h[hk]:.0f}% in {_HARM_WORDS[hk]}")
    pk = "preyield" if ph["preyield"] >= ph["postyield"] else "postyield"
    parts.append(f"{100 * ph[pk]:.0f}% {_PHASE_WORDS[pk]}")
    comp = ph["compression"]
    if abs(comp - 0.5) > 0.15:
        side = "compression" if comp > 0.5 else "extension"
        parts.append(f"{100 * max(comp, 1 - comp):.0f}% on the {side} stroke")
    ends = ph["stroke_ends"]
    if ends > 0.6:
        parts.append(f"{100 * ends:.0f}% in the outer thirds of the stroke")
    elif ph["stroke_middle"] > 0.6:
        parts.append(f"{100 * ph['stroke_middle']:.0f}% in the middle third of the stroke")
    trends = []
    for k, v in loc["rank_correlation"].items():
        if v is not None and abs(v) >= 0.6:
            trends.append(f"{'grows' if v > 0 else 'falls'} with {k.replace('_', ' ')} "
                          f"(rank correlation {v:+.2f})")
    t = loc["time"]
    if t["first_third"] > 1.5 * t["last_third"] or t["last_third"] > 1.5 * t["first_third"]:
        trends.append(f"changes within tests (first third {100 * t['first_third']:.0f}%, last "
                      f"third {100 * t['last_third']:.0f}%)")
    text = "; ".join(parts)
    if trends:
        text += "; it " + " and ".join(trends)
    return text + "."
