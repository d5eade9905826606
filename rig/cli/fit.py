"""``rig fit PATH... [--models ...] [--json OUT] [--csv OUT] [--validate PATH...]``."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rig.core.errors import InputError, RecordingError
from rig.core.files import check_outputs, json_safe, write_text_atomic

if TYPE_CHECKING:
    from collections.abc import Callable

    from rig.executor import Executor


def register(sub: Any) -> None:
    """Add ``rig fit``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "fit", help="identify the damper models on recorded sinusoidal tests",
        description="Identify equivalent damping, complex stiffness and the damper models on "
        "recorded tests (files, or archives of nested folders), on every core or on a Dask "
        "cluster.",
    )
    p.add_argument("paths", nargs="+", metavar="PATH",
                   help="recording CSVs, campaign logs, rig exports, or folders of them (walked "
                        "with their sub-folders)")
    p.add_argument("--models", default="all",
                   help="comma-separated models (bingham, biviscous, hysteretic_biviscous, nvep, "
                        "bouc_wen) or 'all' or 'paper' (the four of the paper); default all")
    p.add_argument("--json", metavar="OUT", help="write the results as JSON")
    p.add_argument("--csv", metavar="OUT", help="write one row per test and model as CSV")
    p.add_argument("--validate", nargs="+", metavar="PATH",
                   help="validation recordings: predict them from parameters interpolated over "
                        "current x frequency (paper section XI)")
    p.add_argument("--no-offset", action="store_true",
                   help="do not fit a force offset (the load cell is tared exactly)")
    p.add_argument("--force", action="store_true", help="overwrite existing --json/--csv files")
    p.add_argument("--quiet", action="store_true",
                   help="no table on the terminal (and no progress bar)")
    p.add_argument("--show-skipped", action="store_true",
                   help="with --quiet: still list the files passed over, with the reason")
    p.add_argument("--workers", type=int, metavar="N",
                   help="fit the tests in N local processes (default: the cores this process "
                        "may use; 1: one after the other in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the tests on a dask.distributed cluster (e.g. tcp://host:8786; "
                        "default $RIG_SCHEDULER); recordings are read where a task runs when "
                        "every worker sees the same PATHs, else their arrays are sent")
    p.add_argument("--jsonl", metavar="OUT",
                   help="stream one JSON line per test to OUT as results arrive (in completion "
                        "order; fitted tests, skipped ones with 'skipped', failed with 'error')")
    p.add_argument("--resume", action="store_true",
                   help="with --jsonl: append to OUT, skipping the tests already in it")
    p.add_argument("--summary", action="store_true",
                   help="print a Markdown summary: mean force and damping error per model, "
                        "zero-field and field tests apart (the paper's Figs 14-15)")
    p.set_defaults(func=run)


def parse_models(text: str) -> tuple[str, ...]:
    """Model names from the --models option."""
    from rig.analysis.models import MODELS, PAPER_MODELS
    from rig.analysis.pipeline import ALL_MODELS

    if text == "all":
        return ALL_MODELS
    if text == "paper":
        return PAPER_MODELS
    names = tuple(m.strip() for m in text.split(",") if m.strip())
    bad = [m for m in names if m not in MODELS and m != "spencer"]  # spencer: records only
    if bad or not names:
        raise InputError(
            f"--models: unknown model {', '.join(repr(b) for b in bad) or '(none given)'} "
            f"(expected some of {', '.join(MODELS)}, or 'all' or 'paper')"
        )
    return names


@dataclass(frozen=True)
class FitTask:
    """One test to fit: where to read it (or its arrays, when the worker cannot read the path)."""

    index: int  # position in the listing: results are put back in this order
    source: Any  # rig.inputs.Source
    models: tuple[str, ...]
    offset: bool
    recording: Any = None  # rig.recording.Recording, shipped only when needed
    records: bool = True  # a non-periodic recording with motion is fitted in the time domain


