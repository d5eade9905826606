"""Time-domain identification and prediction on non-periodic records (random, chirp, earthquake).

A sinusoidal test is analysed cycle by cycle (:mod:`rig.analysis.pipeline`); a record that is not
periodic is analysed here, over the whole record:

1. :func:`prepare_record` conditions it. Velocity is the record's ``v`` channel when it has one,
   else a zero-phase Savitzky-Golay derivative of x (cut-off ~50 Hz; the force is never filtered).
   The control input is the ``I`` channel (coil current) or a ``V_*`` column (command voltage
   to the current driver); else the nominal ``current_A`` is a constant input. Left out of the
   fit, and reported: the rest before and after the motion, samples at the ADC full scale (a
   plateau of >= 3 samples at the extreme force, plus a guard of 2 samples), and a clipped tail
   (from the first saturated sample when the rest of the record has no unsaturated motion
   reversal of the force: the signature of a test that ended on a stop).
2. :func:`fit_records` identifies a model over one or more records. The paper's algebraic models
   (Bingham, biviscous, hysteretic biviscous, NVEP) use the same constrained least squares as the
   sine tests, on every scored sample. The modified Bouc-Wen model (constant parameters) and
   Spencer's model with the input and its first-order filter (:mod:`rig.analysis.spencer`) are
   integrated over the whole record from rest, and the parameters fitted by trust-region
   reflective least squares (log coordinates, a small data-driven multi-start).
3. :func:`predict_record` predicts a record from parameters identified elsewhere and scores it:
   force error of eq (27) and the correlation of measured and predicted force over the scored
   samples. A constant force offset is fitted (the load-cell tare is not physics).

The result is a :class:`~rig.analysis.fitting.FitResult`, the same contract as the sine fits
(params in SI, force error over the scored samples, standard errors, converged); the damping
error is ``nan`` (no cycle, no Ceq).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

from rig.analysis import spencer
from rig.analysis.fitting import FitData, FitResult, _stderr, fit_model
from rig.analysis.lm import LMResult, levenberg_marquardt, scipy_fd
from rig.analysis.models import MODELS, Motion
from rig.core.errors import AnalysisError, RecordingError
from rig.recording import Recording

Array = np.ndarray

#: models with a time-domain form, fitted over a whole record
RECORD_MODELS = ("bingham", "biviscous", "hysteretic_biviscous", "nvep", "bouc_wen", "spencer")
#: models integrated in time (the others are algebraic in x, v and sgn(a))
INTEGRATED = ("bouc_wen", "spencer")

_VELOCITY_CUTOFF_HZ = 50.0
_SAT_GUARD = 2  # samples left out on each side of a saturated run
_REST_MARGIN_S = 0.05


@dataclass(frozen=True)
class Exclusions:
    """What :func:`prepare_record` left out of the fit, and why."""

    rest_head_s: float  # duration of rest before the motion
    rest_tail_s: float  # duration of rest after the motion
    saturated: int  # samples at the ADC full scale (within the fitted span)
    saturation_N: float | None  # the full-scale force found, if any
    clipped_tail_from_s: float | None  # record time from which a clipped tail is left out
    excluded: int  # samples of the record not scored, in all
    total: int

    def to_json(self) -> dict[str, Any]:
        """JSON form."""
        return dict(self.__dict__)

    def describe(self) -> str:
        """One line for the terminal."""
        parts = []
        if self.rest_head_s > 0 or self.rest_tail_s > 0:
            parts.append(f"rest {self.rest_head_s:.2f} s before, {self.rest_tail_s:.2f} s after")
        if self.saturated:
            parts.append(f"{self.saturated} saturated samples (|F| = {self.saturation_N:.6g} N)")
        if self.clipped_tail_from_s is not None:
            parts.append(f"clipped tail from t = {self.clipped_tail_from_s:.3f} s")
        what = "; ".join(parts) if parts else "nothing"
        return f"left out {self.excluded} of {self.total} samples: {what}"


@dataclass(frozen=True)
class TimeRecord:
    """A non-periodic record conditioned for time-domain fitting (SI units).

    Arrays span the integration window (the motion, rest and clipped tail cut off); ``mask``
    marks the samples scored by a fit (saturated samples are integrated through but not scored).
    """

    source: str
    t: Array
    x: Array
    v: Array
    a: Array
    F: Array
    mask: Array
    u: Array | None  # control input over the window, None when there is none
    input_kind: str  # "current" (channel), "voltage" (channel), "nominal current" or "none"
    input_name: str  # the column it came from, or the metadata key
    current_a: float | None  # mean coil current (channel or nominal) when the input is a current
    velocity_source: str
    exclusions: Exclusions
    start: int  # index of the window in the original record
    metadata: Mapping[str, Any] = field(default_factory=dict)

    @property
    def varying_input(self) -> bool:
        """Whether the input channel varies (so Spencer's input dependence is identifiable)."""
        if self.u is None:
            return False
        u = np.maximum(self.u, 0.0)
        return float(np.ptp(u)) > 0.05 * max(float(np.max(u)), 1e-12)

    def motion(self) -> Motion:
        """Kinematics over the window."""
        return Motion(self.t, self.x, self.v, self.a)

    def dominant_frequency_hz(self) -> float:
        """Velocity-power-weighted mean frequency of the displacement (scored span)."""
        dt = float(np.median(np.diff(self.t)))
        xc = self.x - np.mean(self.x)
        spec = np.abs(np.fft.rfft(xc * np.hanning(len(xc)))) ** 2
        f = np.fft.rfftfreq(len(xc), dt)
        w = spec * f**2  # velocity power
        return float(np.sum(w * f) / np.sum(w)) if np.sum(w) > 0 else math.nan

    def to_json(self) -> dict[str, Any]:
        """The per-record entry of ``rig fit --json`` (without fits)."""
        return {"source": self.source, "samples": len(self.t), "scored": int(self.mask.sum()),
                "t_start_s": float(self.t[0]), "t_stop_s": float(self.t[-1]),
                "input": self.input_kind, "input_column": self.input_name,
                "current_A": self.current_a, "velocity": self.velocity_source,
                "dominant_frequency_Hz": self.dominant_frequency_hz(),
                "peak_displacement_m": float(np.max(np.abs(self.x - np.mean(self.x)))),
                "peak_velocity_m_s": float(np.max(np.abs(self.v))),
                "excluded": self.exclusions.to_json()}


# ----------------------------------------------------------------------------- conditioning


def _derivatives(t: Array, x: Array) -> tuple[Array, Array]:
    """Zero-phase Savitzky-Golay first and second derivatives (cut-off ~50 Hz)."""
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    fc = min(_VELOCITY_CUTOFF_HZ, fs / 10.0)
    order = 3
    # -3 dB cut-off of a Savitzky-Golay smoother: fc ~ (order + 1) fs / (3.2 N - 4.6)
    n = round(((order + 1) * fs / fc + 4.6) / 3.2) | 1
    n = max(n, order + 2 if (order + 2) % 2 else order + 3)
    n = min(n, (len(x) - 1) | 1 if len(x) % 2 == 0 else len(x))
    if n <= order:
        raise AnalysisError("record too short to differentiate")
    v = savgol_filter(x, n, order, deriv=1, delta=dt, mode="interp")
    a = savgol_filter(x, n, order, deriv=2, delta=dt, mode="interp")
    return np.asarray(v), np.asarray(a)


def _saturation(F: Array, full_scale: float | None = None) -> tuple[Array, float | None]:
    """Samples at the ADC full scale.

    Given the full scale (metadata ``F_full_scale_N``), every sample at or beyond it; else an
    extreme force held for >= 3 consecutive samples in >= 2 separate runs (a clipped signal
    flattens many peaks; a quantised one may repeat its single highest value, which is not
    saturation).
    """
    sat = np.zeros(len(F), dtype=bool)
    level: float | None = None
    if full_scale is not None:
        sat = np.abs(F) >= full_scale * (1.0 - 1e-9)
        return sat, (full_scale if sat.any() else None)
    for sign in (1.0, -1.0):
        ext = float(np.max(sign * F))
        if ext <= 0:
            continue
        at = sign * F >= ext - 1e-9 * ext
        edges = np.diff(np.concatenate([[0], at.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        if int(np.sum(stops - starts >= 3)) >= 2:
            sat |= at
            level = max(level or 0.0, ext)
    return sat, level


def _clipped_tail(x: Array, sat: Array) -> int | None:
    """Start of a clipped tail: the force saturates while x is out beyond its earlier stroke.

    At the start ``s`` of each run of saturated force samples, the displacement is compared
    with its range over the first 90 % of the samples before ``s``; at the first run where it
    lies beyond that range by more than 5 % of the range (the actuator ran onto a stop, or the
    position channel failed), everything from the last sample still inside the range is the
    clipped tail. Saturation inside the normal stroke is not a tail: those samples are only
    left out of the scoring.
    """
    edges = np.diff(np.concatenate([[0], sat.astype(np.int8)]))
    for s in np.flatnonzero(edges == 1):
        ref = x[: int(0.9 * s)]
        if len(ref) < 16:
            continue
        lo, hi = float(np.min(ref)), float(np.max(ref))
        tol = 0.05 * (hi - lo)
        if lo - tol <= x[s] <= hi + tol:
            continue
        inside = np.flatnonzero((x[:s] >= lo) & (x[:s] <= hi))
        return int(inside[-1]) + 1 if len(inside) else None
    return None


def _input(rec: Recording) -> tuple[Array | None, str, str, float | None]:
    """The control input: current channel, a ``V_*`` voltage column, or the nominal current."""
    if rec.I is not None:
        return rec.I, "current", "I", None
    for name, col in rec.extra.items():
        if name.startswith("V_") and np.all(np.isfinite(col)):
            return col, "voltage", name, None
    cur = rec.meta_float("current_A")
    if cur is not None:
        return None, "nominal current", "current_A", cur
    return None, "none", "", None


def prepare_record(rec: Recording) -> TimeRecord:
    """Condition a record for time-domain fitting; raises :class:`RecordingError` if it cannot be.

    See the module docstring for what is left out.
    """
    t, x, F = rec.t, rec.x, rec.F
    n = len(t)
    if rec.v is not None and np.all(np.isfinite(rec.v)):
        v = rec.v
        _, a = _derivatives(t, x)
        vsrc = "v channel of the record"
    else:
        v, a = _derivatives(t, x)
        vsrc = "Savitzky-Golay derivative of x (zero phase)"
    vabs = np.abs(v)
    vpk = float(np.percentile(vabs, 99.5))
    xspan = float(np.ptp(x))
    if vpk <= 0 or xspan <= 0 or not np.isfinite(vpk):
        raise RecordingError(rec.source, "no motion in the displacement channel")
    # noise floor of the velocity: the quietest tenth of the record
    moving = vabs > max(0.02 * vpk, 3.0 * float(np.percentile(vabs, 10)))
    # sustained motion: most samples of a 50 ms window moving (no edge effects, no spikes)
    dt = float(np.median(np.diff(t)))
    w = max(3, round(0.05 / dt))
    moving = np.convolve(moving.astype(float), np.ones(w) / w, mode="same") > 0.5
    idx = np.flatnonzero(moving)
    if len(idx) < 16 or xspan < 1e-6:
        raise RecordingError(rec.source, "no motion in the displacement channel "
                             f"(peak-to-peak {xspan * 1e3:.3g} mm)")
    margin = round(_REST_MARGIN_S / dt)
    i0 = max(0, int(idx[0]) - margin)
    i1 = min(n, int(idx[-1]) + margin + 1)
    sat, level = _saturation(F, rec.meta_float("F_full_scale_N"))
    clipped_from: float | None = None
    tail = _clipped_tail(x, sat)
    if tail is not None and tail > i0 + 16:
        back = max(i0 + 16, tail - margin)
        clipped_from = float(t[back])
        i1 = min(i1, back)
    sl = slice(i0, i1)
    guard = sat.copy()
    for k in range(1, _SAT_GUARD + 1):
        guard[k:] |= sat[:-k]
        guard[:-k] |= sat[k:]
    mask = ~guard[sl]
    if int(mask.sum()) < 16:
        raise RecordingError(rec.source, "fewer than 16 unsaturated samples of motion")
    u, kind, name, nominal = _input(rec)
    if kind == "current" and u is not None:
        current: float | None = float(np.mean(u[sl]))
    else:
        current = nominal
    excl = Exclusions(
        rest_head_s=float(t[i0] - t[0]), rest_tail_s=float(t[-1] - t[i1 - 1])
        if clipped_from is None else 0.0,
        saturated=int(sat[sl].sum()), saturation_N=level,
        clipped_tail_from_s=clipped_from, excluded=n - int(mask.sum()), total=n)
    return TimeRecord(
        source=rec.source, t=t[sl], x=x[sl], v=v[sl], a=a[sl], F=F[sl], mask=mask,
        u=None if u is None else np.asarray(u[sl], dtype=float), input_kind=kind,
        input_name=name, current_a=current, velocity_source=vsrc, exclusions=excl, start=i0,
        metadata=dict(rec.metadata))


# ----------------------------------------------------------------------------- model forces


def record_force(model: str, rec: TimeRecord, params: Mapping[str, float]) -> Array:
    """Force of a model along a record (no offset); Bouc-Wen and Spencer start from rest."""
    if model == "spencer":
        return spencer.spencer_force(rec.t, rec.x, rec.v, rec.u, params)
    if model == "bouc_wen":
        return spencer.spencer_force(rec.t, rec.x, rec.v, None, spencer.bouc_wen_params(params))
    if model not in MODELS:
        raise AnalysisError(f"unknown model '{model}'")
    return MODELS[model].force(rec.motion(), params)


def correlation(F: Array, Fhat: Array) -> float:
    """Pearson correlation of measured and model force."""
    a, b = F - F.mean(), Fhat - Fhat.mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / den if den > 0 else math.nan


def force_error_over(F: Array, Fhat: Array) -> float:
    """Eq (27) over the given samples: RMS error / peak measured force."""
    fmax = float(np.max(np.abs(F)))
    return float(np.sqrt(np.mean((F - Fhat) ** 2))) / fmax if fmax > 0 else math.nan


# ----------------------------------------------------------------------------- fitting


@dataclass(frozen=True)
class RecordFit:
    """A model identified over one or more records."""

    fit: FitResult
    correlation: float
    sources: tuple[str, ...]
    per_record: tuple[dict[str, Any], ...]

    def to_json(self) -> dict[str, Any]:
        """JSON form: the FitResult fields plus correlation and the per-record scores."""
        return {**self.fit.to_json(), "correlation": self.correlation,
                "n_samples": self.fit.n_samples, "records": list(self.per_record)}


def _algebraic_fit(model: str, recs: Sequence[TimeRecord], offset: bool,
                   hbv: FitResult | None) -> FitResult:
    t = np.concatenate([r.t[r.mask] for r in recs])
    m = Motion(t, np.concatenate([r.x[r.mask] for r in recs]),
               np.concatenate([r.v[r.mask] for r in recs]),
               np.concatenate([r.a[r.mask] for r in recs]))
    F = np.concatenate([r.F[r.mask] for r in recs])
    data = FitData(m, F, math.nan, float(np.max(np.abs(m.x - m.x.mean()))), False, math.nan,
                   np.zeros_like(F), float(np.max(np.abs(F))))
    return fit_model(model, data, offset, hbv)


# free coordinates of the integrated fits: (name, kind) with kind "log" (positive, log scale)
# or "lin" (>= 0, scaled by a force / length or force / velocity scale)
_BW_FREE = (("alpha", "log"), ("beta", "log"), ("gamma", "log"), ("c0", "log"), ("c1", "log"),
            ("k0", "k"), ("k1", "k"))
_SP_FREE = (("alpha_a", "log"), ("alpha_b", "b"), ("c0a", "log"), ("c0b", "b"),
            ("c1a", "log"), ("c1b", "b"), ("k0", "k"), ("k1", "k"), ("beta", "log"),
            ("gamma", "log"), ("eta", "log"))


def _bw_start(hb: Mapping[str, float], dy: float) -> dict[str, float]:
    """Bouc-Wen estimates from hysteretic biviscous parameters and a yield displacement dy.

    Postyield z saturates at z_max = (A / (beta + gamma))^(1/2) = A dy: the postyield slope is
    c0 c1 / (c0 + c1) (= Cpo) and the yield force c1 alpha z_max / (c0 + c1) (= Fy); preyield
    the damping tends to c1 (= Cpr).
    """
    A = 301.0
    cpr, cpo = max(hb["Cpr"], 2.0 * hb["Cpo"] + 1.0), max(hb["Cpo"], 1.0)
    c1 = cpr
    c0 = cpo * c1 / (c1 - cpo)
    zmax = A * dy
    beta = A / (2.0 * zmax**2)
    alpha = max(hb["Fy"], 1.0) * (c0 + c1) / (c1 * zmax)
    return {"alpha": alpha, "beta": beta, "gamma": beta, "c0": c0, "c1": c1, "k0": 0.0,
            "k1": 0.0, "A": A, "n": 2.0, "x0": 0.0}


def _hbv_on(recs: Sequence[TimeRecord], sel: list[Array] | None, offset: bool) -> dict[str, float]:
    """A hysteretic biviscous fit on selected scored samples (for start values)."""
    parts = []
    for k, r in enumerate(recs):
        m = r.mask if sel is None else (r.mask & sel[k])
        parts.append(m)
    if sum(int(p.sum()) for p in parts) < 50:
        parts = [r.mask for r in recs]
    sub = [TimeRecord(**{**r.__dict__, "mask": p}) for r, p in zip(recs, parts, strict=True)]
    return _algebraic_fit("hysteretic_biviscous", sub, offset, None).params


def _integrated_fit(model: str, recs: Sequence[TimeRecord], offset: bool,
                    max_nfev: int, baseline: bool = False) -> FitResult:
    t0 = time.perf_counter()
    F_all = np.concatenate([r.F[r.mask] for r in recs])
    fscale = float(np.max(np.abs(F_all))) or 1.0
    xs = max(max(float(np.std(r.x)) for r in recs), 1e-6)
    vs = max(max(float(np.std(r.v)) for r in recs), 1e-6)
    spec = _SP_FREE if model == "spencer" else _BW_FREE
    names = [k for k, _ in spec]
    uscale = 1.0
    if model == "spencer":
        uscale = max(max(float(np.max(np.maximum(r.u, 0.0))) for r in recs if r.u is not None),
                     1e-9)

    def scale_of(kind: str, name: str) -> float:
        if kind == "k":
            return fscale / xs
        # input-dependent parts: alpha_b is a stiffness-like term of z; c*b are dampings
        base = fscale / xs if name == "alpha_b" else fscale / vs
        return base / uscale

    def unpack(q: Array) -> tuple[dict[str, float], float]:
        p: dict[str, float] = {}
        for i, (k, kind) in enumerate(spec):
            p[k] = math.exp(q[i]) if kind == "log" else q[i] * scale_of(kind, k)
        p.update(A=301.0, n=2.0, x0=0.0)
        f0 = q[len(spec)] * fscale if offset else 0.0
        return p, f0

    def pack(p: Mapping[str, float], f0: float) -> Array:
        q = [math.log(max(p[k], 1e-30)) if kind == "log" else p[k] / scale_of(kind, k)
             for k, kind in spec]
        return np.array(q + ([f0 / fscale] if offset else []))

    def kernel_params(p: Mapping[str, float]) -> dict[str, float]:
        return dict(p) if model == "spencer" else spencer.bouc_wen_params(p)

    kmap = {"alpha": "alpha_a", "c0": "c0a", "c1": "c1a"}
    cols = [spencer.SENS_PARAMS.index(kmap.get(k, k)) for k in names]

    def simulate(p: Mapping[str, float]) -> list[Array]:
        kp = kernel_params(p)
        return [spencer.spencer_force(r.t, r.x, r.v, r.u if model == "spencer" else None, kp)
                for r in recs]

    def resid(q: Array) -> Array:
        p, f0 = unpack(q)
        out = [(Fh[r.mask] + f0 - r.F[r.mask]) / fscale
               for Fh, r in zip(simulate(p), recs, strict=True)]
        res = np.concatenate(out)
        return np.where(np.isfinite(res), res, 1e3)

    def jac(q: Array) -> Array:
        p, _ = unpack(q)
        kp = kernel_params(p)
        blocks = []
        for r in recs:
            _, dF = spencer.spencer_force_sens(r.t, r.x, r.v,
                                               r.u if model == "spencer" else None, kp)
            fac = np.array([(p[k] if kind == "log" else scale_of(kind, k)) / fscale
                            for k, kind in spec])
            Jr = dF[r.mask][:, cols] * fac
            if offset:
                Jr = np.column_stack([Jr, np.ones(len(Jr))])
            blocks.append(Jr)
        J = np.concatenate(blocks)
        return np.where(np.isfinite(J), J, 0.0)

    # start values: hysteretic biviscous fits (at low and high input for Spencer), then a scan
    # of the yield displacement on the integrated cost
    if model == "spencer":
        thr = [np.maximum(r.u, 0.0) > 0.5 * uscale if r.u is not None
               else np.zeros(len(r.t), dtype=bool) for r in recs]
        lo = _hbv_on(recs, [~s for s in thr], offset)
        hi = _hbv_on(recs, thr, offset)
    else:
        lo = hi = _hbv_on(recs, None, offset)
    dys = xs * np.array([0.003, 0.01, 0.03, 0.1, 0.3])
    starts = []
    nfev = 0
    for dy in dys:
        b0 = _bw_start(lo, float(dy))
        if model == "spencer":
            b1 = _bw_start(hi, float(dy))
            p = {"alpha_a": b0["alpha"], "alpha_b": max(b1["alpha"] - b0["alpha"], 0.0) / uscale,
                 "c0a": b0["c0"], "c0b": max(b1["c0"] - b0["c0"], 0.0) / uscale,
                 "c1a": b0["c1"], "c1b": max(b1["c1"] - b0["c1"], 0.0) / uscale,
                 "k0": 0.0, "k1": 0.0, "beta": b0["beta"], "gamma": b0["gamma"], "eta": 100.0}
        else:
            p = b0
        q = pack(p, 0.0)
        r0 = resid(q)
        nfev += 1
        if offset:
            q[-1] = -float(np.mean(r0))  # the mean residual sets the offset
            r0 = r0 + q[-1]
        starts.append((float(r0 @ r0), q))
    starts.sort(key=lambda s: s[0])
    lo_b = np.array([math.log(1e-3) if kind == "log" else 0.0 for _, kind in spec]
                    + ([-np.inf] if offset else []))
    hi_b = np.array([math.log(1e13) if kind == "log" else np.inf for _, kind in spec]
                    + ([np.inf] if offset else []))
    best: LMResult | None = None
    for _, q0 in starts[:2]:
        if baseline:
            res = scipy_fd(resid, q0, lo_b, hi_b, max_nfev)
        else:
            res = levenberg_marquardt(resid, jac, q0, lo_b, hi_b, max_nfev)
        nfev += res.nfev
        if best is None or res.cost < best.cost:
            best = res
        if res.success:
            break  # the second-best start only when the best one did not converge
    if best is None:
        raise AnalysisError(f"{model}: no start could be integrated")
    p, f0 = unpack(best.x)
    J = jac(best.x) * fscale
    se_names = [*names] + (["F0"] if offset else [])
    for i, (k, kind) in enumerate(spec):
        J[:, i] = J[:, i] / p[k] if kind == "log" else J[:, i] / scale_of(kind, k)
    if offset:
        J[:, len(spec)] /= fscale
    r = -resid(best.x) * fscale
    if model == "bouc_wen":
        params = {k: float(p[k]) for k in MODELS["bouc_wen"].params}
    else:
        params = {k: float(p[k]) for k in spencer.PARAMS}
    cost = float(r @ r)
    fmax = fscale
    return FitResult(
        model=model, params=params, offset_N=float(f0), cost=cost,
        force_error=math.sqrt(cost / len(r)) / fmax, damping_error=math.nan,
        Ceq_model=math.nan, Ceq_measured=math.nan, converged=bool(best.success),
        message=f"time-domain least squares: {best.message}",
        stderr=_stderr(J, r, se_names), nfev=nfev, time_s=time.perf_counter() - t0,
        n_samples=len(r))


def fit_records(recs: Sequence[TimeRecord], model: str, offset: bool = True,
                max_nfev: int = 60, hbv: FitResult | None = None,
                baseline: bool = False) -> RecordFit:
    """Identify ``model`` over one or more records at once (one parameter set).

    Spencer's model needs a varying input channel in at least one record. ``baseline`` fits the
    integrated models with scipy's finite-difference least squares instead of the
    sensitivity-based Levenberg-Marquardt (for the benchmark).
    """
    if model not in RECORD_MODELS:
        raise AnalysisError(f"unknown model '{model}' (known: {', '.join(RECORD_MODELS)})")
    if model == "spencer" and not any(r.varying_input for r in recs):
        raise AnalysisError("spencer: needs a varying input channel (I_A or V_*); "
                            "at a constant current it is the bouc_wen model")
    if model in INTEGRATED:
        fit = _integrated_fit(model, recs, offset, max_nfev, baseline)
    else:
        fit = _algebraic_fit(model, recs, offset, hbv)
    scores = []
    Fs, Fh = [], []
    for r in recs:
        pred = record_force(model, r, fit.params)[r.mask] + fit.offset_N
        meas = r.F[r.mask]
        Fs.append(meas)
        Fh.append(pred)
        scores.append({"source": r.source, "force_error": force_error_over(meas, pred),
                       "correlation": correlation(meas, pred)})
    return RecordFit(fit, correlation(np.concatenate(Fs), np.concatenate(Fh)),
                     tuple(r.source for r in recs), tuple(scores))


def record_models(rec: TimeRecord, models: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """The requested models that apply to a record, and the reasons for those that do not."""
    out, skipped = [], {}
    for m in models:
        if m == "spencer" and not rec.varying_input:
            skipped[m] = "needs a varying input channel (I_A or V_*)"
        else:
            out.append(m)
    return out, skipped


def fit_record(rec: TimeRecord, models: Sequence[str], offset: bool = True) -> dict[str, RecordFit]:
    """Fit every applicable model to one record (hysteretic biviscous first: it seeds NVEP)."""
    todo, _ = record_models(rec, models)
    order = sorted(todo, key=lambda m: 0 if m == "hysteretic_biviscous" else 1)
    out: dict[str, RecordFit] = {}
    for m in order:
        hb = out["hysteretic_biviscous"].fit if "hysteretic_biviscous" in out else None
        out[m] = fit_records([rec], m, offset, hbv=hb)
    return {m: out[m] for m in todo}


# ----------------------------------------------------------------------------- prediction


@dataclass(frozen=True)
class RecordPrediction:
    """A record predicted from parameters identified elsewhere."""

    source: str
    model: str
    params: dict[str, float]
    origin: str  # where the parameters came from
    offset_N: float
    force_error: float
    correlation: float
    t: Array = field(repr=False)
    F: Array = field(repr=False)
    Fhat: Array = field(repr=False)
    mask: Array = field(repr=False)

    def to_json(self) -> dict[str, Any]:
        """JSON form (without the arrays)."""
        return {"source": self.source, "model": self.model, "params": self.params,
                "origin": self.origin, "offset_N": self.offset_N,
                "force_error": self.force_error, "correlation": self.correlation}


def predict_record(rec: TimeRecord, model: str, params: Mapping[str, float],
                   origin: str = "", offset: bool = True) -> RecordPrediction:
    """Predict a record and score it (eq 27 and correlation over the scored samples).

    With ``offset`` a constant force offset is fitted (the mean error over the scored samples).
    """
    if model == "spencer" and rec.u is None:
        raise AnalysisError(f"{rec.source}: spencer needs an input channel; the record has none")
    Fhat = record_force(model, rec, params)
    if not np.all(np.isfinite(Fhat)):
        raise AnalysisError(f"{rec.source}: the {model} model diverged along the record")
    m = rec.mask
    f0 = float(np.mean(rec.F[m] - Fhat[m])) if offset else 0.0
    Fhat = Fhat + f0
    return RecordPrediction(rec.source, model, dict(params), origin, f0,
                            force_error_over(rec.F[m], Fhat[m]), correlation(rec.F[m], Fhat[m]),
                            rec.t, rec.F, Fhat, m)


def constant_velocity_forces(v: Array, F: Array, velocities: Sequence[float],
                             rtol: float = 0.01, x: Array | None = None,
                             ) -> list[dict[str, float]]:
    """The force-velocity curve of a triangle test: the force at each constant velocity.

    For each velocity, the samples whose |v| is within ``rtol`` of it, split by the sign of v;
    the damper force is half the difference of the two directions' forces (a tare cancels):
    their medians, or, given the displacement ``x``, the force at mid-stroke (x = 0) of a
    straight line F = a + b x fitted to each direction's samples, so that a stiffness (the
    damper's pre-yield stiffness, a gas spring) over strokes that do not centre on x = 0 does
    not bias it.
    """
    out = []
    for vel in velocities:
        near = np.abs(np.abs(v) - vel) <= rtol * vel
        pos, neg = near & (v > 0), near & (v < 0)
        if pos.sum() < 3 or neg.sum() < 3:
            raise AnalysisError(f"no constant-velocity stroke at {vel:g} m/s in the record")
        if x is None:
            fp, fn = float(np.median(F[pos])), float(np.median(F[neg]))
        else:
            fp, fn = (float(np.polyfit(x[sel], F[sel], 1)[1]) for sel in (pos, neg))
        out.append({"velocity_m_s": float(vel), "force_N": 0.5 * (fp - fn),
                    "offset_N": 0.5 * (fp + fn), "samples": int(near.sum())})
    return out
