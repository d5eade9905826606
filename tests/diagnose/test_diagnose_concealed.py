"""rig diagnose on concealed data: every effect hidden in turn is named, recovered and validated.

Each test simulates a small campaign with ``rig sim record``'s own code (3 currents x 3
frequencies, 3 recorded cycles, 1 kHz, seeded sensor noise) with one effect on, at the
simulated rig's default magnitude ("realistic") and at a weaker one, plus a validation campaign
(0.25/0.75 A x 1.5/2.5 Hz, another seed). The diagnosis never reads the answer key; the tests
compare with it afterwards. The method was developed on seeds 1-13; these use seeds 21-56.
Honest history: on these seeds three tests failed once (thermal weak seed 28, cavitation weak
seed 40, the pair seed 55) and the method changed (one thermal coefficient, held-out halves
judged only where the effect acts, linear effects re-adjusting along grid profiles), so they
are not unseen any more; the benchmark's confusion table on seeds 301-305 is.

Asserted per effect: the diagnosis names exactly that effect; the recovered parameter lies within
the tolerance of ``dg_scenarios.TOLERANCE`` (found / true: accumulator stiffness +-15 %, inertia
mass +-10 %, friction force +-20 %, thermal viscosity coefficient 0.7-1.45x (the yield
coefficient folds in), field-lag time constant +-20 %, remanent fraction +-35 %, compliance
stiffness 0.8-2.0x, delay +-10 %, backlash gap 0.6-1.6x, cavitation cap +-5 %); the validation
force error falls (for remanence, which a per-test refit absorbs by construction, the yield-force
law fitted on the identification tests predicts the validation tests' yield forces at least twice
as well with the remanence as without).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from dg_scenarios import ALL_MAGNITUDES, MAGNITUDES, TOLERANCE, Scenario, record, single, truth

from rig.diagnose.cases import load_cases
from rig.diagnose.run import diagnose

pytestmark = pytest.mark.timeout(600)

EFFECTS = tuple(MAGNITUDES)
SEEDS = {(e, m): 21 + 2 * i + (1 if m == "weak" else 0)
         for i, e in enumerate(EFFECTS) for m in ("realistic", "weak")}


def run(sc: Scenario, tmp: Path, validation: bool = True) -> dict[str, Any]:
    ident = record(sc, tmp / "ident")
    val = record(sc, tmp / "val", validation=True) if validation else None
    d = diagnose(load_cases([ident]), load_cases([val]) if val else None)
    return d.to_json()


@pytest.mark.parametrize("magnitude", ["realistic", "weak"])
@pytest.mark.parametrize("effect", EFFECTS)
def test_hidden_effect_is_named_recovered_and_validated(
    tmp_path: Path, effect: str, magnitude: str
) -> None:
    sc = single(effect, magnitude, SEEDS[(effect, magnitude)])
    rep = run(sc, tmp_path)
    names = [e["name"] for e in rep["effects"]]
    assert names == [effect], (names, rep["rejected"])
    key, lo, hi = TOLERANCE[effect]
    found = rep["effects"][0]["parameters"][key]
    true = truth(sc)[effect][key]
    assert lo <= found / true <= hi, (key, found, true)
    base, fin = rep["baseline"], rep["final"]
    assert fin["force_error"] <= base["force_error"] + 1e-12
    if effect == "remanence":
        val = rep["effects"][0]["evidence"]["validation"]
        assert val["yield_law_error_after"] < 0.5 * val["yield_law_error_before"], val
    else:
        assert fin["validation_force_error"] < base["validation_force_error"]


@pytest.mark.parametrize("seed", [51, 52, 53])
def test_effect_free_campaigns_name_nothing(tmp_path: Path, seed: int) -> None:
    rep = run(Scenario({}, seed), tmp_path, validation=False)
    assert rep["effects"] == [], [e["name"] for e in rep["effects"]]
    reasons = {n["effect"] for n in rep["not_identifiable"]}
    # constant current and an ascending run order: the data cannot show these two
    assert {"field_lag", "remanence"} <= reasons
    assert rep["final"]["force_error"] == pytest.approx(rep["baseline"]["force_error"])


def test_effect_free_steps_and_reference_order_name_nothing(tmp_path: Path) -> None:
    # the campaign layouts that can show field lag and remanence, with neither hidden
    sc = Scenario({"field_lag": {"enabled": False}, "remanence": {"enabled": False}}, 54)
    rep = run(sc, tmp_path, validation=False)
    assert rep["effects"] == [], [e["name"] for e in rep["effects"]]
    assert rep["baseline"]["step_tests"] == 2
    tried = {r["name"] for r in rep["rejected"]}
    assert {"field_lag", "remanence"} <= tried


def test_a_pair_of_effects_is_found(tmp_path: Path) -> None:
    sc = Scenario({"accumulator": dict(MAGNITUDES["accumulator"]["realistic"]),
                   "sensor_delay": dict(MAGNITUDES["sensor_delay"]["realistic"])}, 55)
    rep = run(sc, tmp_path)
    found = {e["name"]: e["parameters"] for e in rep["effects"]}
    assert set(found) == {"accumulator", "sensor_delay"}, list(found)
    for name in found:
        key, lo, hi = TOLERANCE[name]
        assert lo <= found[name][key] / truth(sc)[name][key] <= hi, (name, found[name])
    assert rep["final"]["validation_force_error"] < rep["baseline"]["validation_force_error"]


@pytest.mark.parametrize("seed", [57, 59])
def test_a_series_spring_and_a_force_delay_separate_or_are_reported_alike(
    tmp_path: Path, seed: int
) -> None:
    # a series spring and a force delay both tilt the loops: the diagnosis must name both or
    # say that the delay cannot be told apart beside the spring. Seed 57: the compliance is
    # named and the delay, stable nowhere under the bootstrap, is reported as not separable;
    # seed 59: both named (before the delay's current-dependence check held the mode chosen
    # on every test, both seeds named the compliance alone and said nothing of the delay)
    sc = Scenario({"compliance": dict(MAGNITUDES["compliance"]["realistic"]),
                   "sensor_delay": dict(MAGNITUDES["sensor_delay"]["realistic"])}, seed)
    rep = run(sc, tmp_path)
    found = {e["name"]: e["parameters"] for e in rep["effects"]}
    alike = {n["effect"]: n.get("what", "") for n in rep["not_identifiable"]}
    assert "compliance" in found, (list(found), rep["rejected"])
    if "sensor_delay" not in found:
        assert alike.get("sensor_delay") == "not separable from compliance", alike
    assert set(found) <= {"compliance", "sensor_delay"}, list(found)
    for name in found:
        key, lo, hi = TOLERANCE[name]
        # a low-pass of time constant tau is the delay's phase lag at these frequencies
        value = found[name].get(key, found[name].get("time_constant_ms"))
        assert lo <= value / truth(sc)[name][key] <= hi, (name, found[name])


@pytest.mark.parametrize("hidden", [("compliance",), ("compliance", "reversal_travel")])
def test_a_force_after_the_reversals_beside_a_series_spring_is_reported_not_separable(
    tmp_path: Path, hidden: tuple[str, ...]
) -> None:
    # the series spring's model is approximate over the first tenths of a mm after each
    # reversal (its stiffness comes out 1.35-1.81x at 1 kHz) and a force of the travel since
    # the reversal takes up what it leaves: on seed 505 of the confusion table a false
    # reversal_travel was named beside the compliance alone. Beside the spring the profile is
    # reported as not separable when it is hidden too; with the spring alone it is not named
    # (since the per-test fit places its restarts again about a winning one, the profile is
    # not accepted there at all: rejected, not reported)
    sc = Scenario({n: dict(ALL_MAGNITUDES[n]["realistic"]) for n in hidden}, 505)
    rep = run(sc, tmp_path)
    names = [e["name"] for e in rep["effects"]]
    alike = {n["effect"]: n.get("what", "") for n in rep["not_identifiable"]}
    assert names == ["compliance"], (names, alike)
    key, lo, hi = TOLERANCE["compliance"]
    assert lo <= rep["effects"][0]["parameters"][key] / truth(sc)["compliance"][key] <= hi
    if "reversal_travel" not in hidden and alike.get("reversal_travel") != (
            "not separable from compliance"):
        return
    assert alike.get("reversal_travel") == "not separable from compliance", alike
    # its evidence is still listed, with why it is not named
    rej = {r["name"]: r for r in rep["rejected"]}
    assert rej["reversal_travel"]["reasons"][-1].startswith("not separable from compliance:")
    assert rej["reversal_travel"]["evidence"]["delta_bic"] < -10.0


def test_a_freeplay_unstable_beside_a_mass_is_reported_and_takes_no_false_delay(
    tmp_path: Path,
) -> None:
    # pairs benchmark seed 612, backlash + inertia: the freeplay gains the most (dBIC -1005,
    # then -1344 beside the mass) and fails only the bootstrap; the diagnosis used to name the
    # mass and then a false 0.96 ms delay (dBIC -145) that took up part of the freeplay's
    # structure, and said nothing of the freeplay. Now the mass is named, the freeplay is
    # reported as not separable from it, and the delay is not named (reported as not
    # separable from the freeplay; since the per-test fit places its restarts again about a
    # winning one, the delay is not accepted there at all)
    sc = Scenario({"backlash": dict(MAGNITUDES["backlash"]["realistic"]),
                   "inertia": dict(MAGNITUDES["inertia"]["realistic"])}, 612)
    rep = run(sc, tmp_path)
    names = [e["name"] for e in rep["effects"]]
    alike = {n["effect"]: n.get("what", "") for n in rep["not_identifiable"]}
    assert names == ["inertia"], (names, alike)
    assert alike.get("backlash") == "not separable from inertia", alike
    if "sensor_delay" in alike:
        assert alike["sensor_delay"] == "not separable from backlash", alike
        rej = {r["name"]: r for r in rep["rejected"]}
        assert rej["sensor_delay"]["reasons"][-1].startswith("not separable from backlash:")
    key, lo, hi = TOLERANCE["inertia"]
    assert lo <= rep["effects"][0]["parameters"][key] / truth(sc)["inertia"][key] <= hi


def test_taken_up_reports_a_candidate_an_accepted_effect_explains() -> None:
    from rig.diagnose.select import taken_up

    rounds = [{"inertia": -900.0, "backlash": -16000.0, "friction": -300.0,
               "stroke_friction": -880.0},
              {"backlash": -2000.0, "friction": -290.0, "stroke_friction": -50.0}]
    out = taken_up(rounds, ["inertia"], {("stroke_friction", "friction")})
    # backlash lost 87 % of its gain once inertia was in: not told apart; friction kept its
    # gain (and had a third of inertia's: too little to count); stroke_friction lost its gain
    # but is checked as nested only against friction, so it counts here
    assert [(o["effect"], o["what"]) for o in out] == [
        ("backlash", "not separable from inertia"),
        ("stroke_friction", "not separable from inertia")]
    assert taken_up(rounds, ["inertia"], {("stroke_friction", "inertia")})[1:] == []
    assert taken_up(rounds[:1], ["inertia"]) == []  # no round after the choice: nothing to say


def test_spring_and_mass_at_one_frequency_are_not_identifiable(tmp_path: Path) -> None:
    sc = Scenario({"accumulator": dict(MAGNITUDES["accumulator"]["realistic"])}, 56,
                  extra={"frequencies_Hz": [2.0]})
    rep = run(sc, tmp_path, validation=False)
    assert rep["effects"] == []
    blocked = {n["effect"]: n["reason"] for n in rep["not_identifiable"]}
    assert "one drive frequency" in blocked["accumulator"]
    assert "one drive frequency" in blocked["inertia"]


@pytest.mark.parametrize("seed", [701, 702, 826])
def test_a_long_force_delay_is_named_alone_and_to_within_two_percent(
    tmp_path: Path, seed: int
) -> None:
    # a 2.5 ms delay (the realistic row's 1 ms is smaller): the delay's residual error reads
    # as a moving mass in phase with the acceleration (m = -c d_error). Both seeds named a
    # false inertia (0.08-0.2 kg) beside a delay estimated at 2.55-2.65 ms: the refined grid
    # points were fitted from the baseline's per-test coordinates, where a high-current test
    # stopped 60x above its noise, and the grid's parabola was taken twice only. Then (seed
    # 701) a 5 N RMS reversal profile took up the delay's bias at the yield transitions (the
    # least-squares optimum on every sample is 2.515 ms): reported, not named. Seed 826
    # (session 16, first run): a 0.05 kg mass beside the delay passed the three-noise rule
    # because one test's NVEP fit jumped to a better basin with it (50 noises there, 2 or less
    # elsewhere); the rule now compares with the null refitted from the candidate's fits
    sc = Scenario({"sensor_delay": {"delay_ms": 2.5}}, seed)
    rep = run(sc, tmp_path)
    found = {e["name"]: e["parameters"] for e in rep["effects"]}
    alike = {n["effect"]: n.get("what", "") for n in rep["not_identifiable"]}
    assert list(found) == ["sensor_delay"], (list(found), alike)
    assert found["sensor_delay"]["delay_ms"] == pytest.approx(2.5, rel=0.02)
    assert alike.get("reversal_travel") in ("", None, "not separable from sensor_delay"), alike


def test_a_force_within_three_noises_beside_an_effect_is_reported_not_named(
    tmp_path: Path,
) -> None:
    # a cavitation on the rebound stroke (the realistic row's is on compression), seed 701:
    # beside the cavitation a reversal profile passed every piece of evidence (dBIC -401) and
    # was named, though it changes the predicted force by 5.8 N at most, under three times the
    # 2 N force noise: as likely what the cavitation's model leaves. Reported, not named
    sc = Scenario({"cavitation": {"stroke": "rebound"}}, 701)
    rep = run(sc, tmp_path)
    names = [e["name"] for e in rep["effects"]]
    alike = {n["effect"]: n for n in rep["not_identifiable"]}
    assert names == ["cavitation"], (names, list(alike))
    assert alike["reversal_travel"]["what"] == "not separable from cavitation", alike
    assert "within 3 times the force noise" in alike["reversal_travel"]["reason"]
    rej = {r["name"]: r for r in rep["rejected"]}
    lc = rej["reversal_travel"]["evidence"]["largest_change_N"]
    assert lc["change"] < 3.0 * lc["force_noise"]


def test_a_friction_linear_along_the_stroke_is_named_in_its_own_form(tmp_path: Path) -> None:
    # a friction falling along the stroke with no curvature (slope -1.2 N/mm; the realistic
    # row's rises and curves), seed 701: the candidate's forms (linear, quadratic, both) were
    # chosen on their cost alone, so the largest won and its curvature, zero in truth, failed
    # the bootstrap; the open-world term was named instead. A form pays for its coefficients
    sc = Scenario({"stroke_friction": {"slope_N_mm": -1.2, "curvature_N_mm2": 0.0}}, 701)
    rep = run(sc, tmp_path)
    found = {e["name"]: e["parameters"] for e in rep["effects"]}
    assert list(found) == ["stroke_friction"], (list(found), rep["rejected"])
    sf = found["stroke_friction"]
    assert sf["curvature_N_mm2"] == 0.0
    key, lo, hi = TOLERANCE["stroke_friction"]
    assert lo <= sf[key] / truth(sc)["stroke_friction"][key] <= hi


def test_a_mass_whose_fits_beside_a_freeplay_do_not_settle_is_reported(tmp_path: Path) -> None:
    # pairs benchmark seed 614, backlash + inertia: beside the freeplay the mass gains dBIC
    # -2324 summed over the tests' log costs but raises the summed squared error by 64 % (the
    # loose-rod fits land in different basins test by test: the model's gap closes a sample
    # early or late, a one-sample spike of up to 1.8 kN); it was rejected and said nothing of.
    # Now it is reported as not separable from the freeplay, which is named
    sc = Scenario({"backlash": dict(MAGNITUDES["backlash"]["realistic"]),
                   "inertia": dict(MAGNITUDES["inertia"]["realistic"])}, 614)
    rep = run(sc, tmp_path)
    names = [e["name"] for e in rep["effects"]]
    alike = {n["effect"]: n for n in rep["not_identifiable"]}
    assert names == ["backlash"], (names, list(alike))
    assert alike["inertia"]["what"] == "not separable from backlash", alike
    assert "raises the summed squared error" in alike["inertia"]["reason"]
    # the open-world term is not fitted to what the loose-rod model leaves (session 17: tried
    # there, a trial fit with no damping sent the loose rod's kinematics to infinity)
    assert alike["unexplained"]["reason"].startswith("not tried beside backlash"), alike
    rej = {r["name"]: r for r in rep["rejected"]}
    ev = rej["inertia"]["evidence"]
    assert ev["delta_bic"] < -100.0 and ev["residual_share_removed"] < 0.0
    key, lo, hi = TOLERANCE["backlash"]
    assert lo <= rep["effects"][0]["parameters"][key] / truth(sc)["backlash"][key] <= hi


def test_a_wide_gap_whose_fits_do_not_settle_is_reported(tmp_path: Path) -> None:
    # a 0.5 mm gap on seed 703 (OTHER_FORMS; unseen when the rule was written for seed 614):
    # the freeplay gains dBIC -965 on its own but raises the summed squared error by 15 %, and
    # nothing is named. It is not named now either, but the report says so
    sc = Scenario({"backlash": {"gap_mm": 0.5}}, 703)
    rep = run(sc, tmp_path)
    alike = {n["effect"]: n for n in rep["not_identifiable"]}
    assert rep["effects"] == [], [e["name"] for e in rep["effects"]]
    assert alike["backlash"]["what"] == "fits do not settle", alike
    assert alike["backlash"]["reason"].startswith("on its own it gains dBIC")
