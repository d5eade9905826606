"""The per-sample physics loop, compiled with numba.

Everything the loop needs is packed into flat float64 arrays so one compiled function serves
every configuration: ``P`` (parameters and commands, indices ``P_*``), ``LAW`` (one row per
damper-model parameter: value at 0 A and at 1 A, frequency factor already applied, thermal
class), ``S`` (the state, indices ``S_*``, carried from call to call) and ``OUT`` (one row per
output sample, columns ``C_*``). ``sim.physics.plant`` builds them from the config; the
equations are those of ``docs/physics.md``.

Sign convention: ``x`` and ``v`` are positive in compression (rod going in) and a positive force
is compressive (it resists compression), so a damper force has the sign of ``v``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

Array = np.ndarray

# damper models
M_NVEP = 0
M_HB = 1
M_BW = 2
MODEL_CODES = {"nvep": M_NVEP, "hysteretic_biviscous": M_HB, "bouc_wen": M_BW}

# thermal classes of a model parameter
TH_NONE = 0
TH_VISCOUS = 1
TH_YIELD = 2

NPAR_MAX = 10

# ----------------------------------------------------------------------------- P: parameters
_p = iter(range(1000))
P_MODEL = next(_p)
P_NPAR = next(_p)
P_ACT_IDEAL = next(_p)
P_KP = next(_p)            # position loop gain [1/s]
P_FF = next(_p)            # velocity feed-forward [1]
P_TAU_V = next(_p)         # servo-valve time constant [s]
P_VMAX = next(_p)          # valve velocity limit [m/s]
P_FSTALL = next(_p)        # actuator stall force [N]
P_COIL_R = next(_p)
P_COIL_L = next(_p)
P_VCOMP = next(_p)
P_ISAT = next(_p)
P_SNORM = next(_p)         # tanh(1 A / I_sat)
P_ACC_ON = next(_p)
P_AROD = next(_p)
P_APIST = next(_p)
P_VGAS = next(_p)
P_PABS0 = next(_p)
P_PATM = next(_p)
P_NPOLY = next(_p)
P_TARE = next(_p)
P_INERTIA_ON = next(_p)
P_MASS = next(_p)
P_FRIC_ON = next(_p)
P_FRIC_F = next(_p)
P_FRIC_VS = next(_p)
P_TH_ON = next(_p)
P_T_AMB = next(_p)
P_T_REF = next(_p)
P_C_TH = next(_p)
P_G_TH = next(_p)
P_BETA_VISC = next(_p)
P_ALPHA_YIELD = next(_p)
P_FL_ON = next(_p)
P_TAU_F = next(_p)
P_REM_ON = next(_p)
P_REM_FRAC = next(_p)
P_REM_DECAY = next(_p)
P_COMP_ON = next(_p)
P_KS = next(_p)
P_BL_ON = next(_p)
P_HALF_GAP = next(_p)
P_KCONTACT = next(_p)
P_CAV_ON = next(_p)
P_PVAP = next(_p)
P_CAV_SOFT = next(_p)
P_CAV_SIGN = next(_p)      # +1: compression stroke cavitates, -1: rebound
P_LP_ON = next(_p)
P_TAU_LP = next(_p)
P_ASYM_ON = next(_p)
P_ASYM_Y = next(_p)        # yield force x (1 + a sgn v)
P_ASYM_C = next(_p)        # viscous force x (1 + b sgn v)
P_ES_ON = next(_p)
P_ES_XC = next(_p)         # compression stop contact point [m]
P_ES_XR = next(_p)         # rebound stop contact point [m] (from mid-stroke, positive)
P_ES_KC = next(_p)         # compression stop stiffness [N/m] (0: none)
P_ES_KR = next(_p)
P_ES_W = next(_p)          # onset width [m]
P_SF_ON = next(_p)
P_SF_F0 = next(_p)         # stroke friction F0 + F1 x + F2 x^2 [N, N/m, N/m^2]
P_SF_F1 = next(_p)
P_SF_F2 = next(_p)
P_SF_VS = next(_p)
P_HMAX = next(_p)
P_BW_H = next(_p)          # largest RK4 step of the Bouc-Wen state
# commands
P_AMP_CMD = next(_p)
P_FREQ = next(_p)
P_RUNNING = next(_p)
P_RAMP_RATE = next(_p)     # amplitude ramp rate [m/s]
P_I_CMD = next(_p)
P_PROG_ON = next(_p)       # 1: the reference is the program table REF, not the sine
P_PROG_T0 = next(_p)       # time of the table's first point [s]
P_PROG_RATE = next(_p)     # table points per second [1/s]
P_PROG_STOP = next(_p)     # program time the reference is frozen at (< 0: not frozen) [s]
NP = next(_p)

# ----------------------------------------------------------------------------- S: state
_s = iter(range(1000))
S_T = next(_s)
S_PHASE = next(_s)
S_AMP = next(_s)
S_XA = next(_s)
S_VA = next(_s)
S_AA = next(_s)
S_XD = next(_s)
S_VD = next(_s)
S_AD = next(_s)
S_I = next(_s)
S_IF = next(_s)
S_IPK = next(_s)
S_IMAG = next(_s)
S_TEMP = next(_s)
S_Y = next(_s)
S_Z = next(_s)
S_FCHAIN = next(_s)
S_FLP = next(_s)
S_FFL = next(_s)
S_FFR = next(_s)
S_FGAS = next(_s)
S_FIN = next(_s)
S_POWER = next(_s)
S_ENERGY = next(_s)
S_REF = next(_s)
S_NODE_FAIL = next(_s)
S_SPOOL = next(_s)
S_HLAST = next(_s)      # substep of the cached decay factors below
S_E_COIL = next(_s)
S_E_FIELD = next(_s)
S_E_REM = next(_s)
S_E_SPOOL = next(_s)
S_E_TH = next(_s)
S_E_LP = next(_s)
S_PAR_I = next(_s)      # magnetising current and temperature the parameters were made for
S_PAR_T = next(_s)
S_TS = next(_s)         # time at the start of the present substep
S_PAR0 = next(_s)
NS = S_PAR0 + NPAR_MAX

# ----------------------------------------------------------------------------- OUT columns
_c = iter(range(1000))
C_XA = next(_c)
C_VA = next(_c)
C_AA = next(_c)
C_XD = next(_c)
C_VD = next(_c)
C_AD = next(_c)
C_F = next(_c)        # force through the chain (what an ideal load cell reads)
C_FSENS = next(_c)    # after the low-pass lag of the force channel
C_FFL = next(_c)      # fluid (model) force
C_FFR = next(_c)      # seal friction
C_FGAS = next(_c)     # gas spring
C_FIN = next(_c)      # inertia m a
C_I = next(_c)        # coil current
C_IF = next(_c)       # field (lagged) current
C_IMAG = next(_c)     # magnetising current incl. remanence
C_TEMP = next(_c)
C_POWER = next(_c)
C_ENERGY = next(_c)
C_REF = next(_c)      # commanded position
C_PAR0 = next(_c)
NC = C_PAR0 + NPAR_MAX


# ----------------------------------------------------------------------------- pieces


@njit(cache=True)
def gas_force(P: Array, x: float) -> float:  # pragma: no cover - compiled
    """Gas spring force on the rod at compression ``x`` (positive: compressive), untared."""
    vol = P[P_VGAS] - P[P_AROD] * x
    p = P[P_PABS0] * (P[P_VGAS] / vol) ** P[P_NPOLY]
    return (p - P[P_PATM]) * P[P_AROD]


@njit(cache=True)
def gas_pressure(P: Array, x: float) -> float:  # pragma: no cover - compiled
    """Absolute gas pressure at compression ``x``."""
    vol = P[P_VGAS] - P[P_AROD] * x
    return P[P_PABS0] * (P[P_VGAS] / vol) ** P[P_NPOLY]


@njit(cache=True)
def _smooth_min(a: float, b: float, s: float) -> float:  # pragma: no cover - compiled
    m = min(a, b)
    return m - s * math.log1p(math.exp(-abs(a - b) / s))


@njit(cache=True)
def _softplus(z: float) -> float:  # pragma: no cover - compiled
    """``log(1 + e^z)`` without overflow (the end stops' smooth onset)."""
    return max(z, 0.0) + math.log1p(math.exp(-abs(z)))


@njit(cache=True)
def _bw_rates(
    x: float, v: float, y: float, z: float, S: Array
) -> tuple[float, float]:  # pragma: no cover - compiled
    """dy/dt and dz/dt of the modified Bouc-Wen model with the current parameters in S."""
    alpha = S[S_PAR0 + 0]
    beta = S[S_PAR0 + 1]
    gamma = S[S_PAR0 + 2]
    A = S[S_PAR0 + 3]
    n = S[S_PAR0 + 4]
    c0 = S[S_PAR0 + 5]
    c1 = S[S_PAR0 + 6]
    k0 = S[S_PAR0 + 7]
    yd = (alpha * z + c0 * v + k0 * (x - y)) / (c0 + c1)
    r = v - yd
    az = abs(z)
    if n == 2.0:
        zn1 = az
    else:
        zn1 = az ** (n - 1.0)
    zd = -gamma * abs(r) * z * zn1 - beta * r * zn1 * az + A * r
    return yd, zd


@njit(cache=True)
def _bw_advance(
    S: Array, x0: float, v0: float, x1: float, v1: float, h: float, hmax: float
) -> None:  # pragma: no cover - compiled
    """RK4 of (y, z) over one substep with x, v linear between the end points."""
    nsub = max(1, math.ceil(h / hmax - 1e-9))
    dt = h / nsub
    y = S[S_Y]
    z = S[S_Z]
    for s in range(nsub):
        f0 = s / nsub
        fm = (s + 0.5) / nsub
        f1 = (s + 1.0) / nsub
        xa = x0 + f0 * (x1 - x0)
        va = v0 + f0 * (v1 - v0)
        xm = x0 + fm * (x1 - x0)
        vm = v0 + fm * (v1 - v0)
        xb = x0 + f1 * (x1 - x0)
        vb = v0 + f1 * (v1 - v0)
        k1y, k1z = _bw_rates(xa, va, y, z, S)
        k2y, k2z = _bw_rates(xm, vm, y + 0.5 * dt * k1y, z + 0.5 * dt * k1z, S)
        k3y, k3z = _bw_rates(xm, vm, y + 0.5 * dt * k2y, z + 0.5 * dt * k2z, S)
        k4y, k4z = _bw_rates(xb, vb, y + dt * k3y, z + dt * k3z, S)
        y += dt * (k1y + 2.0 * k2y + 2.0 * k3y + k4y) / 6.0
        z += dt * (k1z + 2.0 * k2z + 2.0 * k3z + k4z) / 6.0
    S[S_Y] = y
    S[S_Z] = z


@njit(cache=True)
def fluid_force(
    model: int, x: float, v: float, a: float, S: Array
) -> float:  # pragma: no cover - compiled
    """The damper model force with the parameters in ``S[S_PAR0:]`` (Bouc-Wen: state y, z)."""
    if model == M_NVEP:
        Kve = S[S_PAR0 + 0]
        Cve = S[S_PAR0 + 1]
        Cvi = S[S_PAR0 + 2]
        Fc = S[S_PAR0 + 3]
        vy = S[S_PAR0 + 4]
        eps_y = S[S_PAR0 + 5]
        eps_c = S[S_PAR0 + 6]
        svi = 0.5 * (1.0 + math.tanh((abs(v) - vy) / (4.0 * eps_y)))
        sve = 1.0 - svi
        sc = math.tanh(v / (4.0 * eps_c))
        return sve * (Kve * x + Cve * v) + svi * Cvi * v + sc * Fc
    if model == M_HB:
        Fy = S[S_PAR0 + 0]
        Cpo = S[S_PAR0 + 1]
        Cpr = S[S_PAR0 + 2]
        v0 = S[S_PAR0 + 3]
        sgn = 1.0 if a >= 0.0 else -1.0
        f = Cpr * (v - sgn * v0)
        lo = Cpo * v - Fy
        hi = Cpo * v + Fy
        return min(max(f, lo), hi)
    # modified Bouc-Wen: F = c1 ydot + k1 (x - x0)
    yd, _ = _bw_rates(x, v, S[S_Y], S[S_Z], S)
    return S[S_PAR0 + 6] * yd + S[S_PAR0 + 8] * (x - S[S_PAR0 + 9])


@njit(cache=True)
def _damper_total(
    P: Array, S: Array, model: int, x: float, v: float, a: float
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """(fluid force after cavitation, seal friction, gas force) at (x, v, a)."""
    ffl = fluid_force(model, x, v, a, S)
    if P[P_ASYM_ON] > 0.0:
        if model == M_NVEP:
            # the yield (Fc) and viscous (Cve, Cvi) parts, each larger on one stroke
            svi = 0.5 * (1.0 + math.tanh((abs(v) - S[S_PAR0 + 4]) / (4.0 * S[S_PAR0 + 5])))
            visc = ((1.0 - svi) * S[S_PAR0 + 1] + svi * S[S_PAR0 + 2]) * v
            yld = S[S_PAR0 + 3] * math.tanh(v / (4.0 * S[S_PAR0 + 6]))
            ffl += P[P_ASYM_Y] * abs(yld) + P[P_ASYM_C] * abs(visc)
        else:
            ffl += P[P_ASYM_Y] * (1.0 if v >= 0.0 else -1.0) * ffl
    pg = 0.0
    if P[P_CAV_ON] > 0.0 or P[P_ACC_ON] > 0.0:
        pg = gas_pressure(P, x)
    if P[P_CAV_ON] > 0.0:
        if P[P_CAV_SIGN] > 0.0:
            cap = (pg - P[P_PVAP]) * (P[P_APIST] - P[P_AROD])
            ffl = _smooth_min(ffl, cap, P[P_CAV_SOFT])
        else:
            cap = (pg - P[P_PVAP]) * P[P_APIST]
            ffl = -_smooth_min(-ffl, cap, P[P_CAV_SOFT])
    ffr = 0.0
    if P[P_FRIC_ON] > 0.0:
        ffr = P[P_FRIC_F] * math.tanh(v / P[P_FRIC_VS])
    if P[P_SF_ON] > 0.0:
        fs = max(P[P_SF_F0] + P[P_SF_F1] * x + P[P_SF_F2] * x * x, 0.0)
        ffr += fs * math.tanh(v / P[P_SF_VS])
    fg = 0.0
    if P[P_ACC_ON] > 0.0:
        fg = (pg - P[P_PATM]) * P[P_AROD] - P[P_TARE]
    if P[P_ES_ON] > 0.0:
        w = P[P_ES_W]
        fg += P[P_ES_KC] * w * _softplus((x - P[P_ES_XC]) / w)
        fg -= P[P_ES_KR] * w * _softplus((-x - P[P_ES_XR]) / w)
    return ffl, ffr, fg


@njit(cache=True)
def _spring(P: Array, delta: float) -> float:  # pragma: no cover - compiled
    """Force of the fixture/load-cell link at stretch ``delta`` = x_actuator - x_damper."""
    k = P[P_KS] if P[P_COMP_ON] > 0.0 else P[P_KCONTACT]
    if P[P_BL_ON] > 0.0:
        g = P[P_HALF_GAP]
        if delta > g:
            return k * (delta - g)
        if delta < -g:
            return k * (delta + g)
        return 0.0
    return k * delta


@njit(cache=True)
def _node_residual(
    P: Array, S: Array, model: int, h: float, xa1: float, v: float
) -> float:  # pragma: no cover - compiled
    """Force balance on the moving mass at the end of a substep, for node velocity v."""
    x = S[S_XD] + h * v
    a = (v - S[S_VD]) / h
    ffl, ffr, fg = _damper_total(P, S, model, x, v, a)
    m = P[P_MASS] if P[P_INERTIA_ON] > 0.0 else 0.0
    return m * a + ffl + ffr + fg - _spring(P, xa1 - x)


@njit(cache=True)
def _servo_residual(
    P: Array, S: Array, model: int, h: float, xa0: float, va0: float, u: float, v: float
) -> float:  # pragma: no cover - compiled
    """Load-flow balance of the rigidly coupled actuator for end-of-substep velocity v."""
    x = xa0 + 0.5 * (va0 + v) * h
    a = (v - va0) / h
    ffl, ffr, fg = _damper_total(P, S, model, x, v, a)
    m = P[P_MASS] if P[P_INERTIA_ON] > 0.0 else 0.0
    load = ffl + ffr + fg + m * a
    sg = 1.0 if u >= 0.0 else -1.0
    return v - u * math.sqrt(max(0.0, 1.0 - sg * load / P[P_FSTALL]))


# the two implicit balances one root solver serves: which residual ``_residual`` evaluates
R_NODE = 0  # backward-Euler node velocity of the compliant chain (``_node_residual``)
R_SERVO = 1  # velocity of the rigidly coupled servo actuator (``_servo_residual``)


@njit(cache=True)
def _residual(
    kind: int, P: Array, S: Array, model: int, h: float, a: float, b: float, u: float, v: float
) -> float:  # pragma: no cover - compiled
    """The residual ``kind`` at velocity v (``a``, ``b``, ``u``: that residual's arguments)."""
    if kind == R_NODE:
        return _node_residual(P, S, model, h, a, v)
    return _servo_residual(P, S, model, h, a, b, u, v)


@njit(cache=True)
def _secant(
    kind: int, P: Array, S: Array, model: int, h: float, a: float, b: float, u: float,
    v: float, g: float, v1: float, g1: float, n: int, tol: float,
) -> tuple[float, float, float, float, bool]:  # pragma: no cover - compiled
    """Up to ``n`` secant steps from (v, g), (v1, g1), abandoned once they stop converging.

    Returns the last two iterates and their residuals, and whether ``|g1| <= tol``.
    """
    for _ in range(n):
        if abs(g1) <= tol:
            return v, g, v1, g1, True
        if g1 == g or abs(g1) > 0.7 * abs(g):
            return v, g, v1, g1, False
        v2 = v1 - g1 * (v1 - v) / (g1 - g)
        v, g = v1, g1
        v1 = v2
        g1 = _residual(kind, P, S, model, h, a, b, u, v1)
    return v, g, v1, g1, False


@njit(cache=True)
def _bracketed_root(
    kind: int, P: Array, S: Array, model: int, h: float, a: float, b: float, u: float,
    lo: float, hi: float, v: float, tol: float, xtol: float, dv_scale: float, dv_base: float,
    dv_v: float, maxit: int,
) -> float:  # pragma: no cover - compiled
    """The root of a residual increasing in v, bracketed by ``residual(lo) <= 0 <= residual(hi)``.

    Safeguarded Newton from ``v`` (a finite-difference slope, step
    ``dv_scale * (dv_base + dv_v * |v|)``); a step that leaves the bracket, or a slope that is
    not positive, bisects instead. Stops at ``|residual| <= tol``, at a bracket narrower than
    ``xtol * (1 + |v|)``, or after ``maxit`` steps.
    """
    for _ in range(maxit):
        g = _residual(kind, P, S, model, h, a, b, u, v)
        if abs(g) <= tol:
            return v
        if g > 0.0:
            hi = v
        else:
            lo = v
        if hi - lo <= xtol * (1.0 + abs(v)):
            return v
        dv = dv_scale * (dv_base + dv_v * abs(v))
        slope = (_residual(kind, P, S, model, h, a, b, u, v + dv) - g) / dv
        vn = v - g / slope if slope > 0.0 else 0.5 * (lo + hi)
        if not (lo < vn < hi):
            vn = 0.5 * (lo + hi)
        v = vn
    return v


@njit(cache=True)
def _solve_node(
    P: Array, S: Array, model: int, h: float, xa1: float
) -> float:  # pragma: no cover - compiled
    """Backward-Euler node velocity: secant steps, else bracket and :func:`_bracketed_root`."""
    v0 = S[S_VD]
    scale = 1.0 + abs(S[S_FCHAIN])
    # one Newton step from the extrapolated velocity, then secant steps
    tol = 1e-10 * scale
    v = v0 + S[S_AD] * h
    g = _node_residual(P, S, model, h, xa1, v)
    if abs(g) <= tol:
        return v
    dv = 1e-7 * (1.0 + abs(v))
    slope = (_node_residual(P, S, model, h, xa1, v + dv) - g) / dv
    if slope > 0.0:
        v1 = v - g / slope
        g1 = _node_residual(P, S, model, h, xa1, v1)
        v, g, v1, g1, done = _secant(R_NODE, P, S, model, h, xa1, 0.0, 0.0, v, g, v1, g1, 10,
                                     tol)
        if done:
            return v1
    # fallback: bracket around the last velocity, walking away from it in doubling steps
    g0 = _node_residual(P, S, model, h, xa1, v0)
    if g0 == 0.0:
        return v0
    step = max(1e-3, abs(S[S_VA] - v0) + 1e-3)
    lo = v0
    hi = v0
    glo = g0
    ghi = g0
    if g0 > 0.0:
        for _ in range(200):
            lo = hi - step
            glo = _node_residual(P, S, model, h, xa1, lo)
            if glo <= 0.0:
                break
            hi = lo
            ghi = glo
            step *= 2.0
    else:
        for _ in range(200):
            hi = lo + step
            ghi = _node_residual(P, S, model, h, xa1, hi)
            if ghi >= 0.0:
                break
            lo = hi
            glo = ghi
            step *= 2.0
    if glo > 0.0 or ghi < 0.0:
        S[S_NODE_FAIL] += 1.0
        return v0
    v = lo - glo * (hi - lo) / (ghi - glo)  # regula falsi start
    return _bracketed_root(R_NODE, P, S, model, h, xa1, 0.0, 0.0, lo, hi, v, tol, 1e-13,
                           1e-7, 1.0, 1.0, 60)


@njit(cache=True)
def _solve_servo(
    P: Array, S: Array, model: int, h: float, xa0: float, va0: float, u: float
) -> float:  # pragma: no cover - compiled
    """Actuator velocity from the valve opening ``u`` and the load it drives (implicit)."""
    if u == 0.0:
        return 0.0
    # explicit guess from the last load, then bracket on the side of the valve opening
    sg = 1.0 if u >= 0.0 else -1.0
    v = u * math.sqrt(max(0.0, 1.0 - sg * S[S_FCHAIN] / P[P_FSTALL]))
    tol = 1e-10 * (abs(u) + 1e-6)
    # secant iterations from a fixed-point step (the residual's slope is 1 + the load-flow
    # term); near stall the law's slope is unbounded and the bracketed solve takes over
    g = _servo_residual(P, S, model, h, xa0, va0, u, v)
    if abs(g) <= tol:
        return v
    v1 = v - g
    g1 = _servo_residual(P, S, model, h, xa0, va0, u, v1)
    v, g, v1, g1, done = _secant(R_SERVO, P, S, model, h, xa0, va0, u, v, g, v1, g1, 8, tol)
    if done:
        return v1
    if abs(g1) < abs(g):
        v, g = v1, g1
    if abs(g) <= tol:
        return v
    # bracket [0, 4u] (on the side of u), widened until the residual changes sign
    lo = 0.0 if u > 0.0 else u * 4.0
    hi = u * 4.0 if u > 0.0 else 0.0
    glo = _servo_residual(P, S, model, h, xa0, va0, u, lo)
    ghi = _servo_residual(P, S, model, h, xa0, va0, u, hi)
    for _ in range(60):
        if ghi >= 0.0:
            break
        hi = hi + (hi - lo)
        ghi = _servo_residual(P, S, model, h, xa0, va0, u, hi)
    for _ in range(60):
        if glo <= 0.0:
            break
        lo = lo - (hi - lo)
        glo = _servo_residual(P, S, model, h, xa0, va0, u, lo)
    if glo > 0.0 or ghi < 0.0:
        S[S_NODE_FAIL] += 1.0
        return v
    if not (lo < v < hi):
        v = 0.5 * (lo + hi)
    return _bracketed_root(R_SERVO, P, S, model, h, xa0, va0, u, lo, hi, v, tol, 1e-14,
                           1e-8, abs(u) + 1e-6, 0.0, 80)


@njit(cache=True)
def _decays(P: Array, S: Array, h: float) -> None:  # pragma: no cover - compiled
    """exp(-h / tau) of every first-order element, recomputed only when the substep changes."""
    if h == S[S_HLAST]:
        return
    S[S_HLAST] = h
    S[S_E_COIL] = math.exp(-h * P[P_COIL_R] / P[P_COIL_L]) if P[P_COIL_L] > 0.0 else 0.0
    S[S_E_FIELD] = math.exp(-h / P[P_TAU_F])
    S[S_E_REM] = math.exp(-h / P[P_REM_DECAY]) if P[P_REM_DECAY] > 0.0 else 1.0
    S[S_E_SPOOL] = math.exp(-h / P[P_TAU_V])
    S[S_E_TH] = math.exp(-h * P[P_G_TH] / P[P_C_TH])
    S[S_E_LP] = math.exp(-h / P[P_TAU_LP])


@njit(cache=True)
def _settle(value: float, target: float) -> float:  # pragma: no cover - compiled
    """Snap a first-order state onto its target once within rounding (no denormal tails)."""
    if abs(value - target) <= 1e-15 * (abs(target) + 1e-3):
        return target
    return value


@njit(cache=True)
def _update_params(P: Array, LAW: Array, S: Array) -> None:  # pragma: no cover - compiled
    if S[S_IMAG] == S[S_PAR_I] and S[S_TEMP] == S[S_PAR_T]:
        return
    S[S_PAR_I] = S[S_IMAG]
    S[S_PAR_T] = S[S_TEMP]
    s = math.tanh(S[S_IMAG] / P[P_ISAT]) / P[P_SNORM]
    dT = S[S_TEMP] - P[P_T_REF]
    fv = 1.0
    fy = 1.0
    if P[P_TH_ON] > 0.0:
        fv = math.exp(-P[P_BETA_VISC] * dT)
        fy = max(0.0, 1.0 - P[P_ALPHA_YIELD] * dT)
    for k in range(int(P[P_NPAR])):
        val = LAW[k, 0] + (LAW[k, 1] - LAW[k, 0]) * s
        cls = int(LAW[k, 2])
        if cls == TH_VISCOUS:
            val *= fv
        elif cls == TH_YIELD:
            val *= fy
        S[S_PAR0 + k] = val


@njit(cache=True)
def _table_at(P: Array, REF: Array, t: float) -> float:  # pragma: no cover - compiled
    """The program's reference at time ``t``: linear between points, the ends held."""
    tau = t - P[P_PROG_T0]
    if P[P_PROG_STOP] >= 0.0 and tau > P[P_PROG_STOP]:
        tau = P[P_PROG_STOP]
    u = tau * P[P_PROG_RATE]
    n = REF.shape[0]
    if u <= 0.0:
        return REF[0]
    if u >= n - 1:
        return REF[n - 1]
    k = int(u)
    f = u - k
    return REF[k] + f * (REF[k + 1] - REF[k])


@njit(cache=True)
def _substep(P: Array, LAW: Array, S: Array, h: float,
             REF: Array) -> None:  # pragma: no cover - compiled
    model = int(P[P_MODEL])
    node = P[P_COMP_ON] > 0.0 or P[P_BL_ON] > 0.0
    prog = P[P_PROG_ON] > 0.0
    # --- command: amplitude ramp and phase
    target = P[P_AMP_CMD] if P[P_RUNNING] > 0.0 else 0.0
    amp0 = S[S_AMP]
    rate = P[P_RAMP_RATE]
    if rate <= 0.0:
        amp1 = target
    elif amp0 < target:
        amp1 = min(amp0 + rate * h, target)
    else:
        amp1 = max(amp0 - rate * h, target)
    amp_dot = (amp1 - amp0) / h
    w = 2.0 * math.pi * P[P_FREQ]
    ph0 = S[S_PHASE]
    ph = ph0 + w * h
    if ph >= 2.0 * math.pi:
        ph = ph % (2.0 * math.pi)
    S[S_PHASE] = ph
    S[S_AMP] = amp1
    sn = math.sin(ph)
    cs = math.cos(ph)
    r = amp1 * sn
    rd = amp1 * w * cs + amp_dot * sn
    rp0 = 0.0
    if prog:
        ts = S[S_TS]
        rp0 = _table_at(P, REF, ts)
        r = _table_at(P, REF, ts + h)
        rd = (r - rp0) / h
        S[S_TS] = ts + h
    S[S_REF] = r
    # --- coil (L/R) and the field lag cascaded on it: exact over the substep
    lim = P[P_VCOMP] / P[P_COIL_R]
    itgt = min(max(P[P_I_CMD], -lim), lim)
    _decays(P, S, h)
    u0 = S[S_I] - itgt
    ec = S[S_E_COIL]
    tau_c = P[P_COIL_L] / P[P_COIL_R]
    S[S_I] = _settle(itgt + u0 * ec, itgt)
    if P[P_FL_ON] > 0.0:
        tau_f = P[P_TAU_F]
        ef = S[S_E_FIELD]
        wf = (S[S_IF] - itgt) * ef
        if tau_c > 0.0:
            if abs(tau_c - tau_f) > 1e-12 * tau_f:
                wf += u0 * tau_c / (tau_c - tau_f) * (ec - ef)
            else:
                wf += u0 * (h / tau_f) * ef
        S[S_IF] = _settle(itgt + wf, itgt)
    else:
        S[S_IF] = S[S_I]
    # --- remanence, then the damper parameters for this substep
    ia = abs(S[S_IF])
    if P[P_REM_ON] > 0.0:
        if ia >= S[S_IPK]:
            S[S_IPK] = ia
        elif P[P_REM_DECAY] > 0.0:
            S[S_IPK] = _settle(ia + (S[S_IPK] - ia) * S[S_E_REM], ia)
        pk = S[S_IPK]
        S[S_IMAG] = ia + P[P_REM_FRAC] * pk * (1.0 - ia / pk) if pk > 0.0 else ia
    else:
        S[S_IMAG] = ia
    _update_params(P, LAW, S)
    # --- actuator
    xa0 = S[S_XA]
    va0 = S[S_VA]
    if P[P_ACT_IDEAL] > 0.0:
        xa1 = r
        va1 = rd
        aa1 = (rd - va0) / h if prog else -amp1 * w * w * sn + 2.0 * amp_dot * w * cs
    else:
        # position loop with velocity feed-forward, evaluated at the middle of the substep
        if prog:
            rm = 0.5 * (rp0 + r)
            rdm = rd
        else:
            phm = ph0 + 0.5 * w * h
            ampm = 0.5 * (amp0 + amp1)
            rm = ampm * math.sin(phm)
            rdm = ampm * w * math.cos(phm) + amp_dot * math.sin(phm)
        xm = xa0 + 0.5 * h * va0
        vcmd = P[P_FF] * rdm + P[P_KP] * (rm - xm)
        vmax = P[P_VMAX]
        vcmd = min(max(vcmd, -vmax), vmax)
        # servo-valve spool (as a no-load velocity) follows the command through its lag
        u = vcmd + (S[S_SPOOL] - vcmd) * S[S_E_SPOOL]
        S[S_SPOOL] = u
        # load flow: v = u sqrt(1 - sgn(u) F / F_stall)
        if node:
            sg = 1.0 if u >= 0.0 else -1.0
            va1 = u * math.sqrt(max(0.0, 1.0 - sg * S[S_FCHAIN] / P[P_FSTALL]))
        else:
            va1 = _solve_servo(P, S, model, h, xa0, va0, u)
        xa1 = xa0 + 0.5 * (va0 + va1) * h
        aa1 = (va1 - va0) / h
    S[S_XA] = xa1
    S[S_VA] = va1
    S[S_AA] = aa1
    # --- damper kinematics and forces
    xd0 = S[S_XD]
    vd0 = S[S_VD]
    m = P[P_MASS] if P[P_INERTIA_ON] > 0.0 else 0.0
    if node:
        vd1 = _solve_node(P, S, model, h, xa1)
        xd1 = xd0 + h * vd1
        ad1 = (vd1 - vd0) / h
        ffl, ffr, fg = _damper_total(P, S, model, xd1, vd1, ad1)
        fch = _spring(P, xa1 - xd1)
        fin = fch - ffl - ffr - fg
        if model == M_BW:
            _bw_advance(S, xd0, vd0, xd1, vd1, h, P[P_BW_H])
    else:
        xd1 = xa1
        vd1 = va1
        ad1 = aa1
        if model == M_BW:
            _bw_advance(S, xd0, vd0, xd1, vd1, h, P[P_BW_H])
        ffl, ffr, fg = _damper_total(P, S, model, xd1, vd1, ad1)
        fin = m * ad1
        fch = ffl + ffr + fg + fin
    S[S_XD] = xd1
    S[S_VD] = vd1
    S[S_AD] = ad1
    S[S_FFL] = ffl
    S[S_FFR] = ffr
    S[S_FGAS] = fg
    S[S_FIN] = fin
    f_prev = S[S_FCHAIN]
    S[S_FCHAIN] = fch
    # --- heat: dissipated power (fluid + seal), lumped body, exact exponential step
    pw = (ffl + ffr) * vd1
    S[S_POWER] = pw
    S[S_ENERGY] += pw * h
    if P[P_TH_ON] > 0.0:
        g = P[P_G_TH]
        if g > 0.0:
            teq = P[P_T_AMB] + pw / g
            S[S_TEMP] = teq + (S[S_TEMP] - teq) * S[S_E_TH]
        else:
            S[S_TEMP] += pw * h / P[P_C_TH]
    # --- force channel low-pass, exact for a force linear over the substep
    if P[P_LP_ON] > 0.0:
        tau = P[P_TAU_LP]
        e = S[S_E_LP]
        slope = tau * (fch - f_prev) / h
        S[S_FLP] = fch - slope + (S[S_FLP] - f_prev + slope) * e
    else:
        S[S_FLP] = fch


@njit(cache=True, nogil=True)
def advance(t_out: Array, P: Array, LAW: Array, S: Array, OUT: Array, REF: Array) -> None:
    """Advance the plant through the sample times ``t_out``, writing one OUT row per sample.

    ``REF`` is the program table (used when ``P[P_PROG_ON]``; any 1-element array otherwise).
    """
    n = t_out.shape[0]
    hmax = P[P_HMAX]
    for k in range(n):
        span = t_out[k] - S[S_T]
        nsub = max(1, math.ceil(span / hmax - 1e-9))
        h = span / nsub
        S[S_TS] = S[S_T]
        for _ in range(nsub):
            _substep(P, LAW, S, h, REF)
        S[S_T] = t_out[k]
        OUT[k, C_XA] = S[S_XA]
        OUT[k, C_VA] = S[S_VA]
        OUT[k, C_AA] = S[S_AA]
        OUT[k, C_XD] = S[S_XD]
        OUT[k, C_VD] = S[S_VD]
        OUT[k, C_AD] = S[S_AD]
        OUT[k, C_F] = S[S_FCHAIN]
        OUT[k, C_FSENS] = S[S_FLP]
        OUT[k, C_FFL] = S[S_FFL]
        OUT[k, C_FFR] = S[S_FFR]
        OUT[k, C_FGAS] = S[S_FGAS]
        OUT[k, C_FIN] = S[S_FIN]
        OUT[k, C_I] = S[S_I]
        OUT[k, C_IF] = S[S_IF]
        OUT[k, C_IMAG] = S[S_IMAG]
        OUT[k, C_TEMP] = S[S_TEMP]
        OUT[k, C_POWER] = S[S_POWER]
        OUT[k, C_ENERGY] = S[S_ENERGY]
        OUT[k, C_REF] = S[S_REF]
        for j in range(NPAR_MAX):
            OUT[k, C_PAR0 + j] = S[S_PAR0 + j]
