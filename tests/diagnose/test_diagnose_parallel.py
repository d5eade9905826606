"""``rig diagnose --workers 2`` gives the report of ``--workers 1``, number for number.

The per-test refits behind the baseline, every candidate's profile and every refit run on a
pool of two spawned processes (:mod:`rig.diagnose.parallel`); the JSON reports of the two runs
are compared whole, apart from the fields that are timings.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from dg_scenarios import MAGNITUDES, Scenario, record

from rig.cli import main

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

TIMING_KEYS = {"time_s", "elapsed_s", "seconds"}


def _no_timing(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _no_timing(v) for k, v in doc.items() if k not in TIMING_KEYS}
    if isinstance(doc, list):
        return [_no_timing(v) for v in doc]
    return doc


def test_two_workers_give_the_serial_report(tmp_path: Path) -> None:
    # a grid candidate (the delay) and a linear one (the gas spring) hidden together: the
    # profiles, the polish sweep and the bootstrap all run on the pool
    sc = Scenario({"sensor_delay": dict(MAGNITUDES["sensor_delay"]["realistic"]),
                   "accumulator": dict(MAGNITUDES["accumulator"]["realistic"])}, 47)
    ident, val = record(sc, tmp_path / "ident"), record(sc, tmp_path / "val", validation=True)
    docs = []
    for n in (1, 2):
        out = tmp_path / f"w{n}.json"
        assert main(["diagnose", str(ident), "--validate", str(val), "--workers", str(n),
                     "--json", str(out), "--quiet"]) == 0
        docs.append(json.loads(out.read_text()))
    serial, pooled = docs
    assert sorted(e["name"] for e in serial["effects"]) == ["accumulator", "sensor_delay"]
    assert _no_timing(pooled) == _no_timing(serial)


def test_workers_must_be_positive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["diagnose", str(tmp_path), "--workers", "0", "--quiet"]) == 2
    assert "--workers: expected a positive number of workers, got 0" in capsys.readouterr().err


def test_an_error_after_the_pool_started_stops_its_workers() -> None:
    # a user mistake found while the tests are read (the workers are still importing the
    # diagnosis) ends the command at once: the workers are terminated, not waited for
    import signal

    from rig.diagnose import parallel

    with pytest.raises(ValueError, match="a mistake"):
        with parallel.case_pool(2):
            pool = parallel._pool
            assert pool is not None
            procs = list(pool.ex._pool._processes.values())  # type: ignore[union-attr]
            assert len(procs) == 2
            raise ValueError("a mistake")
    assert parallel._pool is None
    assert [p.exitcode for p in procs] == [-signal.SIGTERM] * 2
