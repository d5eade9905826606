"""Issue 13 item 1: every signal that ends ``rig run`` passes through the safe state.

A real ``rig run`` process runs against ``rig sim serve`` (another process), and the device
state is read from the emulators' side afterwards (``rig sim serve`` prints it when it stops),
so what is checked is what the devices were left in, not what the controller believed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from rig.log import open_log

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]  # on the device emulators

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = """\
name = "sig"
amplitude_mm = 20.0
currents_A = [1.0]
frequencies_Hz = [2.0, 3.0]
settle_cycles = 2
record_cycles = 40
"""
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], Path]]:
    """``rig sim serve`` at max speed and a lenient rig config that reaches it."""
    sim_toml = tmp_path / "sim.toml"
    sim_toml.write_text('seed = 3\n[devices]\nspeed = "max"\n', encoding="utf-8")
    written = tmp_path / "served.toml"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig", "sim", "serve", "--config", str(sim_toml), "--speed",
         "max", "--write-rig-config", str(written)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=tmp_path,
        start_new_session=True)
    try:
        assert proc.stdout is not None
        while True:
            line = proc.stdout.readline()
            assert line, proc.stderr.read() if proc.stderr else ""
            if line.startswith("Ctrl-C stops."):
                break
        rig = tmp_path / "rig.toml"
        rig.write_text(written.read_text().replace("timeout_s = 0.5\n", "timeout_s = 10.0\n"))
        yield proc, rig
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def _final_state(serve: subprocess.Popen[str]) -> str:
    serve.send_signal(signal.SIGINT)
    out, err = serve.communicate(timeout=30)
    assert serve.returncode == 0, err
    (line,) = [ln for ln in out.splitlines() if "final device state" in ln]
    return line


def _run_and_signal(tmp_path: Path, rig: Path, signals: list[signal.Signals],
                    gap_s: float = 0.0) -> tuple[int, str, str, Path]:
    camp = tmp_path / "c.toml"
    camp.write_text(CAMPAIGN)
    log = tmp_path / "run.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig", "run", str(camp), "--rig", str(rig), "--plain",
         "--fitter", "thread", "--log", str(log)], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        seen = []
        assert proc.stdout is not None
        for line in proc.stdout:
            seen.append(line)
            if "cycle I1.00A_f2.00Hz #1" in line:  # the coil at 1 A, the rod moving
                for sig in signals:
                    if proc.poll() is None:
                        proc.send_signal(sig)
                    time.sleep(gap_s)  # spread out (signals sent at once merge into one)
                break
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, "".join(seen) + out, err, log


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT, signal.SIGTERM, signal.SIGUSR1])
def test_a_terminating_signal_leaves_the_supply_off_and_the_drive_disabled(
        tmp_path: Path, served: tuple[subprocess.Popen[str], Path], sig: signal.Signals) -> None:
    serve, rig = served
    rc, out, err, log = _run_and_signal(tmp_path, rig, [sig])
    state = _final_state(serve)
    assert "supply setpoint 0 A, output off; drive disabled, stopped" in state, (state, out, err)
    assert rc == 128 + sig, (out, err)
    assert "Traceback" not in err
    assert f"campaign interrupted: interrupted ({sig.name})" in out
    assert "rig left safe: actuator stopped and disabled, coil at 0 A and off" in out
    with open_log(log) as r:
        (att,) = r.attempts()
        events = att.events()
        assert [e.kind for e in events][-2:] == ["interrupt", "safe_state"]
        assert events[-2].message == f"interrupted ({sig.name})"
        assert events[-1].data["confirmed"] is True


def test_a_burst_of_ctrl_c_ends_safe_with_the_summary_and_no_traceback(
        tmp_path: Path, served: tuple[subprocess.Popen[str], Path]) -> None:
    serve, rig = served
    rc, out, err, log = _run_and_signal(tmp_path, rig, [signal.SIGINT] * 40, gap_s=0.03)
    state = _final_state(serve)
    assert "supply setpoint 0 A, output off; drive disabled, stopped" in state, (state, out, err)
    assert rc == 130, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "campaign 'sig': 0/2 tests complete" in out
    assert "campaign interrupted: interrupted (Ctrl-C)" in out
    with open_log(log) as r:
        assert len(r.attempts()) == 1


def _serve_until_ready(tmp_path: Path) -> tuple[subprocess.Popen[str], Path]:
    written = tmp_path / "served.toml"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig", "sim", "serve", "--plant", "simple", "--speed", "max",
         "--write-rig-config", str(written)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=tmp_path,
        start_new_session=True)
    assert proc.stdout is not None
    while True:
        line = proc.stdout.readline()
        assert line, proc.stderr.read() if proc.stderr else ""
        if line.startswith("Ctrl-C stops."):
            break
    from rig.core.config import load_rig_config

    return proc, Path(load_rig_config(written).daq.port.url).parent


def test_sim_serve_cleans_up_after_sigterm_and_after_sigkill(tmp_path: Path) -> None:
    from sim.devices.rig import start_simulated_rig

    proc, directory = _serve_until_ready(tmp_path)
    try:
        assert directory.is_dir()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "stopped; devices closed" in out and not directory.exists()
    proc, directory = _serve_until_ready(tmp_path)
    try:
        proc.kill()  # SIGKILL: no chance to clean up
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert directory.is_dir()
    with start_simulated_rig() as sim:  # the next simulated rig removes the orphan
        assert not directory.exists() and sim.directory.is_dir()
