"""Benchmark of ``rig diagnose`` on a plant rig did not write (``../shared/data/foreign/``).

    python benchmarks/bench_diagnose_foreign.py [--data DIR] [--campaign NAME ...] [--json OUT]
    python benchmarks/bench_diagnose_foreign.py --outside [--onto NAME] [--data DIR] [--json OUT]
    python benchmarks/bench_diagnose_foreign.py --named [--campaign NAME ...] [--force NAME ...]

Each campaign of the foreign set (an independently written damper plant, one hidden effect per
campaign or none; README.md and answers.json there) is diagnosed as a user would: the
identification folder (54 tests) with ``--validate`` on the validation folder (48 tests). The
effects named are compared with the hidden ones in ``answers.json`` (read only to score, never by
the diagnosis). Printed per campaign: named / true, exact (named set equal to the true set),
false names, missed effects, the validation force error before (NVEP per test) and after (with
the named effects held), whether it fell, the baseline's noise floor (repeatable and
non-repeatable force error, phase-averaged over the steady cycles), and the time.

Targets (issue 12): every campaign exact, no false name, and the validation force error lower
wherever an effect is present (for effects that act between tests, which the per-test refit
absorbs, the validation tests' per-test parameters fitting the identified law better). The exit
status is 1 when any target is missed.

``--outside``: instead, each force of ``OUTSIDE_FORMS`` (``tests/diagnose/dg_scenarios.py``:
physics no candidate models) is written onto the foreign null campaign's recordings (both
folders), and what is named is scored right, missed (fewer names than due) or false (a name that is
not that physics), as ``bench_diagnose.py --outside`` does on our own plant; exit 1 on a false
one. ``--onto NAME``: onto that campaign instead (its hidden effect, from ``answers.json``, must
be named too, as ``bench_diagnose.py --outside --beside``).

``--named [--campaign NAME ...]``: pairs on the foreign plant: each force of ``NAMED_FORCES``
(named physics written as a force: a seal friction, a tared gas spring, a moving mass, a rebound
stop, a friction along the stroke, at magnitudes the foreign set does not use) onto each
campaign; right when the campaign's hidden effect and the written one are named (or a candidate
that contains both), missed when only one or nothing is (reported: the one missed is said to be
not separable from one named), false otherwise; exit 1 on a false one. On the kinematic
campaigns (delay, compliance, freeplay) the force is written at the damper's motion (from
answers.json: a play operator of the gap, the drive's motion less the force over the series
stiffness) and delayed with the force channel.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "foreign"
if not DEFAULT_DATA.is_dir():  # a worktree next to the shared folder
    DEFAULT_DATA = Path("/work/shared/data/foreign")

sys.path.insert(0, str(ROOT / "tests" / "diagnose"))

import dg_scenarios as S  # noqa: E402

from rig.diagnose.cases import load_cases  # noqa: E402
from rig.diagnose.parallel import case_pool  # noqa: E402
from rig.diagnose.run import diagnose  # noqa: E402
from rig.executor import default_workers  # noqa: E402


def run_campaign(folder: Path, truth: set[str], seed: int) -> dict[str, Any]:
    """Diagnose one campaign and score it against the hidden effects."""
    t0 = time.perf_counter()
    with case_pool(default_workers()) as pool:  # as rig diagnose runs 54 tests: on every core
        ident = load_cases([folder / "identification"])
        val_dir = folder / "validation"
        val = load_cases([val_dir]) if val_dir.is_dir() else None
        pool.give([*ident, *(val or [])])
        d = diagnose(ident, val, seed=seed)
    dt = time.perf_counter() - t0
    named = [e["name"] for e in d.effects]
    ns = set(named)
    vb, va = d.baseline["validation_force_error"], d.final["validation_force_error"]
    # effects between tests leave the per-test refit unchanged: their held-out figure is the
    # validation tests' per-test parameters against the identified law
    between = [e for e in d.effects if _between(e)]
    lower = bool(vb is not None and va is not None and va < vb * (1 - 1e-4)) or bool(
        between and len(between) == len(d.effects) and all(_law_better(e) for e in between))
    return {
        "named": named, "true": sorted(truth), "exact": ns == truth,
        "false": sorted(ns - truth), "missed": sorted(truth - ns),
        "parameters": {e["name"]: e["parameters"] for e in d.effects},
        "force_error_before": d.baseline["force_error"],
        "force_error_after": d.final["force_error"],
        "validation_force_error_before": d.baseline["validation_force_error"],
        "validation_force_error_after": d.final["validation_force_error"],
        "repeatable_force_error": d.baseline.get("repeatable_force_error"),
        "non_repeatable_force_error": d.baseline.get("non_repeatable_force_error"),
        "not_identifiable": d.not_identifiable,
        "rejected": [{"name": r["name"], "reasons": r["reasons"]} for r in d.rejected],
        "validation_lower": lower,
        "time_s": dt,
    }


def _between(e: dict[str, Any]) -> bool:
    return e["name"] == "remanence" or e["parameters"].get("acts") == "between tests"


def _law_better(e: dict[str, Any]) -> bool:
    v = e["evidence"].get("validation", {})
    if "cost_ratio" in v:
        return bool(v["cost_ratio"] < 1.0)
    if "yield_law_error_after" in v:
        return bool(v["yield_law_error_after"] < v["yield_law_error_before"])
    return False


def outside(null: Path, seed: int, beside: str | None = None,
            forms: dict[str, S.Outside] | None = None,
            plant: dict[str, Any] | None = None) -> dict[str, Any]:
    """Each force of ``forms`` (default ``OUTSIDE_FORMS``) on a campaign: right, missed or false?

    ``null``: the campaign's folder (the effect-free one, or one with the effect ``beside``,
    which must then be named too: ``Outside.verdict``). ``plant``: the hidden effect's
    parameters (answers.json), so that the force is written where that plant's effect puts it
    (at the damper's motion behind a series spring or a freeplay; delayed with the force
    channel).
    """
    damper, delay = None, 0.0
    p = plant or {}
    if beside == "compliance":
        damper = S.series_spring(float(p["stiffness_N_m"]))
    elif beside == "backlash":
        damper = S.freeplay(float(p["gap_m"]))
    elif beside == "sensor_delay":
        delay = float(p["delay_s"])
    runs: dict[str, Any] = {}
    forms = S.OUTSIDE_FORMS if forms is None else forms
    print(("physics outside the library" if forms is S.OUTSIDE_FORMS else "named physics")
          + f", written onto {null}" + (f" (hidden there: {beside})" if beside else ""))
    with tempfile.TemporaryDirectory() as td:
        for k, (label, form) in enumerate(forms.items()):
            folder = Path(td) / f"out{k}"
            folder.mkdir()
            for sub in ("identification", "validation"):
                S.inject(null / sub, folder / sub, form.force, form.position, damper, delay)
            r = run_campaign(folder, set(), seed)
            r["verdict"] = form.verdict(r["named"], beside)
            if r["verdict"] == "missed" and _reported(r, {beside, *form.allowed[0]} - {None}):
                r["verdict"] = "reported"
            r["what"] = form.what
            runs[label] = r
            print(f"  {label:20s} named {', '.join(r['named']) or '(none)':28s} "
                  f"{r['verdict'].upper():7s} validation force error "
                  f"{_pct(r['validation_force_error_before'])} -> "
                  f"{_pct(r['validation_force_error_after'])} %  repeatable "
                  f"{_pct(r['repeatable_force_error'])} / {_pct(r['non_repeatable_force_error'])}"
                  f" %  {r['time_s']:5.1f} s", flush=True)
    n = S.tally([r["verdict"] for r in runs.values()])
    print(f"  right {n['right']}, missed {n['missed']} (fewer names than due), reported "
          f"{n['reported']}, false {n['false']} of {len(runs)}")
    return runs


def named_pairs(args: argparse.Namespace) -> int:
    """``--named``: each force of ``NAMED_FORCES`` beside each campaign's hidden effect."""
    key = _answers(args)
    if key is None:
        return 2
    answers, names = key
    results: dict[str, Any] = {}
    for n in names:
        hidden = list(answers[n]["effects"])
        beside = hidden[0] if hidden else None
        forms = {k: f for k, f in S.NAMED_FORCES.items()
                 if k != beside and (not args.force or k in args.force)}
        results[n] = outside(args.data / n, args.seed, beside, forms,
                             answers[n]["effects"].get(beside) if beside else None)
    verdicts = [r["verdict"] for runs in results.values() for r in runs.values()]
    n = S.tally(verdicts)
    print(f"named physics beside the foreign campaigns: right {n['right']}, missed "
          f"{n['missed']}, reported as not separable {n['reported']}, false {n['false']} of "
          f"{len(verdicts)}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=str) + "\n")
    return 1 if n["false"] else 0


def _answers(args: argparse.Namespace) -> tuple[dict[str, Any], list[str]] | None:
    """The answer key and the campaigns asked for (None: the error is printed)."""
    answers_path = args.data / "answers.json"
    try:
        answers = json.loads(answers_path.read_text())
    except (OSError, ValueError):
        print(f"{answers_path}: not readable (expected the foreign set's answer key)",
              file=sys.stderr)
        return None
    names = args.campaign or list(answers)
    unknown = [n for n in names if n not in answers]
    if unknown:
        print(f"{answers_path}: no campaign {', '.join(unknown)} (has {', '.join(answers)})",
              file=sys.stderr)
        return None
    return answers, names


def _reported(r: dict[str, Any], due: set[str]) -> bool:
    """Every effect due and not named is reported as not separable from one that is."""
    said = {n["effect"] for n in r["not_identifiable"]
            if str(n.get("what", "")).startswith("not separable")}
    missing = due - set(r["named"])
    return bool(missing) and missing <= said


def _pct(x: float | None) -> str:
    return "   -  " if x is None else f"{100 * x:6.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA,
                    help="the foreign set (folders per campaign and answers.json)")
    ap.add_argument("--campaign", nargs="+", metavar="NAME",
                    help="only these campaigns (default: every one in answers.json)")
    ap.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    ap.add_argument("--json", metavar="OUT", help="write every figure as JSON")
    ap.add_argument("--outside", action="store_true",
                    help="write each force of OUTSIDE_FORMS onto the null campaign instead")
    ap.add_argument("--onto", metavar="NAME", default="null",
                    help="with --outside: onto this campaign (its one hidden effect must be "
                         "named too; default: null)")
    ap.add_argument("--force", nargs="+", metavar="NAME", choices=list(S.NAMED_FORCES),
                    help="with --named: only these forces of NAMED_FORCES")
    ap.add_argument("--named", action="store_true",
                    help="write each force of NAMED_FORCES (named physics) onto every campaign "
                         "of --campaign instead: pairs on a plant rig did not write")
    args = ap.parse_args()
    if args.named:
        return named_pairs(args)
    if args.outside:
        onto = args.data / args.onto
        if not (onto / "identification").is_dir():
            print(f"{onto / 'identification'}: not found (expected a campaign of the foreign "
                  "set)", file=sys.stderr)
            return 2
        hidden: list[str] = []
        if args.onto != "null":
            answers_path = args.data / "answers.json"
            try:
                hidden = list(json.loads(answers_path.read_text())[args.onto]["effects"])
            except (OSError, ValueError, KeyError, TypeError):
                print(f"{answers_path}: no effects listed for campaign {args.onto!r}",
                      file=sys.stderr)
                return 2
            if len(hidden) != 1:
                print(f"{answers_path}: campaign {args.onto!r} hides {len(hidden)} effects "
                      "(--onto takes a campaign with one)", file=sys.stderr)
                return 2
        runs = outside(onto, args.seed, hidden[0] if hidden else None)
        if args.json:
            Path(args.json).write_text(json.dumps(runs, indent=2, default=str) + "\n")
        return 1 if any(r["verdict"] == "false" for r in runs.values()) else 0
    key = _answers(args)
    if key is None:
        return 2
    answers, names = key
    results: dict[str, Any] = {}
    print(f"foreign set {args.data}: {len(names)} campaigns, identification + --validate")
    print(f"{'campaign':14s} {'named':28s} {'true':16s} exact false missed "
          f"{'val FE before %':>15s} {'after %':>8s} {'lower':>5s} {'repeat. %':>9s} "
          f"{'non-rep. %':>10s} {'time s':>7s}")
    for n in names:
        truth = set(answers[n]["effects"])
        r = run_campaign(args.data / n, truth, args.seed)
        results[n] = r
        print(f"{n:14s} {', '.join(r['named']) or '(none)':28s} "
              f"{', '.join(r['true']) or '(none)':16s} {'yes' if r['exact'] else 'NO ':5s} "
              f"{len(r['false']):5d} {len(r['missed']):6d} "
              f"{_pct(r['validation_force_error_before']):>15s} "
              f"{_pct(r['validation_force_error_after']):>8s} "
              f"{('yes' if r['validation_lower'] else 'NO') if r['true'] else '-':>5s} "
              f"{_pct(r['repeatable_force_error']):>9s} "
              f"{_pct(r['non_repeatable_force_error']):>10s} {r['time_s']:7.1f}", flush=True)
    exact = sum(r["exact"] for r in results.values())
    false = sum(len(r["false"]) for r in results.values())
    missed = sum(len(r["missed"]) for r in results.values())
    not_lower = [n for n, r in results.items() if r["true"] and not r["validation_lower"]]
    print()
    print(f"exact {exact}/{len(results)} (target {len(results)}/{len(results)}), "
          f"false names {false} (target 0), missed {missed}; validation force error not lower "
          f"where an effect is present: {', '.join(not_lower) or 'none'}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=str) + "\n")
    ok = exact == len(results) and false == 0 and not not_lower
    print("targets met" if ok else "targets MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