@dataclass(frozen=True)
class FitOutcome:
    """What a task sends back: a test without its sample arrays, or why it was skipped."""

    index: int
    label: str
    test: Any = None  # rig.analysis.pipeline.TestAnalysis, motion and force emptied
    skipped: str | None = None
    explicit: bool = False
    record: dict[str, Any] | None = None  # the ``records`` entry of a non-periodic record


def fit_task(task: FitTask) -> FitOutcome:
    """Read (where this runs) and analyse one test; a worker runs this."""
    import dataclasses

    import numpy as np

    from rig.analysis.models import MODELS, Motion
    from rig.analysis.pipeline import analyse_recording
    from rig.inputs import read_source

    src = task.source
    try:
        rec = task.recording if task.recording is not None else read_source(src)
    except RecordingError as err:  # a file named on its own must be readable
        return FitOutcome(task.index, src.label, skipped=err.problem, explicit=src.named)
    if rec.source != src.label:  # read by absolute path on a cluster: keep the user's name
        rec = dataclasses.replace(rec, source=src.label)
    sine_models = tuple(m for m in task.models if m in MODELS)
    try:
        test = analyse_recording(rec, sine_models, task.offset)
    except RecordingError as err:  # ... and, holding one recording, a sinusoidal test
        problem = err.problem
        if task.records:  # or a non-periodic record with motion: fitted in the time domain
            from rig.analysis.records import condition, fit_record_entry

            try:
                entry = fit_record_entry(condition(rec), task.models, task.offset)
            except RecordingError as err2:
                problem = f"not a sinusoidal test, nor a record: {err2.problem}"
            else:
                return FitOutcome(task.index, src.label, record=entry)
        return FitOutcome(task.index, src.label, skipped=problem, explicit=src.explicit)
    empty = np.empty(0)
    light = dataclasses.replace(test, motion=Motion(empty, empty, empty, empty), F=empty)
    return FitOutcome(task.index, src.label, test=light)


@dataclass
class FitRun:
    """The results of ``rig fit`` over every source, in listing order."""

    tests: list[Any] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    failed: list[dict[str, str]] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)  # non-periodic records
    done: int = 0  # tests fitted in this run (kept or not)
    resumed: int = 0  # tests found in the --jsonl output and not run again
    executor: str = ""


def test_line(test: Any) -> str:
    """The ``--jsonl`` line of a fitted test (the ``--json`` entry on one line)."""
    return json.dumps(json_safe(test.to_json()))


def fit_sources(
    paths: list[str], models: tuple[str, ...], offset: bool,
    executor: Callable[[int], Executor[Any, Any]] | None = None, *,
    recursive: bool = False, progress: bool = False, keep: bool = True,
    done: frozenset[str] = frozenset(), on_line: Any = None,
) -> FitRun:
    """Fit every test named by ``paths`` on ``executor(number of tests)`` (serial when None).

    Sources are listed lazily (:func:`rig.inputs.iter_sources`), first only to count them (the
    progress bar's total), then as tasks with a bounded number in flight; a task reads its
    recording where it runs. ``done`` holds labels not to run again (resume); ``on_line(text)``
    receives one JSON line per test as results arrive; with ``keep`` the tests (without their
    arrays) are returned in listing order. A test named on its own that is not a sinusoidal
    test is an error; one found in a folder is skipped with its reason; a test whose task
    raises is reported in ``failed`` and does not stop the others.
    """
    from rig.executor import SerialExecutor
    from rig.inputs import Skipped, iter_sources

    out = FitRun()
    analysed_skips: dict[int, dict[str, str]] = {}
    with _Progress(progress) as bar:
        bar.step("listing the recordings")
        total = 0
        for item in iter_sources(paths, recursive):
            if isinstance(item, Skipped):
                out.skipped.append({"source": item.source, "reason": item.reason})
            elif item.label in done:
                out.resumed += 1
            else:
                total += 1
        with (executor or (lambda n: SerialExecutor()))(total) as ex:
            out.executor = ex.describe()
            _fit_all(ex, paths, models, offset, recursive, done, total, bar, out, keep,
                     analysed_skips, on_line)
    out.skipped += [analysed_skips[k] for k in sorted(analysed_skips)]
    return out


