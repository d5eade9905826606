"""On-line identification: one whole cycle in, its characterisation and model fits out.

The engine cuts the sample stream into cycles (:class:`CycleSplitter`) and hands each to
:func:`fit_cycle` in a worker, so acquisition never waits for a fit. Bouc-Wen is not in the
default on-line set: its time integration costs about a second per cycle.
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
