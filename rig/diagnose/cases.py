"""Per-test data for the diagnosis: the steady window of a recording, ready for model evaluation.

A :class:`Case` holds what every candidate effect needs from one test, computed once:

* the kinematics of the steady window (``x`` about mid-stroke, ``v``, ``a``) and the Fourier
  series they come from, so they can be evaluated at shifted times (a force-channel delay);
* the measured force, its smoothed time derivative (compliance, low-pass inversion) and eq (27)'s
  normaliser ``fmax``;
* the within-test heating regressors: the body temperature change when a temperature channel
  is recorded (a straight line fitted over the window), and the dissipated energy otherwise;
* the current over the window (current-step tests), the run order, and the baseline NVEP fit in
  the compiled fitter's coordinates ``q = (Kve, Cve, Cvi, Fc, ln vy, ln eps_y, ln eps_c, F0)``.

:func:`load_cases` reads recordings (files, folders or a campaign log) into cases, fitting the
baseline per test (``rig fit``'s NVEP fit, seeded by the hysteretic biviscous fit as always).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

from rig.analysis.fitting import FitData, FitResult, ceq_weights, fit_model
from rig.analysis.models import Motion
from rig.analysis.pipeline import TestAnalysis, prepare_test
from rig.analysis.reversal import travel_since_reversal
from rig.analysis.signal import fourier_kinematics
from rig.core.errors import InputError, RecordingError
from rig.inputs import read_inputs
from rig.recording import Recording

Array = np.ndarray

#: a test whose coil current moves by more than this within the window is a current-step test
STEP_CURRENT_A = 0.05


@dataclass
class Case:
    """One test prepared for the diagnosis (SI units)."""

    source: str
    kind: str  # "steady" (constant current) or "step" (the current changes within the window)
    frequency_hz: float
    current_a: float | None
    amplitude_m: float
    run_index: float | None
    t: Array
    x: Array
    v: Array
    a: Array
    F: Array
    Fdot: Array  # dF/dt over ~4 ms (the low-pass inversion)
    Fdot_smooth: Array  # dF/dt over ~8 ms (the compliance's rod velocity: noise matters more)
    fmax: float
    coef: Array  # Fourier coefficients of x about mid-stroke: [c, drift, a1, b1, a2, b2, ...]
    t_mid: float
    heat: Array  # within-test heating regressor (K when ``heat_unit`` is "K", J when "J")
    heat_unit: str
    current_t: Array | None  # coil current over the window [A], when recorded
    ceq_w: Array  # Ceq = ceq_w @ F (eqs 2-3)
    Ceq: float
    noise_n: float  # robust estimate of the force noise [N] (from second differences)
    analysis: TestAnalysis
    q0: Array  # baseline NVEP in the compiled fitter's coordinates
    lower: Array
    upper: Array
    baseline: FitResult
    metadata: dict[str, Any] = field(default_factory=dict)
    record_s: float = math.nan  # duration of the whole recording (heating between tests)
    mean_temperature_c: float | None = None  # over the steady window, when recorded
    _harm: tuple[Array, Array, Array] | None = field(default=None, repr=False)
    _rev: tuple[Array, Array] | None = field(default=None, repr=False)
    _kin: tuple[float, Array, Array, Array] | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        """Samples in the steady window."""
        return len(self.t)

    @property
    def dt(self) -> float:
        """Sample interval [s]."""
        return float(np.median(np.diff(self.t)))

    @property
    def omega(self) -> float:
        """Angular drive frequency [rad/s]."""
        return 2.0 * math.pi * self.frequency_hz

    def kinematics_at(
        self, shift_s: float, idx: Array | slice | None = None
    ) -> tuple[Array, Array, Array]:
        """X (about mid-stroke), v, a of the Fourier series at ``t - shift_s``.

        Uses the cached harmonic matrices: ``cos k w (t - d)`` expands into the cached
        ``cos k w t`` and ``sin k w t`` columns, so a shift costs two matrix-vector products.
        """
        if self._kin is None or self._kin[0] != shift_s:
            # every sample at this shift, kept: the candidates beside a delay in the model ask
            # for the same shift thousands of times, on one part of the test or another
            self._kin = (shift_s, *self._kinematics(shift_s))
        sel = slice(None) if idx is None else idx
        _d, x, v, acc = self._kin
        return x[sel].copy(), v[sel].copy(), acc[sel].copy()  # the caller's to change

    def _kinematics(self, shift_s: float) -> tuple[Array, Array, Array]:
        if self._harm is None:
            k = np.arange(1, (len(self.coef) - 2) // 2 + 1)
            ph = np.outer(self.t, k * self.omega)
            self._harm = (np.cos(ph), np.sin(ph), k)
        C, S, k = self._harm
        a, b = self.coef[2::2], self.coef[3::2]
        kw = k * self.omega
        cd, sd = np.cos(kw * shift_s), np.sin(kw * shift_s)
        al = a * cd - b * sd  # x(t - d) = sum al_k cos(k w t) + be_k sin(k w t)
        be = a * sd + b * cd
        x = C @ al + S @ be + self.coef[1] * (self.t - shift_s - self.t_mid)
        v = C @ (kw * be) - S @ (kw * al) + self.coef[1]
        acc = -(C @ (kw * kw * al) + S @ (kw * kw * be))
        return x, v, acc

    @property
    def vmax(self) -> float:
        """Peak speed of the window [m/s]."""
        return float(np.max(np.abs(self.v))) if self.n else 0.0

    def reversal_travel(self) -> tuple[Array, Array]:
        """Travel since the last reversal [m] and the direction since it (+-1), per sample.

        From the rod's position: a reversal is an extreme past which it moves back by more
        than 0.5 % of the amplitude (noise makes none); the window is taken as periodic
        before its first extreme (it holds whole cycles).
        """
        if self._rev is None:
            h = max(0.005 * abs(self.amplitude_m), 1e-6)
            self._rev = travel_since_reversal(self.x, h)
        return self._rev

    def label(self) -> str:
        """Short description: current and frequency."""
        cur = "?" if self.current_a is None else f"{self.current_a:.2f} A"
        return f"{Path(self.source).name} ({cur}, {self.frequency_hz:.3g} Hz)"


def series(coef: Array, t: Array, t_mid: float, omega: float) -> tuple[Array, Array, Array]:
    """Evaluate ``x = c + d (t - t_mid) + sum a_k cos(k w t) + b_k sin(k w t)`` and derivatives."""
    K = (len(coef) - 2) // 2
    x = np.full_like(t, coef[0]) + coef[1] * (t - t_mid)
    v = np.full_like(t, coef[1])
    a = np.zeros_like(t)
    for k in range(1, K + 1):
        ak, bk = coef[2 * k], coef[2 * k + 1]
        kw = k * omega
        c, s = np.cos(kw * t), np.sin(kw * t)
        x += ak * c + bk * s
        v += kw * (-ak * s + bk * c)
        a += -kw * kw * (ak * c + bk * s)
    return x, v, a


def force_derivative(t: Array, F: Array, span_s: float = 0.004) -> Array:
    """dF/dt by a cubic Savitzky-Golay filter over about ``span_s`` (at least 5 samples)."""
    dt = float(np.median(np.diff(t)))
    w = max(5, round(span_s / dt) | 1)
    if w > len(F):
        w = len(F) if len(F) % 2 else len(F) - 1
    if w < 5:
        return np.gradient(F, dt)
    return np.asarray(savgol_filter(F, w, 3, deriv=1, delta=dt, mode="interp"))


def nvep_coordinates(fit: FitResult) -> Array:
    """A FitResult of NVEP in the compiled fitter's coordinates."""
    p = fit.params
    return np.array([p["Kve"], p["Cve"], p["Cvi"], p["Fc"], math.log(p["vy"]),
                     math.log(p["eps_y"]), math.log(p["eps_c"]), fit.offset_N])