def _fit_all(ex: Executor[Any, Any], paths: list[str], models: tuple[str, ...], offset: bool,
             recursive: bool, done: frozenset[str], total: int, bar: _Progress, out: FitRun,
             keep: bool, analysed_skips: dict[int, dict[str, str]], on_line: Any) -> None:
    from rig.executor import SerialExecutor
    from rig.inputs import Source, iter_sources, read_source

    kept: dict[int, Any] = {}
    kept_records: dict[int, dict[str, Any]] = {}
    failed: dict[int, dict[str, str]] = {}  # in listing order at the end, as the serial run
    ship = not ex.local_files and not ex.sees(os.path.abspath(p) for p in paths)

    def tasks() -> Any:
        k = -1
        for item in iter_sources(paths, recursive):
            if not isinstance(item, Source) or item.label in done:
                continue
            k += 1
            rec = None
            if not ex.local_files:
                if ship:  # the workers cannot read our files: send the arrays
                    try:
                        rec = read_source(item)
                    except RecordingError as err:
                        if item.named:
                            raise
                        analysed_skips[k] = {"source": item.label, "reason": err.problem}
                        continue
                else:
                    item = dataclasses.replace(item, path=os.path.abspath(item.path))
            yield FitTask(k, item, models, offset, rec)

    if bar.enabled and isinstance(ex, SerialExecutor):
        from rig.analysis.warmup import warm_up

        bar.step("compiling the fitter (first run only)")
        from rig.analysis.models import MODELS

        warm_up(tuple(m for m in models if m in MODELS))
    bar.start(total, f"fitting on {ex.describe()}")
    for task, res, err in ex.run(fit_task, tasks()):  # type: FitTask, FitOutcome | None, BaseException | None
        label = task.source.label
        if err is not None or res is None:
            reason = f"{type(err).__name__}: {err}"
            failed[task.index] = {"source": label, "error": reason}
            line = json.dumps({"source": label, "error": reason})
        elif res.skipped is not None:
            if res.explicit:
                raise RecordingError(label, res.skipped)
            analysed_skips[res.index] = {"source": label, "reason": res.skipped}
            line = json.dumps({"source": label, "skipped": res.skipped})
        elif res.record is not None:
            out.done += 1
            line = json.dumps(json_safe({"source": label, "record": res.record}))
            kept_records[res.index] = res.record
        else:
            out.done += 1
            line = test_line(res.test)
            if keep:
                kept[res.index] = res.test
        if on_line is not None:
            on_line(line)
        bar.advance(Path(label).name)
    out.tests = [kept[k] for k in sorted(kept)]
    out.records = [kept_records[k] for k in sorted(kept_records)]
    out.failed += [failed[k] for k in sorted(failed)]


def analyse_paths(
    paths: list[str], models: tuple[str, ...], offset: bool, progress: bool = False
) -> tuple[list[Any], list[dict[str, str]]]:
    """Analyse every recording (:mod:`rig.inputs`) here, one after the other (``--workers 1``).

    A file named explicitly that cannot be analysed is an error. With ``progress`` a bar with
    the ETA is drawn on standard error while the tests are fitted (a terminal only).
    """
    run = fit_sources(paths, models, offset, progress=progress)
    if not run.tests:
        raise InputError("no sinusoidal test could be analysed in " + ", ".join(paths))
    return run.tests, run.skipped


