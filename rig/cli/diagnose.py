"""``rig diagnose``: where simulation and recordings differ, and which physics is missing.

``rig diagnose PATH... [--validate PATH... | --hold-out PATTERNS] [--select PATTERNS]
[--against SIM.toml] [--json OUT] [--report DIR] [--write-sim OUT]`` (``docs/diagnose.md``).

``--select`` and ``--hold-out`` pick tests out of PATH by shell patterns on their file names
(a campaign log's tests as ``LOG.h5:TEST_ID``), so an identification / held-out split of a
folder is one command and needs no folders of links.
"""

from __future__ import annotations

import argparse
import fnmatch
import os
import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rig.core.errors import InputError, RecordingError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rig.diagnose.cases import Case


def register(sub: Any) -> None:
    """Add ``rig diagnose``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "diagnose", help="locate a model-recording mismatch, name the missing physics, model it",
        description="Fit the NVEP model per test (or compare with a simulation), locate the "
        "residual, and add rig and damper effects (accumulator, inertia, friction, "
        "thermal_drift, field_lag, remanence, compliance, sensor_delay, backlash, cavitation, "
        "asymmetry, end_stop, stroke_friction) "
        "only where the evidence demands them. See docs/diagnose.md.",
    )
    p.add_argument("paths", nargs="+", metavar="PATH",
                   help="recording CSV files, folders of them, or a campaign log (.h5)")
    p.add_argument("--validate", nargs="+", metavar="PATH",
                   help="validation recordings: the shared effect parameters found on PATH are "
                        "held and scored on them")
    p.add_argument("--select", metavar="PATTERNS",
                   help="keep only the tests of PATH whose file name matches one of these "
                        "comma-separated shell patterns (a campaign log's tests are named "
                        "LOG.h5:TEST_ID), e.g. '*_raw.csv'")
    p.add_argument("--hold-out", metavar="PATTERNS", dest="hold_out",
                   help="hold the tests of PATH that match these comma-separated shell "
                        "patterns out as the validation set (instead of --validate), e.g. "
                        "'*_2mm_5.00Hz_*,*_5mm_4.00Hz_*'")
    p.add_argument("--against", metavar="SIM.toml",
                   help="compare with this simulated rig instead of the NVEP fitted per test")
    p.add_argument("--json", metavar="OUT", help="write the JSON report")
    p.add_argument("--report", metavar="DIR", help="write summary.md and PNG figures to DIR")
    p.add_argument("--write-sim", metavar="OUT", dest="write_sim",
                   help="write a sim config (TOML) with the fitted laws and the accepted effects")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes the per-test refits run on (default: the cores this "
                        "process may use, from 24 tests on; 1: in this process); the report is "
                        "the same whatever N")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--quiet", action="store_true", help="no progress or table on the terminal")
    p.set_defaults(func=run)


def _check_outputs(args: argparse.Namespace) -> None:
    from rig.core.files import check_output, check_outputs

    check_outputs([("--json", args.json), ("--write-sim", args.write_sim)], force=args.force)
    if args.report:
        check_output(args.report, "--report", folder=True)
    if args.report and (Path(args.report) / "summary.md").exists() and not args.force:
        raise InputError(f"{Path(args.report) / 'summary.md'}: already exists "
                         "(use --force to overwrite)")


def _patterns(option: str, text: str) -> list[str]:
    pats = [q.strip() for q in text.split(",") if q.strip()]
    if not pats:
        raise InputError(f"{option}: expected comma-separated file-name patterns, got {text!r}")
    return pats


def _matches(source: str, patterns: Sequence[str]) -> bool:
    name = Path(source).name
    return any(fnmatch.fnmatchcase(name, q) for q in patterns)


def select_cases(
    paths: Sequence[str | os.PathLike[str]], select: str | None, hold_out: str | None,
    skipped: list[dict[str, str]],
) -> tuple[list[Case], list[Case] | None]:
    """The tests under ``paths`` kept by ``select``, split by ``hold_out``.

    Returns the identification cases and the held-out ones (None without ``hold_out``). A
    recording that is not a sinusoidal test is skipped as in ``load_cases`` unless it was named
    on its own. Every pattern must match some test (else a one-line error).
    """
    from rig.diagnose.cases import make_case
    from rig.inputs import read_inputs

    inputs = read_inputs(paths)
    recs = inputs.recordings
    skipped.extend(inputs.skipped)
    where = ", ".join(map(str, paths))
    if select is not None:
        keep = _patterns("--select", select)
        for q in keep:
            if not any(_matches(r.source, [q]) for r in recs):
                raise InputError(f"--select: no test of {where} matches {q!r}")
        recs = [r for r in recs if _matches(r.source, keep)]
    held = _patterns("--hold-out", hold_out) if hold_out is not None else []
    for q in held:
        if not any(_matches(r.source, [q]) for r in recs):
            raise InputError(f"--hold-out: no selected test of {where} matches {q!r}")
    explicit = inputs.explicit
    ident: list[Case] = []
    val: list[Case] = []
    for rec in recs:
        try:
            case = make_case(rec)
        except RecordingError as err:
            if rec.source in explicit:
                raise
            skipped.append({"source": rec.source, "reason": err.problem})
            continue
        (val if held and _matches(rec.source, held) else ident).append(case)
    if not ident:
        raise InputError(f"no sinusoidal test of {where} is left to identify on"
                         + (" (--hold-out took them all)" if held else ""))
    if held and not val:
        raise InputError(f"--hold-out: the tests of {where} it matches are not sinusoidal tests")
    return ident, (val if held else None)


#: with no --workers, fewer tests than this are diagnosed in this process
MIN_POOL_TESTS = 24


def _count(paths: Sequence[str], validate: Sequence[str] | None) -> int | None:
    """How many recordings the PATHs name (listed, not read), or None if they cannot be."""
    from rig.core.errors import RecordingError
    from rig.inputs import Source, iter_sources

    try:
        return sum(isinstance(s, Source) for s in iter_sources([*paths, *(validate or [])]))
    except RecordingError:
        return None  # reading them says what is wrong


def run(args: argparse.Namespace) -> int:
    """Handler of ``rig diagnose``: with one BLAS thread, as ``rig fit`` runs its fits.

    The diagnosis solves thousands of small least-squares problems; a BLAS thread pool spins
    on each one and, on a busy machine, costs far more than it gives (the 54-test benchmark:
    236 s with the default pool, 162 s with one thread, at load 10 on 2 cores).
    """
    from threadpoolctl import threadpool_limits

    from rig.executor import BLAS_THREADS

    with threadpool_limits(limits=BLAS_THREADS):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from rig.diagnose import report
    from rig.diagnose.cases import load_cases
    from rig.diagnose.parallel import case_pool
    from rig.diagnose.run import diagnose
    from rig.executor import pool_workers

    _check_outputs(args)
    # the pool pays from a few dozen tests on (measured: 13 tests 12 s serial, 14-16 s on two
    # workers; 54 tests 56 s serial, 38 s on two); below, the default is this process
    n = _count(args.paths, args.validate) if args.workers is None else None
    workers = pool_workers(args.workers, n, MIN_POOL_TESTS)
    against = None
    if args.against:
        from sim.config import load_sim_config

        against = load_sim_config(args.against)
    say = (lambda s: None) if args.quiet else (lambda s: print(s, file=sys.stderr))
    t0 = time.perf_counter()
    skipped: list[dict[str, str]] = []
    if args.hold_out is not None and args.validate:
        raise InputError("--hold-out and --validate: give one (--hold-out takes the validation "
                         "tests out of PATH)")
    val: list[Case] | None
    # the workers start now and import the diagnosis while the tests are read
    with case_pool(workers) as pool:
        if args.select is not None or args.hold_out is not None:
            cases, val = select_cases(args.paths, args.select, args.hold_out, skipped)
        else:
            cases = load_cases(args.paths, skipped)
            val = None
        if args.validate:
            val = load_cases(args.validate, skipped)
        say(f"read {len(cases)} tests" + (f" and {len(val)} validation tests" if val else "")
            + f" in {time.perf_counter() - t0:.1f} s"
            + (f"; diagnosing on {workers} worker processes" if workers > 1 else ""))
        pool.give([*cases, *(val or [])])
        d = diagnose(cases, val, against, args.against or "", args.seed, say)
    d.skipped = skipped
    command = "rig diagnose " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 2 and sys.argv[1] == "diagnose" else ""
    if args.json:
        report.write_text(args.json, report.json_text(d), args.force)
    if args.report:
        report.write_report(d, args.report, command, args.force)
    if args.write_sim:
        from rig.diagnose.simconfig import format_toml, nvep_laws, sim_tables, write_sim_config

        end = d.end
        assert end is not None
        laws = nvep_laws(end.cases, [e.q for e in end.evals])
        seeds = {c.metadata.get("seed") for c in cases}
        first = next(iter(seeds))
        seed = int(first) if len(seeds) == 1 and isinstance(first, int) else 0
        rate = float(np.median([1.0 / c.dt for c in cases]))
        tables = sim_tables(d.effects_si, laws, [float(e.q[7]) for e in end.evals],
                            end.cases[0].heat_unit if end.cases else "K", seed, rate,
                            d.lag_ms, d.remanence)
        header = ("written by rig diagnose: NVEP laws fitted to the per-test fits and the "
                  "accepted effects\n" + (command or ""))
        write_sim_config(args.write_sim, format_toml(tables, header), args.force)
    if not args.quiet:
        print("\n".join(report.table(d)))
        print(f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0
