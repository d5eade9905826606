"""What a run did: :class:`RunSummary`, the engine's return value (the log has the details)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rig.core.events import STOP_KINDS
from rig.core.records import EventRecord
from rig.engine.options import Outcome

__all__ = ["RunSummary"]


@dataclass
class RunSummary:
    """What a run did (the engine's return value; the log has the details).

    ``late_fits`` counts fits that came back after their test had ended (each one is also a
    ``late_fit`` event); ``frequency_fallbacks`` counts recorded cycles whose frequency could
    not be measured (each one a ``frequency_fallback`` event).
    """

    outcome: Outcome = "completed"
    reason: str = ""
    planned: int = 0
    completed: list[str] = field(default_factory=list)
    incomplete: list[str] = field(default_factory=list)
    cycles: int = 0
    fits: int = 0
    fit_failures: int = 0
    late_fits: int = 0
    frequency_fallbacks: int = 0
    fit_latencies_s: list[float] = field(default_factory=list)
    fit_compute_s: list[float] = field(default_factory=list)
    fit_periods_s: list[float] = field(default_factory=list)
    samples: int = 0
    lost_frames: int = 0
    crc_errors: int = 0
    events: list[EventRecord] = field(default_factory=list)
    safe_state_confirmed: bool = True
    safe_state_errors: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    stop_signal: int | None = None

    def latency_percentile(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of the fit latency [s] (nan with no fits)."""
        if not self.fit_latencies_s:
            return math.nan
        return float(np.percentile(self.fit_latencies_s, q))

    @property
    def trips(self) -> list[EventRecord]:
        """The events that stopped a test (trip, fault, interrupt, error)."""
        return [e for e in self.events if e.kind in STOP_KINDS]
