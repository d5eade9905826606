"""rig diagnose on the physics real dampers show: asymmetry, end stops, friction along the stroke,
a force over the travel since each reversal.

Each effect is hidden at the simulated rig's default magnitude in the small campaign of
``dg_scenarios`` (3 currents x 3 frequencies, 3 recorded cycles, 1 kHz, seeded noise) with a
validation campaign on another seed; the diagnosis never reads the answer key. Seeds 71-75 were
not used while the candidates were developed (that used seeds 1 and 2). Asserted: the effect
is named alone, its parameter within ``dg_scenarios.TOLERANCE`` (found / true: yield asymmetry
+-15 %, friction slope along the stroke +-20 %, end-stop stiffness +-15 %: 0.92-1.004x on seeds
501-503 at both magnitudes since the Nelder-Mead search along the valley of contact point,
onset and stiffness, 0.22-0.67x before it; the reversal profile's RMS force +-20 %: 0.945x since
the joint Gauss-Newton steps with the per-test NVEP, 0.42x before), the force error and the
validation force error fall. Effect-free campaigns naming nothing (with these candidates
in the library) is ``test_diagnose_concealed.test_effect_free_campaigns_name_nothing``.
``--write-sim`` carries the three effects: the tables it writes load back to the same model
parameters.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from dg_scenarios import STROKE_MAGNITUDES, TOLERANCE, Scenario, record, single, truth

from rig.diagnose.cases import load_cases
from rig.diagnose.run import diagnose
from rig.diagnose.simconfig import effects_from_sim, format_toml, sim_tables, write_sim_config
from sim.config import load_sim_config

pytestmark = pytest.mark.timeout(600)

SEEDS = {"asymmetry": 71, "end_stop": 73, "stroke_friction": 75, "reversal_travel": 77}


def run(sc: Scenario, tmp: Path) -> dict[str, Any]:
    ident = record(sc, tmp / "ident")
    val = record(sc, tmp / "val", validation=True)
    return diagnose(load_cases([ident]), load_cases([val])).to_json()


@pytest.mark.parametrize("effect", list(STROKE_MAGNITUDES))
def test_stroke_effect_is_named_recovered_and_validated(tmp_path: Path, effect: str) -> None:
    sc = single(effect, "realistic", SEEDS[effect])
    rep = run(sc, tmp_path)
    names = [e["name"] for e in rep["effects"]]
    assert names == [effect], (names, rep["rejected"])
    key, lo, hi = TOLERANCE[effect]
    found = rep["effects"][0]["parameters"][key]
    true = truth(sc)[effect][key]
    assert lo <= found / true <= hi, (key, found, true)
    if effect == "reversal_travel":  # the deficit of the default profile, read out in words
        assert "smaller than the NVEP's" in rep["effects"][0]["description"]
    assert rep["final"]["force_error"] < rep["baseline"]["force_error"]
    assert rep["final"]["validation_force_error"] < rep["baseline"]["validation_force_error"]


def test_write_sim_carries_the_stroke_effects(tmp_path: Path) -> None:
    effects = {
        "asymmetry": {"ay": 0.0, "ac": 0.0, "a": 0.12},
        "end_stop": {"kc": 1.2e5, "kr": 0.0, "xc": 0.021, "xr": 1.0, "w": 8e-4},
        "stroke_friction": {"F0": 18.0, "F1": 700.0, "F2": 2.5e4, "vs": 1e-3},
    }
    tables = sim_tables(effects, {}, [], "K", 3, None)
    out = tmp_path / "sim.toml"
    write_sim_config(out, format_toml(tables))
    back = effects_from_sim(load_sim_config(out))
    assert back["asymmetry"] == pytest.approx({"ay": 0.12, "ac": 0.12, "a": 0.0})
    assert back["end_stop"]["kc"] == pytest.approx(1.2e5)
    assert back["end_stop"]["kr"] == 0.0
    assert back["end_stop"]["xc"] == pytest.approx(0.021)
    assert back["end_stop"]["w"] == pytest.approx(8e-4)
    assert back["stroke_friction"] == pytest.approx(effects["stroke_friction"])


def test_write_sim_carries_the_reversal_travel_profile(tmp_path: Path) -> None:
    from rig.analysis.reversal import keys

    coef = {k: (-120.0 if k.endswith(" I") else 15.0) * (1 + j) for j, k in enumerate(keys(True))}
    tables = sim_tables({"reversal_travel": coef}, {}, [], "K", 3, None)
    out = tmp_path / "sim.toml"
    write_sim_config(out, format_toml(tables))
    cfg = load_sim_config(out)
    assert cfg.plant.reversal_travel.enabled
    assert cfg.plant.reversal_travel.travel_mm[-1] == pytest.approx(0.8)
    assert effects_from_sim(cfg)["reversal_travel"] == pytest.approx(coef)
