"""The noise floor of a model: how much of its residual repeats from cycle to cycle.

The residual of each steady test is cut into its whole cycles and phase-averaged (every cycle
resampled onto a common phase grid by linear interpolation over its own samples). With ``K``
cycles, the mean cycle ``m`` and the deviations ``d_k = r_k - m``:

* the **non-repeatable** part has the variance ``s2 = sum_k |d_k|^2 / ((K - 1) M)`` over the
  ``M`` phase points: noise, and anything that changes from one cycle to the next;
* the **repeatable** part is the mean cycle with the noise it still carries removed:
  ``max(mean(m^2) - s2 / K, 0)``: the physics a model could still explain.

Both are RMS values over the test's largest measured force (the normalisation of eq 27), and
means over the tests that have two or more whole cycles. A model whose repeatable error is
near zero has explained everything that repeats; the non-repeatable error is what no model of
the cycle can remove.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rig.diagnose.cases import Case

Array = np.ndarray


def cycle_split(case: Case, residual: Array) -> tuple[float, float] | None:
    """(repeatable, non-repeatable) RMS of one test's residual over its peak force."""
    cyc = case.analysis.cycles
    if len(cyc) < 2 or not case.fmax > 0:
        return None
    w0 = case.analysis.window.start
    spans = [(c.start - w0, c.stop - w0) for c in cyc]
    spans = [(a, b) for a, b in spans if 0 <= a and b <= len(residual) and b - a >= 8]
    if len(spans) < 2:
        return None
    m = min(b - a for a, b in spans)
    grid = np.linspace(0.0, 1.0, m, endpoint=False)
    rows = []
    for a, b in spans:
        seg = residual[a:b]
        ph = np.arange(b - a) / (b - a)
        rows.append(np.interp(grid, ph, seg))
    R = np.array(rows)
    k = len(R)
    mean = R.mean(axis=0)
    s2 = float(np.sum((R - mean) ** 2)) / ((k - 1) * m)
    rep2 = max(float(np.mean(mean * mean)) - s2 / k, 0.0)
    return math.sqrt(rep2) / case.fmax, math.sqrt(s2) / case.fmax


def mean_split(cases: Sequence[Case], residuals: Sequence[Array]) -> tuple[float, float] | None:
    """Mean (repeatable, non-repeatable) force error over the tests with two whole cycles.

    None where no test has two.
    """
    parts = [cycle_split(c, r) for c, r in zip(cases, residuals, strict=True)]
    ok = [p for p in parts if p is not None]
    if not ok:
        return None
    return float(np.mean([p[0] for p in ok])), float(np.mean([p[1] for p in ok]))


def noise_floor(cases: Sequence[Case], residuals: Sequence[Array]) -> dict[str, float | None]:
    """Mean repeatable and non-repeatable force errors over the tests (:func:`mean_split`)."""
    rep = mean_split(cases, residuals)
    return {"repeatable_force_error": None if rep is None else rep[0],
            "non_repeatable_force_error": None if rep is None else rep[1]}
