"""rig export: a campaign log to recording CSVs, MATLAB .mat and HDF5, read back and compared."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.io import loadmat

from rig.cli import main
from rig.core.errors import InputError
from rig.core.records import CycleRecord, SampleBlock
from rig.export import CSV_RTOL, export_log, read_hdf5_recordings
from rig.log import TestSetpoint, open_log
from rig.recording import read_recording, read_recordings
from rig.sinks import LogSink

FS = 1000.0
TESTS = [("I0.0_f2.00", 0.0, 2.0), ("I0.4_f2.00", 0.4, 2.0), ("I0.4/f3", 0.4, 3.0)]
X0 = 0.0254


def _write_log(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """Three sinusoidal tests (6 cycles, cycles 1..5 recorded) and one interrupted attempt."""
    rng = np.random.default_rng(7)
    sink = LogSink.create(path, sync=False)
    truth: dict[str, dict[str, np.ndarray]] = {}
    for n, (tid, cur, f) in enumerate(TESTS):
        sink.on_test_start(TestSetpoint(tid, cur, f, X0))
        m = round(6 * FS / f)
        t = 100.0 * n + np.arange(m) / FS
        w = 2 * math.pi * f
        x = X0 * np.sin(w * t)
        v = X0 * w * np.cos(w * t)
        F = 800.0 * v + (200.0 + 1500.0 * cur) * np.tanh(v / 0.02) + rng.normal(0, 5.0, m)
        current = cur + rng.normal(0, 1e-3, m)
        temp = 25.0 + 0.1 * n + rng.normal(0, 0.01, m)
        truth[tid] = {"t": t, "x_m": x, "F_N": F, "I_A": current, "T_C": temp}
        for a in range(0, m, 137):
            b = min(a + 137, m)
            sink.on_block(SampleBlock(t[a:b], x[a:b], F[a:b], current[a:b], temp[a:b]))
        per = round(FS / f)
        for k in range(1, 6):
            s = slice(k * per, (k + 1) * per)
            sink.on_cycle(CycleRecord(tid, k, t[s], x[s], v[s], v[s], F[s], f, cur))
        sink.on_test_end(tid, True)
    sink.on_test_start(TestSetpoint("tripped", 1.0, 1.0, X0))
    t = np.arange(500) / FS
    sink.on_block(SampleBlock(t, t, t))
    sink.on_cycle(CycleRecord("tripped", 0, t[:100], t[:100], t[:100], t[:100], t[:100], 1, 1))
    sink.on_test_end("tripped", False)
    sink.close()
    return truth


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("log") / "campaign.h5"
    return path, _write_log(path)


def _cycle_span(tid: str) -> slice:
    f = dict((t, f) for t, _, f in TESTS)[tid]
    per = round(FS / f)
    return slice(per, 6 * per)


def test_csv_loads_back_with_read_recording(tmp_path: Path, logged: tuple) -> None:
    log, truth = logged
    items = export_log(log, tmp_path / "out", "csv")
    assert [p.name for p in sorted((tmp_path / "out").iterdir())] == [
        "001_I0.0_f2.00.csv", "002_I0.4_f2.00.csv", "003_I0.4_f3.csv", "index.csv"]
    assert [it.n_samples for it in items] == [2500, 2500, 1665]
    for it, (tid, cur, f) in zip(items, TESTS, strict=True):
        rec = read_recording(it.path)
        s = _cycle_span(tid)
        want = truth[tid]
        assert rec.columns == ("t_s", "x_m", "F_N", "I_A", "T_C")
        m = rec.metadata
        assert (m["test_id"], m["run_index"], m["frequency_Hz"], m["current_A"]) == (
            tid, it.run_index, f, cur)
        assert m["amplitude_mm"] == pytest.approx(25.4, abs=1e-12) and m["n_cycles"] == 5
        assert m["temperature_C"] == float(np.mean(want["T_C"][s]))
        for got, name in ((rec.t, "t"), (rec.x, "x_m"), (rec.F, "F_N"), (rec.I, "I_A"),
                          (rec.T, "T_C")):
            exp = want[name][s]
            assert got is not None and got.shape == exp.shape
            rel = np.abs(got - exp) / np.maximum(np.abs(exp), 1e-300)
            assert float(np.max(rel)) <= CSV_RTOL  # 9 significant digits
            assert float(np.max(rel)) > 0 or name == "t"  # it is a text format, not a copy
    recs = read_recordings([tmp_path / "out"])  # the folder: index.csv is passed over
    assert [r.metadata["test_id"] for r in recs] == [t for t, _, _ in TESTS]
    index = (tmp_path / "out" / "index.csv").read_text().splitlines()
    assert index[0].startswith("run_index,test_id,file,frequency_Hz")
    assert index[3].startswith("3,I0.4/f3,003_I0.4_f3.csv,3.0,0.4,25.4")


def test_mat_and_hdf5_are_bit_exact(tmp_path: Path, logged: tuple) -> None:
    log, truth = logged
    items = export_log(log, tmp_path / "mat", "mat", span="all")
    for it, (tid, _, f) in zip(items, TESTS, strict=True):
        d = loadmat(it.path)
        for name, key in (("t", "t_s"), ("x_m", "x_m"), ("F_N", "F_N"), ("I_A", "I_A"),
                          ("T_C", "T_C")):
            assert d[key].shape == (len(truth[tid]["t"]), 1)
            want = truth[tid][name]
            assert np.array_equal(d[key].ravel().view(np.uint64), want.view(np.uint64))
        per = round(FS / f)
        assert d["cycle_start"].ravel().tolist() == [per * k for k in range(1, 6)]
        assert d["cycle_end"].ravel().tolist() == [per * k for k in range(2, 7)]
        assert str(d["test_id"][0]) == tid and float(d["frequency_Hz"][0, 0]) == f
    items = export_log(log, tmp_path / "h5", "hdf5")
    (target,) = {it.path for it in items}
    assert target.name == "campaign.recordings.h5"
    recs = read_hdf5_recordings(target)
    assert [r.metadata["test_id"] for r in recs] == [t for t, _, _ in TESTS]
    for r, (tid, cur, _) in zip(recs, TESTS, strict=True):
        s = _cycle_span(tid)
        for got, name in ((r.t, "t"), (r.x, "x_m"), (r.F, "F_N"), (r.I, "I_A"), (r.T, "T_C")):
            assert got is not None
            assert np.array_equal(got.view(np.uint64), truth[tid][name][s].view(np.uint64))
        assert r.meta_float("current_A") == cur and r.metadata["n_cycles"] == 5


def test_csv_reads_with_pandas_read_csv_comment_hash(tmp_path: Path, logged: tuple) -> None:
    """docs/recording-format.md: ``pandas.read_csv(path, comment="#")`` reads every export."""
    pd = pytest.importorskip("pandas")
    log, truth = logged
    items = export_log(log, tmp_path / "out", "csv")
    for it, (tid, _, _) in zip(items, TESTS, strict=True):
        df = pd.read_csv(it.path, comment="#")
        assert list(df.columns) == ["t_s", "x_m", "F_N", "I_A", "T_C"]
        assert all(str(dt) == "float64" for dt in df.dtypes)
        s = _cycle_span(tid)
        assert len(df) == s.stop - s.start == it.n_samples
        for col, name in (("t_s", "t"), ("x_m", "x_m"), ("F_N", "F_N"), ("I_A", "I_A"),
                          ("T_C", "T_C")):
            want = truth[tid][name][s]
            got = df[col].to_numpy()
            assert float(np.max(np.abs(got - want) / np.maximum(np.abs(want), 1e-300))) \
                <= CSV_RTOL, col
    index = pd.read_csv(tmp_path / "out" / "index.csv", comment="#")
    assert list(index["run_index"]) == [1, 2, 3]
    assert list(index["test_id"]) == [t for t, _, _ in TESTS]
    assert list(index["file"]) == [it.path.name for it in items]


def test_mat_carries_units_and_says_cycle_bounds_are_0_based(tmp_path: Path,
                                                              logged: tuple) -> None:
    log, truth = logged
    items = export_log(log, tmp_path / "mat", "mat")
    d = loadmat(items[0].path, squeeze_me=True, struct_as_record=False)
    units = d["units"]
    want = {"t_s": "s", "x_m": "m", "F_N": "N", "I_A": "A", "T_C": "degC",
            "frequency_Hz": "Hz", "current_A": "A", "amplitude_mm": "mm",
            "temperature_C": "degC"}
    for name, unit in want.items():
        assert getattr(units, name) == unit, name
    # every variable but the text fields has its unit
    assert set(units._fieldnames) == {k for k in d if not k.startswith("__")} - {
        "units", "description"}
    assert "0-based" in units.cycle_start and "exclusive" in units.cycle_end
    assert "cycle_start(k)+1 : cycle_end(k)" in d["description"]
    # and it is so: cycle k (0-based here) is t_s[cycle_start[k]:cycle_end[k]], one period
    f = TESTS[0][2]
    per = round(FS / f)
    t = d["t_s"]
    for a, b in zip(d["cycle_start"], d["cycle_end"], strict=True):
        assert b - a == per
        assert t[b - 1] - t[a] == pytest.approx((per - 1) / FS, abs=1e-9)
    assert t[d["cycle_start"][0]] == truth[TESTS[0][0]]["t"][per]  # 2nd logged cycle, 1st kept


def test_incomplete_attempts_only_on_request(tmp_path: Path, logged: tuple) -> None:
    log, _ = logged
    items = export_log(log, tmp_path / "all", "csv", include_incomplete=True)
    assert [it.test_id for it in items] == [t for t, _, _ in TESTS] + ["tripped"]
    rec = read_recording(items[-1].path)
    assert rec.metadata["status"] == "incomplete" and rec.metadata["attempt"] == 1
    assert len(rec.t) == 100


def test_existing_outputs_are_never_overwritten_silently(tmp_path: Path, logged: tuple) -> None:
    log, _ = logged
    out = tmp_path / "out"
    out.mkdir()
    victim = out / "002_I0.4_f2.00.csv"
    victim.write_text("precious\n")
    with pytest.raises(InputError, match=r"002_I0\.4_f2\.00\.csv: already exists; refusing"):
        export_log(log, out, "csv")
    assert victim.read_text() == "precious\n"
    assert list(out.iterdir()) == [victim]  # checked before anything was written
    export_log(log, out, "csv", overwrite=True)
    assert read_recording(victim).metadata["test_id"] == "I0.4_f2.00"
    export_log(log, out, "hdf5")
    with pytest.raises(InputError, match=r"campaign\.recordings\.h5: already exists"):
        export_log(log, out, "hdf5")


def test_cli_export_then_rig_fit(tmp_path: Path, logged: tuple,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    log, _ = logged
    out = tmp_path / "csv"
    assert main(["export", str(log), "--format", "csv", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("001_I0.0_f2.00.csv  I0.0_f2.00  2500 samples, 5 cycles")
    assert lines[-1] == f"exported 3 tests from {log} to 3 csv file(s) in {out}"
    assert main(["export", str(log), "--format", "csv", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rig: error: ") and "001_I0.0_f2.00.csv: already exists" in err
    # what export writes loads into rig fit: frequency and amplitude come back
    js = tmp_path / "fit.json"
    assert main(["fit", str(out), "--models", "bingham", "--json", str(js), "--quiet"]) == 0
    doc = json.loads(js.read_text())
    got = [(t["frequency_Hz"], t["amplitude_m"]) for t in doc["tests"]]
    assert [round(f, 3) for f, _ in got] == [2.0, 2.0, 3.0]
    assert all(abs(a - X0) < 1e-4 for _, a in got)


def test_cli_errors_name_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.h5"
    assert main(["export", str(missing), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == f"rig: error: {missing}: no such campaign log\n"
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x00" * 64)
    assert main(["export", str(junk), "--out", str(tmp_path / "o")]) == 2
    assert f"{junk}: not a readable HDF5 file" in capsys.readouterr().err
    empty = tmp_path / "empty.h5"
    LogSink.create(empty).close()
    with open_log(empty) as r:
        assert r.tests() == []
    assert main(["export", str(empty), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == (
        f"rig: error: {empty}: holds no complete test to export\n")


def test_rig_fit_reads_the_log_and_every_export_format_alike(
        tmp_path: Path, logged: tuple, capsys: pytest.CaptureFixture[str]) -> None:
    # one rule for every input (rig.inputs): the campaign log itself, and the csv, mat and hdf5
    # exports, give the same tests with every recorded cycle analysed (5, cut at phase zero)
    log, _ = logged
    inputs = {"log": [str(log)]}
    for fmt in ("csv", "mat", "hdf5"):
        out = tmp_path / fmt
        assert main(["export", str(log), "--format", fmt, "--out", str(out)]) == 0
        inputs[fmt] = [str(out)]
    inputs["mat files"] = sorted(str(p) for p in (tmp_path / "mat").glob("*.mat"))
    capsys.readouterr()
    got = {}
    for name, paths in inputs.items():
        js = tmp_path / f"{name.replace(' ', '_')}.json"
        assert main(["fit", *paths, "--models", "bingham", "--json", str(js), "--quiet"]) == 0
        doc = json.loads(js.read_text())
        got[name] = [(round(t["frequency_Hz"], 6), t["cycles"], round(t["Ceq_Ns_m"], 3))
                     for t in doc["tests"]]
    assert [c for _, c, _ in got["log"]] == [5, 5, 5]
    for name in inputs:
        assert got[name] == got["log"], name


def test_rig_fit_names_the_formats_it_reads_for_a_binary_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "scope.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    assert main(["fit", str(junk)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{junk}: not a file rig reads" in err
    assert "recording CSV" in err and ".mat" in err and "campaign logs" in err
    # in a folder the same file is passed over with its reason, and listed when asked
    folder = tmp_path / "mixed"
    folder.mkdir()
    (folder / "scope.mat").write_bytes(bytes(range(256)) * 4)
    (folder / "notes.csv").write_text("when,what\n1,2\n", encoding="utf-8")
    t = np.arange(0, 3.0, 1e-3)
    x = 0.01 * np.sin(2 * math.pi * 2.0 * t)
    body = "\n".join(f"{a:.6f},{b * 1e3:.6f},{2e3 * c:.3f}" for a, b, c in
                     zip(t, x, np.gradient(x, t), strict=True))
    (folder / "good.csv").write_text("t_s,x_mm,F_N\n" + body + "\n", encoding="utf-8")
    assert main(["fit", str(folder), "--models", "bingham", "--quiet", "--show-skipped"]) == 0
    out = capsys.readouterr().out
    assert "skipped 2 file(s)" in out and "scope.mat:" in out and "notes.csv:" in out
