"""``rig sim record``: campaign tests written straight from the plant as recording CSVs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rig.analysis.models import Motion, nvep
from rig.cli import main
from rig.recording import read_recording, read_recordings
from sim.physics.plant import PhysicsPlant

CAMPAIGN = """
name = "small"
amplitude_mm = 25.4
currents_A = [0.0, 1.0]
frequencies_Hz = [1.5, 2.5]
settle_cycles = 1
record_cycles = 2
cooling_pause_s = 1.0

[[current_steps]]
from_A = 0.0
to_A = 1.0
frequency_Hz = 2.0
duration_s = 0.5
"""


@pytest.fixture
def campaign(tmp_path: Path) -> Path:
    p = tmp_path / "small.toml"
    p.write_text(CAMPAIGN, encoding="utf-8")
    return p


def fourier_motion(t: np.ndarray, x: np.ndarray, f: float, harmonics: int = 7) -> Motion:
    """Velocity and acceleration from a periodic Fourier series of x (paper section III)."""
    w = 2 * math.pi * f
    k = np.arange(1, harmonics + 1)
    C, S = np.cos(np.outer(t, k * w)), np.sin(np.outer(t, k * w))
    coef, *_ = np.linalg.lstsq(np.column_stack([np.ones_like(t), C, S]), x, rcond=None)
    a_k, b_k = coef[1:harmonics + 1], coef[harmonics + 1:]
    xs = coef[0] + C @ a_k + S @ b_k
    v = (-S * k * w) @ a_k + (C * k * w) @ b_k
    acc = (-C * (k * w) ** 2) @ a_k + (-S * (k * w) ** 2) @ b_k
    return Motion(t, xs, v, acc)


def record(campaign: Path, out: Path, *extra: str) -> int:
    return main(["sim", "record", str(campaign), "--out", str(out), *extra])


def test_records_every_test_with_its_answer(
    campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rec"
    assert record(campaign, out, "--seed", "3") == 0
    assert "wrote 5 recordings" in capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert names == ["001_I0.00A_f1.50Hz.csv", "002_I0.00A_f2.50Hz.csv", "003_I1.00A_f1.50Hz.csv",
                     "004_I1.00A_f2.50Hz.csv", "005_step_I0.00A-1.00A_f2.00Hz.csv", "index.csv"]
    recs = read_recordings([out])  # index.csv is passed over
    assert [r.metadata["run_index"] for r in recs] == [1, 2, 3, 4, 5]
    pd = pytest.importorskip("pandas")
    df = pd.read_csv(out / "001_I0.00A_f1.50Hz.csv", comment="#")  # docs/recording-format.md
    assert list(df.columns) == ["t_s", "x_mm", "F_N", "I_A", "T_C"]
    assert np.allclose(df["t_s"], recs[0].t, rtol=5e-9, atol=0)
    assert np.allclose(df["x_mm"] * 1e-3, recs[0].x, rtol=5e-9, atol=0)
    assert np.array_equal(df["F_N"], recs[0].F)
    plant = PhysicsPlant()
    for rec in recs[:4]:
        md = rec.metadata
        f, cur = md["frequency_Hz"], md["current_A"]
        assert md["test_id"] == f"I{cur:.2f}A_f{f:.2f}Hz"
        assert (md["seed"], md["effects"], md["model"], md["amplitude_mm"]) == (3, "none", "nvep",
                                                                                25.4)
        assert md["temperature_C"] == pytest.approx(25.0, abs=0.01)
        # only the recorded cycles: t from 0 at 2 kHz, two whole cycles, starting at phase 0
        assert len(rec.t) == round(2 * 2000 / f)
        assert rec.t[0] == 0.0
        assert np.allclose(np.diff(rec.t), 1 / 2000, atol=1e-9)
        assert abs(rec.x[0]) < 3e-4 and rec.x[20] > rec.x[0]
        assert np.ptp(rec.x) == pytest.approx(0.0508, rel=0.01)
        assert rec.I is not None and np.mean(rec.I) == pytest.approx(cur, abs=0.005)
        # the answer key: the plant's parameter laws at this current and frequency
        true = {k: md[f"true_nvep_{k}"] for k in ("Kve", "Cve", "Cvi", "Fc", "vy", "eps_y",
                                                   "eps_c")}
        for k, v in plant.damper_params(cur, f).items():
            assert true[k] == pytest.approx(v, rel=1e-9), k
        # and the recorded force is that model on the recorded motion (up to sensor noise)
        F_hat = nvep(fourier_motion(rec.t, rec.x, f), true)
        rms = math.sqrt(np.mean((rec.F - F_hat) ** 2))
        assert rms < 0.01 * np.max(np.abs(rec.F))
    step = recs[4]
    assert step.metadata["kind"] == "current_step" and step.metadata["step_from_A"] == 0.0
    assert step.I is not None
    assert abs(step.I[0]) < 0.01 and step.I[-1] == pytest.approx(1.0, abs=0.01)
    k63 = int(np.argmax(step.I > 1 - math.exp(-1)))
    assert step.t[k63] == pytest.approx(0.020, abs=0.002)  # coil L/R = 20 ms
    index = (out / "index.csv").read_text(encoding="utf-8").splitlines()
    assert index[0] == "run_index,test_id,kind,current_A,frequency_Hz,file"
    assert index[5] == "5,step_I0.00A-1.00A_f2.00Hz,current_step,1.0,2.0," \
                       "005_step_I0.00A-1.00A_f2.00Hz.csv"


def test_never_overwrites_silently(
    campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rec"
    assert record(campaign, out) == 0
    before = (out / "001_I0.00A_f1.50Hz.csv").read_bytes()
    capsys.readouterr()
    assert record(campaign, out, "--seed", "9") == 2
    err = capsys.readouterr().err
    assert "001_I0.00A_f1.50Hz.csv: already exists" in err and "--overwrite" in err
    assert (out / "001_I0.00A_f1.50Hz.csv").read_bytes() == before
    assert record(campaign, out, "--seed", "9", "--overwrite") == 0
    nine = (out / "001_I0.00A_f1.50Hz.csv").read_bytes()
    assert nine != before
    # --force, as the other commands spell it, is the same option
    assert record(campaign, out, "--force") == 0
    assert (out / "001_I0.00A_f1.50Hz.csv").read_bytes() == before != nine


def test_deterministic_for_a_seed(campaign: Path, tmp_path: Path) -> None:
    for name, seed in (("a", "4"), ("b", "4"), ("c", "5")):
        assert record(campaign, tmp_path / name, "--seed", seed, "--effects", "all") == 0
    f = "004_I1.00A_f2.50Hz.csv"
    assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    assert (tmp_path / "a" / f).read_bytes() != (tmp_path / "c" / f).read_bytes()


def test_effects_and_their_answer_key(campaign: Path, tmp_path: Path) -> None:
    out = tmp_path / "rec"
    assert record(campaign, out, "--effects", "friction,thermal_drift") == 0
    rec = read_recording(out / "004_I1.00A_f2.50Hz.csv")
    md = rec.metadata
    assert md["effects"] == "friction,thermal_drift"
    assert md["true_friction_force_N"] == 30.0
    assert md["true_thermal_drift_heat_capacity_J_K"] == 600.0
    assert "true_inertia_mass_kg" not in md
    # heat carried over from the tests before: hotter than ambient, fluid thinner
    assert md["true_temperature_C"] > 25.5
    assert md["temperature_C"] == pytest.approx(md["true_temperature_C"], abs=0.05)
    assert md["true_nvep_Cvi"] < PhysicsPlant().damper_params(1.0, 2.5)["Cvi"]


def test_hidden_temperature_channel(campaign: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "sim.toml"
    cfg.write_text("seed = 1\n[plant.thermal_drift]\nenabled = true\n"
                   "record_temperature = false\n", encoding="utf-8")
    out = tmp_path / "rec"
    assert record(campaign, out, "--config", str(cfg)) == 0
    rec = read_recording(out / "004_I1.00A_f2.50Hz.csv")
    assert rec.T is None and "T_C" not in rec.columns
    assert rec.meta_float("temperature_C") is None  # written as nan
    assert rec.metadata["true_temperature_C"] > 25.5
    assert rec.metadata["seed"] == 1


def test_include_settle_writes_ramp_and_settle_cycles(campaign: Path, tmp_path: Path) -> None:
    out = tmp_path / "rec"
    assert record(campaign, out, "--include-settle", "--rate", "1000") == 0
    rec = read_recording(out / "002_I0.00A_f2.50Hz.csv")
    start = rec.metadata["record_start_s"]
    assert start == pytest.approx((1 + 1) / 2.5)  # one ramp cycle and one settle cycle
    assert rec.t[0] == pytest.approx(0.001, abs=1e-3)
    assert np.sum(rec.t >= start - 1e-9) == round(2 * 1000 / 2.5)
    # the ramp: the first cycle's peak is well below the recorded amplitude
    first = rec.x[rec.t < 0.4]
    assert np.max(first) < 0.6 * np.max(rec.x[rec.t >= start])


@pytest.mark.parametrize(
    ("args", "config", "needle"),
    [
        (["--effects", "friction,frobnicate"], None,
         "--effects: unknown effect(s) frobnicate (expected 'all', 'none' or some of"),
        ([], "[plant.friction]\nforce = 3\n",
         "sim.toml: field 'plant.friction.force': unknown field"),
        ([], "[plant.damper]\nmodel = \"spring\"\n",
         "sim.toml: field 'plant.damper.model': Input should be 'nvep', 'hysteretic_biviscous' "
         "or 'bouc_wen'"),
        ([], "[plant.backlash]\ngap_mm = -0.1\n",
         "sim.toml: field 'plant.backlash.gap_mm': Input should be greater than 0"),
        (["--rate", "-5"], None, "--rate: expected a sample rate"),
    ],
)
def test_bad_input_is_one_line_naming_the_field(
    campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    args: list[str], config: str | None, needle: str,
) -> None:
    if config is not None:
        (tmp_path / "sim.toml").write_text(config, encoding="utf-8")
        args = [*args, "--config", str(tmp_path / "sim.toml")]
    assert record(campaign, tmp_path / "rec", *args) == 2
    err = capsys.readouterr().err
    assert err.startswith("rig: error: ") and err.count("\n") == 1
    assert needle in err
    assert not (tmp_path / "rec").exists()


def test_bad_campaign_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(CAMPAIGN.replace("currents_A", "current_A"), encoding="utf-8")
    assert record(bad, tmp_path / "rec") == 2
    assert "bad.toml: field 'current_A': unknown field" in capsys.readouterr().err
