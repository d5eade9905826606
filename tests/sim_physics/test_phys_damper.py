"""The damper force in the compiled loop against the pure models of rig.analysis.models."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from phys_helpers import AMP, config, sine, steady

from rig.analysis.models import Motion, bouc_wen_state_run, hysteretic_biviscous, nvep
from sim.physics.plant import PhysicsPlant, saturation


def _motion(run) -> Motion:  # type: ignore[no-untyped-def]
    tr = run.trace
    return Motion(tr.t, tr.x_d, tr.v_d, tr.a_d)


@pytest.mark.parametrize("current", [0.0, 0.4, 1.0])
def test_nvep_force_is_the_paper_model(current: float) -> None:
    run = sine(config(), current=current, freq=2.0, cycles=3)
    tr = run.trace
    params = {k: float(v[-1]) for k, v in tr.params.items()}
    # parameters are constant once the coil current has settled (tau = L/R = 20 ms)
    late = steady(run, 2.0, 1.0)
    for k, v in tr.params.items():
        assert np.ptp(v[late]) <= 1e-9 * abs(params[k])
    F_model = nvep(_motion(run), params)
    assert np.max(np.abs(tr.F[late] - F_model[late])) < 1e-9 * np.max(np.abs(F_model))
    # sensors off: the load-cell channel is the force itself, the LVDT the actuator
    assert np.array_equal(run.block.F_N, tr.F)
    assert np.array_equal(run.block.x_m, tr.x_a)


def test_hysteretic_biviscous_force_is_the_paper_model() -> None:
    run = sine(config(damper={"model": "hysteretic_biviscous"}), current=0.6, freq=1.5, cycles=3)
    tr = run.trace
    params = {k: float(v[-1]) for k, v in tr.params.items()}
    late = steady(run, 1.5, 1.0)
    F_model = hysteretic_biviscous(_motion(run), params)
    assert np.max(np.abs(tr.F[late] - F_model[late])) < 1e-9 * np.max(np.abs(F_model))


def test_bouc_wen_state_matches_the_reference_integrator() -> None:
    run = sine(config(damper={"model": "bouc_wen"}), current=1.0, freq=2.0, cycles=3)
    tr = run.trace
    late = steady(run, 2.0, 1.0)
    params = {k: float(v[-1]) for k, v in tr.params.items()}
    # integrate the same motion (from the same rest state) with the model module's RK4
    m = _motion(run)
    m0 = Motion(np.concatenate([[0.0], m.t]), np.concatenate([[0.0], m.x]),
                np.concatenate([[0.0], m.v]), np.concatenate([[0.0], m.a]))
    # parameters are current dependent during the first 0.1 s; compare after they settle
    F_ref, _, _ = bouc_wen_state_run(m0, params, y0=0.0, z0=0.0, substeps=40)
    err = np.abs(tr.F[late] - F_ref[1:][late])
    assert np.max(np.abs(tr.F)) > 1000.0
    assert np.max(err) < 1e-3 * np.max(np.abs(tr.F))


def test_parameter_laws_of_current_and_frequency() -> None:
    cfg = config()
    p = PhysicsPlant(cfg)
    law = cfg.damper.nvep
    at_ref = p.damper_params(0.0, 2.0)
    assert at_ref["Fc"] == pytest.approx(law.Fc.at_0A, rel=1e-12)
    assert p.damper_params(1.0, 2.0)["Cvi"] == pytest.approx(law.Cvi.at_1A, rel=1e-12)
    # frequency exponent: Kve ~ f^0.2
    assert p.damper_params(1.0, 3.0)["Kve"] / p.damper_params(1.0, 1.5)["Kve"] == pytest.approx(
        2.0 ** law.Kve.freq_exp, rel=1e-12)
    # saturation s(I) = tanh(I/0.8)/tanh(1/0.8) between the end points
    s = float(saturation(0.4, 0.8))
    assert s == pytest.approx(math.tanh(0.5) / math.tanh(1.25), rel=1e-12)
    assert p.damper_params(0.4, 2.0)["Fc"] == pytest.approx(
        law.Fc.at_0A + (law.Fc.at_1A - law.Fc.at_0A) * s, rel=1e-12)
    # the loop uses the same laws
    run = sine(cfg, current=0.4, freq=3.0, cycles=2)
    expect = PhysicsPlant(cfg).damper_params(0.4, 3.0)
    for k, v in run.trace.params.items():
        assert v[-1] == pytest.approx(expect[k], rel=1e-9), k


def test_default_damper_resembles_the_paper() -> None:
    """25.4 mm, 0-1 A, 1-3 Hz: forces of order kN, growing with current and frequency."""
    peaks = {}
    ceq = {}
    for current in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0):
        for freq in (1.0, 3.0):
            run = sine(config(), current=current, freq=freq, cycles=3)
            late = steady(run, freq, 2.0)
            tr = run.trace
            peaks[current, freq] = float(np.max(np.abs(tr.F[late])))
            # equivalent viscous damping, eq (3): E / (pi w X0^2)
            energy = float(np.sum(tr.F[late] * tr.v_d[late]) / 2000.0)
            ceq[current, freq] = energy / (math.pi * 2 * math.pi * freq * AMP**2)
    assert 150.0 < peaks[0.0, 1.0] < 400.0
    assert 1000.0 < peaks[1.0, 1.0] < 2500.0
    assert 2000.0 < peaks[1.0, 3.0] < 3500.0
    for freq in (1.0, 3.0):
        seq = [ceq[i, freq] for i in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)]
        assert all(b > a for a, b in itertools.pairwise(seq))
    # a yield-dominated damper: C_eq falls with frequency at high current (Fig. 3)
    assert ceq[1.0, 3.0] < ceq[1.0, 1.0]
