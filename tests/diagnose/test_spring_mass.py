"""A gas spring and a moving mass hidden together: on a sine both act in phase with x.

On our plant: the realistic 20 bar accumulator and 3 kg mass of the pairs benchmark (seed 841,
not used in development). On the foreign plant: its ``accumulator`` campaign (a polytropic gas
spring, 22 bar, 26 cm^3, 127 mm^2 rod, n = 1.3: 1.77 N/mm at mid-stroke) with a 9 kg moving
mass written onto its recordings (``dg_scenarios.NAMED_FORCES``). The spring and ``-m w^2``
cancel within the tests' frequencies, so neither lowers the cost alone (before session 18
nothing was named). The pair is tried together, then each on its own evidence beside the other.
``answers.json`` is read only to score.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from dg_scenarios import ALL_MAGNITUDES, NAMED_FORCES, Scenario, inject, record, truth

from rig.diagnose.cases import load_cases
from rig.diagnose.run import diagnose

FOREIGN = Path(__file__).resolve().parents[3] / "shared" / "data" / "foreign"
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
needs_foreign = pytest.mark.skipif(not (FOREIGN / "answers.json").exists(),
                                   reason="shared foreign data not present")

MASS_KG = 9.0  # NAMED_FORCES["inertia"]


def _subset(src: Path, dst: Path) -> Path:
    """Every other frequency (1, 1.5 ... 3 Hz) at four currents: 20 of the 54 tests."""
    dst.mkdir()
    for f in sorted(src.glob("test_*.csv")):
        meta = {k.strip("# "): v.strip() for k, v in (
            ln.split("=", 1) for ln in f.read_text().splitlines() if ln.startswith("#"))}
        freq, cur = float(meta["frequency_Hz"]), float(meta["current_A"])
        if round(freq * 2) == freq * 2 and round(cur * 10) in (0, 4, 8, 10):
            (dst / f.name).write_text(f.read_text())
    return dst


def test_a_spring_and_a_mass_on_our_plant_are_named_together(tmp_path: Path) -> None:
    # k 0.91 N/mm and 3 kg: k - m w^2 changes sign near 2.8 Hz, within the 1-3 Hz tests;
    # before session 18 nothing was named (seed 611: the mass alone gains in sample but raises
    # the summed squared error, the spring alone lowers nothing)
    sc = Scenario({"accumulator": dict(ALL_MAGNITUDES["accumulator"]["realistic"]),
                   "inertia": dict(ALL_MAGNITUDES["inertia"]["realistic"])}, 841)
    ident = load_cases([record(sc, tmp_path / "ident")])
    val = load_cases([record(sc, tmp_path / "val", validation=True)])
    d = diagnose(ident, val, seed=0)
    named = {e["name"]: e["parameters"] for e in d.effects}
    assert set(named) == {"accumulator", "inertia"}, [r["reasons"] for r in d.rejected]
    t = truth(sc)
    assert named["inertia"]["mass_kg"] == pytest.approx(t["inertia"]["mass_kg"], rel=0.1)
    assert named["accumulator"]["stiffness_N_mm"] == pytest.approx(
        t["accumulator"]["stiffness_N_mm"], rel=0.15)
    assert d.final["validation_force_error"] < d.baseline["validation_force_error"]


@needs_foreign
def test_a_mass_beside_a_gas_spring_that_it_cancels_is_named_with_it(tmp_path: Path) -> None:
    truth = json.loads((FOREIGN / "answers.json").read_text())["accumulator"]["effects"]
    acc = truth["accumulator"]
    k_true = acc["n"] * acc["p0_Pa"] * acc["rod_area_m2"] ** 2 / acc["gas_volume_m3"]
    src = _subset(FOREIGN / "accumulator" / "identification", tmp_path / "subset")
    assert len(list(src.glob("*.csv"))) == 20
    folder = inject(src, tmp_path / "ident", NAMED_FORCES["inertia"].force)
    cases = load_cases([folder])
    d = diagnose(cases, seed=0)
    named = {e["name"]: e for e in d.effects}
    assert set(named) == {"accumulator", "inertia"}, [r["reasons"] for r in d.rejected]
    assert named["inertia"]["parameters"]["mass_kg"] == pytest.approx(MASS_KG, rel=0.15)
    assert named["accumulator"]["parameters"]["stiffness_N_mm"] * 1e3 == pytest.approx(
        k_true, rel=0.15)
    assert "pair" in named["inertia"]["evidence"]
    assert d.final["force_error"] < 0.6 * d.baseline["force_error"]
