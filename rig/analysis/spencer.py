"""Spencer's modified Bouc-Wen model with a control input and its first-order filter.

Spencer, Dyke, Sain and Carlson (1997), *Phenomenological model for magnetorheological
dampers*, J. Eng. Mech. 123(3):230-238, in SI units (x, y, z in m)::

    F    = c1 ydot + k1 (x - x0)
    zdot = -gamma |xdot - ydot| z |z|^(n-1) - beta (xdot - ydot) |z|^n + A (xdot - ydot)
    ydot = (alpha z + c0 xdot + k0 (x - y)) / (c0 + c1)
    alpha = alpha_a + alpha_b u,  c1 = c1a + c1b u,  c0 = c0a + c0b u
    udot = -eta (u - u_cmd)

``u_cmd`` is the control input of the record: the coil current [A] or the command voltage of
the current driver [V] (the ``*_b`` parameters are per unit of that input). It is held constant
between samples (the drive's zero-order hold) and clipped at >= 0; the filter state ``u`` is
integrated exactly. With ``eta <= 0`` there is no filter (``u = u_cmd``). With ``u_cmd = 0``
(or ``*_b = 0``) the model is the constant-parameter modified Bouc-Wen model of
:mod:`rig.analysis.models`.

Integration: RK4 with x and xdot interpolated linearly between samples; the number of substeps
of each sample interval follows the local stiffness of the z equation (the saturating term
``n (beta + gamma) |xdot| z_max^(n-1)``), so quiet parts of a record cost one step per sample.
The initial state is y = x[0], z = 0, u = u_cmd[0] (the damper at rest at the start).

Published parameters (Spencer et al. 1997, Table 1, x in cm) are in :data:`SPENCER_1997_CM`
and in SI in :func:`spencer_1997_si`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numba import njit

from rig.analysis.models import (  # the Bouc-Wen right-hand side and RK4 step, one each
    _bw_rhs,
    bw_rk4_step,
)

Array = np.ndarray

#: parameter names of the model, in kernel order
PARAMS = ("alpha_a", "alpha_b", "c0a", "c0b", "c1a", "c1b", "k0", "k1", "x0",
          "gamma", "beta", "A", "n", "eta")

#: SI units of the parameters (``U`` is the unit of the input: A or V)
UNITS = {"alpha_a": "N/m", "alpha_b": "N/(m U)", "c0a": "N s/m", "c0b": "N s/(m U)",
         "c1a": "N s/m", "c1b": "N s/(m U)", "k0": "N/m", "k1": "N/m", "x0": "m",
         "gamma": "1/m^2", "beta": "1/m^2", "A": "1", "n": "1", "eta": "1/s"}

#: Spencer et al. (1997) Table 1, as published (x in cm, input the command voltage in V)
SPENCER_1997_CM = {"c0a": 21.0, "c0b": 3.50, "k0": 46.9, "c1a": 283.0, "c1b": 2.95, "k1": 5.00,
                   "x0": 14.3, "alpha_a": 140.0, "alpha_b": 695.0, "gamma": 363.0,
                   "beta": 363.0, "A": 301.0, "n": 2.0, "eta": 190.0}


def spencer_1997_si() -> dict[str, float]:
    """Spencer's published parameters converted to SI (cm -> m; z is a length)."""
    p = SPENCER_1997_CM
    out = {k: 100.0 * p[k] for k in ("c0a", "c0b", "k0", "c1a", "c1b", "k1",
                                      "alpha_a", "alpha_b")}
    n = p["n"]
    # gamma |r| z |z|^(n-1) has the units of r: gamma [cm^-n] -> 100^n [m^-n]
    out.update(x0=p["x0"] / 100.0, gamma=p["gamma"] * 100.0**n, beta=p["beta"] * 100.0**n,
               A=p["A"], n=n, eta=p["eta"])
    return out


@njit(cache=True)
def _substeps(q: Array, t: Array, v: Array, i: int, um: float, stiff: float,
              max_sub: int) -> tuple[int, float]:  # pragma: no cover - compiled
    """RK4 substeps over sample interval ``i`` and their length, from the local stiffness.

    The stiffness is that of the z saturation and of the alpha-coupling at the larger input
    ``um`` of the interval's two ends; ``q`` in :data:`PARAMS` order.
    """
    aa, ab, c0a, c0b, c1a, c1b, k0 = q[0], q[1], q[2], q[3], q[4], q[5], q[6]
    A = q[11]
    dt = t[i] - t[i - 1]
    alpha = aa + ab * um
    c0 = c0a + c0b * um
    c1 = c1a + c1b * um
    vm = max(abs(v[i - 1]), abs(v[i]))
    rate = stiff * vm + A * abs(alpha) / max(c0 + c1, 1e-30) + k0 / max(c0 + c1, 1e-30)
    sub = int(min(max_sub, max(1.0, math.ceil(dt * rate / 1.7))))
    return sub, dt / sub


