"""The crash-safe campaign log (rig.log) and the sink interface (rig.sinks).

The crash test at the bottom SIGKILLs a real child process writing a synthetic campaign through
LogSink at seeded random moments and checks every reported cycle bit-exact after each kill.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from rig.core.errors import LogError
from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock
from rig.core.sink import BaseSink, Sink
from rig.log import CampaignLog, TestSetpoint, journal_path, open_log
from rig.sinks import Fanout, LogSink

ROOT = Path(__file__).resolve().parents[1]

# The synthetic campaign, shared verbatim by the child process (python -c) and the parent.
CAMPAIGN_SRC = r'''
import numpy as np
from rig.log import TestSetpoint
from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock

N_TESTS, N_CYC, BLOCK = 6, 4, 100          # 6 tests x 4 cycles x 2 blocks of 100 samples

def test_ids(seed):
    return [f"S{seed}_T{i}" for i in range(N_TESTS)]

def setpoint(seed, i):
    return TestSetpoint(f"S{seed}_T{i}", 0.2 * (i % 6), 1.0 + 0.25 * i, 0.0254,
                        {"order": i, "seed": seed})

def cycle_blocks(seed, i, k):
    """Two blocks making cycle k of test i, a pure function of (seed, i, k)."""
    rng = np.random.default_rng([seed, i, k])
    n = 2 * BLOCK
    t = 10.0 * i + k * n / 1000.0 + np.arange(n) / 1000.0
    x, F, I, T = (rng.standard_normal(n) for _ in range(4))
    cut = int(rng.integers(20, n - 20))
    mk = lambda a, b, lost: SampleBlock(t[a:b], x[a:b], F[a:b], I[a:b], T[a:b],
                                        seq0=k * n + a, lost_frames=lost)
    return [mk(0, cut, k % 2), mk(cut, n, 0)]

def cycle_record(seed, i, k):
    bl = cycle_blocks(seed, i, k)
    t = np.concatenate([b.t for b in bl]); x = np.concatenate([b.x_m for b in bl])
    F = np.concatenate([b.F_N for b in bl])
    sp = setpoint(seed, i)
    return CycleRecord(sp.test_id, k, t, x, x, x, F, sp.frequency_hz, sp.current_a)

def fit_record(seed, i, k):
    rng = np.random.default_rng([seed, i, k, 7])
    e, c, ks, kl, a, b = rng.standard_normal(6)
    return FitRecord(f"S{seed}_T{i}", k, e, c, ks, kl,
                     {"nvep": {"params": {"a": a, "b": b}, "force_error": abs(e) / 10,
                               "damping_error": abs(c) / 10, "converged": bool(k % 2),
                               "message": "ok"}}, latency_s=0.001 * k)

def run(sink, seed, report=None, pause=0.0):
    """Drive the campaign through a sink, skipping complete tests (what the engine will do)."""
    import time
    done = set(sink.completed)
    for i, tid in enumerate(test_ids(seed)):
        if tid in done:
            continue
        sink.on_test_start(setpoint(seed, i))
        sink.on_event(EventRecord(100.0 + i, "test_start", f"start {tid}", tid, {"i": i}))
        for k in range(N_CYC):
            for b in cycle_blocks(seed, i, k):
                sink.on_block(b)
                if pause:
                    time.sleep(pause)
            sink.on_cycle(cycle_record(seed, i, k))
            sink.on_fit(fit_record(seed, i, k))
            if report:
                report(f"C {tid} {k}")
        sink.on_test_end(tid, True)
        if report:
            report(f"E {tid}")
    sink.close()
'''

CHILD_SRC = CAMPAIGN_SRC + r'''
import os, sys
from rig.sinks import LogSink
path, seed = sys.argv[1], int(sys.argv[2])
def report(line):
    sys.stdout.write(line + "\n"); sys.stdout.flush()
report("R")
sink = LogSink.resume(path) if os.path.exists(path + ".journal") else LogSink.create(
    path, campaign_config=f"seed = {seed}\n", rig_config="sim = true\n")
run(sink, seed, report, pause=0.002)
report("DONE")
'''

camp: dict[str, Any] = {}
exec(CAMPAIGN_SRC, camp)


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def assert_bit_exact(a: np.ndarray | None, b: np.ndarray | None) -> None:
    assert a is not None and b is not None
    assert a.shape == b.shape
    assert np.array_equal(bits(a), bits(b))


def expected_cycle_arrays(seed: int, i: int, k: int) -> dict[str, np.ndarray]:
    bl = camp["cycle_blocks"](seed, i, k)
    return {name: np.concatenate([getattr(b, attr) for b in bl])
            for name, attr in (("t", "t"), ("x_m", "x_m"), ("F_N", "F_N"), ("I_A", "I_A"),
                               ("T_C", "T_C"))}


def check_cycle(view: Any, seed: int, i: int, k: int, cache: dict[str, Any] | None = None) -> None:
    """Cycle k of test i in the log equals the generator, bit for bit, with its fit."""
    if cache is None:
        cache = {}
    if "raw" not in cache:
        cache["raw"] = view.raw()
        cache["spans"] = {s.index: s for s in view.cycles()}
        cache["fits"] = {f.cycle_index: f for f in view.fits()}
    span = cache["spans"][k]
    n = 2 * camp["BLOCK"]
    assert (span.start, span.end) == (k * n, (k + 1) * n)
    data = view.cycle_data(span, cache["raw"])
    for name, arr in expected_cycle_arrays(seed, i, k).items():
        assert_bit_exact(getattr(data, name), arr)
    want = camp["fit_record"](seed, i, k)
    got = cache["fits"][k]
    assert got.energy_J == float(want.energy_J) and got.Kloss_N_m == float(want.Kloss_N_m)
    assert got.models["nvep"]["params"]["b"] == float(want.models["nvep"]["params"]["b"])


def check_whole(view: Any, seed: int, i: int) -> None:
    assert view.complete and view.status == "complete"
    assert [c.index for c in view.cycles()] == list(range(camp["N_CYC"]))
    assert view.n_samples == camp["N_CYC"] * 2 * camp["BLOCK"]
    cache: dict[str, Any] = {}
    for k in range(camp["N_CYC"]):
        check_cycle(view, seed, i, k, cache)
    assert view.setpoint == camp["setpoint"](seed, i)
    assert [e.message for e in view.events()] == [f"start {view.test_id}"]


# ----------------------------------------------------------------------------- round trip


def test_round_trip_bit_exact(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    sink = LogSink.create(path, campaign_config="name = 'x'\n", rig_config='{"a": 1}',
                          rig_format="json", meta={"operator": "me"}, wall_clock=lambda: 1e9)
    camp["run"](sink, 3)
    with open_log(path) as r:
        assert r.completed_ids() == tuple(camp["test_ids"](3))
        assert r.config.campaign_config == "name = 'x'\n"
        assert r.config.rig_config == '{"a": 1}' and r.config.rig_format == "json"
        assert r.config.meta == {"operator": "me"}
        assert r.config.created_utc == "2001-09-09T01:46:40+00:00"
        for i, view in enumerate(r.tests()):
            check_whole(view, 3, i)
            raw = view.raw()
            t_all = np.concatenate([expected_cycle_arrays(3, i, k)["t"] for k in range(4)])
            assert_bit_exact(raw.t, t_all)
            blocks = view.blocks()
            assert blocks.start.tolist()[0::2] == [0, 200, 400, 600]
            assert blocks.lost_frames.tolist() == [0, 0, 1, 0, 0, 0, 1, 0]
            assert view.lost_frames == 2
        assert r.attempts() == []
        cols, table = r.test("S3_T0").fit_table("nvep")
        assert cols == ("params/a", "params/b", "force_error", "damping_error", "converged")
        assert table[:, 4].tolist() == [0.0, 1.0, 0.0, 1.0]
        assert table[2, 1] == float(camp["fit_record"](3, 0, 2).models["nvep"]["params"]["b"])
    # The HDF5 file is plain: the model table is readable without rig.
    with h5py.File(path, "r") as f:
        g = f["tests/S3_T0"]
        ds = g["fits/models/nvep"]
        assert ds.shape == (4, 5) and ds.attrs["columns"] == json.dumps(list(cols),
                                                                         separators=(",", ":"))
        assert np.array_equal(ds[()][:, :4], table[:, :4])
        assert g.attrs["current_A"] == 0.0 and g.attrs["frequency_Hz"] == 1.0
        assert int(f.attrs["writer_open"]) == 0


def test_missing_channels_and_ragged_models(tmp_path: Path) -> None:
    log = CampaignLog.create(tmp_path / "a.h5")
    log.start_test(TestSetpoint("A", 0.4, 2.0, 0.01))
    t = np.arange(10) / 10
    log.append_block(SampleBlock(t[:4], t[:4], -t[:4]))  # no I, no T
    log.append_block(SampleBlock(t[4:], t[4:], -t[4:], I_A=np.full(6, 0.4)))
    log.add_cycle(CycleRecord("A", 0, t[2:9], t[2:9], t[2:9], t[2:9], t[2:9], 2.0, 0.4))
    log.add_fit(FitRecord("A", 0, 1, 2, 3, 4, {"bingham": {"params": {"fc": 10.0}}}))
    log.add_fit(FitRecord("A", 1, 1, 2, 3, 4, {"nvep": {"params": {"k": 5.0}}}))
    log.end_test("A", True)
    log.close()
    with open_log(tmp_path / "a.h5") as r:
        v = r.test("A")
        raw = v.raw()
        assert v.channels == ("t_s", "x_m", "F_N", "I_A")
        assert raw.T_C is None and raw.I_A is not None
        assert np.isnan(raw.I_A[:4]).all() and raw.I_A[4:].tolist() == [0.4] * 6
        (span,) = v.cycles()
        assert (span.start, span.end) == (2, 9)
        assert v.fit_table("bingham")[0] == ("params/fc",)
        fc = v.fit_table("bingham")[1][:, 0]
        k = v.fit_table("nvep")[1][:, 0]
        assert fc[0] == 10.0 and np.isnan(fc[1]) and np.isnan(k[0]) and k[1] == 5.0
        with pytest.raises(LogError, match="test 'A' has no fits of model 'bouc_wen'"):
            v.fit_table("bouc_wen")


# ----------------------------------------------------------------------------- refusals


def test_overwrite_refused_without_flag(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    camp["run"](LogSink.create(path), 1)
    before = path.read_bytes()
    with pytest.raises(LogError, match=r"run\.h5: already exists; refusing to overwrite"):
        CampaignLog.create(path)
    assert path.read_bytes() == before
    path.unlink()  # journal alone still counts as an existing log
    with pytest.raises(LogError, match=r"run\.h5\.journal: already exists"):
        CampaignLog.create(path)
    log = CampaignLog.create(path, overwrite=True, campaign_config="new")
    log.close()
    with open_log(path) as r:
        assert r.tests() == [] and r.config.campaign_config == "new"


def test_killed_creation_leaves_no_log(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    stale = tmp_path / "run.h5.journal.creating-99999"  # a creation killed half-way
    stale.write_bytes(b"RIGLOG-JOUR")
    with pytest.raises(LogError, match=r"run\.h5: no such campaign log"):
        CampaignLog.resume(path)
    log = CampaignLog.create(path)  # not refused: there was no log
    assert not stale.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5", "run.h5.journal"]
    log.close()


def test_foreign_and_malformed_files(tmp_path: Path) -> None:
    text = tmp_path / "notes.h5"
    text.write_text("hello\n")
    with pytest.raises(LogError, match=r"notes\.h5: not a readable HDF5 file"):
        open_log(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(LogError, match=r"other\.h5: not a rig campaign log"):
        open_log(other)
    with pytest.raises(LogError, match=r"other\.h5\.journal: missing, so .*other\.h5 cannot"):
        CampaignLog.resume(other)
    bad = tmp_path / "bad.h5"
    journal_path(bad).write_bytes(b"PK\x03\x04 definitely not a journal")
    with pytest.raises(LogError, match=r"bad\.h5\.journal: not a rig campaign log journal"):
        CampaignLog.resume(bad)
    with pytest.raises(LogError, match=r"nowhere\.h5: no such campaign log"):
        open_log(tmp_path / "nowhere.h5")
    with pytest.raises(LogError, match=r"folder .*missing does not exist"):
        CampaignLog.create(tmp_path / "missing" / "x.h5")


def test_protocol_violations_are_refused(tmp_path: Path) -> None:
    log = CampaignLog.create(tmp_path / "a.h5")
    t = np.arange(5.0)
    with pytest.raises(LogError, match="sample block but no test is in progress"):
        log.append_block(SampleBlock(t, t, t))
    log.start_test(TestSetpoint("A", 0, 1, 0.01))
    with pytest.raises(LogError, match="test 'B' started while test 'A' is in progress"):
        log.start_test(TestSetpoint("B", 0, 1, 0.01))
    with pytest.raises(LogError, match="x_m has 4 samples, t has 5"):
        log.append_block(SampleBlock(t, t[:4], t))
    with pytest.raises(LogError, match="no recorded cycle and cannot be complete"):
        log.end_test("A", True)
    log.append_block(SampleBlock(t, t, t))
    log.add_cycle(CycleRecord("A", 0, t, t, t, t, t, 1.0, 0.0))
    with pytest.raises(LogError, match="fit for test 'Z' but test 'A' is in progress"):
        log.add_fit(FitRecord("Z", 0, 1, 1, 1, 1, {}))
    log.end_test("A", True)
    with pytest.raises(LogError, match="'A' is already complete in this log"):
        log.start_test(TestSetpoint("A", 0, 1, 0.01))
    log.close()
    with pytest.raises(LogError, match="log is closed"):
        log.start_test(TestSetpoint("C", 0, 1, 0.01))


def test_log_in_use_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "a.h5"
    log = CampaignLog.create(path)
    with pytest.raises(LogError, match=r"a\.h5\.journal: in use by another running rig process"):
        open_log(path)
    with pytest.raises(LogError, match="in use"):
        CampaignLog.resume(path)
    with pytest.raises(LogError, match="in use"):
        CampaignLog.create(path, overwrite=True)
    log.close()
    with open_log(path) as r:
        assert r.tests() == []


# ----------------------------------------------------------------------------- crashes in a child

KILL_AT_SRC = CAMPAIGN_SRC + r'''
import os, signal, sys
from rig.sinks import LogSink
path, seed, kill_after = sys.argv[1], int(sys.argv[2]), sys.argv[3]
sink = LogSink.resume(path) if os.path.exists(path + ".journal") else LogSink.create(path)
def report(line):
    if line == kill_after:
        os.kill(os.getpid(), signal.SIGKILL)
run(sink, seed, report)
'''


def run_child(src: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", src, *args], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)


@pytest.mark.timeout(60)
def test_partial_test_is_not_complete_and_resume_never_duplicates(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    # killed right after cycle 2 of test 1 was committed: test 0 complete, test 1 partial
    r = run_child(KILL_AT_SRC, str(path), "5", "C S5_T1 2")
    assert r.returncode == -signal.SIGKILL, r.stderr
    with open_log(path) as rd:  # recovers, does not discard
        assert rd.completed_ids() == ("S5_T0",)
        (partial,) = [v for v in rd.tests(include_incomplete=True) if not v.complete]
        assert partial.test_id == "S5_T1" and partial.status == "running"
        for k in range(3):
            check_cycle(partial, 5, 1, k)
    log = CampaignLog.resume(path)
    info = log.resume_info
    assert info is not None and info.completed == ("S5_T0",) and not info.clean_shutdown
    (d,) = info.discarded
    assert (d.test_id, d.attempt, d.n_cycles, d.n_fits, d.n_samples) == ("S5_T1", 1, 3, 3, 600)
    with pytest.raises(LogError, match="'S5_T0' is already complete"):
        log.start_test(camp["setpoint"](5, 0))
    camp["run"](LogSink(log), 5)
    with open_log(path) as rd:
        ids = [v.test_id for v in rd.tests(include_incomplete=True)]
        assert ids == camp["test_ids"](5)  # every test exactly once
        for i, v in enumerate(rd.tests()):
            check_whole(v, 5, i)
        assert rd.test("S5_T1").attempt == 2
        (att,) = rd.attempts()
        assert (att.test_id, att.status, len(att.cycles())) == ("S5_T1", "aborted", 3)
    # a clean shutdown resumes without any rebuild and reports everything complete
    log = CampaignLog.resume(path)
    assert log.resume_info is not None
    assert log.resume_info.clean_shutdown and not log.resume_info.rebuilt
    assert log.resume_info.completed == tuple(camp["test_ids"](5))
    log.close()


def test_incomplete_test_moves_to_attempts(tmp_path: Path) -> None:
    log = CampaignLog.create(tmp_path / "a.h5")
    t = np.arange(6.0)
    log.start_test(TestSetpoint("A", 0.2, 1, 0.01))
    log.append_block(SampleBlock(t, t, t))
    log.add_cycle(CycleRecord("A", 0, t, t, t, t, t, 1.0, 0.2))
    log.add_event(EventRecord(1.0, "trip", "force 5100 N > 5000 N", "A"))
    log.end_test("A", False, reason="interlock trip")
    log.start_test(TestSetpoint("A", 0.2, 1, 0.01))  # the re-run: attempt 2
    log.close()  # closes with A in progress: ends incomplete
    with open_log(tmp_path / "a.h5") as r:
        assert r.tests(include_incomplete=True) == []
        a1, a2 = r.attempts()
        assert (a1.attempt, a1.status, a1.n_samples) == (1, "incomplete", 6)
        assert [e.kind for e in a1.events()] == ["trip"]
        assert (a2.attempt, a2.status, a2.n_samples) == (2, "incomplete", 0)


# ----------------------------------------------------------------------------- damaged files


def _reference_log(tmp_path: Path) -> Path:
    path = tmp_path / "ref" / "run.h5"
    path.parent.mkdir()
    camp["run"](LogSink.create(path, sync=False), 9)
    return path


def _copy(path: Path, dst: Path) -> Path:
    dst.mkdir()
    shutil.copy2(path, dst / path.name)
    shutil.copy2(journal_path(path), journal_path(dst / path.name))
    return dst / path.name


def test_damaged_hdf5_is_rebuilt_from_journal(tmp_path: Path) -> None:
    ref = _reference_log(tmp_path)
    for n, damage in enumerate(("garble", "truncate", "delete")):
        p = _copy(ref, tmp_path / f"c{n}")
        if damage == "garble":
            with open(p, "r+b") as fh:
                fh.write(os.urandom(2048))
        elif damage == "truncate":
            os.truncate(p, p.stat().st_size // 2)
        else:
            p.unlink()
        with open_log(p) as r:
            for i, v in enumerate(r.tests()):
                check_whole(v, 9, i)
            assert len(r.tests()) == camp["N_TESTS"]


def test_torn_journal_tail_recovers_exact_prefix(tmp_path: Path) -> None:
    ref = _reference_log(tmp_path)
    size = journal_path(ref).stat().st_size
    rng = np.random.default_rng(42)
    cuts = [*sorted(int(c) for c in rng.integers(60, size, 15)), size - 1]
    prev_cycles = -1
    for n, cut in enumerate(cuts):
        p = _copy(ref, tmp_path / f"cut{n}")
        os.truncate(journal_path(p), cut)
        log = CampaignLog.resume(p)
        info = log.resume_info
        assert info is not None and info.rebuilt
        if info.torn_bytes:
            assert info.torn_path is not None
            assert info.torn_path.stat().st_size == info.torn_bytes
            assert journal_path(p).stat().st_size > cut - info.torn_bytes  # + abort/session
        log.close()
        with open_log(p) as r:
            n_cycles = 0
            for v in r.tests():
                i = int(v.test_id.split("_T")[1])
                check_whole(v, 9, i)
                n_cycles += 4
            for v in r.attempts():  # the test cut short: every cycle it has is exact
                i = int(v.test_id.split("_T")[1])
                for c in v.cycles():
                    if c.index in {f.cycle_index for f in v.fits()}:
                        check_cycle(v, 9, i, c.index)
                n_cycles += len(v.cycles())
            assert n_cycles >= prev_cycles  # a longer journal never yields less
            prev_cycles = n_cycles
    assert prev_cycles == camp["N_TESTS"] * 4  # cutting into the close record loses nothing


# ----------------------------------------------------------------------------- sinks


def test_sinks_protocol_and_fanout(tmp_path: Path) -> None:
    class Boom(BaseSink):
        def on_cycle(self, cycle: CycleRecord) -> None:
            raise RuntimeError("view broke")

    errors: list[str] = []
    log_sink = LogSink.create(tmp_path / "a.h5")
    fan = Fanout([Boom(), log_sink], on_error=lambda s, m, e: errors.append(f"{m}: {e}"))
    assert isinstance(log_sink, Sink) and isinstance(fan, Sink)
    t = np.arange(8.0)
    fan.on_block(SampleBlock(t, t, t))  # between tests: not logged, counted
    assert log_sink.blocks_outside_tests == 1
    fan.on_test_start(TestSetpoint("A", 0.0, 1.0, 0.01))
    fan.on_block(SampleBlock(t, t, t))
    with pytest.raises(RuntimeError, match="view broke"):
        fan.on_cycle(CycleRecord("A", 0, t, t, t, t, t, 1.0, 0.0))
    fan.on_test_end("A", True)  # the log got the cycle although the first sink failed
    fan.close()
    assert errors == ["on_cycle: view broke"]
    with open_log(tmp_path / "a.h5") as r:
        assert r.completed_ids() == ("A",)


# ----------------------------------------------------------------------------- SIGKILL trials


def _read_lines(out: str) -> list[str]:
    return [ln for ln in out.splitlines() if ln]


@pytest.mark.timeout(120)
def test_sigkill_at_random_points(tmp_path: Path) -> None:
    """>= 20 seeded SIGKILLs of a real writer; after each, every reported cycle is intact."""
    rng = np.random.default_rng(20240605)
    kills, trials = 0, 0
    seed = 100
    log_path = tmp_path / f"c{seed}" / "run.h5"
    log_path.parent.mkdir()
    while kills < 22:
        trials += 1
        proc = subprocess.Popen(
            [sys.executable, "-c", CHILD_SRC, str(log_path), str(seed)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        )
        assert proc.stdout is not None and proc.stderr is not None
        assert proc.stdout.readline() == "R\n"
        delay = rng.uniform(0.0, 0.06) if rng.random() < 0.3 else rng.uniform(0.06, 0.5)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        rc = proc.wait(timeout=30)
        lines = _read_lines(proc.stdout.read())
        err = proc.stderr.read()
        proc.stdout.close()
        proc.stderr.close()
        if rc == 0:
            assert lines[-1] == "DONE", err
        else:
            assert rc == -signal.SIGKILL, err
            kills += 1
        reported: dict[str, set[int]] = {}  # cycles this child said were written
        for ln in lines:
            if ln.startswith("C "):
                _, tid, k = ln.split()
                reported.setdefault(tid, set()).add(int(k))
        ended = {ln.split()[1] for ln in lines if ln.startswith("E ")}

        # check a copy, so the next child recovers the log exactly as the kill left it
        check = _copy(log_path, tmp_path / f"check{trials}")
        with open_log(check) as r:
            for v in r.tests(include_incomplete=True):
                i = int(v.test_id.split("_T")[1])
                cache: dict[str, Any] = {}
                for k in reported.get(v.test_id, set()):
                    check_cycle(v, seed, i, k, cache)
                if v.complete:
                    check_whole(v, seed, i)
                else:
                    assert v.test_id not in ended
        log = CampaignLog.resume(check)
        info = log.resume_info
        assert info is not None
        assert len(info.discarded) <= 1
        for d in info.discarded:  # the test cut short is not complete, and will be re-run
            assert d.test_id not in info.completed and d.test_id not in ended
        camp["run"](LogSink(log), seed)  # completing via resume: each test exactly once
        with open_log(check) as r:
            views = r.tests(include_incomplete=True)
            assert [v.test_id for v in views] == camp["test_ids"](seed)
            for i, v in enumerate(views):
                check_whole(v, seed, i)
        shutil.rmtree(check.parent)

        if rc == 0:  # this campaign finished: start another one
            seed += 1
            log_path = tmp_path / f"c{seed}" / "run.h5"
            log_path.parent.mkdir()
    assert kills >= 20
    # a fresh, unkilled process resumes the last campaign and finishes it: each test once
    r = run_child(CHILD_SRC, str(log_path), str(seed))
    assert r.returncode == 0 and r.stdout.splitlines()[-1] == "DONE", r.stderr
    with open_log(log_path) as rd:
        views = rd.tests(include_incomplete=True)
        assert [v.test_id for v in views] == camp["test_ids"](seed)
        for i, v in enumerate(views):
            check_whole(v, seed, i)
        assert all(not a.complete for a in rd.attempts())