def nvep_bounds(v: Array) -> tuple[Array, Array]:
    """Box bounds of the NVEP coordinates, as ``rig fit`` uses them."""
    vmax = float(np.max(np.abs(v)))
    lower = np.array([0.0, 0.0, 0.0, 0.0, math.log(1e-4 * vmax), math.log(1e-5 * vmax),
                      math.log(1e-5 * vmax), -np.inf])
    upper = np.array([np.inf] * 4 + [math.log(2.0 * vmax), math.log(vmax), math.log(vmax),
                      np.inf])
    return lower, upper


def _heat(rec: Recording, sl: slice, t: Array, F: Array, v: Array) -> tuple[Array, str]:
    """Within-test heating regressor: temperature change (K) if recorded, else energy (J)."""
    if rec.T is not None:
        T = rec.T[sl]
        ok = np.isfinite(T)
        if ok.sum() >= 4:
            tm = float(t.mean())
            A = np.column_stack([np.ones(int(ok.sum())), t[ok] - tm])
            coef, *_ = np.linalg.lstsq(A, T[ok], rcond=None)
            return coef[1] * (t - tm), "K"
    p = F * v
    E = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))])
    return E - E.mean(), "J"


def make_case(rec: Recording) -> Case:
    """Prepare one recording: steady window, kinematics, derivatives and the baseline fit."""
    test = prepare_test(rec)
    win = test.window
    sl = slice(win.start, win.stop)
    m = test.motion
    kind = "steady"
    I_all = rec.I
    if rec.metadata.get("kind") == "current_step" or (
            I_all is not None and float(np.ptp(I_all[:win.stop])) > STEP_CURRENT_A):
        kind = "step"
        spc = 1.0 / (test.frequency_hz * float(np.median(np.diff(rec.t))))
        if 0 < win.start <= spc + 2:
            # a step recorded from the switch: the steady window starts at the first whole
            # cycle and would miss the transient, which is the point of the test
            sl = slice(0, win.stop)
            k0 = fourier_kinematics(rec.t[sl], rec.x[sl], test.frequency_hz)
            xm = float(k0.coef[0])
            m = Motion(rec.t[sl], k0.x - xm, k0.v, k0.a)
    kin = fourier_kinematics(m.t, m.x, test.frequency_hz)
    t_mid = float(m.t.mean())
    F = np.ascontiguousarray(rec.F[sl], dtype=float)
    current_t = None if rec.I is None else np.asarray(rec.I[sl], dtype=float)
    heat, unit = _heat(rec, sl, m.t, F, m.v)
    X0 = test.linear.amplitude_m
    data = FitData.build(m, F, test.frequency_hz, X0)
    hbv = fit_model("hysteretic_biviscous", data)
    base = fit_model("nvep", data, hbv=hbv)
    lower, upper = nvep_bounds(m.v)
    w = ceq_weights(m, test.frequency_hz, X0)
    run = rec.meta_float("run_index")
    d2 = np.diff(F, 2)
    noise = float(np.median(np.abs(d2 - np.median(d2)))) * 1.4826 / math.sqrt(6.0)
    return Case(
        source=rec.source, kind=kind, frequency_hz=test.frequency_hz, current_a=test.current_a,
        amplitude_m=test.amplitude_m, run_index=run, t=np.ascontiguousarray(m.t),
        x=np.ascontiguousarray(m.x), v=np.ascontiguousarray(m.v), a=np.ascontiguousarray(m.a),
        F=F, Fdot=force_derivative(m.t, F), Fdot_smooth=force_derivative(m.t, F, 0.008),
        fmax=float(np.max(np.abs(F))), coef=kin.coef,
        t_mid=t_mid, heat=heat, heat_unit=unit, current_t=current_t, ceq_w=w, Ceq=float(w @ F),
        noise_n=noise, analysis=test, q0=nvep_coordinates(base), lower=lower, upper=upper,
        baseline=base, metadata=dict(rec.metadata),
        record_s=float(rec.t[-1] - rec.t[0]) if len(rec.t) > 1 else math.nan,
        mean_temperature_c=_mean_temperature(rec, sl),
    )


def _mean_temperature(rec: Recording, sl: slice) -> float | None:
    """The recorded temperature's mean over the steady window (None: not recorded)."""
    if rec.T is None:
        return None
    T = np.asarray(rec.T[sl], dtype=float)
    T = T[np.isfinite(T)]
    return float(T.mean()) if len(T) else None


def load_cases(
    paths: Sequence[str | os.PathLike[str]], skipped: list[dict[str, str]] | None = None
) -> list[Case]:
    """Read and prepare every sinusoidal test under ``paths``.

    A file that is not a sinusoidal test (a chirp, an earthquake record) is passed over and
    listed in ``skipped`` when it came from a folder; a file named explicitly must analyse.
    """
    inputs = read_inputs(paths)
    explicit = inputs.explicit
    if skipped is not None:
        skipped.extend(inputs.skipped)
    cases = []
    for rec in inputs.recordings:
        try:
            cases.append(make_case(rec))
        except RecordingError as err:
            if rec.source in explicit:
                raise
            if skipped is not None:
                skipped.append({"source": rec.source, "reason": err.problem})
    if not cases:
        raise InputError("no sinusoidal test could be analysed in " + ", ".join(map(str, paths)))
    return cases
