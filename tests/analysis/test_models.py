"""The model functions against the paper's equations, evaluated independently."""

import math

import numpy as np
from analysis_synth import sine_motion

from rig.analysis.models import (
    Motion,
    biviscous,
    bouc_wen,
    hysteretic_biviscous,
    nvep,
    yield_velocities,
)


def test_bingham_is_eq_10(motion: Motion) -> None:
    from rig.analysis.models import bingham
    F = bingham(motion, {"Fy": 500.0, "Cpo": 2000.0})
    np.testing.assert_allclose(F, 500.0 * np.sign(motion.v) + 2000.0 * motion.v)


def test_biviscous_matches_piecewise_eq_11_12() -> None:
    p = {"Fy": 800.0, "Cpo": 2000.0, "Cpr": 30000.0}
    vy = p["Fy"] / (p["Cpr"] - p["Cpo"])  # eq 12
    v = np.linspace(-0.3, 0.3, 2001)
    m = Motion(v * 0, v * 0, v, v * 0)
    want = np.where(np.abs(v) <= vy, p["Cpr"] * v, p["Cpo"] * v + np.sign(v) * p["Fy"])
    np.testing.assert_allclose(biviscous(m, p), want, atol=1e-9)


def test_hysteretic_biviscous_matches_eq_13_14_branch_by_branch() -> None:
    p = {"Fy": 800.0, "Cpo": 2000.0, "Cpr": 30000.0, "v0": 0.01}
    v1, v2 = yield_velocities(p)
    assert math.isclose(v1, (800 - 300) / 28000) and math.isclose(v2, (800 + 300) / 28000)
    v = np.linspace(-0.3, 0.3, 3001)
    for acc in (1.0, -1.0):
        m = Motion(v * 0, v * 0, v, np.full_like(v, acc))
        F = hysteretic_biviscous(m, p)
        if acc > 0:  # first three lines of eq 13
            want = np.select(
                [v <= -v1, v <= v2], [p["Cpo"] * v - p["Fy"], p["Cpr"] * (v - p["v0"])],
                p["Cpo"] * v + p["Fy"])
        else:  # last three lines
            want = np.select(
                [v >= v1, v >= -v2], [p["Cpo"] * v + p["Fy"], p["Cpr"] * (v + p["v0"])],
                p["Cpo"] * v - p["Fy"])
        np.testing.assert_allclose(F, want, atol=1e-9)


def test_nvep_limits_eq_23(motion: Motion) -> None:
    p = {"Kve": 3e4, "Cve": 5e3, "Cvi": 2e3, "Fc": 700.0, "vy": 0.05, "eps_y": 1e-4,
         "eps_c": 1e-5}
    F = nvep(motion, p)
    fast = np.abs(motion.v) > 0.06
    slow = np.abs(motion.v) < 0.04
    np.testing.assert_allclose(F[fast], 2e3 * motion.v[fast] + 700 * np.sign(motion.v[fast]),
                               rtol=1e-6)
    sel = slow & (np.abs(motion.v) > 1e-3)
    want = 3e4 * motion.x + 5e3 * motion.v + 700 * np.sign(motion.v)
    np.testing.assert_allclose(F[sel], want[sel], rtol=1e-6)


def test_bouc_wen_pure_viscous_limit_and_convergence() -> None:
    m = sine_motion(2.0, 0.0254, 2000.0)
    # alpha = 0, k0 = k1 = 0: F = c1 ydot with ydot = c0 xdot / (c0 + c1): a dashpot c0 c1/(c0+c1)
    p = {"alpha": 0.0, "beta": 1e6, "gamma": 1e6, "c0": 2000.0, "c1": 6000.0, "k0": 0.0,
         "k1": 0.0}
    np.testing.assert_allclose(bouc_wen(m, p), 1500.0 * m.v, rtol=1e-9, atol=1e-9)
    spencer = {"alpha": 8.35e4, "beta": 3.63e6, "gamma": 3.63e6, "c0": 2100.0, "c1": 2.83e4,
               "k0": 4690.0, "k1": 500.0}
    ref = bouc_wen(m, spencer, substeps=64)
    auto = bouc_wen(m, spencer)  # substeps chosen for stability
    assert np.max(np.abs(auto - ref)) < 1e-3 * np.max(np.abs(ref))
