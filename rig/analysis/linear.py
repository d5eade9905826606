"""Linear characterisation of one cycle: dissipated energy, Ceq, complex stiffness (eqs 2-8)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Array = np.ndarray


def energy_weights(t: Array, period: float | None = None) -> Array:
    """Weights a with E = sum(a * F * v): the trapezoidal rule of eq (2) as a linear form.

    With ``period`` the integral runs over exactly ``period`` from ``t[0]`` (the last partial
    sample interval is interpolated, or extrapolated linearly when the record ends short), so
    the sample grid does not bias E.
    """
    n = len(t)
    a = np.zeros(n)
    h = np.diff(t)
    if period is None:
        a[:-1] += 0.5 * h
        a[1:] += 0.5 * h
        return a
    t_end = t[0] + period
    k = int(np.searchsorted(t, t_end, side="right"))
    if k >= n:
        a[:-1] += 0.5 * h
        a[1:] += 0.5 * h
        e = t_end - t[-1]  # p_end = p[-1] + (p[-1] - p[-2]) e / h[-1]
        a[-1] += 0.5 * e * (2.0 + e / h[-1])
        a[-2] -= 0.5 * e * (e / h[-1])
        return a
    hk = h[: k - 1]
    a[: k - 1] += 0.5 * hk
    a[1:k] += 0.5 * hk
    e = t_end - t[k - 1]
    frac = e / (t[k] - t[k - 1])  # p_end = (1 - frac) p[k-1] + frac p[k]
    a[k - 1] += 0.5 * e * (2.0 - frac)
    a[k] += 0.5 * e * frac
    return a


def cycle_energy(t: Array, F: Array, v: Array, period: float | None = None) -> float:
    """Energy dissipated over one cycle, E = integral of F v dt (eq 2), trapezoidal rule."""
    return float(energy_weights(t, period) @ (F * v))


def fundamental_coefficients(t: Array, y: Array, frequency_hz: float) -> tuple[float, float]:
    """Cosine and sine coefficients of y at the frequency (least squares with an offset)."""
    w = 2.0 * math.pi * frequency_hz
    A = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(coef[0]), float(coef[1])


@dataclass(frozen=True)
class LinearCharacterisation:
    """Equivalent viscous damping and complex stiffness of a cycle (SI units)."""

    energy_J: float
    Ceq_Ns_m: float
    Kstorage_N_m: float
    Kloss_N_m: float
    amplitude_m: float

    @property
    def loss_factor(self) -> float:
        """Loss factor eta = K'' / K' (eq 4); inf when K' is zero."""
        return self.Kloss_N_m / self.Kstorage_N_m if self.Kstorage_N_m != 0 else math.inf


def characterise(
    t: Array, x: Array, v: Array, F: Array, frequency_hz: float
) -> LinearCharacterisation:
    """Energy (eq 2), Ceq (eq 3) and K', K'' (eq 7) over one cycle (or whole cycles)."""
    period = 1.0 / frequency_hz
    n_cycles = max(1, round((t[-1] - t[0] + np.median(np.diff(t))) / period))
    E = cycle_energy(t, F, v, period * n_cycles) / n_cycles
    Xc, Xs = fundamental_coefficients(t, x, frequency_hz)
    Fc, Fs = fundamental_coefficients(t, F, frequency_hz)
    X2 = Xc * Xc + Xs * Xs
    X0 = math.sqrt(X2)
    omega = 2.0 * math.pi * frequency_hz
    ceq = E / (math.pi * omega * X2) if X2 > 0 else math.nan
    k1 = (Fc * Xc + Fs * Xs) / X2 if X2 > 0 else math.nan
    k2 = (Fc * Xs - Fs * Xc) / X2 if X2 > 0 else math.nan
    return LinearCharacterisation(E, ceq, k1, k2, X0)
