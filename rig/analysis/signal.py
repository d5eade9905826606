"""Signal conditioning for sinusoidal dyno tests.

* :func:`estimate_frequency` measures the excitation frequency from the displacement.
* :func:`steady_window` finds the steady part of a record (rest periods, ramp-in and ramp-out
  cycles and offsets excluded) and :func:`segment_cycles` cuts it into whole cycles.
* :func:`fourier_kinematics` fits a periodic Fourier series (plus offset and linear drift) to the
  displacement and differentiates it analytically for velocity and acceleration (paper section
  III). The force is never filtered.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from rig.core.errors import AnalysisError

Array = np.ndarray


def _rough_frequency(t: Array, x: Array) -> float:
    """Dominant frequency of x from a zero-padded FFT peak (DC excluded)."""
    dt = float(np.median(np.diff(t)))
    xc = x - np.mean(x)
    n = len(xc)
    nfft = 1 << math.ceil(math.log2(max(n, 8) * 4))
    spec = np.abs(np.fft.rfft(xc * np.hanning(n), nfft))
    freqs = np.fft.rfftfreq(nfft, dt)
    lo = max(1, int(np.searchsorted(freqs, 1.5 / (t[-1] - t[0]))))
    if lo >= len(spec) - 1:
        return 0.0
    k = lo + int(np.argmax(spec[lo:]))
    return float(freqs[k])


def _sine_fit_rss(t: Array, x: Array, f: float) -> float:
    w = 2.0 * math.pi * f
    A = np.column_stack([np.ones_like(t), t - t.mean(), np.cos(w * t), np.sin(w * t)])
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    r = x - A @ coef
    return float(r @ r)


def refine_frequency(t: Array, x: Array, f0: float) -> float:
    """Least-squares sine-fit frequency near ``f0`` (offset and drift allowed)."""
    span = t[-1] - t[0]
    df = 0.5 / span
    res = minimize_scalar(
        lambda f: _sine_fit_rss(t, x, f), bounds=(f0 - df, f0 + df), method="bounded",
        options={"xatol": 1e-7 * f0},
    )
    return float(res.x)


def envelope(t: Array, x: Array, f: float) -> tuple[Array, Array]:
    """Local mean and fundamental amplitude of x, both averaged over one period."""
    dt = float(np.median(np.diff(t)))
    n = max(3, round(1.0 / (f * dt)))
    kernel = np.ones(min(n, len(x)))
    norm = np.convolve(np.ones(len(x)), kernel, mode="same")  # fewer samples near the ends
    mid = np.convolve(x, kernel, mode="same") / norm
    ph = np.exp(-2j * math.pi * f * t)
    z = np.convolve((x - mid) * ph, kernel, mode="same") / norm
    return mid, 2.0 * np.abs(z)


def _with_record_ends(t: Array, x: Array, mid: Array, up: Array, period: float) -> list[int]:
    """The upward crossings, plus the record's first and last sample where they are crossings.

    A record cut at phase zero (an export, ``rig sim record``) starts and ends on a crossing
    that the two-sample test cannot see, and the running midline is biased within half a
    period of either end. Its first sample counts as a crossing when the next crossing is one
    period later and the sample sits on the midline of the first whole cycle, rising; its last
    sample likewise (as the exclusive end of the cycle before it, like every other crossing).
    """
    bounds = [int(k) for k in up]
    if not bounds:
        return bounds
    def on_midline(k: int, ref: int, rising_from: int) -> bool:
        level = mid[ref]
        seg = x[min(k, ref):max(k, ref) + 1]
        amp = 0.5 * float(seg.max() - seg.min())
        return (amp > 0.0 and abs(float(x[k] - level)) <= 0.1 * amp
                and float(x[rising_from + 1] - x[rising_from]) > 0.0)
    a = bounds[0]
    if a > 1 and abs((t[a] - t[0]) - period) <= 0.03 * period and on_midline(0, a, 0):
        bounds.insert(0, 0)
    b, last = bounds[-1], len(t) - 1
    if (last - b > 1 and abs((t[last] - t[b]) - period) <= 0.03 * period
            and on_midline(last, b, last - 1)):
        bounds.append(last)
    return bounds


@dataclass(frozen=True)
class SteadyWindow:
    """The steady part of a sinusoidal record and its whole cycles."""

    frequency_hz: float
    amplitude_m: float
    cycles: tuple[tuple[int, int], ...]  # (start, stop) sample index, stop exclusive
    periodicity: float  # fraction of the displacement variance at the fundamental

    @property
    def start(self) -> int:
        """First sample of the first steady cycle."""
        return self.cycles[0][0]

    @property
    def stop(self) -> int:
        """One past the last sample of the last steady cycle."""
        return self.cycles[-1][1]


def steady_window(
    t: Array, x: Array, amplitude_tol: float = 0.03, min_periodicity: float = 0.85
) -> SteadyWindow:
    """Find the whole steady cycles of a sinusoidal displacement record.

    Cycles start at upward crossings of the local midline. A cycle is steady when its amplitude
    is within ``amplitude_tol`` of the plateau amplitude and its period within 2 % of the median;
    ramp-in, ramp-out and rest are thereby excluded. Raises :class:`AnalysisError` for a record
    that is not periodic or holds less than one whole steady cycle.
    """
    if len(t) < 16:
        raise AnalysisError("record too short to analyse (fewer than 16 samples)")
    f0 = _rough_frequency(t, x)
    if f0 <= 0.0:
        raise AnalysisError("record holds less than one whole cycle of motion")
    mid, amp = envelope(t, x, f0)
    amax = float(np.percentile(amp, 99))
    moving = amp > 0.5 * amax
    if not np.any(moving):
        raise AnalysisError("no motion found in the displacement channel")
    idx = np.flatnonzero(moving)
    sl = slice(int(idx[0]), int(idx[-1]) + 1)
    f = refine_frequency(t[sl], x[sl], f0)
    mid, amp = envelope(t, x, f)
    # periodicity: share of detrended variance explained by the fundamental in the moving span
    xs = x[sl] - mid[sl]
    w = 2.0 * math.pi * f
    B = np.column_stack([np.cos(w * t[sl]), np.sin(w * t[sl])])
    coef, *_ = np.linalg.lstsq(B, xs, rcond=None)
    var = float(xs @ xs)
    periodicity = 1.0 - float(np.sum((xs - B @ coef) ** 2)) / var if var > 0 else 0.0
    if periodicity < min_periodicity:
        raise AnalysisError(
            f"not a sinusoidal test: a sine at {f:.3g} Hz explains only "
            f"{100 * periodicity:.0f}% of the displacement variance (need "
            f"{100 * min_periodicity:.0f}%)"
        )
    # within half a period of either end the running mean sees part of a cycle only: hold the
    # midline there at its last unbiased value, so no crossing is invented near the ends
    half = round(0.5 / (f * float(np.median(np.diff(t)))))
    if 0 < half < len(mid) // 2:
        mid = mid.copy()
        mid[:half] = mid[half]
        mid[-half:] = mid[-half - 1]
    y = x - mid
    up = np.flatnonzero((y[:-1] < 0.0) & (y[1:] >= 0.0)) + 1
    period = 1.0 / f
    bounds = _with_record_ends(t, x, mid, up, period)
    cand: list[tuple[int, int, float]] = []
    for a, b in itertools.pairwise(bounds):
        dur = t[b] - t[a]
        if abs(dur - period) > 0.03 * period:
            continue
        seg = x[a:b]
        cand.append((int(a), int(b), 0.5 * float(seg.max() - seg.min())))
    if not cand:
        raise AnalysisError("record holds less than one whole cycle of motion")
    amps = np.array([c[2] for c in cand])
    plateau = float(np.median(amps[amps >= 0.9 * amps.max()]))
    durs = np.array([t[b] - t[a] for a, b, _ in cand])
    dmed = float(np.median(durs))
    steady = [
        (a, b) for (a, b, am), d in zip(cand, durs, strict=True)
        if abs(am - plateau) <= amplitude_tol * plateau and abs(d - dmed) <= 0.02 * dmed
    ]
    if not steady:
        raise AnalysisError("record holds no steady whole cycle")
    # keep the longest run of consecutive steady cycles
    runs: list[list[tuple[int, int]]] = [[steady[0]]]
    for c in steady[1:]:
        if c[0] == runs[-1][-1][1]:
            runs[-1].append(c)
        else:
            runs.append([c])
    best = max(runs, key=len)
    # the frequency of the steady cycles alone (ramps bias a fit over the whole motion)
    ss = slice(best[0][0], best[-1][1])
    f_steady = refine_frequency(t[ss], x[ss], f)
    return SteadyWindow(f_steady, plateau, tuple(best), periodicity)


@dataclass(frozen=True)
class Kinematics:
    """Displacement reconstruction and its analytic derivatives on the sample times."""

    x: Array
    v: Array
    a: Array
    frequency_hz: float
    harmonics: int
    coef: Array  # [offset, drift, a1, b1, a2, b2, ...]

    def fundamental(self) -> tuple[float, float]:
        """Cosine and sine coefficients (Xc, Xs) of the fundamental."""
        return float(self.coef[2]), float(self.coef[3])


def default_harmonics(samples_per_cycle: float) -> int:
    """Harmonics kept in the displacement series: up to 15, and below a quarter of the rate."""
    return int(max(1, min(15, samples_per_cycle // 8)))


def fourier_kinematics(
    t: Array, x: Array, frequency_hz: float, harmonics: int | None = None, drift: bool = True
) -> Kinematics:
    """Fit ``x = c + d (t - tm) + sum_k a_k cos(k w t) + b_k sin(k w t)`` and differentiate it."""
    w = 2.0 * math.pi * frequency_hz
    dt = float(np.median(np.diff(t)))
    K = harmonics if harmonics is not None else default_harmonics(1.0 / (frequency_hz * dt))
    tm = float(t.mean())
    cols = [np.ones_like(t), t - tm if drift else np.zeros_like(t)]
    for k in range(1, K + 1):
        cols += [np.cos(k * w * t), np.sin(k * w * t)]
    A = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    if not drift:
        coef[1] = 0.0
    xh = A @ coef
    v = np.full_like(t, coef[1])
    a = np.zeros_like(t)
    for k in range(1, K + 1):
        ak, bk = coef[2 * k], coef[2 * k + 1]
        kw = k * w
        c, s = np.cos(kw * t), np.sin(kw * t)
        v += kw * (-ak * s + bk * c)
        a += -kw * kw * (ak * c + bk * s)
    return Kinematics(xh, v, a, frequency_hz, K, coef)
