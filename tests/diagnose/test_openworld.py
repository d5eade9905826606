"""The open-world term (``unexplained``): found where the library has no name, silent on noise.

A campaign of the simulated rig with no effect is the null. The same recordings with a force
outside the named library written onto the load cell (a position-dependent force, the same in
both directions of motion and growing with the coil current, ``F += 40 N I (x / X)^2``, say a
magnetic pull of the coil on the rod; even in x and v, so the per-test NVEP, odd under
(x, v) -> (-x, -v), cannot take it up) are the positive case. The diagnosis must name
nothing on the first, and on the second report ``unexplained`` with the injected term among
its terms, its coefficient within 20 %, a description in the right symmetry class, and lower
identification and validation errors.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from dg_scenarios import OUTSIDE_FORMS, TAPER_NS_M, ForceLaw, Scenario, inject, record

from rig.cli import main
from rig.recording import read_recordings
from sequences.campaign import Campaign
from sim.config import load_sim_config
from sim.record import record_campaign

pytestmark = pytest.mark.timeout(900)

INJECTED_N = 40.0
SEED = 811  # an effect-free seed the method was not developed on


def _magnetic_pull(t: np.ndarray, xn: np.ndarray, v: np.ndarray, cur: float) -> np.ndarray:
    """The end-of-stroke drag: ``40 N I (x / X)^2``."""
    return INJECTED_N * cur * xn**2


def _inject(src: Path, dst: Path, force: ForceLaw = _magnetic_pull) -> Path:
    return inject(src, dst, force)


@pytest.fixture(scope="module")
def null_data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("ow")
    sc = Scenario({}, SEED, record_cycles=5)  # 5 analysed cycles: the residual's repeats
    return record(sc, tmp / "ident"), record(sc, tmp / "val", validation=True)


def _diagnose(ident: Path, val: Path, out: Path, *extra: str) -> dict[str, object]:
    assert main(["diagnose", str(ident), "--validate", str(val), "--json", str(out),
                 "--quiet", *extra]) == 0
    doc: dict[str, object] = json.loads(out.read_text())
    return doc


def test_nothing_is_named_on_an_effect_free_campaign(
    null_data: tuple[Path, Path], tmp_path: Path
) -> None:
    doc = _diagnose(*null_data, tmp_path / "null.json")
    assert doc["effects"] == []
    base = doc["baseline"]
    assert isinstance(base, dict)
    # the baseline's residual is noise: what repeats is well below what does not, and the
    # report says that is why no open-world term was tried
    assert base["repeatable_force_error"] < 0.5 * base["non_repeatable_force_error"]
    ni = doc["not_identifiable"]
    assert isinstance(ni, list)
    why = {n["effect"]: n["reason"] for n in ni}
    assert "does not repeat" in why["unexplained"]


def test_a_force_outside_the_library_is_reported_as_unexplained(
    null_data: tuple[Path, Path], tmp_path: Path
) -> None:
    ident = _inject(null_data[0], tmp_path / "ident")
    val = _inject(null_data[1], tmp_path / "val")
    simf = tmp_path / "fitted.toml"
    doc = _diagnose(ident, val, tmp_path / "ow.json", "--write-sim", str(simf))
    effects = doc["effects"]
    assert isinstance(effects, list)
    assert [e["name"] for e in effects] == ["unexplained"]
    e = effects[0]
    terms = e["parameters"]["terms_N"]
    # the injected term, per-test or campaign normalised (the amplitude is the same in every
    # test, so both columns are one and the first chosen stands)
    key = next(k for k in terms if k.lstrip("@") == "x^2 I")
    assert len(terms) <= 5
    assert terms[key] == pytest.approx(INJECTED_N, rel=0.2)
    assert "even in x and even in v" in e["description"]
    assert "position-dependent" in e["description"] and "current" in e["description"]
    ev = e["evidence"]
    assert ev["delta_bic"] < -10 and ev["bootstrap"]["stable"] is True
    assert all(h["gain_on_other"] < 0 for h in ev["heldout"].values())
    base, final = doc["baseline"], doc["final"]
    assert isinstance(base, dict) and isinstance(final, dict)
    assert final["force_error"] < 0.8 * base["force_error"]
    assert final["validation_force_error"] < 0.8 * base["validation_force_error"]
    assert final["repeatable_force_error"] < 0.5 * base["repeatable_force_error"]
    assert {"repeatable_force_error", "non_repeatable_force_error"} <= set(base)

    # --write-sim carries the term: the written plant, recorded with and without it on the
    # same seed (the same noise draw), differs by the injected force
    cfg = load_sim_config(simf)
    ow = cfg.plant.unexplained
    assert ow.enabled and ow.terms_N == pytest.approx(terms)
    camp = Campaign.model_validate({
        "name": "ow-check", "amplitude_mm": 25.4, "currents_A": [1.0], "frequencies_Hz": [2.0],
        "settle_cycles": 2, "record_cycles": 3, "cooling_pause_s": 0.0})
    off = cfg.model_copy(update={"plant": cfg.plant.model_copy(
        update={"unexplained": ow.model_copy(update={"enabled": False})})})
    record_campaign(camp, cfg, tmp_path / "with")
    record_campaign(camp, off, tmp_path / "without")
    (a,) = read_recordings([tmp_path / "with"])
    (b,) = read_recordings([tmp_path / "without"])
    x = np.asarray(b.x)
    xn = (x - 0.5 * (x.max() + x.min())) / 0.0254
    diff = np.asarray(a.F) - np.asarray(b.F)
    want = INJECTED_N * 1.0 * xn**2
    want = want - want.mean()
    diff = diff - diff.mean()
    assert np.sqrt(np.mean((diff - want) ** 2)) < 0.2 * np.sqrt(np.mean(want**2))


def _validation_ratio(doc: dict[str, object]) -> float:
    """The final validation force error over the baseline's."""
    base, final = doc["baseline"], doc["final"]
    assert isinstance(base, dict) and isinstance(final, dict)
    return float(final["validation_force_error"]) / float(base["validation_force_error"])


