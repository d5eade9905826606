"""Identification of the damper models by constrained least squares (paper section VII).

The cost is the paper's: the sum of squared force errors over the samples (eqs 24-25), subject
to positive parameters and Cpr > Cpo. Every fit is robust without manual initial conditions:

1. data-driven first estimates (the postyield asymptote, the preyield slope);
2. parameters that enter linearly (damping coefficients, yield forces, stiffnesses, the force
   offset) are solved exactly for any value of the shape parameters (variable projection);
3. a small multi-start over the nonlinear shape parameters (yield velocity, smoothing widths,
   preyield hysteresis width), evaluated on the projected cost;
4. a bounded polish of all parameters together (Levenberg-Marquardt with analytic Jacobians for
   the paper's models; trust-region reflective for Bouc-Wen).

Every fit returns a :class:`FitResult`: parameters in SI, the force error of eq (27), the damping
error (model against measured Ceq), standard errors where estimable, a success flag and message.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from rig.analysis import kernels
from rig.analysis.linear import energy_weights
from rig.analysis.models import BOUC_WEN_FIXED, MODELS, Motion, bouc_wen, hysteretic_biviscous

Array = np.ndarray


# ----------------------------------------------------------------------------- result


@dataclass(frozen=True)
class FitResult:
    """The outcome of one model fit."""

    model: str
    params: dict[str, float]
    offset_N: float
    cost: float
    force_error: float
    damping_error: float
    Ceq_model: float
    Ceq_measured: float
    converged: bool
    message: str
    stderr: dict[str, float] | None = None
    nfev: int = 0
    time_s: float = 0.0
    n_samples: int = 0

    def predict(self, motion: Motion) -> Array:
        """Model force along a motion, offset included."""
        return MODELS[self.model].force(motion, self.params) + self.offset_N

    def to_json(self) -> dict[str, Any]:
        """The JSON form used by ``rig fit --json``."""
        return {
            "params": dict(self.params),
            "offset_N": self.offset_N,
            "force_error": self.force_error,
            "damping_error": self.damping_error,
            "Ceq_model_Ns_m": self.Ceq_model,
            "converged": self.converged,
            "message": self.message,
            "stderr": dict(self.stderr) if self.stderr is not None else None,
            "cost": self.cost,
            "nfev": self.nfev,
            "time_s": self.time_s,
        }


@dataclass(frozen=True)
class FitData:
    """What a fit needs: the kinematics, the measured force and the test frequency.

    ``ceq_weights`` turn any force history on this motion into its Ceq with one dot product
    (the trapezoidal energy of eq 2 over the whole cycles, divided by pi Omega X0^2, eq 3).
    """

    motion: Motion
    F: Array
    frequency_hz: float
    amplitude_m: float
    periodic: bool = True  # the motion spans whole cycles of a steady test
    Ceq: float = field(default=math.nan)
    ceq_weights: Array | None = field(default=None, repr=False)
    fmax: float = math.nan

    @staticmethod
    def build(motion: Motion, F: Array, frequency_hz: float, amplitude_m: float) -> FitData:
        """Assemble fit data and compute the measured Ceq once."""
        F = np.asarray(F, dtype=float)
        w = ceq_weights(motion, frequency_hz, amplitude_m)
        return FitData(motion, F, frequency_hz, amplitude_m, True, float(w @ F), w,
                       float(np.max(np.abs(F))))


def ceq_weights(motion: Motion, frequency_hz: float, amplitude_m: float) -> Array:
    """Weights w with Ceq = w @ F over the whole cycles of the motion (eqs 2-3)."""
    period = 1.0 / frequency_hz
    t = motion.t
    dt = float(np.median(np.diff(t)))
    n = max(1, round((t[-1] - t[0] + dt) / period))
    omega = 2.0 * math.pi * frequency_hz
    return energy_weights(t, n * period) * motion.v / (n * math.pi * omega * amplitude_m**2)


def equivalent_damping(motion: Motion, F: Array, frequency_hz: float, amplitude_m: float) -> float:
    """Ceq = E / (pi Omega X0^2) over the whole cycles of the motion (eqs 2-3)."""
    return float(ceq_weights(motion, frequency_hz, amplitude_m) @ F)


def force_error(F: Array, Fhat: Array) -> float:
    """Eq (27): RMS force error normalised by the maximum measured force."""
    fmax = float(np.max(np.abs(F)))
    return float(np.sqrt(np.mean((F - Fhat) ** 2)) / fmax) if fmax > 0 else math.nan


def effective_samples(r: Array) -> float:
    """Effective number of independent residuals under an AR(1) approximation."""
    n = len(r)
    rc = r - r.mean()
    den = float(rc @ rc)
    if den <= 0 or n < 3:
        return float(n)
    rho = float(rc[:-1] @ rc[1:]) / den
    rho = min(max(rho, 0.0), 0.999)
    return max(2.0, n * (1.0 - rho) / (1.0 + rho))


def _stderr(J: Array, r: Array, names: Sequence[str]) -> dict[str, float] | None:
    """Standard errors from the Jacobian, with the residual variance on effective samples."""
    n, p = J.shape
    neff = effective_samples(r)
    if neff <= p + 1:
        return None
    inv_diag, ok = kernels.spd_inverse_diagonal(np.ascontiguousarray(J.T @ J))
    if not ok or not np.all(np.isfinite(inv_diag)):
        return None
    d = inv_diag * float(r @ r) / (neff - p) * (n / neff)
    if np.any(d < 0):
        return None
    return {k: float(math.sqrt(x)) for k, x in zip(names, d, strict=True)}


def _finish(
    model: str, data: FitData, params: dict[str, float], offset: float, converged: bool,
    message: str, J: Array | None, names: Sequence[str], nfev: int, t0: float,
) -> FitResult:
    Fhat = MODELS[model].force(data.motion, params) + offset
    r = data.F - Fhat
    cost = float(r @ r)
    if data.ceq_weights is not None:
        ceq_m = float(data.ceq_weights @ Fhat)
    else:
        ceq_m = equivalent_damping(data.motion, Fhat, data.frequency_hz, data.amplitude_m)
    derr = abs(ceq_m - data.Ceq) / abs(data.Ceq) if data.Ceq else math.nan
    se = _stderr(J, r, names) if J is not None else None
    fmax = data.fmax if math.isfinite(data.fmax) else float(np.max(np.abs(data.F)))
    return FitResult(
        model=model, params=params, offset_N=offset, cost=cost,
        force_error=math.sqrt(cost / len(r)) / fmax if fmax > 0 else math.nan,
        damping_error=float(derr), Ceq_model=ceq_m,
        Ceq_measured=data.Ceq, converged=converged, message=message, stderr=se, nfev=nfev,
        time_s=time.perf_counter() - t0, n_samples=len(r),
    )


# ----------------------------------------------------------------------------- linear solves


def _lsq_nonneg(A: Array, F: Array, ncon: int) -> tuple[Array, float]:
    """Solve min ||A theta - F||^2 with theta[:ncon] >= 0 (the rest free), exactly.

    The normal equations are solved; if a constrained coefficient comes out negative, every
    subset of constrained coefficients pinned at zero is tried (a handful of columns).
    """
    G = np.ascontiguousarray(A.T @ A)
    b = np.ascontiguousarray(A.T @ F)
    th, cost = kernels.nnls_small(G, b, float(F @ F), ncon)
    return th, float(cost)


# ----------------------------------------------------------------------------- Bingham


def fit_bingham(data: FitData, offset: bool = True) -> FitResult:
    """Bingham plastic: Fy and Cpo enter linearly, so the constrained fit is exact."""
    t0 = time.perf_counter()
    v = data.motion.v
    cols = [np.sign(v), v] + ([np.ones_like(v)] if offset else [])
    A = np.column_stack(cols)
    th, _ = _lsq_nonneg(A, data.F, 2)
    params = {"Fy": float(th[0]), "Cpo": float(th[1])}
    return _finish("bingham", data, params, float(th[2]) if offset else 0.0, True,
                   "exact linear least squares", A, ["Fy", "Cpo", "F0"][: A.shape[1]], 1, t0)


# ----------------------------------------------------------------------------- biviscous family


_HBV_COARSE_SAMPLES = 300
_VY_GRID = np.geomspace(0.004, 0.95, 40)
_DV_GRID = np.linspace(0.0, 0.45, 19)
_DV_ZERO = np.zeros(1)


def _hbv_params(cpr: float, cpo: float, vy: float, dv: float) -> dict[str, float]:
    d = cpr - cpo
    return {"Fy": vy * d, "Cpo": cpo, "Cpr": cpr, "v0": dv * d / cpr if cpr > 0 else 0.0}


def _hbv_jacobian(m: Motion, p: Mapping[str, float], offset: bool) -> Array:
    """Analytic Jacobian of the hysteretic biviscous force w.r.t. (Fy, Cpo, Cpr, v0[, F0])."""
    v = m.v
    s = np.where(m.a >= 0.0, 1.0, -1.0)
    pre = p["Cpr"] * (v - s * p["v0"])
    lo = p["Cpo"] * v - p["Fy"]
    hi = p["Cpo"] * v + p["Fy"]
    in_pre = (pre >= lo) & (pre <= hi)
    sig = np.where(pre > hi, 1.0, -1.0)
    cols = [
        np.where(in_pre, 0.0, sig),
        np.where(in_pre, 0.0, v),
        np.where(in_pre, v - s * p["v0"], 0.0),
        np.where(in_pre, -s * p["Cpr"], 0.0),
    ]
    if offset:
        cols.append(np.ones_like(v))
    return np.column_stack(cols)


def _decimate(n: int, target: int) -> slice:
    return slice(None, None, max(1, n // target))


def fit_hysteretic_biviscous(
    data: FitData, offset: bool = True, hysteretic: bool = True
) -> FitResult:
    """Hysteretic biviscous (or, with ``hysteretic=False``, plain biviscous) fit.

    The two shape parameters (mean yield velocity vy and preyield shift dv) are searched on a
    coarse grid over a decimated cycle, then on a fine local grid over all samples; (Cpr, Cpo,
    F0) are exact for every grid cell. Fy = vy (Cpr - Cpo) and v0 = dv (Cpr - Cpo) / Cpr follow
    from eq (14).
    """
    t0 = time.perf_counter()
    name = "hysteretic_biviscous" if hysteretic else "biviscous"
    v = data.motion.v
    s = np.where(data.motion.a >= 0.0, 1.0, -1.0)
    F = data.F
    vmax = float(np.max(np.abs(v)))
    if vmax <= 0:
        raise ValueError("no motion")
    vys = vmax * _VY_GRID
    dvs = vmax * (_DV_GRID if hysteretic else _DV_ZERO)
    vc, sc, Fc = (np.ascontiguousarray(a, dtype=float) for a in (v, s, F))
    sl = _decimate(len(v), _HBV_COARSE_SAMPLES)
    cost, sol = kernels.hbv_profile(vc[sl].copy(), sc[sl].copy(), Fc[sl].copy(), dvs, vys, offset)
    nfev = cost.size
    if not np.isfinite(cost.min()):
        return _finish(name, data, _hbv_params(1.0, 0.0, float(vys[0]), 0.0), 0.0, False,
                       "no feasible biviscous fit (Cpr > Cpo >= 0)", None, (), nfev, t0)
    ij = np.unravel_index(int(np.argmin(cost)), cost.shape)
    i, j = int(ij[0]), int(ij[1])
    # zoom on every sample: a finer local grid around the best coarse cell (the projected
    # cost is exact on each cell)
    hv = (vys[min(j + 1, len(vys) - 1)] - vys[max(j - 1, 0)]) / 2.0
    hd = (dvs[1] - dvs[0]) if hysteretic else 0.0
    vys2 = np.linspace(max(vys[j] - hv, 1e-9 * vmax), vys[j] + hv, 9)
    dvs2 = np.linspace(max(dvs[i] - hd, 0.0), dvs[i] + hd, 5) if hysteretic else _DV_ZERO
    c2, s2 = kernels.hbv_profile(vc, sc, Fc, dvs2, vys2, offset)
    nfev += c2.size
    if not np.isfinite(c2.min()):
        c2, s2, vys2, dvs2 = cost, sol, vys, dvs
    ij2 = np.unravel_index(int(np.argmin(c2)), c2.shape)
    i2, j2 = int(ij2[0]), int(ij2[1])
    best = (float(c2[i2, j2]), float(vys2[j2]), float(dvs2[i2]), s2[i2, j2])
    cpr, cpo, f0 = (float(q) for q in best[3])
    p = _hbv_params(cpr, cpo, best[1], best[2])
    # polish on every sample: the model is piecewise linear, so Gauss-Newton with the samples
    # assigned to the preyield or a postyield branch is an exact linear solve; re-assign and
    # repeat until no sample changes branch (a few passes)
    free = np.array([0, 1, 2] + ([3] if hysteretic else []) + ([4] if offset else []))
    q0 = np.array([p["Fy"], p["Cpo"], p["Cpr"], p["v0"] if hysteretic else 0.0,
                   f0 if offset else 0.0])
    q, _, passes = kernels.hbv_polish(v, s, F, q0, free, 40)
    nfev += passes
    J = _hbv_jacobian(data.motion, {"Fy": q[0], "Cpo": q[1], "Cpr": q[2], "v0": q[3]},
                      True)[:, free]
    names = ["Fy", "Cpo", "Cpr"] + (["v0"] if hysteretic else []) + (["F0"] if offset else [])
    out = {"Fy": float(q[0]), "Cpo": float(q[1]), "Cpr": float(q[2])}
    if hysteretic:
        out["v0"] = float(q[3])
    return _finish(name, data, out, float(q[4]) if offset else 0.0, True,
                   f"grid-projected least squares, {passes} polish passes", J, names, nfev, t0)


def fit_biviscous(data: FitData, offset: bool = True) -> FitResult:
    """Nonlinear biviscous fit (eqs 11-12)."""
    return fit_hysteretic_biviscous(data, offset=offset, hysteretic=False)


# ----------------------------------------------------------------------------- NVEP

_NVEP_LIN = ("Kve", "Cve", "Cvi", "Fc")


def _nvep_resid_jac(
    m: Motion, F: Array, q: Array, offset: bool
) -> tuple[Array, Array]:
    """Residual and Jacobian in the polish coordinates.

    q = (Kve, Cve, Cvi, Fc, ln vy, ln eps_y, ln eps_c[, F0]).
    """
    Kve, Cve, Cvi, Fc = q[0], q[1], q[2], q[3]
    vy, ey, ec = math.exp(q[4]), math.exp(q[5]), math.exp(q[6])
    F0 = q[7] if offset else 0.0
    x, v = m.x, m.v
    g = (np.abs(v) - vy) / (4.0 * ey)
    T = np.tanh(g)
    svi = 0.5 * (1.0 + T)
    sve = 1.0 - svi
    dS = 0.5 * (1.0 - T * T)
    Sc = np.tanh(v / (4.0 * ec))
    fve = Kve * x + Cve * v
    diff = Cvi * v - fve
    Fhat = sve * fve + svi * Cvi * v + Sc * Fc + F0
    cols = [
        sve * x, sve * v, svi * v, Sc,
        diff * dS * (-vy / (4.0 * ey)),          # d/d ln vy
        diff * dS * (-g),                        # d/d ln ey
        Fc * (1.0 - Sc * Sc) * (-v / (4.0 * ec)),  # d/d ln ec
    ]
    if offset:
        cols.append(np.ones_like(v))
    return F - Fhat, np.column_stack(cols)


def nvep_initial(data: FitData, hbv: FitResult | None = None) -> dict[str, float]:
    """Data-driven first estimates via the hysteretic biviscous fit (paper eq 26 in spirit)."""
    hb = hbv if hbv is not None else fit_hysteretic_biviscous(data, offset=True)
    vmax = float(np.max(np.abs(data.motion.v)))
    d = hb.params["Cpr"] - hb.params["Cpo"]
    vy = hb.params["Fy"] / d if d > 0 else 0.1 * vmax
    return {"vy": float(np.clip(vy, 0.005 * vmax, 0.9 * vmax)), "v0": hb.params["v0"],
            "Cpo": hb.params["Cpo"], "Fy": hb.params["Fy"], "vmax": vmax}


def fit_nvep(
    data: FitData, offset: bool = True, starts: int = 3, hbv: FitResult | None = None
) -> FitResult:
    """NVEP fit: multi-start over (vy, eps_y, eps_c) on the projected cost, then a joint polish.

    ``hbv`` is a hysteretic biviscous fit of the same data, if one was made already.
    """
    t0 = time.perf_counter()
    m, F = data.motion, data.F
    init = nvep_initial(data, hbv)
    vmax = init["vmax"]
    x = np.ascontiguousarray(m.x, dtype=float)
    v = np.ascontiguousarray(m.v, dtype=float)
    Fa = np.ascontiguousarray(F, dtype=float)
    sl = _decimate(len(F), 500)  # for the starts
    sg = _decimate(len(F), 250)  # for the coarse multi-start grid
    vy0 = init["vy"]
    phis = np.array([(min(vy0 * fy, 0.95 * vmax), ey * vmax, ec * vmax)
                     for fy in (0.5, 1.0, 2.0) for ey in (0.01, 0.04, 0.15)
                     for ec in (0.003, 0.015, 0.06)])
    costs, _ = kernels.nvep_projected(x[sg].copy(), v[sg].copy(), Fa[sg].copy(), phis, offset)
    nfev = len(phis)
    order = np.argsort(costs)[:starts]
    lower = np.array([0.0, 0.0, 0.0, 0.0, math.log(1e-4 * vmax), math.log(1e-5 * vmax),
                      math.log(1e-5 * vmax)] + ([-np.inf] if offset else []))
    upper = np.array([np.inf] * 4 + [math.log(2.0 * vmax), math.log(vmax), math.log(vmax)]
                     + ([np.inf] if offset else []))
    # the best starts are run to convergence on the decimated cycle, the winner then on every
    # sample (it starts next to the answer, so the full-resolution polish is short)
    xd, vd, Fd = x[sl].copy(), v[sl].copy(), Fa[sl].copy()
    _, th_d = kernels.nvep_projected(xd, vd, Fd, phis[order], offset)
    best: tuple[float, Array] | None = None
    for k in range(len(order)):
        phi = phis[order[k]]
        th = th_d[k]
        q0 = np.concatenate([th[:4], np.log(phi), th[4:5] if offset else np.zeros(0)])
        q, cost, nf, _ = kernels.nvep_lm(xd, vd, Fd, q0, lower, upper, offset, 100, 1e-9)
        nfev += nf
        if best is None or cost < best[0]:
            best = (cost, q)
    assert best is not None
    q, _, nf, conv = kernels.nvep_lm(x, v, Fa, best[1], lower, upper, offset, 100, 1e-9)
    nfev += nf
    _, J = _nvep_resid_jac(m, F, q, offset)
    params = {"Kve": float(q[0]), "Cve": float(q[1]), "Cvi": float(q[2]), "Fc": float(q[3]),
              "vy": math.exp(q[4]), "eps_y": math.exp(q[5]), "eps_c": math.exp(q[6])}
    # Jacobian in SI coordinates for the standard errors (chain rule for the log parameters)
    Jsi = J.copy()
    Jsi[:, 4] /= params["vy"]
    Jsi[:, 5] /= params["eps_y"]
    Jsi[:, 6] /= params["eps_c"]
    names = [*_NVEP_LIN, "vy", "eps_y", "eps_c"] + (["F0"] if offset else [])
    return _finish("nvep", data, params, float(q[7]) if offset else 0.0, conv,
                   "converged" if conv else "iteration limit reached", Jsi, names, nfev, t0)


# ----------------------------------------------------------------------------- Bouc-Wen

_BW_FREE = ("alpha", "beta", "gamma", "c0", "c1", "k0", "k1")


def bouc_wen_initial(data: FitData, hbv: FitResult | None = None) -> dict[str, float]:
    """First estimates from the hysteretic biviscous fit.

    Postyield the internal variable saturates at z_max = (A / (beta + gamma))^(1/n): then the
    postyield slope is c0 c1 / (c0 + c1) (= Cpo) and the yield force c1 alpha z_max / (c0 + c1)
    (= Fy); preyield the damping tends to c1 (= Cpr). z saturates after a displacement of about
    z_max / A past a reversal, which the yield velocity fixes for a sine.
    """
    hb = (hbv if hbv is not None else fit_hysteretic_biviscous(data, offset=True)).params
    A, n = BOUC_WEN_FIXED["A"], BOUC_WEN_FIXED["n"]
    omega = 2.0 * math.pi * data.frequency_hz
    X = data.amplitude_m
    cpr, cpo = max(hb["Cpr"], 2.0 * hb["Cpo"] + 1.0), max(hb["Cpo"], 1.0)
    c1 = cpr
    c0 = cpo * c1 / (c1 - cpo)
    vy = hb["Fy"] / max(hb["Cpr"] - hb["Cpo"], 1e-9)
    dy = float(np.clip(vy**2 / (2.0 * X * omega**2), 1e-3 * X, 0.3 * X))
    zmax = A * dy
    beta = A / (2.0 * zmax**n)
    alpha = max(hb["Fy"], 1.0) * (c0 + c1) / (c1 * zmax)
    return {"alpha": alpha, "beta": beta, "gamma": beta, "c0": c0, "c1": c1, "k0": 0.0,
            "k1": 0.0}


def fit_bouc_wen(
    data: FitData, offset: bool = True, starts: int = 3, hbv: FitResult | None = None
) -> FitResult:
    """Modified Bouc-Wen fit (A = 301 and n = 2 fixed, x0 = 0; the offset takes k1 x0).

    Up to ``starts`` starts (the data-driven estimate, then beta and gamma scaled by 0.2 and 5);
    given the hysteretic biviscous fit ``hbv``, later starts are skipped once a start fits at
    least as well as it.
    """
    t0 = time.perf_counter()
    m, F = data.motion, data.F
    p0 = bouc_wen_initial(data, hbv)
    fscale = float(np.max(np.abs(F))) or 1.0
    xs = max(data.amplitude_m, 1e-6)
    # coordinates: log of the positive shape/damping parameters, scaled stiffnesses, offset
    logk = ("alpha", "beta", "gamma", "c0", "c1")

    def unpack(q: Array) -> tuple[dict[str, float], float]:
        p = {k: math.exp(q[i]) for i, k in enumerate(logk)}
        p["k0"] = q[5] * fscale / xs
        p["k1"] = q[6] * fscale / xs
        return p, (q[7] * fscale if offset else 0.0)

    def resid(q: Array) -> Array:
        p, f0 = unpack(q)
        return (bouc_wen(m, p, periodic=data.periodic) + f0 - F) / fscale

    best = None
    nfev = 0
    for scale in (1.0, 0.2, 5.0)[:starts]:
        q0 = np.array([math.log(p0["alpha"] * scale ** 0.5), math.log(p0["beta"] * scale),
                       math.log(p0["gamma"] * scale), math.log(p0["c0"]), math.log(p0["c1"]),
                       0.0, 0.0] + ([0.0] if offset else []))
        # physical bounds in log space (SI): alpha 1e-2..1e10 N/m, beta and gamma
        # 1e-3..1e13 1/m^2, c0 and c1 1e-2..1e8 N s/m (also keeps exp() finite)
        lo = np.array([math.log(1e-2), math.log(1e-3), math.log(1e-3), math.log(1e-2),
                       math.log(1e-2), 0.0, 0.0] + ([-np.inf] if offset else []))
        hi = np.array([math.log(1e10), math.log(1e13), math.log(1e13), math.log(1e8),
                       math.log(1e8), np.inf, np.inf] + ([np.inf] if offset else []))
        q0 = np.clip(q0, lo + 1e-9, np.where(np.isfinite(hi), hi - 1e-9, hi))
        try:
            res = least_squares(resid, q0, bounds=(lo, hi), method="trf", x_scale="jac",
                                max_nfev=200, ftol=1e-9, xtol=1e-9)
        except (ValueError, FloatingPointError):
            continue
        nfev += int(res.nfev)
        if best is None or res.cost < best.cost:
            best = res
        # further starts only when this one fits worse than the hysteretic biviscous model
        if hbv is not None and math.sqrt(2.0 * best.cost / len(F)) <= hbv.force_error:
            break
    if best is None:
        return _finish("bouc_wen", data, {**BOUC_WEN_FIXED, **p0}, 0.0, False,
                       "no start could be integrated", None, (), nfev, t0)
    p, f0 = unpack(best.x)
    params = {**p, **BOUC_WEN_FIXED}
    params = {k: float(params[k]) for k in MODELS["bouc_wen"].params}
    J = best.jac * fscale
    # to SI coordinates
    for i, k in enumerate(logk):
        J[:, i] = J[:, i] / params[k]
    J[:, 5] /= fscale / xs
    J[:, 6] /= fscale / xs
    if offset:
        J[:, 7] /= fscale
    names = [*logk, "k0", "k1"] + (["F0"] if offset else [])
    return _finish("bouc_wen", data, params, f0, bool(best.success), str(best.message),
                   J, names, nfev, t0)


# ----------------------------------------------------------------------------- dispatch

FITTERS: dict[str, Callable[..., FitResult]] = {
    "bingham": fit_bingham,
    "biviscous": fit_biviscous,
    "hysteretic_biviscous": fit_hysteretic_biviscous,
    "nvep": fit_nvep,
    "bouc_wen": fit_bouc_wen,
}


def fit_model(
    name: str, data: FitData, offset: bool = True, hbv: FitResult | None = None
) -> FitResult:
    """Fit one model by name; ``hbv`` (a hysteretic biviscous fit) seeds NVEP and Bouc-Wen."""
    try:
        fitter = FITTERS[name]
    except KeyError:
        raise ValueError(f"unknown model '{name}' (known: {', '.join(FITTERS)})") from None
    if name in ("nvep", "bouc_wen") and hbv is not None:
        return fitter(data, offset=offset, hbv=hbv)
    return fitter(data, offset=offset)


def fit_models(
    data: FitData, models: Sequence[str], offset: bool = True
) -> dict[str, FitResult]:
    """Fit several models to the same data, reusing the hysteretic biviscous fit as a seed."""
    out: dict[str, FitResult] = {}
    order = sorted(models, key=lambda m: 0 if m == "hysteretic_biviscous" else 1)
    for name in order:
        out[name] = fit_model(name, data, offset, out.get("hysteretic_biviscous"))
    return {name: out[name] for name in models}


__all__ = [
    "FITTERS", "FitData", "FitResult", "equivalent_damping", "fit_bingham", "fit_biviscous",
    "fit_bouc_wen", "fit_hysteretic_biviscous", "fit_model", "fit_nvep", "force_error",
    "hysteretic_biviscous",
]