class _Progress:
    """A rich progress bar with ETA on standard error, when it is a terminal and asked for."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self._bar: Any = None
        self._task: Any = None

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(TextColumn("rig fit {task.description:<40.40}"), BarColumn(),
                                 MofNCompleteColumn(), TimeElapsedColumn(),
                                 TextColumn("ETA"), TimeRemainingColumn(),
                                 console=Console(stderr=True), transient=True)
            self._bar.start()
            self._task = self._bar.add_task("", total=None)
        return self

    def step(self, what: str) -> None:
        """A preparation step (no test counted)."""
        if self._bar is not None:
            self._bar.update(self._task, description=what[:40])

    def start(self, total: int, what: str) -> None:
        """The tests begin: the clock (and so the ETA) starts here."""
        if self._bar is not None:
            self._bar.reset(self._task, total=total, description=what[:40])

    def advance(self, what: str) -> None:
        """One more test done."""
        if self._bar is not None:
            self._bar.update(self._task, advance=1, description=what[:40])

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()


def read_done(path: Path) -> frozenset[str]:
    """The sources already in a ``--jsonl`` output; a torn last line (a crash) is cut off."""
    if not path.exists():
        return frozenset()
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    done = set()
    for n, line in enumerate(data[:end].splitlines(), start=1):
        try:
            done.add(str(json.loads(line)["source"]))
        except (ValueError, KeyError, TypeError):
            raise InputError(f"{path}: line {n} is not a line of 'rig fit --jsonl' "
                             "(expected a JSON object with 'source')") from None
    if end < len(data):  # the line being written when the last run stopped
        with path.open("r+b") as fh:
            fh.truncate(end)
    return frozenset(done)


def run(args: argparse.Namespace) -> int:
    """Handler of ``rig fit``."""
    from rig.executor import make_executor

    models = parse_models(args.models)
    # every output checked before any input is read or anything written
    check_outputs([("--json", args.json), ("--csv", args.csv)], force=args.force)
    if args.resume and not args.jsonl:
        raise InputError("--resume: needs --jsonl OUT (the output to resume)")
    done: frozenset[str] = frozenset()
    jsonl = Path(args.jsonl) if args.jsonl else None
    if jsonl is not None:
        if args.resume:
            done = read_done(jsonl)
        elif jsonl.exists() and not args.force:
            raise InputError(f"{jsonl}: already exists (use --resume to continue it, or --force "
                             "to overwrite)")
    keep = jsonl is None or bool(args.json or args.csv or args.validate or args.summary)

    def executor(tests: int) -> Any:
        return make_executor(args.workers, args.scheduler, tests=tests)

    fh = None
    try:
        if jsonl is not None:
            fh = jsonl.open("a" if args.resume else "w", encoding="utf-8")

        def emit(line: str) -> None:
            assert fh is not None
            fh.write(line + "\n")
            fh.flush()

        res = fit_sources(args.paths, models, not args.no_offset, executor, recursive=True,
                          progress=not args.quiet, keep=keep, done=done,
                          on_line=emit if fh is not None else None)
    finally:
        if fh is not None:
            fh.close()
    for f in res.failed:
        print(f"rig fit: {f['source']}: failed: {f['error']}", file=sys.stderr)
    tests, skipped = res.tests, res.skipped
    if jsonl is not None and not keep:
        if not args.quiet:
            print(f"rig fit: {res.done} test(s) fitted, {len(skipped)} skipped, "
                  f"{len(res.failed)} failed, {res.resumed} already in {jsonl} "
                  f"({res.executor})")
        elif args.show_skipped and skipped:
            print_skipped(skipped)
        return 1 if res.failed else 0
    if not tests and not res.records and not res.resumed:
        raise InputError("no sinusoidal test could be analysed in " + ", ".join(args.paths))
    doc: dict[str, Any] = {"tests": [t.to_json() for t in tests], "skipped": skipped}
    if res.records:
        doc["records"] = res.records
    if res.failed:
        doc["failed"] = res.failed
    val_records: list[Any] = []
    if args.validate:
        val_skipped: list[dict[str, str]] = []
        doc["validation"] = validation(tests, args.validate, models, not args.no_offset,
                                       val_skipped, val_records)
        doc["validation_skipped"] = val_skipped
        skipped = skipped + val_skipped
        if val_records:
            from rig.analysis.records import predict_records, predictions_json

            vpred = predict_records(doc, val_records, models, not args.no_offset)
            doc["validation_records"] = predictions_json(*vpred)
    if args.json:
        write_text_atomic(args.json, json.dumps(json_safe(doc), indent=1) + "\n", args.force)
    if args.csv:
        write_text_atomic(args.csv, results_csv(tests), args.force)
    sine_models = tuple(m for m in models if m != "spencer")
    if not args.quiet:
        if tests:
            print_table(tests, sine_models, skipped, doc.get("validation"))
        if res.records or doc.get("validation_records"):
            from rig.cli.records import print_predictions, print_records

            print_records(doc.get("records", []))
            if val_records:
                print_predictions(*vpred)
    elif args.show_skipped and skipped:
        print_skipped(skipped)
    if args.summary and args.quiet and res.records:
        # a summary of a folder or log of records (programs, chirps): their time-domain fits,
        # which --quiet otherwise leaves out (it printed nothing for a log of program tests)
        from rig.cli.records import print_records

        print_records(doc.get("records", []))
    if args.summary and tests:
        from rig.report.records import force_velocity_markdown, force_velocity_points

        print(summary_markdown(tests, sine_models))
        print("\nForce-velocity curve (peak velocity [m/s] : peak force [N], per current):\n")
        print(force_velocity_markdown(force_velocity_points(tests)))
    return 1 if res.failed else 0


def summary_markdown(tests: list[Any], models: tuple[str, ...]) -> str:
    """Mean (sd) force error of eq (27) and damping error per model, by field group."""
    import statistics

    zero = 5e-3  # A: a commanded 0 A, whatever the monitor reads
    groups: dict[str, list[Any]] = {
        "zero field (I = 0)": [], "field (I > 0)": [], "current unknown": []}
    for t in tests:
        cur = t.current_setpoint_a
        key = ("current unknown" if cur is None
               else "zero field (I = 0)" if abs(cur) < zero else "field (I > 0)")
        groups[key].append(t)
    lines = ["| tests | n | " + " | ".join(models) + " |",
             "|---|---|" + "---|" * len(models)]
    for label, group in groups.items():
        if not group:
            continue
        for what, key in (("force error", "force_error"), ("damping error", "damping_error")):
            cells = []
            for m in models:
                vals = [getattr(t.fits[m], key) for t in group
                        if math.isfinite(getattr(t.fits[m], key))]
                if not vals:
                    cells.append("-")
                    continue
                sd = statistics.stdev(vals) if len(vals) > 1 else 0.0
                cells.append(f"{100 * statistics.fmean(vals):.1f} % ({100 * sd:.1f})")
            lines.append(f"| {label}, {what} | {len(group)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def validation(
    tests: list[Any], paths: list[str], models: tuple[str, ...], offset: bool,
    skipped: list[dict[str, str]] | None = None, records: list[Any] | None = None,
) -> dict[str, Any]:
    """Predict the validation recordings from the identification set's parameter maps.

    Validation recordings that are not sinusoidal tests are appended to ``records``
    (conditioned for time-domain prediction) when it is given; a file named explicitly must
    then condition. Without ``records``, those found in a folder are appended to ``skipped``.
    """
    from rig.analysis.pipeline import prepare_test
    from rig.analysis.validation import validation_study
    from rig.inputs import read_inputs

    val = []
    inputs = read_inputs(paths)
    dropped = skipped if skipped is not None else []
    dropped.extend(inputs.skipped)
    for rec in inputs.recordings:
        try:
            val.append(prepare_test(rec))
        except RecordingError as err:
            if records is not None:
                from rig.analysis.records import condition

                try:
                    records.append(condition(rec))
                    continue
                except RecordingError as err2:
                    if rec.source in inputs.explicit:
                        raise
                    dropped.append({"source": rec.source, "reason": err2.problem})
                    continue
            if rec.source in inputs.explicit:
                raise
            dropped.append({"source": rec.source, "reason": err.problem})
    if not val and not records:
        raise InputError("--validate: nothing could be analysed in " + ", ".join(paths))
    interpolable = [m for m in models if m not in ("bouc_wen", "spencer")]
    return validation_study(tests, val, interpolable).fit_json(models)


def results_csv(tests: list[Any]) -> str:
    """One row per test and model."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["source", "frequency_Hz", "current_A", "amplitude_m", "cycles", "energy_J",
                "Ceq_Ns_m", "Kstorage_N_m", "Kloss_N_m", "model", "force_error",
                "damping_error", "converged", "offset_N", "params"])
    for t in tests:
        j = t.to_json()
        for name, r in t.fits.items():
            w.writerow([j["source"], j["frequency_Hz"], j["current_A"], j["amplitude_m"],
                        j["cycles"], j["energy_J"], j["Ceq_Ns_m"], j["Kstorage_N_m"],
                        j["Kloss_N_m"], name, r.force_error, r.damping_error, r.converged,
                        r.offset_N, ";".join(f"{k}={v:.6g}" for k, v in r.params.items())])
    return buf.getvalue()


