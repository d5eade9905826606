"""Parameter recovery from synthetic cycles with known parameters and seeded noise.

Noise is Gaussian with a standard deviation of 1 % of the peak force; the tolerances below are
what the fits must meet on every seed listed.
"""

import math

import numpy as np
import pytest
from analysis_synth import sine_motion

from rig.analysis.fitting import FitData, fit_model
from rig.analysis.models import bingham, biviscous, bouc_wen, hysteretic_biviscous, nvep

SEEDS = (1, 2, 3)


def noisy(F: np.ndarray, seed: int, offset: float = 35.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return F + offset + rng.normal(0.0, 0.01 * np.max(np.abs(F)), len(F))


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


@pytest.mark.parametrize("seed", SEEDS)
def test_bingham_recovery(seed: int) -> None:
    m = sine_motion(1.75)
    p = {"Fy": 650.0, "Cpo": 2200.0}
    d = FitData.build(m, noisy(bingham(m, p), seed), 1.75, 0.0254)
    r = fit_model("bingham", d)
    assert r.converged
    assert rel(r.params["Fy"], 650.0) < 0.01 and rel(r.params["Cpo"], 2200.0) < 0.02
    assert r.offset_N == pytest.approx(35.0, abs=3.0)
    assert r.force_error < 0.012  # noise floor 1 %


@pytest.mark.parametrize("seed", SEEDS)
def test_biviscous_recovery(seed: int) -> None:
    m = sine_motion(2.0)
    p = {"Fy": 800.0, "Cpo": 2500.0, "Cpr": 35000.0}
    d = FitData.build(m, noisy(biviscous(m, p), seed), 2.0, 0.0254)
    r = fit_model("biviscous", d)
    for k in p:
        assert rel(r.params[k], p[k]) < 0.03, (k, r.params)
    assert r.force_error < 0.012


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("freq", [1.0, 3.0])
def test_hysteretic_biviscous_recovery(seed: int, freq: float) -> None:
    m = sine_motion(freq)
    p = {"Fy": 900.0, "Cpo": 2500.0, "Cpr": 40000.0, "v0": 0.01}
    d = FitData.build(m, noisy(hysteretic_biviscous(m, p), seed), freq, 0.0254)
    r = fit_model("hysteretic_biviscous", d)
    assert r.converged
    for k in ("Fy", "Cpo", "Cpr"):
        assert rel(r.params[k], p[k]) < 0.03, (k, r.params)
    assert rel(r.params["v0"], 0.01) < 0.10
    assert r.params["Cpr"] > r.params["Cpo"] > 0
    assert r.force_error < 0.012
    assert r.stderr is not None and r.stderr["Fy"] < 0.05 * 900.0


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(
    "p",
    [
        {"Kve": 3e4, "Cve": 8e3, "Cvi": 2.5e3, "Fc": 900.0, "vy": 0.03, "eps_y": 0.005,
         "eps_c": 0.004},
        {"Kve": 1e4, "Cve": 2e3, "Cvi": 1.2e3, "Fc": 120.0, "vy": 0.02, "eps_y": 0.006,
         "eps_c": 0.008},
    ],
    ids=["field", "zero-field"],
)
def test_nvep_recovery(seed: int, p: dict[str, float]) -> None:
    m = sine_motion(2.0)
    d = FitData.build(m, noisy(nvep(m, p), seed), 2.0, 0.0254)
    r = fit_model("nvep", d)
    assert r.converged, r.message
    assert rel(r.params["Cvi"], p["Cvi"]) < 0.03 and rel(r.params["Fc"], p["Fc"]) < 0.05
    for k in ("Kve", "vy", "eps_y", "eps_c"):
        assert rel(r.params[k], p[k]) < 0.25, (k, r.params)
    # the preyield damping is the weakest parameter: the preyield band is a few % of the cycle
    assert rel(r.params["Cve"], p["Cve"]) < 0.5, r.params
    # the optimiser reaches at least the cost of the true parameters
    F_true_cost = float(np.sum((d.F - nvep(m, p) - 35.0) ** 2))
    assert r.cost <= F_true_cost * 1.0001
    assert r.force_error < 0.012
    assert r.damping_error < 0.005


def test_bouc_wen_recovery() -> None:
    m = sine_motion(2.0)
    p = {"alpha": 8.35e4, "beta": 3.63e6, "gamma": 3.63e6, "c0": 2100.0, "c1": 2.83e4,
         "k0": 4690.0, "k1": 500.0}
    F = bouc_wen(m, p)
    d = FitData.build(m, noisy(F, 7), 2.0, 0.0254)
    r = fit_model("bouc_wen", d)
    assert r.force_error < 0.013  # at the 1 % noise floor
    assert r.params["A"] == 301.0 and r.params["n"] == 2.0
    # identifiable combinations at one frequency: the postyield slope c0 c1 / (c0 + c1) and the
    # yield force alpha z_max c1 / (c0 + c1), z_max = sqrt(A / (beta + gamma))
    def slope(q: dict[str, float]) -> float:
        return q["c0"] * q["c1"] / (q["c0"] + q["c1"])

    def yield_force(q: dict[str, float]) -> float:
        return q["alpha"] * math.sqrt(301.0 / (q["beta"] + q["gamma"])) * q["c1"] / (
            q["c0"] + q["c1"])

    assert rel(slope(r.params), slope(p)) < 0.1
    assert rel(yield_force(r.params), yield_force(p)) < 0.1


def test_fits_need_no_initial_conditions_across_scales() -> None:
    """The same code fits a damper 100x weaker and 10x slower without any hint."""
    m = sine_motion(0.2, 0.005, 500.0)
    p = {"Fy": 9.0, "Cpo": 300.0, "Cpr": 9000.0, "v0": 0.0005}
    d = FitData.build(m, noisy(hysteretic_biviscous(m, p), 11, offset=0.0), 0.2, 0.005)
    r = fit_model("hysteretic_biviscous", d)
    assert rel(r.params["Fy"], 9.0) < 0.05 and rel(r.params["Cpr"], 9000.0) < 0.05
    n = fit_model("nvep", d)
    assert n.force_error < 0.02  # NVEP's smooth preyield cannot copy the sharp corners exactly


def test_force_error_is_eq_27() -> None:
    from rig.analysis.fitting import force_error
    F = np.array([1.0, -2.0, 4.0, -1.0])
    Fh = np.array([1.5, -2.0, 3.0, -1.0])
    assert force_error(F, Fh) == pytest.approx(math.sqrt((0.25 + 1.0) / 4) / 4.0)