@njit(cache=True)
def _stage_points(x: Array, v: Array, i: int, s: int, sub: int
                  ) -> tuple[float, float, float, float, float, float]:  # pragma: no cover
    """(x, v) at the start, middle and end of substep ``s`` of interval ``i`` (linear)."""
    f0 = s / sub
    fm = (s + 0.5) / sub
    f1 = (s + 1.0) / sub
    dx = x[i] - x[i - 1]
    dv = v[i] - v[i - 1]
    return (x[i - 1] + f0 * dx, v[i - 1] + f0 * dv, x[i - 1] + fm * dx, v[i - 1] + fm * dv,
            x[i - 1] + f1 * dx, v[i - 1] + f1 * dv)


@njit(cache=True)
def simulate(t: Array, x: Array, v: Array, ucmd: Array, q: Array, max_sub: int
             ) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """Force and filtered input along a record; ``q`` in :data:`PARAMS` order (SI)."""
    aa, ab, c0a, c0b, c1a, c1b, k0, k1, x0 = q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8]
    gamma, beta, A, n, eta = q[9], q[10], q[11], q[12], q[13]
    N = t.shape[0]
    F = np.empty(N)
    U = np.empty(N)
    bg = max(beta + gamma, 1e-30)
    zmax = (A / bg) ** (1.0 / n)
    stiff = n * bg * zmax ** (n - 1.0)
    y = x[0]
    z = 0.0
    u = max(ucmd[0], 0.0)
    for i in range(N):
        uc = max(ucmd[i], 0.0)
        if i > 0:
            up = max(ucmd[i - 1], 0.0)  # zero-order hold of the previous command
            sub, h = _substeps(q, t, v, i, max(u, up), stiff, max_sub)
            dec = math.exp(-eta * h) if eta > 0.0 else 0.0
            for s in range(sub):
                xa, va, xm, vm2, xb, vb = _stage_points(x, v, i, s, sub)
                if eta > 0.0:
                    ua = u
                    umid = up + (u - up) * math.exp(-eta * 0.5 * h)
                    ub = up + (u - up) * dec
                else:
                    ua = up
                    umid = up
                    ub = up
                a1 = aa + ab * ua
                a2 = aa + ab * umid
                a3 = aa + ab * ub
                c0_1 = c0a + c0b * ua
                c0_2 = c0a + c0b * umid
                c0_3 = c0a + c0b * ub
                c1_1 = c1a + c1b * ua
                c1_2 = c1a + c1b * umid
                c1_3 = c1a + c1b * ub
                y, z = bw_rk4_step(xa, va, xm, vm2, xb, vb, y, z, h, c0_1, c1_1, a1, c0_2,
                                   c1_2, a2, c0_3, c1_3, a3, k0, beta, gamma, A, n)
                u = ub
            if eta <= 0.0:
                u = uc
        elif eta <= 0.0:
            u = uc
        alpha = aa + ab * u
        c0 = c0a + c0b * u
        c1 = c1a + c1b * u
        yd, _ = _bw_rhs(x[i], v[i], y, z, c0, c1, k0, alpha, beta, gamma, A, n)
        F[i] = c1 * yd + k1 * (x[i] - x0)
        U[i] = u
    return F, U


def spencer_force(t: Array, x: Array, v: Array, u_cmd: Array | None,
                  p: Mapping[str, float], max_substeps: int = 64) -> Array:
    """Force of the model along a record (SI); ``u_cmd`` None means no input (u = 0)."""
    q = np.array([float(p.get(k, 0.0)) for k in PARAMS])
    tt = np.ascontiguousarray(t, dtype=float)
    u = (np.zeros_like(tt) if u_cmd is None
         else np.ascontiguousarray(u_cmd, dtype=float))
    F, _ = simulate(tt, np.ascontiguousarray(x, dtype=float),
                    np.ascontiguousarray(v, dtype=float), u, q, int(max_substeps))
    return np.asarray(F)