def _diagnose_outside(form: str, null: tuple[Path, Path], tmp: Path) -> dict[str, object]:
    """The null recordings with the force ``OUTSIDE_FORMS[form]`` written on, diagnosed."""
    force = OUTSIDE_FORMS[form].force
    assert force is not None
    ident = _inject(null[0], tmp / "ident", force)
    val = _inject(null[1], tmp / "val", force)
    return _diagnose(ident, val, tmp / "out.json")


def test_a_damping_growing_to_the_stroke_ends_is_unexplained_with_its_term(
    null_data: tuple[Path, Path], tmp_path: Path
) -> None:
    """``300 N s/m (x / X)^2 v``: odd in v, even in x, outside the named library.

    Session 16: the term was found (138 N ``@v x^2``) but a 0.06 N ``@x^5`` chosen beside it
    failed the bootstrap (interval wider than the estimate) and nothing was named; a term
    whose force stays within three force noises everywhere is no longer taken.
    """
    doc = _diagnose_outside("taper", null_data, tmp_path)
    effects = doc["effects"]
    assert isinstance(effects, list)
    assert [e["name"] for e in effects] == ["unexplained"]
    e = effects[0]
    terms = e["parameters"]["terms_N"]
    v_ref = e["parameters"]["v_ref_mm_s"] * 1e-3
    # the campaign-normalised column: (x / x_ref)^2 (v / v_ref), every test at one stroke
    assert terms["@v x^2"] == pytest.approx(TAPER_NS_M * v_ref, rel=0.1)
    noise = 3.0 * 2.5  # three times the simulated rig's force noise, about
    assert all(abs(c) > noise for c in terms.values())
    assert "even in x and odd in v" in e["description"]
    assert "stroke ends" in e["description"]
    assert _validation_ratio(doc) < 0.6


def test_a_breakaway_friction_fading_with_speed_is_named_friction(
    null_data: tuple[Path, Path], tmp_path: Path
) -> None:
    """A 40 N friction at each reversal that fades over 20 mm/s (Stribeck): ``friction``.

    Session 16: ``stroke_friction`` was named, its part beyond a constant friction a 5 N
    curvature along the stroke (within three force noises): the special case is the name.
    """
    doc = _diagnose_outside("breakaway", null_data, tmp_path)
    effects = doc["effects"]
    assert isinstance(effects, list)
    assert [e["name"] for e in effects] == ["friction"]
    # what a sharp friction takes of it beside the per-test yield force: most of the peak
    assert 20.0 < effects[0]["parameters"]["force_N"] < 40.0
    rejected = {r["name"]: r["reasons"] for r in doc["rejected"]}
    # the general form is turned down for its size beyond the friction, not for its fit
    assert any(r.startswith("magnitude") for r in rejected["stroke_friction"])


def test_a_ripple_no_smooth_term_follows_names_nothing(
    null_data: tuple[Path, Path], tmp_path: Path
) -> None:
    """15 N periodic along the stroke (5 mm pitch): no candidate and no library term follows it.

    Session 16: a 0.35 kg mass (3 N at the largest acceleration, dBIC -11) was named; the
    three-noise magnitude rule now applies in the first round too.
    """
    doc = _diagnose_outside("ripple", null_data, tmp_path)
    assert doc["effects"] == []
    base = doc["baseline"]
    assert isinstance(base, dict)
    # it is there, and it repeats: the report says so
    assert base["repeatable_force_error"] > 2.0 * base["non_repeatable_force_error"]
    # the mass passes the information criterion and is turned down for its size
    rejected = {r["name"]: r["reasons"] for r in doc["rejected"]}
    assert any(r.startswith("magnitude: it changes") for r in rejected["inertia"])


