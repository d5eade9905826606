"""rig fit on an archive: the local pool and Dask give the serial results; JSONL, resume, failures.

Real parts: spawned worker processes, a dask.distributed LocalCluster (2 worker processes on
127.0.0.1, closed at the end), a campaign log written by the real log sink, nested folders.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rig.analysis.models import Motion, nvep
from rig.cli import main
from rig.core.records import CycleRecord, SampleBlock
from rig.executor import PoolExecutor, SerialExecutor, make_executor
from rig.inputs import Skipped, Source, iter_sources
from rig.log import TestSetpoint
from rig.recording import write_recording
from rig.sinks import LogSink

MODELS = "bingham,hysteretic_biviscous,nvep"
FS = 1000.0
X0 = 0.0254


def nvep_force(t: np.ndarray, current: float, freq: float, seed: int) -> tuple[Motion, Any]:
    w = 2 * math.pi * freq
    m = Motion(t, X0 * np.sin(w * t), X0 * w * np.cos(w * t), -X0 * w * w * np.sin(w * t))
    p = {"Kve": 2e4, "Cve": 3e3, "Cvi": 1000 + 1500 * current, "Fc": 80 + 1200 * current,
         "vy": 0.03, "eps_y": 0.005, "eps_c": 0.004}
    return m, nvep(m, p) + np.random.default_rng(seed).normal(0, 5, len(t))


def write_csv(folder: Path, current: float, freq: float, seed: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(0, 4 / freq, 1 / FS)
    m, F = nvep_force(t, current, freq, seed)
    return write_recording(folder / f"I{current:.1f}_f{freq:.2f}.csv", t,
                           {"x_mm": m.x * 1e3, "F_N": F},
                           {"frequency_Hz": freq, "current_A": current, "amplitude_mm": 25.4})


def write_log(path: Path, tests: list[tuple[str, float, float]]) -> None:
    """A campaign log from the real sink: 6 cycles per test, cycles 1..5 recorded."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sink = LogSink.create(path, sync=False)
    for n, (tid, cur, f) in enumerate(tests):
        sink.on_test_start(TestSetpoint(tid, cur, f, X0))
        t = 100.0 * n + np.arange(round(6 * FS / f)) / FS
        m, F = nvep_force(t, cur, f, 50 + n)
        current = np.full(len(t), cur)
        for a in range(0, len(t), 137):
            s = slice(a, a + 137)
            sink.on_block(SampleBlock(t[s], m.x[s], F[s], current[s], current[s] * 0 + 25.0))
        per = round(FS / f)
        for k in range(1, 6):
            s = slice(k * per, (k + 1) * per)
            sink.on_cycle(CycleRecord(tid, k, t[s], m.x[s], m.v[s], m.v[s], F[s], f, cur))
        sink.on_test_end(tid, True)
    sink.close()


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Nested folders: 4 recording CSVs, one not sinusoidal, and a campaign log of 2 tests."""
    root = tmp_path_factory.mktemp("archive")
    for k, (batch, cur, f) in enumerate([("batch1", 0.0, 1.5), ("batch1", 0.5, 2.5),
                                         ("batch2/hot", 0.0, 2.5), ("batch2/hot", 0.5, 1.5)]):
        write_csv(root / batch, cur, f, k)
    noise = np.random.default_rng(3).normal(0, 1, 2000)
    write_recording(root / "batch2" / "drift.csv", np.arange(2000) / FS,
                    {"x_mm": np.cumsum(noise) * 0.01, "F_N": noise}, {})
    write_log(root / "logs" / "campaign.h5", [("I0.2_f2", 0.2, 2.0), ("I0.8_f2", 0.8, 2.0)])
    return root


def no_timing(text: str) -> str:
    return re.sub(r'"time_s": [-+0-9.eE]+', '"time_s": 0', text)


@pytest.fixture(scope="module")
def serial(archive: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("serial") / "fit.json"
    assert main(["fit", str(archive), "--models", MODELS, "--workers", "1", "--json", str(out),
                 "--quiet"]) == 0
    text = out.read_text()
    return {"text": text, "doc": json.loads(text)}


def test_archive_is_listed_lazily_and_recursively(archive: Path) -> None:
    items = iter_sources([archive], recursive=True)
    first = next(items)  # nothing beyond the first folder has been looked at yet
    assert isinstance(first, Source) and "batch1" in first.path
    rest = list(items)
    labels = [s.label for s in [first, *rest] if isinstance(s, Source)]
    assert len(labels) == 7 and len(set(labels)) == 7
    assert [s.kind for s in [first, *rest] if isinstance(s, Source)].count("log") == 2
    assert labels[-2:] == [f"{archive}/logs/campaign.h5:I0.2_f2",
                           f"{archive}/logs/campaign.h5:I0.8_f2"]
    assert not any(isinstance(s, Skipped) for s in rest)
    # not recursive: the top folder alone holds nothing rig reads
    with pytest.raises(Exception, match="folder holds nothing rig reads"):
        list(iter_sources([archive]))


def test_serial_fit_of_the_archive(serial: dict[str, Any], archive: Path) -> None:
    doc = serial["doc"]
    assert len(doc["tests"]) == 6  # 4 CSVs and the log's 2 tests; drift.csv is not sinusoidal:
    assert doc["skipped"] == []    # it holds motion, so it is fitted in the time domain
    assert [r["source"] for r in doc["records"]] == [str(archive / "batch2" / "drift.csv")]
    for t in doc["tests"]:
        nv = t["models"]["nvep"]
        assert nv["converged"] and nv["force_error"] < 0.01, t["source"]
    log_tests = [t for t in doc["tests"] if ".h5:" in t["source"]]
    assert [round(t["current_A"], 6) for t in log_tests] == [0.2, 0.8]


def test_pool_gives_the_serial_json_byte_for_byte_and_jsonl_resumes(
        serial: dict[str, Any], archive: Path, tmp_path: Path) -> None:
    out, js = tmp_path / "fit.jsonl", tmp_path / "fit.json"
    assert main(["fit", str(archive), "--models", MODELS, "--workers", "2", "--json", str(js),
                 "--jsonl", str(out), "--quiet"]) == 0
    text = js.read_text()
    assert text != serial["text"]  # the timing fields differ ...
    assert no_timing(text) == no_timing(serial["text"])  # ... and nothing else
    # one line per test, as the results arrived: the --json entries, and the record
    want = {t["source"]: no_timing(json.dumps(t)) for t in serial["doc"]["tests"]}
    lines = out.read_text().splitlines()
    assert len(lines) == 7
    got = [json.loads(ln) for ln in lines]
    assert {g["source"]: no_timing(json.dumps(g)) for g in got if "models" in g} == want
    assert [g["source"] for g in got if "record" in g] == [str(archive / "batch2" / "drift.csv")]
    # an interrupted run: five lines and half of the sixth; resume runs the rest, once each
    out.write_text("\n".join(lines[:5]) + "\n" + lines[5][:50], encoding="utf-8")
    assert main(["fit", str(archive), "--models", MODELS, "--workers", "1", "--jsonl", str(out),
                 "--resume", "--quiet"]) == 0
    again = [json.loads(ln) for ln in out.read_text().splitlines()]
    assert again[:5] == got[:5]
    assert sorted(g["source"] for g in again) == sorted(g["source"] for g in got)
    assert {g["source"]: no_timing(json.dumps(g)) for g in again if "models" in g} == want
    # without --resume an existing output is refused, and left as it was
    before = out.read_bytes()
    assert main(["fit", str(archive), "--jsonl", str(out), "--quiet"]) == 2
    assert out.read_bytes() == before


def test_executors_report_a_failing_task_and_go_on(tmp_path: Path) -> None:
    from scale_helpers import square_fail_or_die

    # in the pool task 5 kills its worker process (once): the pool restarts and the tasks in
    # flight run again; task 3 raises: it is reported and the others go on
    for ex in (SerialExecutor(), PoolExecutor(2)):
        marker = tmp_path / f"died-{ex.name}"
        if ex.name == "serial":
            marker.write_text("not here")  # os._exit would end pytest itself
        with ex:
            got = [(i[0], r, e) for i, r, e in ex.run(square_fail_or_die,
                                                      [(k, str(marker)) for k in range(10)])]
        assert marker.read_text() == ("not here" if ex.name == "serial" else "died")
        assert sorted(i for i, _, _ in got) == list(range(10)), ex.name  # no loss, no double
        assert {i: r for i, r, e in got if e is None} == {i: i * i for i in range(10) if i != 3}
        err = next(e for i, _, e in got if i == 3)
        assert isinstance(err, ValueError) and "three is refused" in str(err)


def test_default_workers_and_bad_values(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RIG_SCHEDULER", "tcp://127.0.0.1:9")  # --workers wins over it
    assert make_executor(1).name == "serial"
    monkeypatch.delenv("RIG_SCHEDULER")
    assert make_executor(tests=3).name == "serial"  # a handful of tests: no pool to start
    assert make_executor(1).name == "serial"
    pool = make_executor(tests=100)
    assert pool.workers == min(len(os.sched_getaffinity(0)), 100)
    pool.close()
    assert main(["fit", ".", "--workers", "0"]) == 2


def test_dask_cluster_with_a_worker_killed_mid_run(serial: dict[str, Any], archive: Path,
                                                   tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    paths = [archive / "batch1", archive / "logs"]  # 4 tests: both workers stay busy
    want = {t["source"]: no_timing(json.dumps(t)) for t in serial["doc"]["tests"]
            if any(t["source"].startswith(str(p)) for p in paths)}
    assert len(want) == 4
    out = tmp_path / "fit.jsonl"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        client.wait_for_workers(2)
        rc: list[int] = []
        run = threading.Thread(target=lambda: rc.append(main(
            ["fit", *map(str, paths), "--models", MODELS, "--scheduler", cluster.scheduler_address,
             "--jsonl", str(out), "--quiet"])))
        run.start()
        try:
            deadline = time.monotonic() + 120
            while not (out.exists() and out.read_text().count("\n") >= 1):  # the 1st result
                assert run.is_alive() and time.monotonic() < deadline, "no result from Dask"
                time.sleep(0.05)
            busy = [w for w, keys in client.processing().items() if keys]
            assert busy, "a test left in flight"  # 3 of the 4 tests are still to come
            victim = client.run(os.getpid, workers=busy[:1])[busy[0]]
            os.kill(victim, signal.SIGKILL)  # a worker dies while it fits a test
        finally:
            run.join(timeout=180)
        assert rc == [0]
        client.wait_for_workers(2)
        assert victim not in set(client.run(os.getpid).values())  # the nanny restarted it

        def retried(dask_scheduler: Any) -> int:
            starts: dict[Any, int] = {}
            for tr in dask_scheduler.transition_log:
                if tr.finish == "processing":
                    starts[tr.key] = starts.get(tr.key, 0) + 1
            return sum(1 for n in starts.values() if n > 1)

        assert client.run_on_scheduler(retried) >= 1  # Dask ran a task again
    lines = [json.loads(ln) for ln in out.read_text().splitlines()]
    assert len(lines) == 4 and len({g["source"] for g in lines}) == 4  # none lost or doubled
    assert {g["source"]: no_timing(json.dumps(g)) for g in lines} == want