def bouc_wen_params(p: Mapping[str, float]) -> dict[str, float]:
    """The kernel parameters of the constant-parameter modified Bouc-Wen model (no input)."""
    return {"alpha_a": p["alpha"], "alpha_b": 0.0, "c0a": p["c0"], "c0b": 0.0, "c1a": p["c1"],
            "c1b": 0.0, "k0": p["k0"], "k1": p["k1"], "x0": p.get("x0", 0.0),
            "gamma": p["gamma"], "beta": p["beta"], "A": p.get("A", 301.0),
            "n": p.get("n", 2.0), "eta": 0.0}


def at_input(p: Mapping[str, float], u: float) -> dict[str, float]:
    """Spencer parameters evaluated at a constant input: the Bouc-Wen parameter set."""
    return {"alpha": p["alpha_a"] + p["alpha_b"] * u, "beta": p["beta"], "gamma": p["gamma"],
            "A": p["A"], "n": p["n"], "c0": p["c0a"] + p["c0b"] * u,
            "c1": p["c1a"] + p["c1b"] * u, "k0": p["k0"], "k1": p["k1"], "x0": p["x0"]}


#: the parameters :func:`simulate_sens` differentiates, in column order (A, n = 2, x0 fixed)
SENS_PARAMS = ("alpha_a", "alpha_b", "c0a", "c0b", "c1a", "c1b", "k0", "k1", "beta", "gamma",
               "eta")


@njit(cache=True, fastmath=True)
def _stage(x: float, xd: float, y: float, z: float, u: float, ue: float, Y: Array, Z: Array,
           q: Array, dY: Array, dZ: Array) -> tuple[float, float]:  # pragma: no cover
    """Right-hand side (n = 2) and its tangents dY, dZ along the parameter directions."""
    aa, ab, c0a, c0b, c1a, c1b, k0 = q[0], q[1], q[2], q[3], q[4], q[5], q[6]
    gamma, beta, A = q[9], q[10], q[11]
    alpha = aa + ab * u
    c0 = c0a + c0b * u
    c1 = c1a + c1b * u
    S = c0 + c1
    yd = (alpha * z + c0 * xd + k0 * (x - y)) / S
    r = xd - yd
    az = abs(z)
    zd = -gamma * abs(r) * z * az - beta * r * z * z + A * r
    sr = 1.0 if r > 0.0 else (-1.0 if r < 0.0 else 0.0)
    dzd_dr = -gamma * sr * z * az - beta * z * z + A
    dzd_dz = -2.0 * gamma * abs(r) * az - 2.0 * beta * r * z
    dyd_dy = -k0 / S
    dyd_dz = alpha / S
    # direct parameter partials of yd
    P = (z / S, u * z / S, (xd - yd) / S, u * (xd - yd) / S, -yd / S, -u * yd / S,
         (x - y) / S)
    for j in range(11):
        pj = 0.0
        if j < 7:
            pj = P[j]
        elif j == 10:
            pj = ue * (ab * z + c0b * xd - yd * (c0b + c1b)) / S
        dyd = dyd_dy * Y[j] + dyd_dz * Z[j] + pj
        qj = 0.0
        if j == 8:
            qj = -r * z * z
        elif j == 9:
            qj = -abs(r) * z * az
        dY[j] = dyd
        dZ[j] = -dzd_dr * dyd + dzd_dz * Z[j] + qj
    return yd, zd


