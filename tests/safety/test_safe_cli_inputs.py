"""Issue 13 items 7, 9, 11: bad outputs and inputs end in one line, exit 2, nothing written.

Every case is the command as a user types it (``rig.cli.main``, real files); each names the
option or file, and leaves the folder exactly as it was.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig.analysis.models import Motion, nvep
from rig.cli import main
from rig.core.config import default_rig_config, dump_rig_config
from rig.recording import write_recording

pytestmark = pytest.mark.timeout(300)

LONG = "a" * 300
CAMPAIGN = """\
name = "c"
amplitude_mm = 25.4
currents_A = [0.0, 1.0]
frequencies_Hz = [2.0]
settle_cycles = 2
record_cycles = 3
"""


def recording(folder: Path) -> Path:
    fs, X, freq = 1000.0, 0.0254, 2.0
    t = np.arange(0, 4 / freq, 1 / fs)
    w = 2 * math.pi * freq
    m = Motion(t, X * np.sin(w * t), X * w * np.cos(w * t), -X * w * w * np.sin(w * t))
    p = {"Kve": 2e4, "Cve": 3e3, "Cvi": 1000.0, "Fc": 80.0, "vy": 0.03, "eps_y": 0.005,
         "eps_c": 0.004}
    F = nvep(m, p) + np.random.default_rng(1).normal(0, 5, len(t))
    return write_recording(folder / "rec.csv", t, {"x_mm": m.x * 1e3, "F_N": F},
                           {"frequency_Hz": freq, "current_A": 0.0, "amplitude_mm": 25.4})


def listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def one_line(capsys: pytest.CaptureFixture[str], rc: int, *words: str) -> str:
    out = capsys.readouterr()
    assert rc == 2, (out.out, out.err)
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rig: error: "), out.err
    assert "Traceback" not in out.err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    recording(tmp_path)
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    (tmp_path / "adir.json").mkdir()
    (tmp_path / "a_file").write_text("x")
    return tmp_path


@pytest.mark.parametrize(("args", "words"), [
    # item 7: every output checked before any is written
    (["fit", "rec.csv", "--json", "new.json", "--csv", "/nonexistent/x.csv"],
     ("--csv /nonexistent/x.csv", "does not exist")),
    (["fit", "rec.csv", "--json", "same.json", "--csv", "same.json"],
     ("--csv same.json: the same file as --json",)),
    (["fit", "rec.csv", "--json", "adir.json", "--force"], ("--json adir.json: is a folder",)),
    # item 9: paths the system refuses
    (["fit", "rec.csv", "--json", LONG + ".json"], ("longer than the file system allows",)),
    (["fit", LONG + ".csv"], ("File name too long",)),
    (["run", "c.toml", "--log", LONG + ".h5"], ("--log", "too long")),
    (["run", "c.toml", "--log", "a_file/x.h5"], ("--log a_file: exists and is not a folder",)),
    (["export", "x.h5", "--out", LONG], ("--out", "longer than the file system allows")),
    (["sim", "record", "c.toml", "--seed", "-1", "--out", "recs"],
     ("--seed: expected a non-negative integer, got -1",)),
])
def test_bad_outputs_and_paths_are_refused_before_anything_is_written(
        folder: Path, capsys: pytest.CaptureFixture[str], args: list[str],
        words: tuple[str, ...]) -> None:
    before = listing(folder)
    one_line(capsys, main(args), *words)
    assert listing(folder) == before


@pytest.mark.parametrize(("old", "new", "words"), [
    ("amplitude_mm = 25.4", "amplitude_mm = true", ("field 'amplitude_mm'", "got True")),
    ("amplitude_mm = 25.4", 'amplitude_mm = "25.4"', ("field 'amplitude_mm'", "got '25.4'")),
    ("currents_A = [0.0, 1.0]", "currents_A = [true]", ("field 'currents_A[0]'",)),
    ("record_cycles = 3", "record_cycles = true", ("field 'record_cycles'", "got True")),
    ("record_cycles = 3", "record_cycles = 3.0", ("field 'record_cycles'", "valid integer")),
])
def test_wrong_types_in_a_campaign_are_refused_not_coerced(
        folder: Path, capsys: pytest.CaptureFixture[str], old: str, new: str,
        words: tuple[str, ...]) -> None:
    (folder / "c.toml").write_text(CAMPAIGN.replace(old, new))
    one_line(capsys, main(["run", "c.toml", "--dry-run"]), "c.toml", *words)


def test_wrong_types_in_rig_and_sim_configs_are_refused(
        folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = dump_rig_config(default_rig_config())
    assert "port = 5020" in text
    (folder / "rig.toml").write_text(text.replace("port = 5020", 'port = "5020"'))
    one_line(capsys, main(["run", "c.toml", "--rig", "rig.toml", "--dry-run"]),
             "rig.toml", "port")
    for bad in ("seed = 1e3", "seed = -1", "seed = true"):
        (folder / "sim.toml").write_text(bad + "\n")
        before = listing(folder)
        one_line(capsys, main(["sim", "record", "c.toml", "--config", "sim.toml", "--out",
                               "recs"]), "sim.toml", "field 'seed'")
        assert listing(folder) == before
        one_line(capsys, main(["sim", "serve", "--config", "sim.toml", "--duration", "0.1"]),
                 "sim.toml", "field 'seed'")


@pytest.mark.slow
def test_a_reader_that_goes_away_does_not_stop_the_campaign(tmp_path: Path) -> None:
    """``rig run ... --plain | head -3``: the view ends, the campaign completes, exit 0."""
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    proc = subprocess.Popen([sys.executable, "-m", "rig", "run", "c.toml", "--plain",
                             "--fitter", "thread", "--log", "x.h5"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    for _ in range(3):
        proc.stdout.readline()
    proc.stdout.close()  # what head does after its 3 lines
    proc.stdout = None
    try:
        _, err_b = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    err, rc = err_b.decode(), proc.returncode
    assert rc == 0, err
    assert "Traceback" not in err and "sink failure" not in err
    from rig.log import open_log

    with open_log(tmp_path / "x.h5") as r:
        assert len(r.completed_ids()) == 2


def test_a_device_that_fails_to_open_leaves_no_runs_folder(
        folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = dump_rig_config(default_rig_config())
    assert text.count("url = ") >= 2
    bad = text.replace('url = "', 'url = "/nonexistent/tty-', 2)
    (folder / "rig.toml").write_text(bad)
    before = listing(folder)
    assert main(["run", "c.toml", "--rig", "rig.toml"]) == 2
    err = capsys.readouterr().err
    # the fitter is prepared before any device is opened; then one line names the device
    lines = err.splitlines()
    assert "Traceback" not in err and lines[-1].startswith("rig: error: "), err
    assert [ln for ln in lines if ln.startswith("rig: error")] == lines[-1:], err
    assert "/nonexistent/tty-" in lines[-1] or "cannot connect" in lines[-1], err
    assert listing(folder) == before  # no runs/ folder, no log
