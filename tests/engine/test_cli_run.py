"""``rig run``: user mistakes end in one line and exit 2; a real run, Ctrl-C and resume."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from rig.cli import main
from rig.core.config import default_rig_config, dump_rig_config
from rig.log import journal_path, open_log

pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parents[2]

SMALL = """\
name = "small"
amplitude_mm = 25.4
currents_A = [0.0, 1.0]
frequencies_Hz = [2.0, 3.0]
settle_cycles = 2
record_cycles = 3
cooling_pause_s = 0.5
"""


def lenient_rig(tmp_path: Path) -> Path:
    """The default rig with a 3 s watchdog and 3 s reply timeouts (the tests share a busy
    machine: a 0.5 s reply timeout can expire while the emulator thread waits for a core)."""
    text = dump_rig_config(default_rig_config()).replace("timeout_s = 0.5\n", "timeout_s = 3.0\n")
    assert "timeout_s = 0.5" not in text
    p = tmp_path / "rig.toml"
    p.write_text(text)
    return p


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def one_error_line(capsys: pytest.CaptureFixture[str], rc: int) -> str:
    out = capsys.readouterr()
    assert rc == 2
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert len(lines) == 1, out.err
    assert "Traceback" not in out.err
    assert lines[0].startswith("rig: error: ")
    return lines[0]


@pytest.mark.parametrize(("text", "words"), [
    (SMALL.replace("frequencies_Hz", "frequencies_hz"), ("field 'frequencies_hz': unknown field",)),
    (SMALL.replace("[0.0, 1.0]", '["low", 1.0]'), ("field 'currents_A[0]'",)),
    (SMALL.replace("record_cycles = 3", "record_cycles = 0"), ("field 'record_cycles'",)),
    (SMALL + "order = 'random'\n", ("field 'seed'",)),
    (SMALL.replace("= 25.4", "= "), ("not valid TOML",)),
], ids=["unknown-key", "bad-type", "out-of-range", "missing-seed", "bad-toml"])
def test_malformed_campaign_names_the_file_and_field(tmp_path: Path, capsys, text: str,
                                                     words: tuple[str, ...]) -> None:
    camp = write(tmp_path, "bad.toml", text)
    line = one_error_line(capsys, main(["run", str(camp), "--dry-run"]))
    assert str(camp) in line
    for w in words:
        assert w in line, line


@pytest.mark.parametrize(("old", "new", "words"), [
    ("max_force_N = 6000.0", "max_force_N = -5.0", ("limits.max_force_N",)),
    ("max_force_N = 6000.0", "max_force = 6000.0", ("limits.max_force: unknown key",)),
    ("sample_rate_hz = 5000", "sample_rate_hz = 'fast'", ("daq.sample_rate_hz",)),
    ('kind = "tcp"', 'kind = "udp"', ("actuator.link",)),
    ("[limits]", "[limits", ("invalid TOML",)),
], ids=["negative", "unknown-key", "bad-type", "bad-link", "bad-toml"])
def test_malformed_rig_file_names_the_file_and_field(tmp_path: Path, capsys, old: str, new: str,
                                                     words: tuple[str, ...]) -> None:
    text = dump_rig_config(default_rig_config())
    assert old in text
    rig = write(tmp_path, "rig.toml", text.replace(old, new, 1))
    camp = write(tmp_path, "c.toml", SMALL)
    line = one_error_line(capsys, main(["run", str(camp), "--rig", str(rig), "--dry-run"]))
    assert str(rig) in line
    for w in words:
        assert w in line, line


def test_envelope_exceeded_is_refused_naming_the_test(tmp_path: Path, capsys) -> None:
    camp = write(tmp_path, "c.toml", SMALL.replace("[2.0, 3.0]", "[2.0, 7.0]"))
    line = one_error_line(capsys, main(["run", str(camp), "--log", str(tmp_path / "x.h5")]))
    assert "test I0.00A_f7.00Hz (#2 of campaign 'small')" in line
    assert "limits.max_velocity_m_s" in line and "nothing was energised" in line
    assert not (tmp_path / "x.h5").exists()  # refused before the log, before the devices


def test_existing_log_is_never_overwritten(tmp_path: Path, capsys) -> None:
    camp = write(tmp_path, "c.toml", SMALL)
    log = tmp_path / "old.h5"
    log.write_bytes(b"precious")
    line = one_error_line(capsys, main(["run", str(camp), "--log", str(log)]))
    assert f"{log}: already exists" in line and "--overwrite" in line
    assert log.read_bytes() == b"precious"


@pytest.mark.parametrize(("args", "words"), [
    (["--rig", "RIG", "--speed", "max"], ("--speed applies to the simulated rig only",)),
    (["--resume", "nope.h5"], ("nope.h5: no such campaign log",)),
    (["--resume", "a.h5", "--log", "b.h5"], ("--log and --resume",)),
], ids=["speed-on-real-rig", "resume-missing", "log-and-resume"])
def test_option_mistakes(tmp_path: Path, capsys, args: list[str], words: tuple[str, ...]) -> None:
    camp = write(tmp_path, "c.toml", SMALL)
    args = [str(tmp_path / a) if a.endswith(".h5") else a for a in args]
    args = [str(lenient_rig(tmp_path)) if a == "RIG" else a for a in args]
    line = one_error_line(capsys, main(["run", str(camp), *args]))
    for w in words:
        assert w in line, line


def test_dry_run_prints_the_plan_and_touches_nothing(tmp_path: Path, capsys,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    rc = main(["run", str(ROOT / "sequences" / "identification.toml"), "--dry-run"])
    out = capsys.readouterr().out
    assert rc == 0
    lines = out.splitlines()
    assert lines[1] == "begin test 1 I0.00A_f1.00Hz (matrix): I=0 A f=1 Hz X=25.4 mm"
    assert sum(ln.startswith("begin test") for ln in lines) == 54
    assert "dry run of campaign 'identification' on the simulated rig: 54 tests to run" in out
    assert "estimated peak force" in out and "nothing was opened or energised" in out
    assert not (tmp_path / "runs").exists()


def rig_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "rig", "run", *args]


@pytest.mark.slow
def test_a_run_from_the_command_line_then_resume_after_ctrl_c(tmp_path: Path) -> None:
    """A real `rig run` process: SIGINT mid-campaign ends safe (exit 130), the log is intact
    and `--resume` finishes it with every test once; the default log goes to runs/."""
    camp = write(tmp_path, "c.toml", SMALL.replace("record_cycles = 3", "record_cycles = 12"))
    rig = lenient_rig(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    sim = write(tmp_path, "s.toml", "seed = 3\n")
    proc = subprocess.Popen(rig_cmd(str(camp), "--plain", "--sim", str(sim), "--rig", str(rig)),
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        assert proc.stdout is not None
        for line in proc.stdout:
            seen.append(line)
            if "cycle I0.00A_f3.00Hz #2" in line:  # test 2 is recording
                proc.send_signal(signal.SIGINT)
                break
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out = "".join(seen) + out
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err
    logs = sorted((tmp_path / "runs").glob("small-*.h5"))
    assert len(logs) == 1 and re.fullmatch(r"small-\d{8}-\d{6}\.h5", logs[0].name)
    log = logs[0]
    assert "campaign interrupted: interrupted (Ctrl-C)" in out
    assert f"continue with: rig run --resume {Path('runs') / log.name}" in out
    assert "rig left safe: actuator stopped and disabled, coil at 0 A and off" in out
    with open_log(log) as r:
        assert r.completed_ids() == ("I0.00A_f2.00Hz",)
        (att,) = r.attempts()
        assert att.test_id == "I0.00A_f3.00Hz"
        kinds = [e.kind for e in att.events()]
        assert kinds[-2:] == ["interrupt", "safe_state"]
        assert att.events()[-1].data["confirmed"] is True
        assert "sim_config" in r.config.meta and r.config.campaign_config.startswith("name =")
    # resume (the campaign comes from the log) and finish
    done = subprocess.run(rig_cmd("--resume", str(log), "--plain", "--sim", str(sim), "--rig",
                                  str(rig)),
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, (done.stdout, done.stderr)
    assert "campaign 'small': 4/4 tests complete (1 from before)" in done.stdout
    assert "test 2/4 start I0.00A_f3.00Hz" in done.stdout
    with open_log(log) as r:
        ids = ["I0.00A_f2.00Hz", "I0.00A_f3.00Hz", "I1.00A_f2.00Hz", "I1.00A_f3.00Hz"]
        assert list(r.completed_ids()) == ids
        assert [v.test_id for v in r.tests()] == ids
        assert all(len(v.cycles()) == 12 and len(v.fits()) == 12 for v in r.tests())
    # the campaign completed cleanly: the journal was checked against the log and deleted
    assert not journal_path(log).exists() and "journal " in done.stdout


@pytest.mark.slow
def test_resume_with_another_campaign_is_refused(tmp_path: Path, capsys) -> None:
    camp = write(tmp_path, "c.toml", SMALL.replace("[0.0, 1.0]", "[0.0]").replace(
        "[2.0, 3.0]", "[3.0]"))
    rig = lenient_rig(tmp_path)
    log = tmp_path / "r.h5"
    sim = write(tmp_path, "s.toml", "")
    assert main(["run", str(camp), "--plain", "--log", str(log), "--sim", str(sim), "--rig",
                 str(rig)]) == 0
    out = capsys.readouterr().out
    assert "campaign 'small': 1/1 tests complete, 3 cycles recorded, 3 fitted" in out
    assert f"log: {log}  (export: rig export {log} --format csv --out DIR)" in out
    other = write(tmp_path, "d.toml", SMALL)
    line = one_error_line(capsys, main(["run", str(other), "--resume", str(log)]))
    assert "field 'currents_A' differs from the campaign in" in line
    assert str(other) in line
