"""Benchmark of ``rig diagnose`` on the real recordings, beside the earlier figures.

The recordings: ``../shared/data/real/``.

    python benchmarks/bench_diagnose_real.py [--set raw|pre|utfpr ...] [--json OUT]

Three splits, each diagnosed as a user would with ``--select``/``--hold-out`` (the held-out
tests are never seen by the fit; the splits were fixed before the open-world term was run on
them):

* ``raw``: UTFSM (maurel-sine) raw DAQ files, identification 25 mm 0.25/0.5 Hz, 10 mm 2 Hz,
  5 mm 3 Hz (20 tests), held out 2 mm 5 Hz and 5 mm 4 Hz (10 tests), as in docs/diagnose.md;
* ``pre``: the files the source preprocessed, identification 25 mm 0.1/0.25/0.5 Hz, 10 mm
  1 Hz (20 tests), held out the two highest frequencies, 2 mm 5 Hz and 5 mm 3 Hz (10 tests);
* ``utfpr``: the UTFPR shaking table, the source's own validation tests (``ensaio.vali*``, 12)
  held out, the other 70 identified.

Printed per set: what is named, the held-out force error before (NVEP per test) and after (the
named effects held, NVEP refitted per test), the repeatable / non-repeatable force error of the
baseline and of the final model, and the figure before this benchmark existed. Targets (issue
12): on ``raw`` the held-out force error <= 2.7 % with every accepted term passing the evidence;
on every set the held-out error not higher than the baseline's. Exit status 1 on a miss.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real"
if not REAL.is_dir():  # a worktree next to the shared folder
    REAL = Path("/work/shared/data/real")

from rig.cli.diagnose import select_cases  # noqa: E402
from rig.diagnose.parallel import case_pool  # noqa: E402
from rig.diagnose.run import diagnose  # noqa: E402
from rig.executor import default_workers  # noqa: E402

SETS: dict[str, dict[str, Any]] = {
    "raw": {"path": REAL / "maurel-sine", "select": "*_raw.csv",
            "hold_out": "*_2mm_5.00Hz_*,*_5mm_4.00Hz_*", "target": 0.027,
            # docs/diagnose.md before issue 12 item 3: nothing named, held-out 3.65 %
            "before": {"named": [], "heldout": 0.0365}},
    "pre": {"path": REAL / "maurel-sine", "select": "*Hz_?.??A.csv",
            "hold_out": "*_2mm_5.00Hz_*,*_5mm_3.00Hz_*", "target": None,
            # before: all 30 diagnosed together (no split), nothing named
            "before": {"named": [], "heldout": None}},
    "utfpr": {"path": REAL / "labcontrol_utfpr_shaking_table", "select": None,
              "hold_out": "*vali*", "target": None,
              "before": {"named": [], "heldout": None}},  # not diagnosed before
}


def run_set(name: str, seed: int) -> dict[str, Any]:
    """Diagnose one split; the figures of the JSON report."""
    spec = SETS[name]
    t0 = time.perf_counter()
    with case_pool(default_workers()) as pool:  # on every core, as rig diagnose
        cases, val = select_cases([spec["path"]], spec["select"], spec["hold_out"], [])
        pool.give([*cases, *(val or [])])
        d = diagnose(cases, val, seed=seed)
    doc = d.to_json()
    b, f = doc["baseline"], doc["final"]
    return {
        "tests": len(cases), "held_out_tests": len(val or []),
        "named": [e["name"] for e in doc["effects"]],
        "descriptions": [e.get("description") for e in doc["effects"]],
        "parameters": [e["parameters"] for e in doc["effects"]],
        "force_error_before": b["force_error"], "force_error_after": f["force_error"],
        "heldout_before": b["validation_force_error"], "heldout_after": f["validation_force_error"],
        "repeatable_before": b["repeatable_force_error"],
        "non_repeatable_before": b["non_repeatable_force_error"],
        "repeatable_after": f["repeatable_force_error"],
        "non_repeatable_after": f["non_repeatable_force_error"],
        "rejected": {r["name"]: r["reasons"] for r in doc["rejected"]},
        "time_s": time.perf_counter() - t0,
    }


def _pc(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.2f}"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; exit status 1 when a target is missed."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", choices=sorted(SETS), help="only these splits")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    names = args.set or list(SETS)
    results: dict[str, dict[str, Any]] = {}
    for n in names:
        print(f"diagnosing {n} ...", file=sys.stderr, flush=True)
        results[n] = run_set(n, args.seed)
    print(f"{'set':6s} {'tests':>9s} {'named':22s} {'held-out %':>18s} {'(before)':>9s} "
          f"{'repeat./non-rep. % before':>26s} {'after':>12s} {'target':>7s} {'time s':>7s}")
    missed = []
    for n, r in results.items():
        spec = SETS[n]
        tgt = spec["target"]
        ok = r["heldout_after"] is not None and r["heldout_before"] is not None and \
            r["heldout_after"] <= r["heldout_before"]
        if tgt is not None:
            ok = ok and r["heldout_after"] <= tgt
        if not ok:
            missed.append(n)
        prev = spec["before"]["heldout"]
        print(f"{n:6s} {r['tests']:4d}+{r['held_out_tests']:<4d} "
              f"{', '.join(r['named']) or '(none)':22s} "
              f"{_pc(r['heldout_before']):>8s} -> {_pc(r['heldout_after']):>6s} "
              f"{_pc(prev):>9s} "
              f"{_pc(r['repeatable_before']):>12s} / {_pc(r['non_repeatable_before']):<11s} "
              f"{_pc(r['repeatable_after']):>5s} / {_pc(r['non_repeatable_after']):<5s}"
              f"{_pc(tgt) if tgt else 'lower':>7s} {r['time_s']:7.1f}")
    for n, r in results.items():
        for name, dsc in zip(r["named"], r["descriptions"], strict=True):
            if dsc:
                print(f"{n}: {name}: {dsc}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=float))
    print("targets: " + ("all met" if not missed else "missed on " + ", ".join(missed)))
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
