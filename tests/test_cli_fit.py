"""``rig fit`` end to end, as a user runs it (a subprocess, real files)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from rig.analysis.models import Motion, nvep
from rig.analysis.pipeline import analyse_recording
from rig.recording import read_recording, write_recording


def rig(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rig", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def make_test(folder: Path, current: float, freq: float, run: int, seed: int) -> Path:
    fs, X = 1000.0, 0.0254
    t = np.arange(0, 4 / freq, 1 / fs)
    w = 2 * math.pi * freq
    m = Motion(t, X * np.sin(w * t), X * w * np.cos(w * t), -X * w * w * np.sin(w * t))
    p = {"Kve": 2e4, "Cve": 3e3, "Cvi": 1000 + 1500 * current, "Fc": 80 + 1200 * current,
         "vy": 0.03, "eps_y": 0.005, "eps_c": 0.004}
    F = nvep(m, p) + np.random.default_rng(seed).normal(0, 5, len(t))
    return write_recording(folder / f"I{current:.1f}_f{freq:.2f}.csv", t,
                           {"x_mm": m.x * 1e3, "F_N": F},
                           {"frequency_Hz": freq, "current_A": current, "amplitude_mm": 25.4,
                            "run_index": run})


def test_fit_folder_writes_json_with_the_documented_keys(tmp_path: Path) -> None:
    ident = tmp_path / "ident"
    ident.mkdir()
    run = 0
    for i, cur in enumerate((0.0, 0.5, 1.0)):
        for j, f in enumerate((1.0, 2.0, 3.0)):
            make_test(ident, cur, f, run, 10 * i + j)
            run += 1
    val = tmp_path / "val"
    val.mkdir()
    make_test(val, 0.25, 1.5, 0, 99)
    out = tmp_path / "fit.json"
    r = rig("fit", str(ident), "--models", "bingham,hysteretic_biviscous,nvep", "--json",
            str(out), "--validate", str(val), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert len(doc["tests"]) == 9
    t0 = doc["tests"][0]
    for k in ("source", "frequency_Hz", "current_A", "amplitude_m", "cycles", "energy_J",
              "Ceq_Ns_m", "Kstorage_N_m", "Kloss_N_m", "models"):
        assert k in t0
    nv = t0["models"]["nvep"]
    assert set(nv["params"]) == {"Kve", "Cve", "Cvi", "Fc", "vy", "eps_y", "eps_c"}
    assert nv["converged"] is True and nv["force_error"] < 0.01
    assert abs(t0["frequency_Hz"] - 1.0) < 1e-3 and abs(t0["amplitude_m"] - 0.0254) < 1e-4
    pred = doc["validation"]["nvep"]["tests"][0]
    assert pred["force_error"] < 0.05  # interpolated between the identified conditions
    assert "force error" in r.stdout and "NVEP" in r.stdout


def test_user_mistakes_give_one_line_and_no_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_mm,F_kg\n0,1,2\n")
    r = rig("fit", str(bad), cwd=tmp_path)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert str(bad) in r.stderr and "unknown unit 'kg'" in r.stderr
    r = rig("fit", str(tmp_path / "nope.csv"), cwd=tmp_path)
    assert r.returncode == 2 and "no such file" in r.stderr
    good = make_test(tmp_path, 0.5, 2.0, 0, 1)
    r = rig("fit", str(good), "--models", "nvep,magic", cwd=tmp_path)
    assert r.returncode == 2 and "unknown model 'magic'" in r.stderr


def test_existing_output_is_not_overwritten(tmp_path: Path) -> None:
    good = make_test(tmp_path, 0.5, 2.0, 0, 1)
    out = tmp_path / "fit.json"
    out.write_text("precious")
    r = rig("fit", str(good), "--models", "bingham", "--json", str(out), cwd=tmp_path)
    assert r.returncode == 2 and "already exists" in r.stderr
    assert out.read_text() == "precious"


def make_record(path: Path, seed: int, still: bool = False) -> Path:
    """A seeded random-motion record of a Bingham damper (not periodic)."""
    from scipy.signal import butter, sosfiltfilt

    fs = 1000.0
    rng = np.random.default_rng(seed)
    t = np.arange(4000) / fs
    x = sosfiltfilt(butter(4, 5.0, fs=fs, output="sos"), rng.normal(size=len(t)))
    x *= 0.0 if still else 0.004 / np.std(x)
    v = np.gradient(x, t)
    F = 3000.0 * v + 150.0 * np.sign(v) + rng.normal(0, 2.0, len(t))
    return write_recording(path, t, {"x_mm": x * 1e3, "v_mm_s": v * 1e3, "F_N": F},
                           {"current_A": 0.5})


def test_fit_identifies_a_non_periodic_record_in_the_time_domain(tmp_path: Path) -> None:
    rec = make_record(tmp_path / "random.csv", 5)
    out = tmp_path / "fit.json"
    r = rig("fit", str(rec), "--models", "bingham,nvep", "--json", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["tests"] == [] and len(doc["records"]) == 1
    e = doc["records"][0]
    assert e["input"] == "nominal current" and e["current_A"] == 0.5
    b = e["models"]["bingham"]
    assert b["converged"] and b["force_error"] < 0.02 and b["correlation"] > 0.999
    assert abs(b["params"]["Cpo"] - 3000.0) < 60.0 and abs(b["params"]["Fy"] - 150.0) < 15.0
    assert b["stderr"] is not None and "left out" in r.stdout
    # --quiet --summary on records alone: their table, not nothing (it printed nothing before)
    r = rig("fit", str(rec), "--models", "bingham", "--quiet", "--summary", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    row = next(line for line in r.stdout.splitlines() if "random.csv" in line)
    err_pct = 100 * b["force_error"]
    assert f"{err_pct:.1f}%" in row, (row, err_pct)
    # predicted from its own fit file
    r = rig("predict", str(out), str(make_record(tmp_path / "other.csv", 6)), "--json",
            str(tmp_path / "pred.json"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    pred = json.loads((tmp_path / "pred.json").read_text())["predictions"]
    assert {p["model"] for p in pred} == {"bingham", "nvep"}
    assert all(p["correlation"] > 0.99 and "record random.csv" == p["origin"] for p in pred)


def test_record_mistakes_give_one_line(tmp_path: Path) -> None:
    still = make_record(tmp_path / "still.csv", 7, still=True)
    r = rig("fit", str(still), cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert str(still) in r.stderr and "no motion" in r.stderr
    bad = tmp_path / "model.json"
    bad.write_text("{\"tests\": []}")
    r = rig("predict", str(bad), str(make_record(tmp_path / "r.csv", 8)), cwd=tmp_path)
    assert r.returncode == 2 and "model.json" in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1


def test_progress_with_eta_on_a_terminal_and_every_cycle_of_a_phase_zero_record(
        tmp_path: Path) -> None:
    import os
    import pty

    ident = tmp_path / "ident"
    ident.mkdir()
    for k, (cur, f) in enumerate([(0.0, 1.0), (0.5, 2.0), (1.0, 3.0)]):
        make_test(ident, cur, f, k + 1, seed=k)
    import threading

    master, slave = pty.openpty()
    chunks: list[bytes] = []

    def drain() -> None:  # the terminal must be read while the bar draws, or it blocks
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        env = {**os.environ, "COLUMNS": "120", "TERM": "xterm"}
        js = tmp_path / "fit.json"
        proc = subprocess.run(
            [sys.executable, "-m", "rig", "fit", str(ident), "--models", "bingham",
             "--json", str(js)], stderr=slave, stdout=subprocess.PIPE, text=True, timeout=280,
            env=env, cwd=tmp_path)
    finally:
        os.close(slave)
        reader.join(10.0)
        os.close(master)
    assert proc.returncode == 0
    screen = b"".join(chunks).decode("utf-8", "replace")
    assert "rig fit" in screen and "ETA" in screen and "/3" in screen
    # the records start and end at phase zero: all 4 recorded cycles are analysed
    assert [t["cycles"] for t in json.loads(js.read_text())["tests"]] == [4, 4, 4]


def test_summary_prints_the_error_table_and_the_force_velocity_curve(tmp_path: Path) -> None:
    # the results come back from the fitting processes without their arrays: the peak force
    # must travel with them (the F-v table crashed on the empty force array before)
    folder = tmp_path / "tests"
    folder.mkdir()
    files = [make_test(folder, cur, f, k, 40 + k)
             for k, (cur, f) in enumerate(((0.0, 1.0), (1.0, 1.0), (1.0, 2.0)))]
    for workers in ("1", "2"):
        r = rig("fit", str(folder), "--models", "nvep", "--quiet", "--summary", "--workers",
                workers, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert "Traceback" not in r.stderr
        assert "| field (I > 0), force error | 2 |" in r.stdout
        rows = {line.split("|")[1].strip(): line.split("|")[2] for line in r.stdout.splitlines()
                if line.startswith("| 0 |") or line.startswith("| 1 |")}
        # each cell: peak velocity 2 pi f X, then half the peak-to-peak force of the file
        for f, cur in zip(files, (0.0, 1.0, 1.0), strict=True):
            rec = read_recording(f)
            steady = analyse_recording(rec, ()).F  # the force over the steady cycles
            half = 0.5 * float(steady.max() - steady.min())
            assert abs(half / (0.5 * float(np.ptp(rec.F))) - 1) < 0.03
            assert f": {half:.0f}" in rows[f"{cur:g}"], (rows, half)
        assert "0.16 : " in rows["0"] and "0.319 : " in rows["1"]


def test_records_beside_sine_tests_are_predicted_from_the_sine_map(tmp_path: Path) -> None:
    # a folder of sine tests with a chirp-like record among them: the validation record is
    # predicted from the sine tests' parameter map (it was predicted from the other record)
    ident = tmp_path / "ident"
    ident.mkdir()
    for k, (cur, f) in enumerate(((0.0, 1.0), (0.0, 2.0), (1.0, 1.0), (1.0, 2.0))):
        make_test(ident, cur, f, k, 60 + k)
    make_record(ident / "random.csv", 8)
    other = make_record(tmp_path / "other.csv", 9)
    out = tmp_path / "fit.json"
    r = rig("fit", str(ident), "--models", "nvep", "--validate", str(other), "--json", str(out),
            "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert len(doc["tests"]) == 4 and len(doc["records"]) == 1
    preds = doc["validation_records"]["predictions"]
    assert [p["model"] for p in preds] == ["nvep"]
    assert preds[0]["origin"].startswith("sine map at 0.5 A"), preds[0]["origin"]
