"""SIGKILL ``rig run`` at seeded random moments, resume each time, check nothing was lost.

Each trial starts a real ``rig run`` (a child of a fork server that has rig loaded, see
``engine_forkhelper.py``) on a tiny campaign at max speed, kills it with SIGKILL at a seeded
random moment after its log appeared, takes a copy of the log as the kill left it, then runs
``rig run --resume`` to the end. Checked: every test complete at the kill is still there bit for
bit (raw samples, cycle spans, fits, same attempt) after the resume; every cycle is whole and
fitted; each test appears exactly once in ``/tests``; interrupted attempts are kept apart.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rig.core.config import default_rig_config, dump_rig_config
from rig.log import journal_path, open_log

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
TRIALS = 20
SEED = 20240611

CAMPAIGN = """\
name = "crash"
amplitude_mm = 25.4
currents_A = [0.0, 1.0]
frequencies_Hz = [2.5, 3.0]
settle_cycles = 1
record_cycles = 2
cooling_pause_s = 0.2
"""
RECORD = 2
IDS = ["I0.00A_f2.50Hz", "I0.00A_f3.00Hz", "I1.00A_f2.50Hz", "I1.00A_f3.00Hz"]
FREQ = {"I0.00A_f2.50Hz": 2.5, "I0.00A_f3.00Hz": 3.0, "I1.00A_f2.50Hz": 2.5,
        "I1.00A_f3.00Hz": 3.0}


class ForkServer:
    def __init__(self, tmp: Path) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1",
                   TMPDIR=str(tmp))  # the emulators' pty folders of killed runs stay in tmp
        self.proc = subprocess.Popen([sys.executable, str(HERE / "engine_forkhelper.py")],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                                     text=True, bufsize=1)

    def ask(self, **cmd: Any) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("fork server died")
        return json.loads(line)

    def run(self, argv: list[str], cwd: Path, out: Path) -> int:
        return int(self.ask(op="run", argv=argv, cwd=str(cwd), out=str(out))["pid"])

    def wait(self, pid: int) -> tuple[int, int]:
        r = self.ask(op="wait", pid=pid)
        return r["code"], r["signal"]

    def close(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            try:
                self.proc.stdin.write(json.dumps({"op": "quit"}) + "\n")
                self.proc.stdin.close()
                self.proc.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ForkServer]:
    srv = ForkServer(tmp_path_factory.mktemp("forktmp"))
    try:
        yield srv
    finally:
        srv.close()


def snapshot(log: Path, scratch: Path) -> dict[str, Any]:
    """What a copy of the log says (the original is left for the resume to recover)."""
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir()
    copy = scratch / log.name
    for p in (log, journal_path(log)):
        if p.exists():
            shutil.copy2(p, scratch / p.name)
    if not journal_path(copy).exists() and not copy.exists():
        return {"tests": {}, "attempts": 0}
    if not journal_path(copy).exists():  # a completed run checks and deletes its journal
        assert not log.exists() or not journal_path(log).exists()
    out: dict[str, Any] = {"tests": {}}
    with open_log(copy) as r:
        ids = [v.test_id for v in r.tests(include_incomplete=True)]
        assert len(ids) == len(set(ids))  # never a test twice
        for v in r.tests():
            out["tests"][v.test_id] = fingerprint(v)
        out["attempts"] = len(r.attempts())
    return out


def fingerprint(v: Any) -> dict[str, Any]:
    raw = v.raw()
    h = hashlib.sha256()
    for a in (raw.t, raw.x_m, raw.F_N, raw.I_A, raw.T_C):
        h.update(np.ascontiguousarray(a).tobytes())
    cycles = v.cycles()
    fits = v.fits()
    # every cycle of a complete test is whole (one period at 5 kHz) and fitted
    assert [c.index for c in cycles] == list(range(RECORD)), v.test_id
    n = 5000.0 / FREQ[v.test_id]
    for c in cycles:
        assert abs((c.end - c.start) - n) <= 3, (v.test_id, c)
        seg = raw.x_m[c.start:c.end]
        assert 0.5 * float(seg.max() - seg.min()) == pytest.approx(0.0254, rel=0.03)
    assert sorted(f.cycle_index for f in fits) == list(range(RECORD))
    return {"attempt": v.attempt, "raw": h.hexdigest(),
            "cycles": [(c.start, c.end, c.t_start, c.t_end) for c in cycles],
            "fits": [json.dumps({"c": f.cycle_index, "E": f.energy_J, "m": f.models},
                                sort_keys=True) for f in fits]}


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_sigkill_at_random_points_then_resume(server: ForkServer, tmp_path: Path) -> None:
    camp = tmp_path / "crash.toml"
    camp.write_text(CAMPAIGN)
    rig = tmp_path / "rig.toml"  # lenient watchdog and reply timeouts (busy machine)
    rig.write_text(dump_rig_config(default_rig_config()).replace(
        "timeout_s = 0.5\n", "timeout_s = 3.0\n"))
    sim = tmp_path / "sim.toml"
    sim.write_text("seed = 1\n")
    common = ["--plain", "--sim", str(sim), "--rig", str(rig), "--fitter", "thread"]

    def wait_for_log(log: Path, pid: int) -> float:
        t0 = time.monotonic()
        while not journal_path(log).exists():
            if time.monotonic() - t0 > 30:
                os.kill(pid, signal.SIGKILL)
                raise AssertionError("the log never appeared")
            time.sleep(0.002)
        return time.monotonic()

    # a reference run to time the campaign (from the log appearing to the process ending)
    ref = tmp_path / "ref"
    ref.mkdir()
    pid = server.run(["run", str(camp), "--log", str(ref / "log.h5"), *common], ref,
                     ref / "out.txt")
    t_log = wait_for_log(ref / "log.h5", pid)
    code, sig = server.wait(pid)
    duration = time.monotonic() - t_log
    assert (code, sig) == (0, 0), (ref / "out.txt").read_text()
    assert list(snapshot(ref / "log.h5", ref / "snap")["tests"]) == IDS

    rng = random.Random(SEED)
    mid_test = 0
    completed_at_kill = []
    for trial in range(TRIALS):
        d = tmp_path / f"trial{trial:02d}"
        d.mkdir()
        log = d / "log.h5"
        pid = server.run(["run", str(camp), "--log", str(log), *common], d, d / "run.txt")
        wait_for_log(log, pid)
        time.sleep(rng.uniform(0.0, 1.1 * duration))
        os.kill(pid, signal.SIGKILL)
        code, sig = server.wait(pid)
        before = snapshot(log, d / "snap")
        completed_at_kill.append(len(before["tests"]))
        # resume to the end
        pid = server.run(["run", "--resume", str(log), *common], d, d / "resume.txt")
        code2, sig2 = server.wait(pid)
        out = (d / "resume.txt").read_text()
        assert (code2, sig2) == (0, 0), out
        after = snapshot(log, d / "snap2")
        assert list(after["tests"]) == IDS, out  # every test, once, in run order
        for tid, fp in before["tests"].items():
            assert after["tests"][tid] == fp, (trial, tid)  # untouched by the resume
        with open_log(log) as r:
            assert list(r.completed_ids()) == IDS
            attempts = r.attempts()
            assert all(not a.complete for a in attempts)
            assert {a.test_id for a in attempts} <= set(IDS) - set(before["tests"])
            mid_test += bool(attempts)
        if sig == 0:  # it finished before the kill: nothing to resume
            assert code == 0 and len(before["tests"]) == len(IDS)
    # how the kills fell (printed, not asserted: it depends on the machine's speed)
    print(f"\nkills: {TRIALS}, tests complete at the kill: {completed_at_kill}, "
          f"kills inside a test: {mid_test}, campaign {duration:.2f} s")
