"""The damper rod behind a loose fixture (backlash): where the rod is when the LVDT reads x_a.

With a gap between the actuator and the rod, the rod's motion is not the actuator's: it follows
from the force balance on the rod (with its moving mass m when `inertia` is in the model),

    x_d = x_a - s b / 2 in contact on side s;  m a_d + F_rod(x_d, v_d) = 0 in the gap

with ``F_rod`` the damper force the current model assigns to the rod (NVEP at coordinates q, plus
a gas spring and seal friction when those effects are in the model). The gap opens when the link
force (the rod force and ``m a_a``, the mass moving with the actuator) reaches zero on the
loaded side and closes on the other side once the actuator has crossed it. The rod's motion in
the gap is stiff: each sample interval is split into substeps of at most ``max_step`` and
solved by backward Euler (a safeguarded Newton iteration on the rod velocity, whose residual is
increasing in it). Two passes over the periodic steady record give the periodic solution. (A
series spring is modelled in :func:`rig.diagnose.model.view` from the measured force: the rod
lags the actuator by the spring's deflection under it.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

Array = np.ndarray

MAX_STEP_S = 2.5e-4


@njit(cache=True)
def rod_force(q: Array, ext: Array, x: float, v: float) -> tuple[float, float, float]:
    """Rod force and its derivatives (d/dx, d/dv): NVEP at q plus gas spring and friction.

    ``ext = (k, k2, Fs, vs, m)``; the moving mass ``m`` is not part of the rod force.
    """
    Kve, Cve, Cvi, Fc = q[0], q[1], q[2], q[3]
    vy, ey, ec = math.exp(q[4]), math.exp(q[5]), math.exp(q[6])
    g = (abs(v) - vy) / (4.0 * ey)
    T = math.tanh(g)
    svi = 0.5 * (1.0 + T)
    sve = 1.0 - svi
    dsvi = 0.5 * (1.0 - T * T) / (4.0 * ey) * (1.0 if v >= 0.0 else -1.0)
    fve = Kve * x + Cve * v
    sc = math.tanh(v / (4.0 * ec))
    F = sve * fve + svi * Cvi * v + Fc * sc
    dFv = -dsvi * fve + sve * Cve + dsvi * Cvi * v + svi * Cvi + Fc * (1.0 - sc * sc) / (4.0 * ec)
    dFx = sve * Kve
    k, k2, Fs, vs = ext[0], ext[1], ext[2], ext[3]
    if k != 0.0 or k2 != 0.0:
        F += k * x + k2 * x * x
        dFx += k + 2.0 * k2 * x
    if Fs != 0.0:
        st = math.tanh(v / vs)
        F += Fs * st
        dFv += Fs * (1.0 - st * st) / vs
    return F, dFx, dFv


@njit(cache=True)
def _solve(q: Array, ext: Array, x0: float, h: float, v0: float
           ) -> float:  # pragma: no cover - compiled
    """Backward-Euler velocity of the free rod: ``m (v - v0) / h + F_rod(x0 + h v, v) = 0``.

    ``v0`` is the velocity at the substep's start (the guess too); ``m = ext[4]``.
    """
    m = ext[4]

    def resid(v: float) -> tuple[float, float]:
        F, dFx, dFv = rod_force(q, ext, x0 + h * v, v)
        return F + m * (v - v0) / h, dFx * h + dFv + m / h

    # Newton from the guess first: the rod force need not be monotonic in v (the NVEP's preyield
    # spring switches in below the yield velocity), and the root continuing the motion is the one
    # nearest the extrapolated velocity
    v = v0
    r, d = resid(v)
    for _ in range(25):
        if d <= 0.0:
            break
        vn = v - r / d
        if abs(vn - v) <= 1e-12 * (1.0 + abs(v)):
            return vn
        rn, dn = resid(vn)
        if abs(rn) > 0.5 * abs(r):
            break  # not contracting: leave it to the bracket
        v, r, d = vn, rn, dn
    v = v0
    r, d = resid(v)
    # fallback: bracket (the residual grows with v overall) and bisect
    step = 1e-3 + abs(v) * 0.1
    lo, hi = v, v
    rlo, rhi = r, r
    if r > 0.0:
        for _ in range(80):
            lo = hi - step
            rlo, _d = resid(lo)
            if rlo <= 0.0:
                break
            hi, rhi = lo, rlo
            step *= 2.0
    else:
        for _ in range(80):
            hi = lo + step
            rhi, _d = resid(hi)
            if rhi >= 0.0:
                break
            lo, rlo = hi, rhi
            step *= 2.0
    if rlo > 0.0 or rhi < 0.0:
        return v
    v = 0.5 * (lo + hi)
    for _ in range(60):
        r, d = resid(v)
        if r == 0.0:
            return v
        if r > 0.0:
            hi = v
        else:
            lo = v
        vn = v - r / d if d > 0.0 else 0.5 * (lo + hi)
        if not (lo < vn < hi):
            vn = 0.5 * (lo + hi)
        if abs(vn - v) <= 1e-12 * (1.0 + abs(v)):
            return vn
        v = vn
    return v


@njit(cache=True)
def loose_rod(
    xa: Array, va: Array, aa: Array, dt: float, q: Array, ext: Array, b: float, max_step: float
) -> tuple[Array, Array, Array]:  # pragma: no cover - compiled
    """Rod position, velocity and contact side (+1, -1; 0 in the gap) behind a gap b.

    In contact the link carries the rod force and the moving mass's ``m aa`` (``m = ext[4]``):
    the gap opens when that sum reaches zero on the loaded side.
    """
    n = xa.shape[0]
    m = max(1, math.ceil(dt / max_step - 1e-9))
    h = dt / m
    half = 0.5 * b
    xd = np.empty(n)
    vd = np.empty(n)
    side = np.empty(n)
    mass = ext[4]
    F0, _a, _b = rod_force(q, ext, xa[0], va[0])
    F0 += mass * aa[0]
    s = 1.0 if F0 >= 0.0 else -1.0
    contact = True
    x = xa[0] - s * half
    v = va[0]
    for p in range(2):
        for i in range(n):
            if contact:
                x = xa[i] - s * half
                v = va[i]
                F, _a, _b = rod_force(q, ext, x, v)
                if s * (F + mass * aa[i]) <= 0.0:
                    contact = False
            else:
                a0 = xa[i - 1] if i > 0 else (xa[n - 1] if p > 0 else xa[0])
                a1 = xa[i]
                for k in range(m):
                    xan = a0 + (a1 - a0) * (k + 1) / m
                    v = _solve(q, ext, x, h, v)
                    x = x + h * v
                    if -s * (xan - x) >= half:
                        contact = True
                        s = -s
                        break
                if contact:
                    x = xa[i] - s * half
                    v = va[i]
            xd[i] = x
            vd[i] = v
            side[i] = s if contact else 0.0
    return xd, vd, side
