"""``rig report PATH [--validate PATH] --out DIR [--models ..] [--frequency HZ] ..``."""

from __future__ import annotations

import argparse
import sys
from typing import Any


def register(sub: Any) -> None:
    """Add ``rig report``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "report", help="the paper's figures and tables from a campaign log or recordings",
        description="Write the characterisation report (PNG figures, report.md, report.html, "
        "report.json) of an identification set - a campaign log, a folder of recording CSVs or "
        "one recording - and optionally of a validation set predicted from it.",
    )
    p.add_argument("path", metavar="PATH", help="campaign log (.h5), recordings folder or file")
    p.add_argument("--validate", metavar="PATH",
                   help="validation set (log, folder or file): predicted from parameters "
                        "interpolated over current x frequency (Figs 16-19)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--models", default="all",
                   help="comma-separated models (bingham, biviscous, hysteretic_biviscous, nvep, "
                        "bouc_wen), 'all' (default) or 'paper' (the four of the paper; Bouc-Wen "
                        "costs about 1 s per test)")
    p.add_argument("--frequency", type=float, metavar="HZ",
                   help="frequency of the cycle figures and Table 3 (default: the tested "
                        "frequency nearest 2 Hz, as in the paper)")
    p.add_argument("--currents", metavar="A,B,..",
                   help="currents of the cycle figures and Table 3 (default: chosen like the "
                        "paper's: all for Fig 2, lowest and highest for Figs 10-13, three for "
                        "Table 3 and Figs 16-17)")
    p.add_argument("--timing-repeats", type=int, default=3, metavar="N",
                   help="Table 3: time each fit N times and keep the fastest (default 3)")
    p.add_argument("--no-offset", action="store_true",
                   help="do not fit a force offset (the load cell is tared exactly)")
    p.add_argument("--force", action="store_true",
                   help="write into an output folder that already holds files")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--workers", type=int, metavar="N",
                   help="fit the tests in N local processes, as rig fit (default: the cores)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``rig report``."""
    from rig.cli.fit import parse_models
    from rig.core.errors import InputError
    from rig.report import build_report, parse_currents

    models = parse_models(args.models)
    currents = parse_currents(args.currents) if args.currents is not None else None
    if args.timing_repeats < 1:
        raise InputError(f"--timing-repeats: expected at least 1, got {args.timing_repeats}")

    def say(msg: str) -> None:
        if not args.quiet:
            print(f"rig report: {msg}", file=sys.stderr, flush=True)

    res = build_report(
        args.path, args.out, validate=args.validate, models=models, frequency_hz=args.frequency,
        currents=currents, force=args.force, offset=not args.no_offset,
        timing_repeats=args.timing_repeats, progress=say, workers=args.workers,
    )
    print(f"wrote {res.out / 'report.md'} and report.html: {res.n_tests} test(s)"
          + (f", {res.n_validation} validation test(s)" if res.n_validation else "")
          + f", {len(res.figures)} figure(s), {len(res.not_drawn)} not drawn")
    for n in res.not_drawn:
        print(f"  not drawn: {n.what}: {n.reason}")
    return 0