def print_skipped(skipped: list[dict[str, str]], con: Any = None) -> None:
    """The files passed over, one line each with the reason."""
    from rich.console import Console

    con = con or Console(file=sys.stdout, width=None if sys.stdout.isatty() else 160)
    con.print(f"skipped {len(skipped)} file(s) or test(s) that are not sinusoidal tests:")
    for s in skipped:
        con.print(f"  {Path(s['source']).name}: {s['reason']}", markup=False)


def print_table(
    tests: list[Any], models: tuple[str, ...], skipped: list[dict[str, str]],
    val: dict[str, Any] | None,
) -> None:
    """The rich summary table."""
    from rich.console import Console
    from rich.table import Table

    from rig.analysis.models import MODELS

    short = {m: MODELS[m].abbrev for m in MODELS}
    table = Table(title="rig fit: force error (eq 27) per model", show_lines=False)
    for col in ("test", "f [Hz]", "I [A]", "X0 [mm]", "Ceq [N s/m]", "K' [N/m]", "K'' [N/m]"):
        table.add_column(col, justify="left" if col == "test" else "right")
    for m in models:
        table.add_column(short.get(m, m), justify="right")
    for t in tests:
        cur = "?" if t.current_a is None else f"{t.current_a:.2f}"
        row = [Path(t.source).name, f"{t.frequency_hz:.3f}", cur, f"{t.amplitude_m * 1e3:.2f}",
               f"{t.linear.Ceq_Ns_m:.0f}", f"{t.linear.Kstorage_N_m:.0f}",
               f"{t.linear.Kloss_N_m:.0f}"]
        for m in models:
            r = t.fits[m]
            row.append(f"{100 * r.force_error:.1f}%" + ("" if r.converged else "*"))
        table.add_row(*row)
    con = Console(file=sys.stdout, width=None if sys.stdout.isatty() else 160)
    con.print(table)
    means = []
    for m in models:
        vals = [t.fits[m].force_error for t in tests if math.isfinite(t.fits[m].force_error)]
        means.append(f"{short.get(m, m)} {100 * sum(vals) / len(vals):.1f}%" if vals else "")
    con.print("mean force error: " + ", ".join(means))
    if skipped:
        print_skipped(skipped, con)
    if val:
        for m, v in val.items():
            if "mean_force_error" in v and v["mean_force_error"] is not None:
                con.print(f"validation {short.get(m, m)}: mean prediction force error "
                          f"{100 * v['mean_force_error']:.1f}% over {len(v['tests'])} tests")
