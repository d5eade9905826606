"""The extended model of one test: NVEP plus a set of rig and damper effects.

The physical chain the model follows (``docs/physics.md`` describes the simulated rig's)::

    LVDT x_a ─[compliance c = 1/k_s, backlash gap b]─ rod x_d ─ mass m ─ damper: NVEP
    (thermal, cavitation cap) + seal friction + gas spring ──> link force
    ──[delay d | low-pass tau]──> load cell

Shared effect parameters are given; the per-test NVEP parameters are fitted for them. The
fit stays a fast variable-projection problem because every effect enters in one of three ways:

* **kinematics** the NVEP sees: the force channel's delay evaluates the LVDT's Fourier series at
  ``t - d``; compliance moves the rod by the link force (``x_d = x_a - c F``,
  ``v_d = v_a - c dF/dt``, the measured force and its 8 ms Savitzky-Golay derivative); backlash
  puts the rod half the gap behind the actuator in contact and, once the rod force reaches
  zero, lets the unloaded rod creep (its damper force zero) until the actuator has crossed the
  gap (:mod:`rig.diagnose.rod`; the rod force uses the current NVEP, so the kinematics and the
  fit are iterated to a fixed point);
* **additive** forces subtracted from the target before the NVEP fit: polytropic gas spring
  ``F0 ((1 - kappa x)^-n - 1)`` (or its Taylor form ``k x + k2 x^2``), inertia ``m a``, seal
  friction ``Fs tanh(v / vs)``;
* **maps** of the damper force: thermal drift multiplies the NVEP's viscous part by
  ``1 - beta dT`` (and its yield part by ``1 - alpha dT``; the candidate keeps ``alpha = 0``),
  dT the within-test heating, solved by a fixed point on the target; cavitation caps one
  stroke's fluid force (samples at the cap are censored from the NVEP fit and predicted by
  the cap); a first-order force low-pass is inverted
  on the target (``F + tau dF/dt``) for the fit and applied to the prediction for the cost;
  samples inside the backlash gap are predicted as the offset alone.

Effects are a mapping ``name -> {parameter: value}`` in SI units (see :data:`PARAM_KEYS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numba import njit

from rig.analysis import kernels, reversal
from rig.diagnose.cases import Case
from rig.diagnose.rod import MAX_STEP_S, loose_rod

Array = np.ndarray
Effects = Mapping[str, Mapping[str, float]]

#: the SI parameters of each effect in the model
PARAM_KEYS: dict[str, tuple[str, ...]] = {
    "accumulator": ("k", "k2", "kappa", "n"),  # N/m, N/m^2 (Taylor form), 1/m, polytropic n
    "inertia": ("m",),                   # kg
    "friction": ("Fs", "vs"),            # N, m/s
    "thermal_drift": ("beta", "alpha"),  # 1/K (or 1/J without a temperature channel)
    "compliance": ("c",),                # m/N (1 / series stiffness)
    "sensor_delay": ("d", "tau"),        # s: pure delay, first-order low-pass time constant
    "backlash": ("b", "play"),  # m, total freeplay; 0: rod creeps, 1: play operator, 2: rod held
    "cavitation": ("cap", "kappa", "side", "soft"),  # N, 1/m, +1 compression / -1 rebound, N
    "asymmetry": ("ay", "ac", "a"),      # 1: yield, viscous, both parts x (1 + a sgn v)
    "end_stop": ("kc", "kr", "xc", "xr", "w"),  # N/m per stop, contact points [m], onset [m]
    "stroke_friction": ("F0", "F1", "F2", "vs"),  # N, N/m, N/m^2, m/s
    # N: profile coefficients over the travel since the last reversal (rig.analysis.reversal)
    "reversal_travel": reversal.keys(True),
}

CAVITATION_SOFTNESS_N = 20.0

#: additive forces of effects defined in other modules (rig.diagnose.openworld registers
#: ``unexplained``): name -> force(case, parameters, x, v, a) on the view's samples [N]
EXTRA_FORCES: dict[str, Callable[[Case, Mapping[str, float], Array, Array, Array], Array]] = {}


@njit(cache=True)
def play(x: Array, half: float) -> Array:  # pragma: no cover - compiled
    """Play operator (backlash) of half-width ``half`` over a periodic record (two passes)."""
    n = x.shape[0]
    y = np.empty(n)
    yd = x[0]
    for _ in range(2):
        for i in range(n):
            lo = x[i] - half
            hi = x[i] + half
            if yd < lo:
                yd = lo
            elif yd > hi:
                yd = hi
            y[i] = yd
    return y


@njit(cache=True)
def lowpass(u: Array, dt: float, tau: float) -> Array:  # pragma: no cover - compiled
    """First-order low-pass ``tau dy/dt = u - y`` over a periodic record (first-order hold)."""
    n = u.shape[0]
    y = np.empty(n)
    if tau <= 0.0:
        for i in range(n):
            y[i] = u[i]
        return y
    e = math.exp(-dt / tau)
    r = tau / dt * (1.0 - e)
    s = 0.0
    for i in range(n):
        s += u[i]
    yk = s / n
    for _ in range(2):
        up = u[n - 1]
        for i in range(n):
            # exact for an input linear between samples (first-order hold)
            yk = u[i] - (u[i] - up) * (tau / dt) + (yk - up + (u[i] - up) * (tau / dt)) * e
            up = u[i]
            y[i] = yk
    _ = r
    return y


def softmin(a: Array, cap: float | Array, s: float) -> Array:
    """Smooth minimum of ``a`` and ``cap`` with softness ``s`` (the simulated rig's form)."""
    m = np.minimum(a, cap)
    return m - s * np.log1p(np.exp(-np.abs(a - cap) / s))


def nvep_parts(q: Array, x: Array, v: Array) -> tuple[Array, Array]:
    """Viscous (Cve, Cvi) and yield (Kve, Fc) parts of the NVEP force at coordinates q."""
    return kernels.nvep_parts(np.asarray(q, dtype=float), x, v)


def asymmetry_parts(q: Array, x: Array, v: Array) -> tuple[Array, Array]:
    """``|Fc tanh(v / 4 eps_c)|`` and ``|viscous part|``: what ``asymmetry`` scales by a, b.

    ``F + a |yield| + b |viscous|`` is the yield force x (1 + a) in compression and x (1 - a)
    in rebound (and the viscous force likewise with b).
    """
    visc, _yld = nvep_parts(q, x, v)
    return np.abs(q[3] * np.tanh(v / (4.0 * math.exp(q[6])))), np.abs(visc)


def softplus(z: Array) -> Array:
    """``log(1 + e^z)`` without overflow."""
    return np.maximum(z, 0.0) + np.log1p(np.exp(-np.abs(z)))


def end_stop_shapes(x: Array, xc: float, xr: float, w: float) -> tuple[Array, Array]:
    """The compression and rebound stops' force per unit stiffness (smooth onset ``w``)."""
    return w * softplus((x - xc) / w), -w * softplus((-x - xr) / w)


def end_stop_force(eff: Effects, x: Array) -> Array:
    """The end stops' force (the simulated rig's form, ``docs/physics.md``)."""
    w = max(_get(eff, "end_stop", "w", 1e-3), 1e-6)
    sc, sr = end_stop_shapes(x, _get(eff, "end_stop", "xc", 1.0), _get(eff, "end_stop", "xr", 1.0),
                             w)
    return _get(eff, "end_stop", "kc") * sc + _get(eff, "end_stop", "kr") * sr


def stroke_friction_force(eff: Effects, x: Array, v: Array) -> Array:
    """Friction varying along the stroke: ``(F0 + F1 x + F2 x^2) tanh(v / vs)``."""
    vs = max(_get(eff, "stroke_friction", "vs", 1e-3), 1e-7)
    amp = (_get(eff, "stroke_friction", "F0") + _get(eff, "stroke_friction", "F1") * x
           + _get(eff, "stroke_friction", "F2") * x * x)
    return amp * np.tanh(v / vs)


def nvep_columns(q: Array, x: Array, v: Array) -> Array:
    """The linear NVEP columns (Kve, Cve, Cvi, Fc, offset) at the shape parameters of q."""
    return kernels.nvep_columns(np.asarray(q, dtype=float), x, v)


def nvep_shape_columns(q: Array, x: Array, v: Array, step: float = 1e-4) -> Array:
    """Derivatives of the NVEP force along its shape coordinates (log vy, eps_y, eps_c)."""
    lin = np.array([q[0], q[1], q[2], q[3], q[7]])
    cols = []
    for j in (4, 5, 6):
        up, dn = q.copy(), q.copy()
        up[j] += step
        dn[j] -= step
        cols.append((nvep_columns(up, x, v) - nvep_columns(dn, x, v)) @ lin / (2.0 * step))
    return np.column_stack(cols)


@dataclass
class View:
    """What the NVEP part of the model sees in one test under a set of effects.

    The arrays cover the test's samples ``idx`` when that is possible, else every sample; in
    the second case ``pick`` selects the samples ``idx`` from them (None: every sample counts).
    """

    pick: Array | None
    x: Array  # damper rod position about mid-stroke [m]
    v: Array
    a: Array
    y: Array  # force target of the NVEP part (sensor inverted, additive forces removed)
    add: Array  # additive forces (gas, inertia, friction) [N]
    fit: Array | None  # samples that inform the NVEP fit (None: all)
    contact: Array | None  # backlash: False while the gap is open
    heat: Array | None  # thermal: within-test heating regressor
    beta: float
    alpha: float
    cap: Array | None  # cavitation cap on the fluid force along the stroke [N]
    side: float
    soft: float  # the cap's knee: smooth-minimum width [N]
    tau: float  # force low-pass time constant [s]
    ay: float = 0.0  # asymmetry of the yield part
    ac: float = 0.0  # asymmetry of the viscous part


def reversal_travel_force(case: Case, p: Mapping[str, float], sel: Array | None,
                          v: Array) -> Array:
    """The force localised in the travel since the last reversal, on the samples ``sel``."""
    s = case.reversal_travel()[0]
    if sel is not None:
        s = s[sel]
    return reversal.reversal_force(p, s, reversal.direction(v, case.vmax),
                                   float(case.current_a or 0.0))


def _get(eff: Effects, name: str, key: str, default: float = 0.0) -> float:
    p = eff.get(name)
    if p is None:
        return default
    return float(p.get(key, default))


def cavitation_cap(x: Array, cap: float, kappa: float) -> Array:
    """The cap along the stroke: ``cap (1 - kappa x)^-1.4`` (gas pressure behind the piston)."""
    return cap * np.maximum(1.0 - kappa * x, 0.05) ** -1.4


def gas_shape(x: Array, kappa: float, n: float) -> Array:
    """The polytropic gas spring's force per unit mid-stroke stiffness, zero at mid-stroke.

    ``F0 ((1 - kappa x)^-n - 1)`` with ``F0 = k / (n kappa)`` (``kappa = A_rod / V0``: the
    gas volume's relative change per metre of rod travel, ``F0 = p0 A_rod``); its slope at
    mid-stroke is 1. ``kappa = 0`` is the linear spring ``x``.
    """
    if kappa == 0.0:
        return x
    return (np.maximum(1.0 - kappa * x, 0.05) ** (-n) - 1.0) / (n * kappa)


def gas_force(eff: Effects, x: Array) -> Array:
    """The accumulator's force: polytropic when ``kappa`` is given, else ``k x + k2 x^2``."""
    k = _get(eff, "accumulator", "k")
    kappa = _get(eff, "accumulator", "kappa")
    if kappa != 0.0:
        return k * gas_shape(x, kappa, _get(eff, "accumulator", "n", 1.4))
    return k * x + _get(eff, "accumulator", "k2") * x * x


def rod_extras(eff: Effects) -> Array:
    """The rod's extra parameters for :mod:`rig.diagnose.rod`: (k, k2, Fs, vs, m).

    A polytropic spring enters by its Taylor series to second order.
    """
    k2 = _get(eff, "accumulator", "k2")
    kappa = _get(eff, "accumulator", "kappa")
    if kappa != 0.0:
        k2 = _get(eff, "accumulator", "k") * (_get(eff, "accumulator", "n", 1.4) + 1.0) \
            * kappa / 2.0
    return np.array([_get(eff, "accumulator", "k"), k2,
                     _get(eff, "friction", "Fs"), max(_get(eff, "friction", "vs", 1e-3), 1e-7),
                     _get(eff, "inertia", "m")])


def needs_rod(eff: Effects) -> bool:
    """Whether the rod's motion depends on the damper force (a backlash whose rod creeps)."""
    return _get(eff, "backlash", "b") > 0.0 and not _get(eff, "backlash", "play") > 0.0


def view(case: Case, eff: Effects, idx: Array | None = None, q: Array | None = None) -> View:
    """Apply the effects' kinematic and additive parts to one test (at samples ``idx``).

    ``q`` (default: the test's baseline) is the NVEP the rod's force balance uses when a
    compliance or a backlash is in the model.
    """
    d = _get(eff, "sensor_delay", "d")
    tau = _get(eff, "sensor_delay", "tau")
    b = _get(eff, "backlash", "b")
    c = _get(eff, "compliance", "c")
    rod = b > 0.0
    full = tau > 0.0 or rod  # these need every sample (a filter, the rod's dynamics)
    sel = None if full else idx
    if d > 0.0:
        x, v, a = case.kinematics_at(d, sel)
    elif sel is None:
        x, v, a = case.x, case.v, case.a
    else:
        x, v, a = case.x[sel], case.v[sel], case.a[sel]
    F = case.F if sel is None else case.F[sel]
    Fdot = case.Fdot if sel is None else case.Fdot[sel]
    yF = F + tau * Fdot if tau > 0.0 else F
    if c > 0.0:
        # the rod lags the actuator by the spring's deflection under the measured link force
        x = x - c * (yF - float(np.mean(case.F)))
        v = v - c * (case.Fdot_smooth if sel is None else case.Fdot_smooth[sel])
    contact = None
    mode = _get(eff, "backlash", "play")
    if rod and mode > 0.0:
        # play operator: the piston stays where the actuator left it while the gap is crossed
        half = 0.5 * b
        xd = play(np.ascontiguousarray(x), half)
        contact = np.abs(x - xd) >= half * (1.0 - 1e-9)
        v = np.where(contact, v, 0.0)
        a = np.where(contact, a, 0.0)
        x = xd
        if mode > 1.5:
            # the rod held by its seals while the gap is crossed: the load cell keeps reading
            # the damper's force at rest (its spring parts at the held position), not zero
            contact = None
    elif rod:
        qq = case.q0 if q is None else q
        xd, vd, side = loose_rod(np.ascontiguousarray(x), np.ascontiguousarray(v),
                                 np.ascontiguousarray(a), case.dt, qq, rod_extras(eff), b,
                                 MAX_STEP_S)
        contact = side != 0.0
        a = np.where(contact, a, 0.0)
        x, v = xd, vd
    add = np.zeros_like(x)
    if "accumulator" in eff:
        add = add + gas_force(eff, x)
    if "inertia" in eff:
        add = add + _get(eff, "inertia", "m") * a
    if "friction" in eff:
        vs = max(_get(eff, "friction", "vs", 1e-3), 1e-7)
        add = add + _get(eff, "friction", "Fs") * np.tanh(v / vs)
    for name, extra in EXTRA_FORCES.items():
        if name in eff:
            add = add + extra(case, eff[name], x, v, a)
    if "end_stop" in eff:
        add = add + end_stop_force(eff, x)
    if "stroke_friction" in eff:
        add = add + stroke_friction_force(eff, x, v)
    if "reversal_travel" in eff:
        add = add + reversal_travel_force(case, eff["reversal_travel"], sel, v)
    y = yF - add
    fit = contact
    cap_arr = None
    side_c = _get(eff, "cavitation", "side", 1.0) or 1.0
    cap = _get(eff, "cavitation", "cap", math.inf) if "cavitation" in eff else math.inf
    soft = _get(eff, "cavitation", "soft", CAVITATION_SOFTNESS_N) or CAVITATION_SOFTNESS_N
    if math.isfinite(cap):
        cap_arr = cavitation_cap(x, cap, _get(eff, "cavitation", "kappa"))
        free = side_c * y < cap_arr - 3.0 * soft
        fit = free if fit is None else (fit & free)
    heat = None
    beta = alpha = 0.0
    if "thermal_drift" in eff:
        heat = case.heat if sel is None else case.heat[sel]
        beta = _get(eff, "thermal_drift", "beta")
        alpha = _get(eff, "thermal_drift", "alpha")
    pick = idx if (full and idx is not None) else None
    return View(pick, np.ascontiguousarray(x), np.ascontiguousarray(v), a, y, add, fit, contact,
                heat, beta, alpha, cap_arr, side_c, soft, tau,
                _get(eff, "asymmetry", "ay") + _get(eff, "asymmetry", "a"),
                _get(eff, "asymmetry", "ac") + _get(eff, "asymmetry", "a"))


def _maps(vw: View) -> bool:
    """Whether the target depends on the NVEP coordinates (iterated to a fixed point)."""
    return (vw.heat is not None and (vw.beta != 0.0 or vw.alpha != 0.0)) or vw.ay != 0.0 \
        or vw.ac != 0.0


def target(vw: View, q: Array) -> Array:
    """The NVEP fit target: thermal multipliers and asymmetry undone at the coordinates q."""
    if not _maps(vw):
        return vw.y
    y = vw.y
    if vw.heat is not None and (vw.beta != 0.0 or vw.alpha != 0.0):
        visc, yld = nvep_parts(q, vw.x, vw.v)
        y = y + vw.heat * (vw.beta * visc + vw.alpha * yld)
    if vw.ay != 0.0 or vw.ac != 0.0:
        ya, va = asymmetry_parts(q, vw.x, vw.v)
        y = y - vw.ay * ya - vw.ac * va
    return y


def predict(case: Case, vw: View, q: Array) -> Array:
    """The model's load-cell force on the view's samples."""
    visc, yld = nvep_parts(q, vw.x, vw.v)
    if vw.heat is not None:
        visc = visc * (1.0 - vw.beta * vw.heat)
        yld = yld * (1.0 - vw.alpha * vw.heat)
    damper = visc + yld
    if vw.ay != 0.0 or vw.ac != 0.0:
        ya, va = asymmetry_parts(q, vw.x, vw.v)
        damper = damper + vw.ay * ya + vw.ac * va
    if vw.cap is not None:
        damper = vw.side * softmin(vw.side * damper, vw.cap, vw.soft)
    F = damper + vw.add + q[7]
    if vw.contact is not None:
        F = np.where(vw.contact, F, q[7])
    if vw.tau > 0.0:
        F = lowpass(np.ascontiguousarray(F), case.dt, vw.tau)
    return F


# restarts around the warm start: narrower smoothing widths (a baseline that absorbed an
# effect widened them), a shifted yield velocity
_START_STEPS = np.array([(1.0, 1.0, 0.35), (1.0, 1.0, 0.6), (1.0, 0.5, 0.5), (0.8, 1.0, 1.0),
                         (1.25, 1.0, 1.0), (1.0, 2.0, 1.6)])
# and a global grid relative to the peak velocity, as ``rig fit`` starts NVEP
_START_GLOBAL = np.array([(fy, ey, ec) for fy in (0.05, 0.12) for ey in (0.007, 0.025)
                          for ec in (0.003, 0.008, 0.025)])


def _starts(x: Array, v: Array, y: Array, q: Array) -> list[Array]:
    """Shape-parameter restarts (local and global) that beat q's shape on the projected cost."""
    vmax = float(np.max(np.abs(v))) or 1.0
    base = np.exp(q[4:7])
    phis = np.vstack([base[None, :], base[None, :] * _START_STEPS, _START_GLOBAL * vmax])
    phis[:, 0] = np.minimum(phis[:, 0], 0.95 * vmax)
    sl = slice(None, None, max(1, len(x) // 250))
    xs, vs, ys = (np.ascontiguousarray(a[sl]) for a in (x, v, y))
    costs, th = kernels.nvep_projected(xs, vs, ys, phis, True)
    out = []
    nloc = 1 + len(_START_STEPS)
    for part in (slice(1, nloc), slice(nloc, len(phis))):
        k = part.start + int(np.argmin(costs[part]))
        if costs[k] < costs[0] * (1.0 - 1e-9):
            out.append(np.concatenate([th[k, :4], np.log(phis[k]), th[k, 4:5]]))
    return out


def fit_nvep(
    case: Case, vw: View, q0: Array, iters: int = 1, max_iter: int = 40, tol: float = 1e-9,
    restart: bool = True,
) -> Array:
    """Refit the per-test NVEP on the view's samples.

    Two starts: the warm start ``q0`` and the best cell of a small projected grid over the shape
    parameters (vy, eps_y, eps_c); the lower final cost wins. The second start matters: a
    baseline that absorbed an effect (a delay widening eps_c, say) is a local minimum once the
    effect is modelled.
    """
    q = np.clip(q0, case.lower, case.upper)
    n = len(vw.x)
    if vw.pick is not None:
        sel = np.zeros(n, dtype=bool)
        sel[vw.pick] = True
    else:
        sel = np.ones(n, dtype=bool)
    if vw.fit is not None:
        sel &= vw.fit
    if sel.sum() < 12:
        return q
    x, v = np.ascontiguousarray(vw.x[sel]), np.ascontiguousarray(vw.v[sel])
    rounds = iters if (vw.heat is not None or vw.ay != 0.0 or vw.ac != 0.0) else 1

    def best_of(starts: list[Array]) -> tuple[Array, float, int]:
        """The lowest-cost Levenberg-Marquardt fit over ``starts``, and which start won."""
        bq, bc, won = starts[0], math.inf, 0
        for k, q_start in enumerate(starts):
            qn, cost, _nfev, _conv = kernels.nvep_lm(
                x, v, y, np.clip(q_start, case.lower, case.upper), case.lower, case.upper,
                True, max_iter, tol)
            if cost < bc:
                bq, bc, won = qn, cost, k
        return bq, bc, won

    best_q = q
    for r in range(max(1, rounds)):
        y = np.ascontiguousarray(target(vw, best_q if r else q)[sel])
        starts = [best_q if r else q]
        if restart and r == 0:
            starts += _starts(x, v, y, q)
        best_q, best_c, won = best_of(starts)
        if won > 0:
            # a restart won: the warm start sat in another basin, and the restarts were placed
            # about it; place them again about the winner (a 2.5 ms delay: a high-current
            # test's fit from the baseline's coordinates stayed 60x above its noise)
            again = _starts(x, v, y, best_q)
            if again:
                q2, c2, _won = best_of(again)
                if c2 < best_c:
                    best_q = q2
    return best_q


@dataclass(frozen=True)
class Evaluation:
    """One test under one model: the refitted NVEP, the prediction and its cost."""

    q: Array
    Fhat: Array
    cost: float

    def force_error(self, case: Case) -> float:
        """Eq (27): RMS force error over the maximum measured force."""
        return math.sqrt(self.cost / case.n) / case.fmax if case.fmax > 0 else math.nan

    def damping_error(self, case: Case) -> float:
        """Relative error of the model's equivalent damping against the measured Ceq."""
        ceq = float(case.ceq_w @ self.Fhat)
        return abs(ceq - case.Ceq) / abs(case.Ceq) if case.Ceq else math.nan


def evaluate(
    case: Case, eff: Effects, q0: Array, idx: Array | None = None, iters: int = 2,
    max_iter: int = 40, restart: bool = True,
) -> Evaluation:
    """Refit the per-test NVEP under ``eff`` and score the prediction.

    With ``idx`` (sample indices) the fit and the cost use those samples only: the profiles
    over shared parameters run on part of a test. ``Fhat`` covers the same samples. When the
    rod's motion depends on the damper force (compliance, backlash) the kinematics and the fit
    are iterated to a fixed point.
    """
    q = q0
    rounds = 3 if needs_rod(eff) else 1
    # a profile (idx given) compares costs between nearby points: a looser tolerance will do
    tol = 1e-7 if idx is not None else 1e-9
    mi = min(max_iter, 20) if idx is not None else max_iter
    for r in range(rounds):
        vw = view(case, eff, idx, q)
        q = fit_nvep(case, vw, q, iters, mi, tol, restart=restart and r == 0)
    vw = view(case, eff, idx, q) if rounds > 1 else vw
    Fhat = predict(case, vw, q)
    if vw.pick is not None:
        Fhat = Fhat[vw.pick]
    F = case.F if idx is None else case.F[idx]
    r = F - Fhat
    return Evaluation(q, Fhat, float(r @ r))
