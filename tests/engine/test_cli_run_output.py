"""``rig run`` output streams, checked on real processes: the live view is drawn on stderr and
stays when stdout alone is redirected; with stderr redirected it becomes plain lines on stdout.
Then the run's log exported by ``rig export`` and the same campaign from ``rig sim record``
number their tests alike (from 1)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from rig.cli import main
from rig.core.config import default_rig_config, dump_rig_config
from rig.recording import read_recordings

pytestmark = [pytest.mark.timeout(180), pytest.mark.slow]  # on the device emulators

ROOT = Path(__file__).resolve().parents[2]

TWO = """\
name = "two"
amplitude_mm = 25.4
currents_A = [0.0, 1.0]
frequencies_Hz = [3.0]
settle_cycles = 2
record_cycles = 3
cooling_pause_s = 0.5
"""


def _lenient_rig(tmp_path: Path) -> Path:
    """3 s reply timeouts: the machine is shared (see test_cli_run.lenient_rig)."""
    text = dump_rig_config(default_rig_config()).replace("timeout_s = 0.5\n", "timeout_s = 3.0\n")
    p = tmp_path / "rig.toml"
    p.write_text(text)
    return p


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("NO_COLOR", "FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE")}
    env.update(PYTHONPATH=str(ROOT), TERM="xterm-256color", COLUMNS="120", LINES="40")
    return env


def _run(tmp_path: Path, name: str, stderr_tty: bool) -> tuple[int, str, str]:
    """``rig run`` with stdout to a file and stderr on a pseudo-terminal or a file."""
    camp = tmp_path / "two.toml"
    camp.write_text(TWO)
    argv = [sys.executable, "-m", "rig", "run", str(camp), "--rig", str(_lenient_rig(tmp_path)),
            "--sim", str(tmp_path / "sim.toml"), "--fitter", "thread",
            "--log", str(tmp_path / f"{name}.h5")]
    (tmp_path / "sim.toml").write_text("seed = 4\n")
    out_path = tmp_path / f"{name}.out"
    err_chunks: list[bytes] = []
    with open(out_path, "wb") as out:
        if stderr_tty:
            master, slave = os.openpty()
            proc = subprocess.Popen(argv, cwd=tmp_path, env=_env(), stdin=subprocess.DEVNULL,
                                    stdout=out, stderr=slave)
            os.close(slave)

            def drain() -> None:  # keep reading, or the child blocks on a full pty
                while True:
                    try:
                        chunk = os.read(master, 65536)
                    except OSError:  # EIO: the child closed its side
                        return
                    if not chunk:
                        return
                    err_chunks.append(chunk)

            reader = threading.Thread(target=drain, daemon=True)
            reader.start()
            try:
                rc = proc.wait(timeout=150)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                reader.join(timeout=10)
                os.close(master)
        else:
            with open(tmp_path / f"{name}.err", "wb") as err:
                proc = subprocess.Popen(argv, cwd=tmp_path, env=_env(),
                                        stdin=subprocess.DEVNULL, stdout=out, stderr=err)
                try:
                    rc = proc.wait(timeout=150)
                finally:
                    if proc.poll() is None:
                        proc.kill()
                        proc.wait()
            err_chunks.append((tmp_path / f"{name}.err").read_bytes())
    return rc, out_path.read_text(), b"".join(err_chunks).decode(errors="replace")


def test_live_view_on_stderr_survives_stdout_redirect_and_numbering_matches_sim_record(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # stdout redirected, stderr a terminal: the live panel is drawn on the terminal
    rc, out, err = _run(tmp_path, "live", stderr_tty=True)
    assert rc == 0, (out, err)
    assert "rig run two" in err  # the panel's title
    assert "2/2 tests 100%" in err  # its progress line
    assert "\x1b[" in err  # drawn with terminal control sequences
    assert "test 1/2 start" not in out and "test 1/2 start" not in err  # no plain lines
    assert "campaign 'two': 2/2 tests complete" in out  # the summary went to the file

    # stderr redirected: plain lines on stdout, no panel, no control sequences anywhere
    rc, out, err = _run(tmp_path, "plain", stderr_tty=False)
    assert rc == 0, (out, err)
    assert "test 1/2 start I0.00A_f3.00Hz" in out and "test 2/2 done I1.00A_f3.00Hz" in out
    assert "rig run two" not in out + err and "\x1b[" not in out + err

    # the log of that run exported, and the same campaign straight from the plant
    assert main(["export", str(tmp_path / "plain.h5"), "--out", str(tmp_path / "exp")]) == 0
    assert main(["sim", "record", str(tmp_path / "two.toml"), "--out",
                 str(tmp_path / "rec")]) == 0
    capsys.readouterr()
    names = {d: sorted(p.name for p in (tmp_path / d).glob("0*.csv")) for d in ("exp", "rec")}
    assert names["exp"] == names["rec"] == ["001_I0.00A_f3.00Hz.csv", "002_I1.00A_f3.00Hz.csv"]
    for d in ("exp", "rec"):
        recs = read_recordings([tmp_path / d])
        assert [(r.metadata["run_index"], r.metadata["test_id"]) for r in recs] == [
            (1, "I0.00A_f3.00Hz"), (2, "I1.00A_f3.00Hz")], d
        index = (tmp_path / d / "index.csv").read_text().splitlines()
        assert [row.split(",")[0] for row in index[1:]] == ["1", "2"], d
