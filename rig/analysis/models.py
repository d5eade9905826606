"""The damper models of Snyder, Kamath and Wereley (2001) and Spencer's modified Bouc-Wen model.

Every model is a pure function ``force(motion, params) -> F`` of the measured kinematics and a
mapping of parameters in SI units (N, m, s). Parameter names follow the paper's nomenclature.

* ``bingham``               eq (10):  F = Fy sgn(v) + Cpo v
* ``biviscous``             eqs (11-12): F = Cpr v inside |v| <= vy, vy = Fy / (Cpr - Cpo),
                            else Cpo v + Fy sgn(v)
* ``hysteretic_biviscous``  eqs (13-14): the biviscous curve whose preyield line is shifted by
                            -v0 while accelerating and by +v0 while decelerating; it is exactly
                            ``clip(Cpr (v - sgn(a) v0), Cpo v - Fy, Cpo v + Fy)``
* ``nvep``                  eqs (15-23): F = Sve (Kve x + Cve v) + Svi Cvi v + Sc Fc with
                            Sve = (1 - tanh((|v| - vy) / (4 eps_y))) / 2, Svi = 1 - Sve,
                            Sc = tanh(v / (4 eps_c))
* ``bouc_wen``              Spencer et al. (1997) modified Bouc-Wen, integrated in time:
                            F = c1 ydot + k1 (x - x0),
                            ydot = (alpha z + c0 xdot + k0 (x - y)) / (c0 + c1),
                            zdot = -gamma |xdot - ydot| z |z|^(n-1) - beta (xdot - ydot) |z|^n
                                   + A (xdot - ydot)

All models here are odd in the motion and carry no force offset; a fit adds an offset ``F0`` as a
nuisance term when asked to (real load cells are rarely tared exactly).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit

Array = np.ndarray


@dataclass(frozen=True)
class Motion:
    """Kinematics of one record or cycle, SI units: t [s], x [m], v [m/s], a [m/s^2]."""

    t: Array
    x: Array
    v: Array
    a: Array

    def __post_init__(self) -> None:
        n = len(self.t)
        if not (len(self.x) == len(self.v) == len(self.a) == n):
            raise ValueError("Motion arrays must have equal length")


def bingham(m: Motion, p: Mapping[str, float]) -> Array:
    """Bingham plastic model, eq (10)."""
    return p["Fy"] * np.sign(m.v) + p["Cpo"] * m.v


def biviscous(m: Motion, p: Mapping[str, float]) -> Array:
    """Nonlinear biviscous model, eqs (11-12)."""
    Fy, Cpo, Cpr = p["Fy"], p["Cpo"], p["Cpr"]
    return np.clip(Cpr * m.v, Cpo * m.v - Fy, Cpo * m.v + Fy)


def hysteretic_biviscous(m: Motion, p: Mapping[str, float]) -> Array:
    """Nonlinear hysteretic biviscous model, eqs (13-14).

    While accelerating (``a > 0``) the preyield branch is ``Cpr (v - v0)`` between the yield
    velocities ``-v1`` and ``v2``; while decelerating it is ``Cpr (v + v0)``. Eq (14) makes the
    branches meet the postyield lines ``Cpo v +- Fy`` exactly, so the model is the preyield line
    clipped between the two postyield lines.
    """
    Fy, Cpo, Cpr, v0 = p["Fy"], p["Cpo"], p["Cpr"], p["v0"]
    s = np.where(m.a >= 0.0, 1.0, -1.0)
    return np.clip(Cpr * (m.v - s * v0), Cpo * m.v - Fy, Cpo * m.v + Fy)


def yield_velocities(p: Mapping[str, float]) -> tuple[float, float]:
    """Compressive and tensile yield velocities v1, v2 of eq (14)."""
    d = p["Cpr"] - p["Cpo"]
    if d <= 0:
        return (math.inf, math.inf)
    return ((p["Fy"] - p["Cpr"] * p["v0"]) / d, (p["Fy"] + p["Cpr"] * p["v0"]) / d)


def nvep_shapes(v: Array, vy: float, eps_y: float, eps_c: float) -> tuple[Array, Array, Array]:
    """Shape functions Sve, Svi, Sc of eqs (16), (19), (21)."""
    svi = 0.5 * (1.0 + np.tanh((np.abs(v) - vy) / (4.0 * eps_y)))
    return 1.0 - svi, svi, np.tanh(v / (4.0 * eps_c))


def nvep(m: Motion, p: Mapping[str, float]) -> Array:
    """Nonlinear viscoelastic-plastic model, eqs (15-23)."""
    sve, svi, sc = nvep_shapes(m.v, p["vy"], p["eps_y"], p["eps_c"])
    return sve * (p["Kve"] * m.x + p["Cve"] * m.v) + svi * p["Cvi"] * m.v + sc * p["Fc"]


# ----------------------------------------------------------------------------- Bouc-Wen


@njit(cache=True)
def _bw_rhs(
    x: float, xd: float, y: float, z: float, c0: float, c1: float, k0: float,
    alpha: float, beta: float, gamma: float, A: float, n: float,
) -> tuple[float, float]:  # pragma: no cover - compiled
    yd = (alpha * z + c0 * xd + k0 * (x - y)) / (c0 + c1)
    r = xd - yd
    az = abs(z)
    if n == 2.0:
        zn1 = az
        zn = az * az
    else:
        zn1 = az ** (n - 1.0)
        zn = zn1 * az
    zd = -gamma * abs(r) * z * zn1 - beta * r * zn + A * r
    return yd, zd


@njit(cache=True)
def bw_rk4_step(
    xa: float, va: float, xm: float, vm: float, xb: float, vb: float, y: float, z: float,
    h: float, c0_1: float, c1_1: float, a1: float, c0_2: float, c1_2: float, a2: float,
    c0_3: float, c1_3: float, a3: float, k0: float, beta: float, gamma: float, A: float,
    n: float,
) -> tuple[float, float]:  # pragma: no cover - compiled
    """One RK4 step of the Bouc-Wen state (y, z) over ``h``.

    The inputs (x, v) and the coefficients (c0, c1, alpha) at the step's start (1), middle (2)
    and end (3).
    """
    k1y, k1z = _bw_rhs(xa, va, y, z, c0_1, c1_1, k0, a1, beta, gamma, A, n)
    k2y, k2z = _bw_rhs(xm, vm, y + 0.5 * h * k1y, z + 0.5 * h * k1z,
                       c0_2, c1_2, k0, a2, beta, gamma, A, n)
    k3y, k3z = _bw_rhs(xm, vm, y + 0.5 * h * k2y, z + 0.5 * h * k2z,
                       c0_2, c1_2, k0, a2, beta, gamma, A, n)
    k4y, k4z = _bw_rhs(xb, vb, y + h * k3y, z + h * k3z, c0_3, c1_3, k0, a3, beta, gamma, A, n)
    return (y + h * (k1y + 2.0 * k2y + 2.0 * k3y + k4y) / 6.0,
            z + h * (k1z + 2.0 * k2z + 2.0 * k3z + k4z) / 6.0)


@njit(cache=True)
def _bw_simulate(
    t: Array, x: Array, v: Array, c0: float, c1: float, k0: float, k1: float, x0: float,
    alpha: float, beta: float, gamma: float, A: float, n: float, y0: float, z0: float,
    substeps: int,
) -> tuple[Array, float, float]:  # pragma: no cover - compiled
    """RK4 with x, v interpolated linearly between samples; returns F and the final state."""
    N = t.shape[0]
    F = np.empty(N)
    y = y0
    z = z0
    yd, _ = _bw_rhs(x[0], v[0], y, z, c0, c1, k0, alpha, beta, gamma, A, n)
    F[0] = c1 * yd + k1 * (x[0] - x0)
    for i in range(N - 1):
        dt = (t[i + 1] - t[i]) / substeps
        for s in range(substeps):
            f0 = s / substeps
            fm = (s + 0.5) / substeps
            f1 = (s + 1.0) / substeps
            xa = x[i] + f0 * (x[i + 1] - x[i])
            va = v[i] + f0 * (v[i + 1] - v[i])
            xm = x[i] + fm * (x[i + 1] - x[i])
            vm = v[i] + fm * (v[i + 1] - v[i])
            xb = x[i] + f1 * (x[i + 1] - x[i])
            vb = v[i] + f1 * (v[i + 1] - v[i])
            y, z = bw_rk4_step(xa, va, xm, vm, xb, vb, y, z, dt, c0, c1, alpha, c0, c1, alpha,
                               c0, c1, alpha, k0, beta, gamma, A, n)
        yd, _ = _bw_rhs(x[i + 1], v[i + 1], y, z, c0, c1, k0, alpha, beta, gamma, A, n)
        F[i + 1] = c1 * yd + k1 * (x[i + 1] - x0)
    return F, y, z


BOUC_WEN_FIXED = {"A": 301.0, "n": 2.0, "x0": 0.0}


def bouc_wen_state_run(
    m: Motion, p: Mapping[str, float], y0: float = 0.0, z0: float = 0.0, substeps: int = 1
) -> tuple[Array, float, float]:
    """Integrate the modified Bouc-Wen model along a motion from the state (y0, z0)."""
    q = {**BOUC_WEN_FIXED, **p}
    return _bw_simulate(
        np.ascontiguousarray(m.t, dtype=float), np.ascontiguousarray(m.x, dtype=float),
        np.ascontiguousarray(m.v, dtype=float), float(q["c0"]), float(q["c1"]), float(q["k0"]),
        float(q["k1"]), float(q["x0"]), float(q["alpha"]), float(q["beta"]), float(q["gamma"]),
        float(q["A"]), float(q["n"]), float(y0), float(z0), int(substeps),
    )


def bouc_wen_substeps(m: Motion, p: Mapping[str, float]) -> int:
    """RK4 substeps per sample interval that keep the stiff z equation stable.

    The fastest rate is that of the saturating z term, n (beta + gamma) |v| z_max^(n-1), with
    z_max = (A / (beta + gamma))^(1/n), plus the coupling A alpha / (c0 + c1).
    """
    q = {**BOUC_WEN_FIXED, **p}
    bg = max(q["beta"] + q["gamma"], 1e-30)
    n = q["n"]
    zmax = (q["A"] / bg) ** (1.0 / n)
    vmax = float(np.max(np.abs(m.v))) if len(m.v) else 0.0
    rate = n * bg * vmax * zmax ** (n - 1.0) + q["A"] * q["alpha"] / max(q["c0"] + q["c1"], 1e-30)
    dt = float(np.max(np.diff(m.t))) if len(m.t) > 1 else 0.0
    return int(min(256, max(1, math.ceil(dt * rate / 1.7))))


def bouc_wen(
    m: Motion, p: Mapping[str, float], periodic: bool = True, substeps: int | None = None
) -> Array:
    """Modified Bouc-Wen force along a motion.

    With ``periodic`` (the motion is one or more whole cycles of a steady test) the model is run
    over the motion twice and the second pass is returned, so the internal state (y, z) starts
    on its periodic orbit rather than at rest; the first pass starts at y = x[0], z = 0.
    ``substeps`` defaults to :func:`bouc_wen_substeps`.
    """
    if substeps is None:
        substeps = bouc_wen_substeps(m, p)
    if periodic:
        _, y, z = bouc_wen_state_run(m, p, y0=float(m.x[0]), z0=0.0, substeps=substeps)
        F, _, _ = bouc_wen_state_run(m, p, y0=y, z0=z, substeps=substeps)
        return F
    F, _, _ = bouc_wen_state_run(m, p, y0=float(m.x[0]), z0=0.0, substeps=substeps)
    return F


# ----------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class ModelSpec:
    """A model: its name, parameter names with SI units, the pure force function, and how it shows.

    ``short`` names it in a report's tables and legends, ``abbrev`` in the narrow table of
    ``rig fit``; ``color`` is its colour in every figure; ``labels`` names its parameters on
    figure axes (mathtext; a parameter without one shows its own name).
    """

    name: str
    title: str
    params: tuple[str, ...]
    units: Mapping[str, str]
    force: Callable[[Motion, Mapping[str, float]], Array] = field(repr=False)
    short: str = ""
    abbrev: str = ""
    color: str = "tab:gray"
    labels: Mapping[str, str] = field(default_factory=dict)


MODELS: dict[str, ModelSpec] = {
    "bingham": ModelSpec(
        "bingham", "Bingham plastic (eq 10)", ("Fy", "Cpo"),
        {"Fy": "N", "Cpo": "N s/m"}, bingham,
        short="Bingham", abbrev="Bingham", color="tab:blue",
        labels={"Fy": "yield force $F_y$", "Cpo": "postyield damping $C_{po}$"},
    ),
    "biviscous": ModelSpec(
        "biviscous", "nonlinear biviscous (eqs 11-12)", ("Fy", "Cpo", "Cpr"),
        {"Fy": "N", "Cpo": "N s/m", "Cpr": "N s/m"}, biviscous,
        short="biviscous", abbrev="biviscous", color="tab:orange",
        labels={"Fy": "yield force $F_y$", "Cpo": "postyield damping $C_{po}$",
                "Cpr": "preyield damping $C_{pr}$"},
    ),
    "hysteretic_biviscous": ModelSpec(
        "hysteretic_biviscous", "nonlinear hysteretic biviscous (eqs 13-14)",
        ("Fy", "Cpo", "Cpr", "v0"),
        {"Fy": "N", "Cpo": "N s/m", "Cpr": "N s/m", "v0": "m/s"}, hysteretic_biviscous,
        short="hyst. biviscous", abbrev="hyst.biv.", color="tab:green",
        labels={"Fy": "yield force $F_y$", "Cpo": "postyield damping $C_{po}$",
                "Cpr": "preyield damping $C_{pr}$", "v0": "zero-force velocity $v_0$"},
    ),
    "nvep": ModelSpec(
        "nvep", "nonlinear viscoelastic-plastic (eqs 15-23)",
        ("Kve", "Cve", "Cvi", "Fc", "vy", "eps_y", "eps_c"),
        {"Kve": "N/m", "Cve": "N s/m", "Cvi": "N s/m", "Fc": "N", "vy": "m/s",
         "eps_y": "m/s", "eps_c": "m/s"}, nvep,
        short="NVEP", abbrev="NVEP", color="tab:red",
        labels={"Kve": "preyield stiffness $K_{ve}$", "Cve": "preyield damping $C_{ve}$",
                "Cvi": "postyield damping $C_{vi}$", "Fc": "yield force $F_c$",
                "vy": "yield velocity $v_y$", "eps_y": r"yield smoothing $\epsilon_y$",
                "eps_c": r"Coulomb smoothing $\epsilon_c$"},
    ),
    "bouc_wen": ModelSpec(
        "bouc_wen", "modified Bouc-Wen (Spencer et al. 1997)",
        ("alpha", "beta", "gamma", "A", "n", "c0", "c1", "k0", "k1", "x0"),
        {"alpha": "N/m", "beta": "1/m^2", "gamma": "1/m^2", "A": "1", "n": "1",
         "c0": "N s/m", "c1": "N s/m", "k0": "N/m", "k1": "N/m", "x0": "m"},
        lambda m, p: bouc_wen(m, p),
        short="Bouc-Wen", abbrev="Bouc-Wen", color="tab:purple",
    ),
}

PAPER_MODELS = ("bingham", "biviscous", "hysteretic_biviscous", "nvep")


def model_force(name: str, m: Motion, params: Mapping[str, float], offset: float = 0.0) -> Array:
    """Force of the named model along a motion, plus a constant offset."""
    return MODELS[name].force(m, params) + offset