@njit(cache=True, fastmath=True)
def simulate_sens(t: Array, x: Array, v: Array, ucmd: Array, q: Array, max_sub: int
                  ) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """Force and its derivatives along :data:`SENS_PARAMS` (forward sensitivities, n = 2).

    The same RK4 steps as :func:`simulate` (same substeps), with the tangent equations
    integrated alongside, so the Jacobian costs one pass instead of one pass per parameter.
    """
    c1a, c1b, k1, x0 = q[4], q[5], q[7], q[8]
    gamma, beta, A, n, eta = q[9], q[10], q[11], q[12], q[13]
    N = t.shape[0]
    F = np.empty(N)
    dF = np.zeros((N, 11))
    bg = max(beta + gamma, 1e-30)
    zmax = (A / bg) ** (1.0 / n)
    stiff = n * bg * zmax ** (n - 1.0)
    # kernel order of q: (aa, ab, c0a, c0b, c1a, c1b, k0, k1, x0, gamma, beta, A, n, eta)
    qs = q.copy()
    Y = np.zeros(11)
    Z = np.zeros(11)
    T2y = np.zeros(11)
    T2z = np.zeros(11)
    k1y_ = np.zeros(11)
    k1z_ = np.zeros(11)
    k2y_ = np.zeros(11)
    k2z_ = np.zeros(11)
    k3y_ = np.zeros(11)
    k3z_ = np.zeros(11)
    k4y_ = np.zeros(11)
    k4z_ = np.zeros(11)
    y = x[0]
    z = 0.0
    u = max(ucmd[0], 0.0)
    ue = 0.0
    for i in range(N):
        if i > 0:
            up = max(ucmd[i - 1], 0.0)
            sub, h = _substeps(q, t, v, i, max(u, up), stiff, max_sub)
            em = math.exp(-eta * 0.5 * h) if eta > 0.0 else 0.0
            e1 = em * em
            for s in range(sub):
                xa, va, xm, vm2, xb, vb = _stage_points(x, v, i, s, sub)
                if eta > 0.0:
                    ua, uea = u, ue
                    umid = up + (u - up) * em
                    uem = ue * em - 0.5 * h * (u - up) * em
                    ub = up + (u - up) * e1
                    ueb = ue * e1 - h * (u - up) * e1
                else:
                    ua = umid = ub = up
                    uea = uem = ueb = 0.0
                k1y, k1z = _stage(xa, va, y, z, ua, uea, Y, Z, qs, k1y_, k1z_)
                for j in range(11):
                    T2y[j] = Y[j] + 0.5 * h * k1y_[j]
                    T2z[j] = Z[j] + 0.5 * h * k1z_[j]
                k2y, k2z = _stage(xm, vm2, y + 0.5 * h * k1y, z + 0.5 * h * k1z, umid, uem,
                                  T2y, T2z, qs, k2y_, k2z_)
                for j in range(11):
                    T2y[j] = Y[j] + 0.5 * h * k2y_[j]
                    T2z[j] = Z[j] + 0.5 * h * k2z_[j]
                k3y, k3z = _stage(xm, vm2, y + 0.5 * h * k2y, z + 0.5 * h * k2z, umid, uem,
                                  T2y, T2z, qs, k3y_, k3z_)
                for j in range(11):
                    T2y[j] = Y[j] + h * k3y_[j]
                    T2z[j] = Z[j] + h * k3z_[j]
                k4y, k4z = _stage(xb, vb, y + h * k3y, z + h * k3z, ub, ueb, T2y, T2z, qs,
                                  k4y_, k4z_)
                y += h * (k1y + 2.0 * k2y + 2.0 * k3y + k4y) / 6.0
                z += h * (k1z + 2.0 * k2z + 2.0 * k3z + k4z) / 6.0
                for j in range(11):
                    Y[j] += h * (k1y_[j] + 2.0 * k2y_[j] + 2.0 * k3y_[j] + k4y_[j]) / 6.0
                    Z[j] += h * (k1z_[j] + 2.0 * k2z_[j] + 2.0 * k3z_[j] + k4z_[j]) / 6.0
                u, ue = ub, ueb
            if eta <= 0.0:
                u = max(ucmd[i], 0.0)
                ue = 0.0
        elif eta <= 0.0:
            u = max(ucmd[i], 0.0)
        c1 = c1a + c1b * u
        yd, _ = _stage(x[i], v[i], y, z, u, ue, Y, Z, qs, k1y_, k1z_)
        F[i] = c1 * yd + k1 * (x[i] - x0)
        for j in range(11):
            dF[i, j] = c1 * k1y_[j]
        dF[i, 4] += yd
        dF[i, 5] += u * yd
        dF[i, 7] += x[i] - x0
        dF[i, 10] += c1b * ue * yd
    return F, dF


def spencer_force_sens(t: Array, x: Array, v: Array, u_cmd: Array | None,
                       p: Mapping[str, float], max_substeps: int = 64) -> tuple[Array, Array]:
    """Force and its Jacobian along :data:`SENS_PARAMS` (n must be 2)."""
    if float(p.get("n", 2.0)) != 2.0:
        raise ValueError("sensitivities are implemented for n = 2")
    q = np.array([float(p.get(k, 0.0)) for k in PARAMS])
    tt = np.ascontiguousarray(t, dtype=float)
    u = (np.zeros_like(tt) if u_cmd is None
         else np.ascontiguousarray(u_cmd, dtype=float))
    F, dF = simulate_sens(tt, np.ascontiguousarray(x, dtype=float),
                          np.ascontiguousarray(v, dtype=float), u, q, int(max_substeps))
    return np.asarray(F), np.asarray(dF)
