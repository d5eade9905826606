"""On-line identification: one whole cycle in, its characterisation and model fits out.

The engine cuts the sample stream into cycles (:class:`CycleSplitter`) and hands each to
:func:`fit_cycle` in a worker, so acquisition never waits for a fit. Bouc-Wen is not in the
default on-line set: its time integration costs about a second per cycle. Each recorded
cycle's frequency is measured from its mid-level crossings (:func:`estimate_cycle_frequency`);
while settling, the engine compares :func:`cycle_stats` from cycle to cycle (the Ceq of
:func:`rig.analysis.linear.characterise`, the same as the fits report).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rig.analysis.fitting import FitData, FitResult, fit_models
from rig.analysis.linear import LinearCharacterisation, characterise
from rig.analysis.models import PAPER_MODELS, Motion
from rig.analysis.signal import fourier_kinematics, refine_frequency
from rig.core.records import FitRecord

Array = np.ndarray
ONLINE_MODELS: tuple[str, ...] = PAPER_MODELS


@dataclass(frozen=True)
class CycleFit:
    """What the on-line fitter finds in one cycle."""

    frequency_hz: float
    motion: Motion
    linear: LinearCharacterisation
    fits: dict[str, FitResult]
    latency_s: float

    def record(self, test_id: str, cycle_index: int) -> FitRecord:
        """The immutable record the log, the live view and the exporter subscribe to."""
        return FitRecord(
            test_id=test_id, cycle_index=cycle_index, energy_J=self.linear.energy_J,
            Ceq_Ns_m=self.linear.Ceq_Ns_m, Kstorage_N_m=self.linear.Kstorage_N_m,
            Kloss_N_m=self.linear.Kloss_N_m,
            models={k: {"params": dict(r.params), "offset_N": r.offset_N,
                        "force_error": r.force_error, "damping_error": r.damping_error,
                        "converged": r.converged} for k, r in self.fits.items()},
            latency_s=self.latency_s,
        )


def fit_cycle(
    t: Array, x: Array, F: Array, frequency_hz: float,
    models: Sequence[str] = ONLINE_MODELS, offset: bool = True, refine: bool = True,
) -> CycleFit:
    """Characterise and fit one whole cycle (samples from one upward crossing to the next).

    ``frequency_hz`` is the commanded frequency; with ``refine`` the cycle's own frequency is
    measured by a sine fit near it (real drives run off nominal).
    """
    t0 = time.perf_counter()
    t = np.asarray(t, dtype=float)
    f = refine_frequency(t, x, frequency_hz) if refine else frequency_hz
    kin = fourier_kinematics(t, x, f)
    m = Motion(t, kin.x - kin.coef[0], kin.v, kin.a)
    lin = characterise(t, m.x, m.v, F, f)
    data = FitData.build(m, F, f, lin.amplitude_m)
    fits = fit_models(data, list(models), offset) if models else {}
    return CycleFit(f, m, lin, fits, time.perf_counter() - t0)


class CycleSplitter:
    """Cuts a stream of samples into whole cycles at upward crossings of the mid-stroke.

    Feed blocks with :meth:`push`; it returns the (t, x, F, I, T) arrays of every cycle
    completed by the block. The midline is the mean of the last whole cycle (the commanded
    offset at first), so slow drift does not move the cut points.
    """

    def __init__(self, frequency_hz: float, sample_rate_hz: float, midline_m: float = 0.0,
                 min_amplitude_m: float = 0.0) -> None:
        self.period_n = sample_rate_hz / frequency_hz
        self.mid = midline_m
        self.min_amp = min_amplitude_m
        self._buf: list[Array] = []
        self._start: int | None = None

    def push(
        self, t: Array, x: Array, F: Array, I: Array | None = None,  # noqa: E741
        T: Array | None = None,
    ) -> list[dict[str, Array]]:
        """Add samples; return the completed cycles as dicts of arrays (t, x, F, I, T)."""
        n = len(t)
        cols = [t, x, F, I if I is not None else np.full(n, math.nan),
                T if T is not None else np.full(n, math.nan)]
        new = np.column_stack(cols)
        self._buf.append(new)
        data = np.concatenate(self._buf) if len(self._buf) > 1 else new
        xs = data[:, 1] - self.mid
        up = np.flatnonzero((xs[:-1] < 0.0) & (xs[1:] >= 0.0)) + 1
        out: list[dict[str, Array]] = []
        start = self._start
        for u in up:
            if start is None:
                start = int(u)
                continue
            length = u - start
            if abs(length - self.period_n) > 0.1 * self.period_n:
                start = int(u)  # not a whole cycle (ramp, glitch): restart from here
                continue
            seg = data[start:u]
            amp = 0.5 * float(seg[:, 1].max() - seg[:, 1].min())
            if amp >= self.min_amp:
                out.append({"t": seg[:, 0], "x": seg[:, 1], "F": seg[:, 2], "I": seg[:, 3],
                            "T": seg[:, 4]})
                self.mid = float(np.mean(seg[:, 1]))
            start = int(u)
        # keep only what an unfinished cycle needs
        keep_from = start if start is not None else max(0, len(data) - 1)
        self._buf = [data[keep_from:]]
        self._start = 0 if start is not None else None
        return out


@dataclass(frozen=True)
class CycleStats:
    """What settling compares from cycle to cycle."""

    amplitude_m: float
    force_pp_n: float
    ceq_ns_m: float


def cycle_stats(t: Array, x: Array, F: Array, frequency_hz: float) -> CycleStats:
    """Displacement amplitude (fundamental), peak-to-peak force and Ceq (eq 3) of one cycle."""
    t = np.asarray(t, dtype=float)
    kin = fourier_kinematics(t, x, frequency_hz)
    lin = characterise(t, kin.x - kin.coef[0], kin.v, F, frequency_hz)
    ceq = lin.Ceq_Ns_m if math.isfinite(lin.Ceq_Ns_m) else 0.0
    return CycleStats(lin.amplitude_m, float(np.max(F) - np.min(F)), ceq)


@dataclass(frozen=True)
class FrequencyEstimate:
    """A cycle's frequency, or the nominal one when it could not be measured (``why``)."""

    frequency_hz: float
    measured: bool
    why: str = ""


