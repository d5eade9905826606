"""Issue 13 items 10 and 12: absurd recordings refused, one rule for the files of a folder."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rig.analysis.models import Motion, nvep
from rig.cli import main
from rig.core.errors import RecordingError
from rig.recording import format_recording, read_recording, recording_paths

pytestmark = pytest.mark.timeout(300)


def signals(n_cycles: int = 4) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    fs, X, freq = 1000.0, 0.0254, 2.0
    t = np.arange(0, n_cycles / freq, 1 / fs)
    w = 2 * math.pi * freq
    m = Motion(t, X * np.sin(w * t), X * w * np.cos(w * t), -X * w * w * np.sin(w * t))
    p = {"Kve": 2e4, "Cve": 3e3, "Cvi": 1000.0, "Fc": 80.0, "vy": 0.03, "eps_y": 0.005,
         "eps_c": 0.004}
    F = nvep(m, p) + np.random.default_rng(1).normal(0, 5, len(t))
    return t, {"x_mm": m.x * 1e3, "F_N": F, "I_A": np.full(len(t), 0.5)}


META = {"frequency_Hz": 2.0, "current_A": 0.5, "amplitude_mm": 25.4}


def write(path: Path, t: np.ndarray, cols: dict[str, np.ndarray]) -> Path:
    path.write_text(format_recording(t, cols, META), encoding="utf-8")
    return path


@pytest.mark.parametrize(("change", "words"), [
    (lambda t, c: (t, {**c, "x_mm": c["x_mm"] * 1e300}),
     ("column 'x_mm'", "outside the physical range |x| <= 10 m")),
    (lambda t, c: (t * 1e-300, c), ("column 't_s'", "closer than")),
    (lambda t, c: (t, {**c, "I_A": np.full(len(t), 1e300)}),
     ("column 'I_A'", "outside the physical range |I| <= 1000 A")),
    (lambda t, c: (t, {**c, "F_N": c["F_N"] * 1e30}), ("column 'F_N'", "|F| <= 10 MN")),
])
def test_absurd_values_are_refused_naming_file_and_column(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], change, words) -> None:
    path = write(tmp_path / "absurd.csv", *change(*signals()))
    with pytest.raises(RecordingError) as exc:
        read_recording(path)
    for w in (str(path), *words):
        assert w in str(exc.value), exc.value
    assert main(["fit", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Warning" not in err and words[0] in err


def test_a_utf8_bom_is_accepted_and_short_files_say_why(tmp_path: Path) -> None:
    t, cols = signals()
    text = format_recording(t, cols, META)
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    rec = read_recording(bom)
    assert np.array_equal(rec.t, read_recording(write(tmp_path / "plain.csv", t, cols)).t)
    three = write(tmp_path / "three.csv", t[:3], {k: v[:3] for k, v in cols.items()})
    with pytest.raises(RecordingError, match="3 data rows; a recording needs at least 4"):
        read_recording(three)


def test_a_folder_lists_every_file_it_passes_over(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    t, cols = signals()
    folder = tmp_path / "recs"
    folder.mkdir()
    write(folder / "good.csv", t, cols)
    text = format_recording(t, cols, META)
    (folder / "bom.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())
    (folder / "semicolon.csv").write_text(text.replace(",", ";"))
    (folder / "binary.csv").write_bytes(bytes(range(256)) * 4)
    (folder / "empty.csv").write_text("")
    skipped: list[dict[str, str]] = []
    found = recording_paths([folder], skipped)
    assert [p.name for p in found] == ["bom.csv", "good.csv"]
    reasons = {Path(s["source"]).name: s["reason"] for s in skipped}
    assert set(reasons) == {"semicolon.csv", "binary.csv", "empty.csv"}
    assert "';'" in reasons["semicolon.csv"] and "binary" in reasons["binary.csv"]
    assert reasons["empty.csv"] == "empty file"
    out = tmp_path / "fit.json"
    assert main(["fit", str(folder), "--json", str(out), "--quiet", "--models", "bingham"]) == 0
    doc = json.loads(out.read_text())
    assert len(doc["tests"]) == 2
    assert {Path(s["source"]).name for s in doc["skipped"]} == set(reasons)
    # diagnose reads the folder by the same rule (it used to stop at the first bad file)
    from rig.diagnose.cases import load_cases

    skipped_d: list[dict[str, str]] = []
    cases = load_cases([folder], skipped_d)
    assert len(cases) == 2
    assert {Path(s["source"]).name for s in skipped_d} == set(reasons)


def test_an_explicit_bad_file_is_an_error_even_for_validate(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = write(tmp_path / "good.csv", *signals())
    garbage = tmp_path / "garbage.csv"
    garbage.write_text("t_s,x_mm,F_N\n1,2\n")
    assert main(["fit", str(good), "--validate", str(garbage), "--quiet"]) == 2
    assert "garbage.csv" in capsys.readouterr().err


def test_report_of_an_empty_log_says_so_and_creates_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    assert main(["report", str(empty), "--out", str(tmp_path / "rep"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "not a readable HDF5 file" in err and "no header row" not in err
    assert not (tmp_path / "rep").exists()
