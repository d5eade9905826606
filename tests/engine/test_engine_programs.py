"""Displacement programs on the simulated rig, through the real drivers, into a campaign log.

One campaign runs once (module fixture) on the physics plant at ``max`` speed: a triangle at
0 and 1 A (the force-velocity test) and a seeded random program at 0.5 A. The drive plays each
program from its waveform table (FC16 upload); the log keeps every sample. Then:

* the force-velocity curve read off the triangle's constant-velocity strokes (the force at
  mid-stroke of each direction, half their difference) against the plant's own: its NVEP
  parameters at that current from its parameter laws, evaluated at x = 0 and the stroke's
  velocity (``sim.physics``), within 2 %;
* ``rig fit LOG --models nvep`` identifies the random record offline in the time domain and
  recovers the plant's true NVEP parameters within 5 %.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from engine_helpers import SimRun, rig_config, run_on_sim
from scipy.signal import savgol_filter

from rig.analysis.models import Motion, nvep
from rig.analysis.timedomain import constant_velocity_forces
from rig.cli import main as rig_main
from rig.inputs import iter_sources, read_source
from sequences.campaign import Campaign, bare_program
from sequences.programs import render

pytestmark = pytest.mark.timeout(900)

VELOCITIES = [0.02, 0.05, 0.1, 0.2]
NVEP_KEYS = ("Kve", "Cve", "Cvi", "Fc", "vy", "eps_y", "eps_c")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> SimRun:
    camp = Campaign.model_validate({
        "name": "programs",
        "programs": [
            {"kind": "triangle", "velocities_m_s": VELOCITIES, "stroke_mm": 8.0, "strokes": 2,
             "currents_A": [0.0, 1.0]},
            {"kind": "random", "rms_mm": 3.0, "band_hz": 4.0, "duration_s": 4.0, "seed": 11,
             "currents_A": [0.0, 0.5]},
        ],
    })
    r = run_on_sim(tmp_path_factory.mktemp("programs"), camp)
    assert r.error is None, r.error
    return r


def test_every_program_test_completes_with_its_table_uploaded_and_the_rig_left_safe(
    run: SimRun,
) -> None:
    assert run.summary is not None
    assert run.summary.completed == ["triangle1_I0.00A", "triangle1_I1.00A", "random1_I0.00A",
                                     "random1_I0.50A"]
    assert run.state.safe and not run.state.errors
    programs = run.recorder.events("program")
    assert [e.data["mode"] for e in programs] == ["table"] * 4
    assert not run.recorder.kinds("cycle")   # a program is not cut into cycles


def _log_tests(run: SimRun) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    out = {}
    for src in iter_sources([run.log_path]):
        rec = read_source(src)
        out[rec.source.split(":")[-1]] = (rec.t, rec.x, rec.F)
    return out


def test_the_triangle_force_velocity_curve_is_the_plants_within_2_percent(
    run: SimRun,
) -> None:
    tests = _log_tests(run)
    plant = run.plant
    f_ref = plant.config.damper.frequency_ref_Hz
    for test_id, current in (("triangle1_I0.00A", 0.0), ("triangle1_I1.00A", 1.0)):
        t, x, F = tests[test_id]
        fs = 1.0 / float(np.median(np.diff(t)))
        v = savgol_filter(x, 51, 3, deriv=1, delta=1.0 / fs)
        curve = constant_velocity_forces(v, F, VELOCITIES, x=x)
        p = plant.damper_params(current, f_ref)
        for point in curve:
            vel = point["velocity_m_s"]
            truth = float(nvep(Motion(np.zeros(1), np.zeros(1), np.array([vel]), np.zeros(1)),
                               p)[0])
            assert point["force_N"] == pytest.approx(truth, rel=0.02), (test_id, vel)


def test_rig_fit_identifies_the_random_records_with_the_plants_nvep_parameters(
    run: SimRun, tmp_path: Path,
) -> None:
    """At 0 A every NVEP parameter within 5 %. At 0.5 A every one but the pre-yield damping
    Cve within 5 %: Cve is weakly determined there (its force below the yield velocity,
    Cve v < 2300 N s/m x 0.027 m/s = 60 N, sits beside a yield force of 970 N whose tanh
    step is read through a differentiated, noisy x), so it is held to 20 % only."""
    out = tmp_path / "fit.json"
    assert rig_main(["fit", f"{run.log_path}", "--models", "nvep", "--json", str(out),
                     "--workers", "1", "--quiet"]) == 0
    doc = json.loads(out.read_text())
    f_ref = run.plant.config.damper.frequency_ref_Hz
    for cur in (0.0, 0.5):
        (entry,) = [e for e in doc["records"] if e["source"].endswith(f"random1_I{cur:.2f}A")]
        fit = entry["models"]["nvep"]
        assert fit["converged"] and fit["force_error"] < 0.04
        truth = run.plant.damper_params(cur, f_ref)
        for key in NVEP_KEYS:
            tol = 0.20 if (cur, key) == (0.5, "Cve") else 0.05
            assert fit["params"][key] == pytest.approx(truth[key], rel=tol), (cur, key)


def test_a_drive_that_streams_setpoints_plays_the_program_at_the_configured_rate(
    tmp_path: Path,
) -> None:
    """``[actuator.program] kind = "stream"``: one setpoint per 1 / rate_hz of DAQ time.

    A held setpoint carries no velocity feed-forward, so the drive's position loop (20 Hz)
    falls short at the 2 ms reversals by about v / (2 pi 20 Hz) plus a setpoint period:
    the peaks are held to 10 % (about 6 % short on this plant)."""
    base = rig_config()
    assert base.actuator.program is not None
    prog = base.actuator.program.model_copy(update={"kind": "stream", "rate_hz": 200.0})
    cfg = base.model_copy(update={"actuator": base.actuator.model_copy(
        update={"program": prog})})
    camp = Campaign.model_validate({"name": "stream", "programs": [
        {"kind": "triangle", "velocities_m_s": [0.02], "stroke_mm": 5.0, "strokes": 2,
         "currents_A": [0.5]}]})
    r = run_on_sim(tmp_path, camp, config=cfg)
    assert r.error is None and r.summary is not None
    assert r.summary.completed == ["triangle1_I0.50A"] and r.state.safe
    (event,) = r.recorder.events("program")
    assert event.data["mode"] == "stream"
    n = int(event.data["points"])
    _t, x = render(bare_program(camp.programs[0]), 200.0)
    assert n == len(x)
    blocks = r.recorder.kinds("block")
    xs = np.concatenate([b.x_m for b in blocks])
    assert float(xs.max()) == pytest.approx(float(x.max()), rel=0.10)
    assert float(xs.min()) == pytest.approx(float(x.min()), rel=0.10)
    assert r.state.actuator_requests > n   # a setpoint write per point, beside the rest
