"""Settling: when the response to a new setpoint is steady.

Steady: a cycle's amplitude, peak-to-peak force and Ceq are each within the tolerance of the
cycle before it, after at least ``min_cycles`` cycles.
"""

from __future__ import annotations

import numpy as np

from rig.analysis.online import CycleStats, cycle_stats

__all__ = ["Settler"]


def _rel(a: float, b: float) -> float:
    scale = max(abs(a), abs(b))
    return abs(a - b) / scale if scale > 0 else 0.0


class Settler:
    """Follows the cycles of one ``Settle`` step (:meth:`push` each whole cycle)."""

    def __init__(self, min_cycles: int = 0, tolerance: float = 0.02) -> None:
        self.min_cycles = min_cycles
        self.tolerance = tolerance
        self.seen = 0
        self.steady = min_cycles == 0
        self._prev: CycleStats | None = None

    def push(self, t: np.ndarray, x: np.ndarray, F: np.ndarray, frequency_hz: float) -> bool:
        """Take one cycle; returns whether the response is now steady."""
        stats = cycle_stats(t, x, F, frequency_hz)
        self.seen += 1
        prev, self._prev = self._prev, stats
        if prev is not None and self.seen >= self.min_cycles:
            tol = self.tolerance
            if (_rel(stats.amplitude_m, prev.amplitude_m) < tol
                    and _rel(stats.force_pp_n, prev.force_pp_n) < tol
                    and _rel(stats.ceq_ns_m, prev.ceq_ns_m) < tol):
                self.steady = True
        return self.steady
