"""The report's inputs: a campaign log or recordings, analysed and fitted test by test."""

from __future__ import annotations

import math
import os
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.analysis.pipeline import (
    TestAnalysis,
    analyse_recording,
    fit_test,
    prepare_test,
)
from rig.analysis.validation import ValidationStudy
from rig.analysis.validation import validation_study as predict_validation
from rig.core.errors import InputError, RecordingError
from rig.core.records import EventRecord
from rig.inputs import is_campaign_log, read_inputs
from rig.log import ConfigSnapshot, TestView, open_log
from rig.recording import Recording


@dataclass(frozen=True)
class LoggedTest:
    """One test of a campaign log as the campaign record shows it."""

    test_id: str
    status: str
    attempt: int
    current_a: float
    frequency_hz: float
    amplitude_m: float
    n_samples: int
    n_cycles: int
    n_fits: int
    lost_frames: int
    crc_errors: int
    temperature_c: tuple[float, float, float] | None  # mean, min, max over the raw samples
    n_events: int
    online_ceq: float | None = None  # mean Ceq of the on-line per-cycle fits in the log


@dataclass(frozen=True)
class CampaignRecord:
    """What a campaign log says about how the campaign went."""

    path: str
    config: ConfigSnapshot
    tests: tuple[LoggedTest, ...]  # complete tests, in run order
    incomplete: tuple[LoggedTest, ...]  # cut short (in /tests) and discarded attempts
    events: tuple[EventRecord, ...]  # campaign and test events, by wall time


@dataclass(frozen=True)
class DataSet:
    """Recordings to analyse, from a log or from files."""

    path: str
    kind: str  # "log" or "recordings"
    recordings: tuple[Recording, ...]
    unreadable: tuple[tuple[str, str], ...]  # (source, reason) of files that could not be read
    record: CampaignRecord | None = None


def _logged(view: TestView) -> LoggedTest:
    raw = view.raw()
    temp = None
    if raw.T_C is not None and np.any(np.isfinite(raw.T_C)):
        temp = (float(np.nanmean(raw.T_C)), float(np.nanmin(raw.T_C)), float(np.nanmax(raw.T_C)))
    blocks = view.blocks()
    sp = view.setpoint
    fits = view.fits()
    ceqs = [f.Ceq_Ns_m for f in fits if math.isfinite(f.Ceq_Ns_m)]
    return LoggedTest(
        test_id=view.test_id, status=view.status, attempt=view.attempt, current_a=sp.current_a,
        frequency_hz=sp.frequency_hz, amplitude_m=sp.amplitude_m, n_samples=len(raw),
        n_cycles=len(view.cycles()), n_fits=len(fits),
        lost_frames=int(np.sum(blocks.lost_frames)), crc_errors=int(np.sum(blocks.crc_errors)),
        temperature_c=temp, n_events=len(view.events()),
        online_ceq=statistics.fmean(ceqs) if ceqs else None,
    )


def campaign_record(path: str | os.PathLike[str]) -> CampaignRecord:
    """What a campaign log says about how its campaign went (its tests' samples not read)."""
    with open_log(path) as reader:
        reader.check_intact()
        views = reader.tests(include_incomplete=True)
        complete = [v for v in views if v.complete]
        events = list(reader.events())
        for v in [*views, *reader.attempts()]:
            events.extend(v.events())
        return CampaignRecord(
            path=str(path), config=reader.config,
            tests=tuple(_logged(v) for v in complete),
            incomplete=tuple(_logged(v) for v in [*(v for v in views if not v.complete),
                                                   *reader.attempts()]),
            events=tuple(sorted(events, key=lambda e: e.t_wall)),
        )


def load_data(path: str | os.PathLike[str]) -> DataSet:
    """The recordings of a campaign log, an export, a folder or one recording file.

    The recordings are read as ``rig fit`` and ``rig diagnose`` read them
    (:func:`rig.inputs.read_inputs`); a campaign log named on its own adds its campaign record.
    Files of a folder that cannot be read are listed in ``unreadable``; a file named on its own
    that cannot be read is an error.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{path}: no such file or folder")
    inputs = read_inputs([p])
    bad = tuple((s["source"], s["reason"]) for s in inputs.skipped)
    if not is_campaign_log(p):
        return DataSet(str(path), "recordings", tuple(inputs.recordings), bad)
    if not inputs.recordings:
        raise InputError(f"{path}: the campaign log holds no complete test")
    return DataSet(str(path), "log", tuple(inputs.recordings), bad, campaign_record(p))


def analyse_data(
    data: DataSet, models: Sequence[str], offset: bool = True, fit: bool = True,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[TestAnalysis], list[tuple[str, str]]]:
    """Analyse (and fit, unless ``fit`` is false) every recording as ``rig fit`` does.

    Returns the tests and the (source, reason) of every recording that is not a sinusoidal test.
    A single file named on its own that is not one is an error.
    """
    tests: list[TestAnalysis] = []
    skipped = list(data.unreadable)
    single = (data.kind == "recordings" and not Path(data.path).is_dir()
              and len(data.recordings) == 1)
    for k, rec in enumerate(data.recordings):
        if progress is not None:
            progress(f"{'fitting' if fit else 'preparing'} {k + 1}/{len(data.recordings)}: "
                     f"{Path(rec.source).name}")
        try:
            tests.append(analyse_recording(rec, models, offset) if fit else prepare_test(rec))
        except RecordingError as err:
            if single:
                raise
            skipped.append((rec.source, err.problem))
    return tests, skipped


def _fit_one(task: tuple[int, TestAnalysis, tuple[str, ...], bool]) -> TestAnalysis:
    _, t, models, offset = task
    return fit_test(t, models, offset)


def fit_tests(
    prepared: Sequence[TestAnalysis], models: Sequence[str], offset: bool = True,
    workers: int | None = None, progress: Callable[[str], None] | None = None,
) -> list[TestAnalysis]:
    """Fit prepared tests on the executor of ``rig fit`` (:mod:`rig.executor`), in their order.

    ``workers`` as ``rig fit --workers`` (default: the cores, a pool from 8 tests on); the
    results are the serial ones whatever the number of workers.
    """
    from rig.executor import make_executor

    say = progress or (lambda _msg: None)
    done: dict[int, TestAnalysis] = {}
    tasks = ((k, t, tuple(models), offset) for k, t in enumerate(prepared))
    with make_executor(workers, tests=len(prepared)) as ex:
        for task, res, err in ex.run(_fit_one, tasks):
            if err is not None or res is None:
                raise err or RuntimeError("no result")
            done[task[0]] = res
            say(f"fitted {len(done)}/{len(prepared)}: {test_name(res)}")
    return [done[k] for k in range(len(prepared))]




def test_name(t: TestAnalysis) -> str:
    """Short name of a test: its file name, or its name within a log (``LOG:test_id``)."""
    p = Path(t.source)
    if p.is_file() or ":" not in t.source:
        return p.name
    return t.source.rsplit(":", 1)[-1]




def validation_study(
    ident: Sequence[TestAnalysis], val: DataSet, models: Sequence[str],
    progress: Callable[[str], None] | None = None,
) -> ValidationStudy:
    """Analyse the validation set and predict it (:mod:`rig.analysis.validation`)."""
    tests, skipped = analyse_data(val, (), fit=False, progress=progress)
    return predict_validation(ident, tests, models, val.path, skipped)