def test_a_friction_growing_along_the_stroke_is_still_named_stroke_friction(
    null_data: tuple[Path, Path], tmp_path: Path
) -> None:
    """30 N |x| / X: the variation along the stroke is many noises; the special-case rule
    (a friction along the stroke within three noises of a friction is the friction) leaves
    it alone."""
    doc = _diagnose_outside("V bearing", null_data, tmp_path)
    effects = doc["effects"]
    assert isinstance(effects, list)
    assert [e["name"] for e in effects] == ["stroke_friction"]
    p = effects[0]["parameters"]
    # growing towards both ends alike (no slope); the per-test Fc takes the mean
    assert p["curvature_N_mm2"] > 0.0
    assert abs(p["force_at_compression_end_N"] - p["force_at_rebound_end_N"]) < 2.0


@pytest.fixture(scope="module")
def friction_data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The same seed with a 30 N seal friction hidden (the table's realistic setting)."""
    tmp = tmp_path_factory.mktemp("ow-friction")
    sc = Scenario({"friction": {"force_N": 30.0}}, SEED, record_cycles=5)
    return record(sc, tmp / "ident"), record(sc, tmp / "val", validation=True)


def _named_beside_friction(doc: dict[str, object]) -> dict[str, dict[str, Any]]:
    """The parameters by name, the names being ``friction`` and ``unexplained``."""
    effects = doc["effects"]
    assert isinstance(effects, list)
    assert sorted(e["name"] for e in effects) == ["friction", "unexplained"]
    return {e["name"]: e["parameters"] for e in effects}


def test_an_orifice_beside_a_friction_is_the_friction_and_an_unexplained_damping(
    friction_data: tuple[Path, Path], tmp_path: Path
) -> None:
    """``400 N s^2/m^2 v|v|`` on a campaign with a 30 N friction: ``friction`` + ``unexplained``.

    On a sine ``v|v| = sgn(v) w^2 (X^2 - x^2)``: a friction falling towards the stroke ends, so
    the friction along the stroke took the friction and the orifice together (session 16,
    seed 831: ``stroke_friction`` + ``unexplained``; the open-world term was not tried beside
    a named effect at all). A friction's variation is the same in the slowest and the fastest
    tests; the orifice's grows nine times from 1 to 3 Hz.
    """
    doc = _diagnose_outside("orifice", friction_data, tmp_path)
    by = _named_beside_friction(doc)
    assert 25.0 < by["friction"]["force_N"] < 36.0
    # the damping law is the term's largest part: v|v| over the campaign's peak speed
    terms = by["unexplained"]["terms_N"]
    v_ref = by["unexplained"]["v_ref_mm_s"] * 1e-3
    # (the campaign's column: one law for every test, not one scaled by each test's speed)
    assert max(terms, key=lambda k: abs(terms[k])) == "@v|v|"
    # within 25 % of 400 N s^2/m^2 (the per-test NVEP takes a part of it)
    assert 0.75 * 400.0 < terms["@v|v|"] / v_ref**2 < 1.25 * 400.0
    rejected = {r["name"]: r["reasons"] for r in doc["rejected"]}
    assert any(r.startswith("speed dependence") for r in rejected["stroke_friction"])
    assert _validation_ratio(doc) < 0.8


def test_a_spring_growing_with_the_current_beside_a_friction_leaves_the_friction_named(
    friction_data: tuple[Path, Path], tmp_path: Path
) -> None:
    """``60 N I x / X`` on the campaign with a 30 N friction: ``friction`` + ``unexplained``.

    Session 16 (seed 831): the friction was rejected because the high-current tests on their
    own "show no friction" (the spring's residual, correlated from sample to sample, leaves
    them 19-64 effective samples of about 2500), though they found 28 N against the
    low-current tests' 24 N; the open-world term then carried the friction. The check now
    rejects only estimates that disagree.
    """
    doc = _diagnose_outside("current spring", friction_data, tmp_path)
    by = _named_beside_friction(doc)
    # the per-test yield force takes a part of a friction this sharp (0.77x on this seed)
    assert 18.0 < by["friction"]["force_N"] < 36.0
    # what the term carries grows with the current, as the spring does
    assert all(k.endswith(" I") for k in by["unexplained"]["terms_N"])
