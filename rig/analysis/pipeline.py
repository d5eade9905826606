"""Per-test analysis of a recording: steady cycles, kinematics, linear characterisation, fits.

``analyse_recording`` is what ``rig fit`` runs on every file; the on-line fitter runs
``analyse_cycle`` on every cycle as it arrives.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rig.analysis.fitting import FitData, FitResult, fit_model, fit_models
from rig.analysis.linear import LinearCharacterisation, characterise
from rig.analysis.models import Motion
from rig.analysis.signal import SteadyWindow, fourier_kinematics, steady_window
from rig.core.errors import AnalysisError, RecordingError
from rig.recording import Recording

Array = np.ndarray

ALL_MODELS = ("bingham", "biviscous", "hysteretic_biviscous", "nvep", "bouc_wen")


@dataclass(frozen=True)
class CycleAnalysis:
    """The linear characterisation of one steady cycle."""

    index: int
    start: int
    stop: int
    linear: LinearCharacterisation


@dataclass(frozen=True)
class TestAnalysis:
    """Everything rig measures and fits on one sinusoidal test."""

    source: str
    frequency_hz: float
    frequency_nominal_hz: float | None
    amplitude_m: float  # half the peak-to-peak displacement of the steady cycles
    amplitude_nominal_m: float | None
    current_a: float | None
    current_source: str  # "measured" (I_A channel), "nominal" (metadata) or "unknown"
    temperature_c: float | None
    window: SteadyWindow
    x_mid_m: float  # mean position of the steady motion (subtracted from motion.x)
    motion: Motion  # kinematics over the steady window, x about the mid-stroke
    F: Array  # measured force over the steady window (unfiltered)
    cycles: tuple[CycleAnalysis, ...]
    linear: LinearCharacterisation  # over the whole steady window
    fits: dict[str, FitResult] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    #: half the peak-to-peak force over the steady window [N] (kept when F is not: ``rig fit``
    #: returns its results without the arrays)
    peak_force_n: float = math.nan

    @property
    def current_setpoint_a(self) -> float | None:
        """The commanded current (metadata ``current_A``) if known, else the measured one.

        Parameter maps and the zero-field/field split use it: a measured 0 A reads +-1e-4 A.
        """
        nominal = self.metadata.get("current_A")
        try:
            value = float(nominal) if nominal is not None else math.nan
        except (TypeError, ValueError):
            value = math.nan
        return value if math.isfinite(value) else self.current_a

    def to_json(self) -> dict[str, Any]:
        """The per-test entry of ``rig fit --json``."""
        lin = self.linear
        return {
            "source": self.source,
            "frequency_Hz": self.frequency_hz,
            "frequency_nominal_Hz": self.frequency_nominal_hz,
            "current_A": self.current_a,
            "current_source": self.current_source,
            "current_setpoint_A": self.current_setpoint_a,
            "amplitude_m": self.amplitude_m,
            "amplitude_nominal_m": self.amplitude_nominal_m,
            "temperature_C": self.temperature_c,
            "cycles": len(self.cycles),
            "energy_J": lin.energy_J,
            "Ceq_Ns_m": lin.Ceq_Ns_m,
            "Kstorage_N_m": lin.Kstorage_N_m,
            "Kloss_N_m": lin.Kloss_N_m,
            "loss_factor": lin.loss_factor,
            "per_cycle": [
                {"index": c.index, "energy_J": c.linear.energy_J, "Ceq_Ns_m": c.linear.Ceq_Ns_m,
                 "Kstorage_N_m": c.linear.Kstorage_N_m, "Kloss_N_m": c.linear.Kloss_N_m}
                for c in self.cycles
            ],
            "models": {k: r.to_json() for k, r in self.fits.items()},
        }


def _nominal(rec: Recording, key: str, scale: float = 1.0) -> float | None:
    v = rec.meta_float(key)
    return v * scale if v is not None else None


def prepare_test(rec: Recording) -> TestAnalysis:
    """Find the steady cycles, reconstruct the kinematics and characterise the test (no fits)."""
    try:
        win = steady_window(rec.t, rec.x)
    except AnalysisError as err:
        raise RecordingError(rec.source, str(err)) from None
    sl = slice(win.start, win.stop)
    t = rec.t[sl]
    kin = fourier_kinematics(t, rec.x[sl], win.frequency_hz)
    # the models assume motion about the centre of the stroke: remove the mean position
    x_mid = float(kin.coef[0])
    motion = Motion(t, kin.x - x_mid, kin.v, kin.a)
    F = rec.F[sl]
    cycles = []
    for k, (a, b) in enumerate(win.cycles):
        i0, i1 = a - win.start, b - win.start
        # include the first sample of the next cycle when there is one, to close the loop
        j1 = min(i1 + 1, len(t))
        lin = characterise(t[i0:j1], motion.x[i0:j1], kin.v[i0:j1], F[i0:j1], win.frequency_hz)
        cycles.append(CycleAnalysis(k, a, b, lin))
    whole = characterise(t, motion.x, kin.v, F, win.frequency_hz)
    if rec.I is not None:
        current: float | None = float(np.nanmean(rec.I[sl]))
        csrc = "measured"
    else:
        current = rec.meta_float("current_A")
        csrc = "nominal" if current is not None else "unknown"
    if rec.T is not None:
        temp: float | None = float(np.nanmean(rec.T[sl]))
    else:
        temp = rec.meta_float("temperature_C")
    return TestAnalysis(
        source=rec.source, frequency_hz=win.frequency_hz,
        frequency_nominal_hz=_nominal(rec, "frequency_Hz"), amplitude_m=win.amplitude_m,
        amplitude_nominal_m=_nominal(rec, "amplitude_mm", 1e-3), current_a=current,
        current_source=csrc, temperature_c=temp, window=win, x_mid_m=x_mid, motion=motion, F=F,
        cycles=tuple(cycles), linear=whole, metadata=dict(rec.metadata),
        peak_force_n=0.5 * float(np.max(F) - np.min(F)),
    )


def middle_cycle(test: TestAnalysis) -> tuple[Motion, Array]:
    """The kinematics and force of the middle steady cycle of a test."""
    c = test.cycles[len(test.cycles) // 2]
    i0, i1 = c.start - test.window.start, c.stop - test.window.start
    m = test.motion
    return Motion(m.t[i0:i1], m.x[i0:i1], m.v[i0:i1], m.a[i0:i1]), test.F[i0:i1]


def fit_test(
    test: TestAnalysis, models: Sequence[str] = ALL_MODELS, offset: bool = True
) -> TestAnalysis:
    """Fit the models to a prepared test.

    The paper's models are fitted to every steady cycle at once; Bouc-Wen, whose time
    integration is costly, to the middle steady cycle (as the source of the real data did).
    """
    X0 = test.linear.amplitude_m  # fundamental amplitude, as in Ceq of the test (eq 3)
    data = FitData.build(test.motion, test.F, test.frequency_hz, X0)
    fits = fit_models(data, [m for m in models if m != "bouc_wen"], offset)
    if "bouc_wen" in models:
        if len(test.cycles) > 1:
            m1, F1 = middle_cycle(test)
            bw_data = FitData.build(m1, F1, test.frequency_hz, X0)
        else:
            bw_data = data
        fits["bouc_wen"] = fit_model("bouc_wen", bw_data, offset,
                                     fits.get("hysteretic_biviscous"))
    return TestAnalysis(**{**test.__dict__, "fits": {m: fits[m] for m in models}})


def analyse_recording(
    rec: Recording, models: Sequence[str] = ALL_MODELS, offset: bool = True
) -> TestAnalysis:
    """Prepare and fit one recording."""
    return fit_test(prepare_test(rec), models, offset)
