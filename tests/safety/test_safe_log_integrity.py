"""Issue 13 items 5-6 (+ the journal's keeping, issue 10): no good data dropped or changed.

A log of 8 complete tests is written through the real writer; then one bit of its journal is
flipped, or bytes of its HDF5 file are overwritten, as the issue's reproductions did.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from rig.cli import main
from rig.core.errors import LogError
from rig.core.records import CycleRecord, FitRecord, SampleBlock
from rig.log import CampaignLog, TestSetpoint, drop_journal, journal_path, open_log

N_TESTS, N_CYC, N = 8, 3, 400


def write_log(path: Path) -> None:
    log = CampaignLog.create(path, campaign_config='name = "x"\n', sync=False)
    for i in range(N_TESTS):
        tid = f"T{i}"
        log.start_test(TestSetpoint(tid, 0.1 * i, 1.0 + i, 0.02))
        for k in range(N_CYC):
            rng = np.random.default_rng([i, k])
            t = 10.0 * i + (k * N + np.arange(N)) / 1000.0
            x, F, current = (rng.standard_normal(N) for _ in range(3))
            log.append_block(SampleBlock(t, x, F, current, None, seq0=k * N))
            log.add_cycle(CycleRecord(tid, k, t, x, x, x, F, 1.0 + i, 0.1 * i))
            log.add_fit(FitRecord(tid, k, 1.0, 2.0, 3.0, 4.0,
                                  {"nvep": {"params": {"a": float(k)}, "force_error": 0.01,
                                            "converged": True}}))
        log.end_test(tid, True)
    log.close()


def digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture
def log(tmp_path: Path) -> Path:
    path = tmp_path / "log" / "run.h5"
    path.parent.mkdir()
    write_log(path)
    return path


def flip_bit_mid_journal(path: Path) -> int:
    j = journal_path(path)
    data = bytearray(j.read_bytes())
    at = len(data) // 4  # a quarter in: most of the campaign lies after it
    data[at] ^= 0x10
    j.write_bytes(bytes(data))
    return at


def test_a_flipped_bit_mid_journal_is_corruption_and_nothing_is_written(
        log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    flip_bit_mid_journal(log)
    before = digest(log.parent)
    with pytest.raises(LogError, match=r"journal corrupt at byte \d+ .* intact frame\(s\) after"):
        open_log(log)
    with pytest.raises(LogError, match="journal corrupt"):
        CampaignLog.resume(log)
    # the read-only dry run, export and a real resume: one line, exit 2, nothing changed
    for args in (["run", "--resume", str(log), "--dry-run"],
                 ["export", str(log), "--out", str(log.parent / "csv")],
                 ["run", "--resume", str(log)]):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "journal corrupt" in err and "Traceback" not in err, err
        assert digest(log.parent) == before
        assert sorted(p.name for p in log.parent.iterdir()) == ["run.h5", "run.h5.journal"]


def test_a_reader_never_rewrites_a_stale_log(log: Path) -> None:
    with h5py.File(log, "r+") as f:  # stale: the HDF5 file lost the last test's end
        del f["tests/T7"]
    before = digest(log.parent)
    with open_log(log) as r:
        assert r.completed_ids() == tuple(f"T{i}" for i in range(N_TESTS))
        assert "read from the journal" in r.note
    assert digest(log.parent) == before


def overwrite_raw_bytes(path: Path, tests: list[str]) -> None:
    """Overwrite 64 bytes inside the raw F_N data of some tests, in place (bit rot)."""
    offsets = []
    with h5py.File(path, "r") as f:
        for tid in tests:
            ds = f[f"tests/{tid}/raw/F_N"]
            offsets.append(ds.id.get_chunk_info(0).byte_offset)
    with open(path, "r+b") as fh:
        for off in offsets:
            fh.seek(off + 64)
            fh.write(b"\x7f" * 64)


def test_damaged_hdf5_data_are_read_from_the_journal_copies(log: Path) -> None:
    with open_log(log) as r:
        want = {v.test_id: v.raw().F_N.copy() for v in r.tests()}
    overwrite_raw_bytes(log, ["T2", "T5"])
    before = digest(log.parent)
    with open_log(log) as r:
        assert "fail their checksums" in r.note
        assert r.damaged() == {}
        for v in r.tests():
            assert np.array_equal(v.raw().F_N, want[v.test_id])
    assert digest(log.parent) == before


def test_without_its_journal_a_damaged_log_names_the_tests_and_exports_nothing(
        log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert drop_journal(log) > 0 and not journal_path(log).exists()
    overwrite_raw_bytes(log, ["T2", "T5"])
    with open_log(log) as r:
        assert set(r.damaged()) == {"T2", "T5"}
        assert r.damaged()["T2"] == ["raw/F_N"]
    out = log.parent / "csv"
    assert main(["export", str(log), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "the data of 2 test(s) differ from the checksums" in err and "T2 (raw/F_N)" in err
    assert not out.exists()


def test_the_journal_is_dropped_only_when_it_holds_nothing_more(log: Path,
                                                               tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(log.parent, copy)
    # a campaign in progress (no close record) keeps its journal
    live = tmp_path / "live.h5"
    w = CampaignLog.create(live, sync=False)
    w.start_test(TestSetpoint("A", 0.0, 1.0, 0.01))
    w.commit()
    with pytest.raises(LogError, match="in use by another running rig process"):
        drop_journal(live)
    w.close()
    # a writer killed mid-test: no close record
    j = journal_path(live)
    data = j.read_bytes()
    w2 = CampaignLog.resume(live)
    w2.start_test(TestSetpoint("B", 0.0, 1.0, 0.01))
    w2.commit()
    killed = j.read_bytes()
    w2.close()
    j.write_bytes(killed)
    assert len(killed) > len(data)
    with pytest.raises(LogError, match="did not end cleanly"):
        drop_journal(live)
    # an HDF5 file that disagrees with the journal keeps it
    overwrite_raw_bytes(copy / "run.h5", ["T1"])
    with pytest.raises(LogError, match="does not match it"):
        drop_journal(copy / "run.h5")
    assert journal_path(copy / "run.h5").exists()
    size = journal_path(log).stat().st_size
    assert drop_journal(log) == size
    with open_log(log) as r:
        assert len(r.tests()) == N_TESTS and r.damaged() == {}