def estimate_cycle_frequency(t: Array, x: Array, nominal_hz: float, points: int = 6,
                             tolerance: float = 0.02) -> FrequencyEstimate:
    """The frequency of one whole cycle from its two mid-level crossings.

    The cycle runs from an upward crossing of its mean level to just before the next one;
    each crossing is placed by a straight line through the ``points`` samples at that end.
    A cycle too short for that, with no upward slope at an end, or whose estimate is more than
    ``tolerance`` off ``nominal_hz`` (a malformed cycle) gets ``nominal_hz``, not measured.
    """
    k = min(points, len(t) // 4)
    if k < 2:
        return FrequencyEstimate(nominal_hz, False, f"a cycle of {len(t)} samples is too short")
    m = float(np.mean(x))

    def crossing(ts: Array, xs: Array) -> float:
        slope, icpt = np.polyfit(ts - ts[0], xs, 1)
        return float(ts[0] + (m - icpt) / slope) if slope > 0 else math.nan

    span = crossing(t[-k:], x[-k:]) - crossing(t[:k], x[:k])
    f = 1.0 / span if span > 0 else math.nan  # nan > 0 is False too
    if not math.isfinite(f):
        return FrequencyEstimate(nominal_hz, False, "no upward mid-level crossing at an end")
    if abs(f / nominal_hz - 1.0) >= tolerance:
        return FrequencyEstimate(nominal_hz, False, f"the crossings give {f:.4g} Hz, more than "
                                 f"{100 * tolerance:g} % off the nominal {nominal_hz:g} Hz")
    return FrequencyEstimate(f, True)


def cycle_frequency(t: Array, x: Array, nominal_hz: float, points: int = 6) -> float:
    """:func:`estimate_cycle_frequency`, its frequency only (``nominal_hz`` on a fallback)."""
    return estimate_cycle_frequency(t, x, nominal_hz, points).frequency_hz
