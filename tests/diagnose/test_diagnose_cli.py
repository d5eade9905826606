"""``rig diagnose`` on the command line: JSON schema, report, --write-sim, --against, errors.

The --write-sim check closes the loop the issue asks for: the written sim config, recorded with
``rig sim record``'s own code on the same campaign and seed (so the sensor noise is the same
draw), reproduces the recordings several times better than the simulated rig's defaults.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from dg_scenarios import MAGNITUDES, Scenario, campaign, record

from rig.cli import main
from rig.recording import read_recordings
from sim.config import SimConfig, load_sim_config
from sim.record import record_campaign

pytestmark = pytest.mark.timeout(600)

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def accumulator_data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, Path, Path]:
    tmp = tmp_path_factory.mktemp("acc")
    sc = Scenario({"accumulator": dict(MAGNITUDES["accumulator"]["realistic"])}, 61)
    return sc, record(sc, tmp / "ident"), record(sc, tmp / "val", validation=True)


def test_json_report_and_write_sim(
    accumulator_data: tuple[Scenario, Path, Path], tmp_path: Path
) -> None:
    sc, ident, val = accumulator_data
    out, rep, simf = tmp_path / "d.json", tmp_path / "report", tmp_path / "fitted.toml"
    rc = main(["diagnose", str(ident), "--validate", str(val), "--json", str(out),
               "--report", str(rep), "--write-sim", str(simf), "--quiet"])
    assert rc == 0
    doc = json.loads(out.read_text())
    b, f = doc["baseline"], doc["final"]
    assert b["model"] == "nvep per test"
    assert set(b) >= {"model", "force_error", "validation_force_error"}
    assert [e["name"] for e in doc["effects"]] == ["accumulator"]
    e = doc["effects"][0]
    assert set(e) >= {"name", "parameters", "where", "evidence", "force_error",
                      "validation_force_error"}
    assert e["evidence"]["delta_bic"] < -10
    assert e["evidence"]["bootstrap"]["stable"] is True
    # the gas spring acts in phase with the displacement, over the whole stroke
    assert e["where"]["harmonic"]["fundamental_x"] > 0.5
    assert f["force_error"] < 0.5 * b["force_error"]
    assert f["validation_force_error"] < 0.5 * b["validation_force_error"]
    assert {n["effect"] for n in doc["not_identifiable"]} >= {"field_lag", "remanence"}
    assert len(doc["tests"]) == 9
    assert all(t["force_error_after"] < t["force_error_before"] for t in doc["tests"])
    md = (rep / "summary.md").read_text()
    assert "accumulator" in md and "Not identifiable" in md
    for name in ("residual_phase.png", "residual_harmonics.png", "loops.png"):
        assert (rep / name).read_bytes()[:8] == PNG
    # the written sim config reproduces the recordings better than the defaults
    fitted = load_sim_config(simf)
    assert fitted.plant.accumulator.enabled
    assert fitted.plant.accumulator.pressure_bar == pytest.approx(20.0, rel=0.15)
    assert fitted.seed == sc.seed
    orig = {Path(r.source).name: r.F for r in read_recordings([ident])}

    def rms_to_orig(cfg: SimConfig, where: Path) -> float:
        record_campaign(campaign(sc), cfg, where)
        recs = read_recordings([where])
        return float(np.mean([np.sqrt(np.mean((r.F - orig[Path(r.source).name]) ** 2))
                              for r in recs]))

    default = SimConfig(seed=sc.seed, record={"sample_rate_Hz": sc.rate_hz})
    err_fitted = rms_to_orig(fitted, tmp_path / "re_fitted")
    err_default = rms_to_orig(default, tmp_path / "re_default")
    assert err_fitted < 0.25 * err_default, (err_fitted, err_default)


def test_against_a_simulation_without_the_effect(
    accumulator_data: tuple[Scenario, Path, Path], tmp_path: Path
) -> None:
    _sc, ident, _val = accumulator_data
    simf = tmp_path / "sim.toml"
    simf.write_text("seed = 1\n")
    out = tmp_path / "d.json"
    assert main(["diagnose", str(ident), "--against", str(simf), "--json", str(out),
                 "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["baseline"]["model"].startswith("simulation")
    # the simulation lacks the gas spring: its own force misses by more than a refit does
    assert doc["baseline"]["simulation_force_error"] > doc["baseline"]["refit_force_error"]
    assert [e["name"] for e in doc["effects"]] == ["accumulator"]
    assert doc["final"]["force_error"] < 0.5 * doc["baseline"]["simulation_force_error"]


def test_bad_inputs_are_one_line_errors(
    accumulator_data: tuple[Scenario, Path, Path], tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _sc, ident, _val = accumulator_data
    assert main(["diagnose", str(tmp_path / "nowhere"), "--quiet"]) == 2
    assert "nowhere" in capsys.readouterr().err
    existing = tmp_path / "exists.json"
    existing.write_text("{}")
    assert main(["diagnose", str(ident), "--json", str(existing), "--quiet"]) == 2
    assert "already exists" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant.friction]\nforce_N = 'a lot'\n")
    assert main(["diagnose", str(ident), "--against", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "force_N" in err
