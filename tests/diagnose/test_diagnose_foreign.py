"""Effects between tests on the foreign plant (shared/data/foreign, written independently of rig).

Two of its campaigns hide an effect that acts between tests, in a shuffled run order, with no
thermocouple channel: a thermal drift (the damper heats from test to test) and a remanence that
follows the previous test's current. The per-test NVEP fits absorb both; the diagnosis finds them
from the per-test parameters against their current x frequency surface. Each must be found by
its own mechanism and not by the other's. ``answers.json`` is read only to score.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rig.diagnose import between, laws
from rig.diagnose.cases import Case, load_cases
from rig.diagnose.select import baseline

FOREIGN = Path(__file__).resolve().parents[3] / "shared" / "data" / "foreign"
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900),
              pytest.mark.skipif(not (FOREIGN / "answers.json").exists(),
                                 reason="shared foreign data not present")]


def _campaign(name: str) -> tuple[list[Case], list[np.ndarray]]:
    ident = load_cases([FOREIGN / name / "identification"])
    return ident, [e.q for e in baseline(ident).evals]


def test_thermal_drift_between_tests_is_found_and_not_taken_for_remanence() -> None:
    ident, q = _campaign("thermal_drift")
    truth = json.loads((FOREIGN / "answers.json").read_text())["thermal_drift"]["effects"]
    assert "thermal_drift" in truth
    fit = between.fit_between(ident, q, 0)
    assert fit.accepted, fit.reasons
    p = fit.parameters()
    assert p["acts"] == "between tests"
    assert p["viscosity_per_kJ"] > 0
    # the fraction of the heat kept from one test to the next: 23 s per test against a
    # 400 s time constant is exp(-23/400) = 0.94
    assert 0.85 <= p["heat_retained_per_test"] <= 1.0
    for half in fit.evidence["heldout"].values():
        assert half["cost_ratio_on_other"] < 0.5
    for mode in laws.HISTORY_MODES:
        if laws.remanence_blocked(ident, mode) is None:
            assert not laws.fit_remanence(ident, q, 0, mode).accepted


def test_remanence_of_the_previous_test_is_found_and_not_taken_for_heating() -> None:
    ident, q = _campaign("remanence")
    truth = json.loads((FOREIGN / "answers.json").read_text())["remanence"]["effects"]
    r_true = truth["remanence"]["equivalent_A_per_A"]
    fit = laws.fit_remanence(ident, q, 0, "previous")
    assert fit.accepted, fit.reasons
    assert 0.65 * r_true <= fit.r <= 1.35 * r_true
    assert fit.evidence["relative_rms_after"] < 0.8 * fit.evidence["relative_rms_before"]
    assert not between.fit_between(ident, q, 0).accepted


def test_a_freeplay_crossed_with_the_rod_held_is_named_with_its_gap() -> None:
    # the foreign backlash: after every reversal the force stays at the damper's force at rest
    # (65-380 N, growing with the current) while the actuator crosses the gap; neither a rod
    # that creeps nor a load cell reading zero in the gap lowers the cost there
    from rig.diagnose.candidates.grid import Backlash
    from rig.diagnose.select import assess, context

    ident = load_cases([FOREIGN / "backlash" / "identification"])
    truth = json.loads((FOREIGN / "answers.json").read_text())["backlash"]["effects"]
    gap_true = truth["backlash"]["gap_m"]
    start = baseline(ident)
    tr = assess(Backlash(), context(start, lambda s: None), start, None, 0)
    assert tr.accepted, tr.reasons
    rep = Backlash().report(tr.params, ident)
    assert rep["mode"] == "rod held, force at rest kept"
    assert rep["gap_mm"] * 1e-3 == pytest.approx(gap_true, rel=0.05)
    assert tr.state is not None
    assert tr.state.force_error() < 0.5 * start.force_error()


def test_a_friction_along_the_stroke_beside_the_freeplay_is_not_named() -> None:
    # beside the foreign freeplay (0.78 mm, rod held) a quadratic friction along the stroke
    # (about 26 N at mid-stroke, -6 N at the ends) passes every piece of evidence: it takes up
    # what the freeplay's model leaves after each reversal, which in a sinusoidal test is at
    # the stroke ends. It was named beside the freeplay once the candidate's forms paid for
    # their coefficients; it is confounded with the freeplay (reported, not named)
    from rig.diagnose.candidates.grid import Backlash
    from rig.diagnose.candidates.stroke import StrokeFriction
    from rig.diagnose.select import assess, confounded, context

    ident = load_cases([FOREIGN / "backlash" / "identification"])
    start = baseline(ident)
    bl = assess(Backlash(), context(start, lambda s: None), start, None, 0)
    assert bl.accepted and bl.state is not None
    tr = assess(StrokeFriction(), context(bl.state, lambda s: None), bl.state, None, 0)
    assert tr.accepted, tr.reasons
    assert tr.params.get("F2", 0.0) < 0.0
    assert confounded(tr.candidate, bl.state) == "backlash"
