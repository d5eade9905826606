"""Benchmark of ``rig diagnose``: timing on a 54-test campaign, and the confusion table.

    python benchmarks/bench_diagnose.py [--seeds 3] [--first-seed 101] [--skip-timing]
                                        [--skip-table] [--effects A,B] [--record-cycles 3]
                                        [--pairs] [--other] [--outside [--beside EFFECT]]
                                        [--json OUT]

**Timing.** The paper's Table 1 campaign (54 tests, 0-1 A x 1-3 Hz, 5 recorded cycles, 2 kHz:
``sequences/identification.toml``) is simulated by ``rig sim record``'s code with a force-channel
delay hidden (1 ms), then read and diagnosed (baseline NVEP per test, every candidate, the
evidence). Printed against the target of the issue (60 s) and against ``rig fit``'s NVEP fits
of the same recordings (the baseline the diagnosis starts from), with the ratios. Then the same
diagnosis on a pool of two worker processes (``rig diagnose --workers 2``): its time, the
speed-up, and whether its report is the serial one apart from timings (exit 1 if not).

**Confusion table.** Every effect hidden in turn, at the simulated rig's default magnitude and
at a weaker one, over ``--seeds`` seeds, plus effect-free campaigns (twice as many seeds), on
the small campaigns of the tests (3 currents x 3 frequencies, 3 recorded cycles, 1 kHz; current
steps for field lag, a reference run order for remanence; validation campaign 2 x 2 on another
seed). Rows: the effect hidden; columns: the effects named (a run may name several or none).
The seeds differ from the ones the method was developed on (1-13) and from the tests' (21-61).
``--record-cycles 5`` records (and analyses) five cycles per test instead of three: the residual's
repeatable part, which gates the open-world term beside the named effect, is measured over more
cycles.

**Pairs** (``--pairs``). Two effects hidden together at the realistic magnitude (``PAIRS``), on
the seed ``--first-seed``: what is named, what is reported as not separable, and the found /
true ratios; exit 1 unless every pair is named exactly or one of it is named and the other
reported as not separable from it.

**Other magnitudes and forms** (``--other``). Each effect of ``OTHER_FORMS`` (a stronger or
another-shaped setting than both rows of the table: a 2.5 ms delay, a rebound cavitation, a
one-sided stop, a falling linear stroke friction...) hidden alone on ``--first-seed``: named
alone or not, and found / true against the table's tolerance (printed, not a target: the
figures are reported as measured).

**Physics outside the library** (``--outside``). Each force of ``OUTSIDE_FORMS`` (an orifice's
``v|v|``, a damping growing to the stroke ends, a breakaway friction, a position sensor's
nonlinearity, mains hum...) written onto the recordings of an effect-free campaign (5 recorded
cycles, so the residual's repeats show) on ``--first-seed``: what is named, against the sets of
right answers (``unexplained``, or a named mechanism that is that physics, or nothing where the
campaign cannot tell it): right, missed (fewer names than due, none false) or false (a name
that is not that physics); exit 1 on a false one. With ``--beside EFFECT`` the forces are written
onto a campaign with that effect hidden instead: it must be named too (missed otherwise), and
the verdict is on the other names.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "diagnose"))

import dg_scenarios as S  # noqa: E402

from rig.analysis.pipeline import analyse_recording  # noqa: E402
from rig.diagnose.cases import load_cases  # noqa: E402
from rig.diagnose.parallel import case_pool  # noqa: E402
from rig.diagnose.report import json_text  # noqa: E402
from rig.diagnose.run import EFFECT_NAMES, diagnose  # noqa: E402
from rig.recording import read_recordings  # noqa: E402
from sequences.campaign import load_campaign  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.physics.config import PlantConfig  # noqa: E402
from sim.record import record_campaign  # noqa: E402

TARGET_S = 60.0
WORKERS = 2  # the pool of the timing's second run (rig diagnose --workers 2)


def timing(tmp: Path) -> dict[str, Any]:
    """Diagnose the 54-test Table 1 campaign with a hidden 1 ms delay."""
    camp = load_campaign(ROOT / "sequences" / "identification.toml")
    cfg = SimConfig(seed=7, plant=PlantConfig.model_validate(
        {"sensor_delay": {"enabled": True, "delay_ms": 1.0}}))
    out = tmp / "table1"
    record_campaign(camp, cfg, out)
    # compile (or load from numba's cache) every kernel outside the clock: a first run on a
    # new machine compiles once, then never again
    warm = sorted(p for p in out.glob("*.csv") if p.name != "index.csv")[:6]
    analyse_recording(read_recordings([warm[0]])[0], ("hysteretic_biviscous", "nvep"))
    diagnose(load_cases(warm))
    t0 = time.perf_counter()
    recs = read_recordings([out])
    for r in recs:
        analyse_recording(r, ("hysteretic_biviscous", "nvep"))
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    cases = load_cases([out])
    t_load = time.perf_counter() - t0
    d = diagnose(cases)
    t_total = time.perf_counter() - t0
    # the same diagnosis on a pool (rig diagnose --workers 2): the pool starts while the tests
    # are read, as in rig diagnose
    t0 = time.perf_counter()
    with case_pool(WORKERS) as pool:
        pooled_cases = load_cases([out])
        pool.give(pooled_cases)
        dp = diagnose(pooled_cases)
    t_pool = time.perf_counter() - t0
    same = _same(dp, d)
    return {"tests": len(cases), "samples": int(sum(c.n for c in cases)),
            "rig_fit_s": t_fit, "load_and_baseline_s": t_load, "diagnose_total_s": t_total,
            "diagnose_pool_s": t_pool, "pool_workers": WORKERS, "pool_same_report": same,
            "named": [e["name"] for e in d.effects],
            "parameters": [e["parameters"] for e in d.effects],
            "force_error_before": d.baseline["force_error"],
            "force_error_after": d.final["force_error"]}


def _no_timing(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _no_timing(v) for k, v in doc.items() if k != "time_s"}
    if isinstance(doc, list):
        return [_no_timing(v) for v in doc]
    return doc


def _same(a: Any, b: Any) -> bool:
    """The two diagnoses' JSON reports are the same apart from timings."""
    return bool(_no_timing(json.loads(json_text(a))) == _no_timing(json.loads(json_text(b))))


def record_and_diagnose(sc: S.Scenario, work: Path) -> tuple[Any, float]:
    """Simulate the scenario's identification and validation campaigns; diagnose them (s)."""
    ident = S.record(sc, work / "ident")
    val = S.record(sc, work / "val", validation=True)
    t0 = time.perf_counter()
    d = diagnose(load_cases([ident]), load_cases([val]))
    return d, time.perf_counter() - t0


def confusion(seeds: list[int], tmp: Path, effects: list[str] | None = None,
              record_cycles: int = 3) -> dict[str, Any]:
    """Hide each effect (two magnitudes, each seed) and count what the diagnosis names.

    ``effects`` keeps only those rows (``none``: the effect-free campaigns); ``record_cycles``
    per test (every recorded cycle is analysed).
    """
    rows: dict[str, dict[str, int]] = {}
    runs = []
    scenarios: list[tuple[str, S.Scenario]] = []
    for e in S.ALL_MAGNITUDES:
        if effects is not None and e not in effects:
            continue
        for mag in ("realistic", "weak"):
            for s in seeds:
                scenarios.append((f"{e} ({mag})", replace(S.single(e, mag, s),
                                                         record_cycles=record_cycles)))
    null_seeds = [s + 500 for s in seeds] + [s + 600 for s in seeds]
    for s in null_seeds if effects is None or "none" in effects else []:
        scenarios.append(("none", S.Scenario({}, s, record_cycles=record_cycles)))
    for k, (row, sc) in enumerate(scenarios):
        d, dt = record_and_diagnose(sc, tmp / f"run{k}")
        named = [e["name"] for e in d.effects]
        counts = rows.setdefault(row, {"runs": 0})
        counts["runs"] += 1
        for n in named or ["(none)"]:
            counts[n] = counts.get(n, 0) + 1
        rec = {"hidden": row, "seed": sc.seed, "named": named, "time_s": dt,
               "parameters": {e["name"]: e["parameters"] for e in d.effects},
               "truth": S.truth(sc)}
        runs.append(rec)
        print(f"  {row:26s} seed {sc.seed:4d}: {', '.join(named) or '(none)':30s} {dt:5.1f} s",
              flush=True)
    return {"rows": rows, "runs": runs}


#: two effects hidden together (issue 12: pairs must separate or be reported as not separable)
PAIRS = (("accumulator", "sensor_delay"), ("friction", "thermal_drift"),
         ("compliance", "sensor_delay"), ("asymmetry", "friction"), ("backlash", "inertia"),
         ("cavitation", "remanence"), ("stroke_friction", "accumulator"),
         ("field_lag", "compliance"), ("accumulator", "inertia"))  # the last: session 18


def pairs(seed: int, tmp: Path) -> dict[str, Any]:
    """Each pair of ``PAIRS`` hidden at the realistic magnitude: what is named, and how well."""
    runs = []
    for k, (a, b) in enumerate(PAIRS):
        sc = S.Scenario({a: dict(S.ALL_MAGNITUDES[a]["realistic"]),
                         b: dict(S.ALL_MAGNITUDES[b]["realistic"])}, seed, label=f"{a}+{b}")
        d, dt = record_and_diagnose(sc, tmp / f"pair{k}")
        named = [e["name"] for e in d.effects]
        found = {e["name"]: e["parameters"] for e in d.effects}
        ratios = {n: {key: found[n][key] / v for key, v in tr.items()
                      if n in found and isinstance(found[n].get(key), float) and v}
                  for n, tr in S.truth(sc).items()}
        both = set(named) == {a, b}
        alike = [f"{n['effect']} {n['what']}" for n in d.not_identifiable
                 if "separable" in n.get("what", "")]
        # one of the pair named alone, the other said to be not separable from it
        said = len(named) == 1 and named[0] in (a, b) and any(
            n["effect"] == (b if named[0] == a else a)
            and n.get("what") == f"not separable from {named[0]}" for n in d.not_identifiable)
        runs.append({"pair": [a, b], "seed": seed, "named": named, "both": both,
                     "reported_alike": said, "not_separable": alike,
                     "found_over_true": ratios, "time_s": dt})
        shown = "; ".join(f"{n} " + ", ".join(f"{key} {r:.3f}x" for key, r in rs.items())
                          for n, rs in ratios.items() if rs)
        verdict = "both" if both else ("REPORTED ALIKE" if said else "NOT BOTH")
        print(f"  {a + ' + ' + b:36s} named {', '.join(named) or '(none)':34s} "
              f"{verdict}  {shown}{'; ' + '; '.join(alike) if alike else ''}  {dt:5.1f} s",
              flush=True)
    return {"runs": runs, "both": sum(r["both"] for r in runs),
            "reported": sum(r["reported_alike"] for r in runs), "of": len(runs)}


def other_forms(seed: int, tmp: Path) -> dict[str, Any]:
    """Each effect of ``OTHER_FORMS`` hidden alone: named alone, and found / true."""
    runs = []
    for k, (label, (effect, settings)) in enumerate(S.OTHER_FORMS.items()):
        sc = S.Scenario({effect: dict(settings)}, seed, label=label)
        d, dt = record_and_diagnose(sc, tmp / f"other{k}")
        named = [e["name"] for e in d.effects]
        found = {e["name"]: e["parameters"] for e in d.effects}
        key, lo, hi = S.TOLERANCE[effect]
        true = S.truth(sc).get(effect, {}).get(key)
        got = found.get(effect, {}).get(key)
        ratio = got / true if isinstance(got, float) and true else None
        alone = named == [effect]
        runs.append({"form": label, "effect": effect, "seed": seed, "named": named,
                     "alone": alone, "key": key, "found_over_true": ratio,
                     "within_tolerance": ratio is not None and lo <= ratio <= hi,
                     "time_s": dt})
        shown = f"{key} {ratio:.3f}x" if ratio is not None else ""
        print(f"  {label:38s} named {', '.join(named) or '(none)':34s} "
              f"{'alone' if alone else 'NOT ALONE'}  {shown}  {dt:5.1f} s", flush=True)
    return {"runs": runs, "alone": sum(r["alone"] for r in runs), "of": len(runs),
            "within_tolerance": sum(r["within_tolerance"] for r in runs)}


def outside(seed: int, tmp: Path, beside: str | None = None) -> dict[str, Any]:
    """Each force of ``OUTSIDE_FORMS`` on an effect-free campaign: right, missed or false?

    ``beside``: on a campaign with that effect hidden (realistic) instead; it must be named
    too, and the verdict is on the other names.
    """
    sc = S.Scenario({beside: dict(S.ALL_MAGNITUDES[beside]["realistic"])} if beside else {},
                    seed, record_cycles=5)
    null_i, null_v = S.record(sc, tmp / "null_ident"), S.record(sc, tmp / "null_val", True)
    runs = []
    for k, (label, form) in enumerate(S.OUTSIDE_FORMS.items()):
        ident = S.inject(null_i, tmp / f"out{k}_ident", form.force, form.position)
        val = S.inject(null_v, tmp / f"out{k}_val", form.force, form.position)
        t0 = time.perf_counter()
        d = diagnose(load_cases([ident]), load_cases([val]))
        dt = time.perf_counter() - t0
        named = sorted(e["name"] for e in d.effects)
        verdict = form.verdict(named, beside)
        desc = next((e.get("description", "") for e in d.effects
                     if e["name"] == "unexplained"), "")
        runs.append({"form": label, "what": form.what, "seed": seed, "named": named,
                     "verdict": verdict, "force_error_before": d.baseline["force_error"],
                     "force_error_after": d.final["force_error"], "description": desc,
                     "time_s": dt})
        print(f"  {label:20s} named {', '.join(named) or '(none)':28s} {verdict.upper():7s}"
              f"  force error {100 * d.baseline['force_error']:.3f} -> "
              f"{100 * d.final['force_error']:.3f} %  {dt:5.1f} s", flush=True)
    return {"runs": runs, "of": len(runs), "beside": beside,
            **S.tally([r["verdict"] for r in runs])}


def table(rows: dict[str, dict[str, int]]) -> str:
    """The confusion table in Markdown."""
    cols = [*EFFECT_NAMES, "(none)"]
    short = {"accumulator": "acc", "inertia": "inert", "friction": "fric",
             "thermal_drift": "therm", "field_lag": "lag", "remanence": "reman",
             "compliance": "compl", "sensor_delay": "delay", "backlash": "backl",
             "cavitation": "cavit", "asymmetry": "asym", "end_stop": "stop",
             "stroke_friction": "sfric", "reversal_travel": "rev", "(none)": "none"}
    out = ["| hidden \\ named | runs | " + " | ".join(short[c] for c in cols) + " |",
           "|---|---|" + "---|" * len(cols)]
    for row, counts in rows.items():
        cells = [str(counts.get(c, 0)) if counts.get(c, 0) else "." for c in cols]
        out.append(f"| {row} | {counts['runs']} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds per effect and magnitude")
    ap.add_argument("--first-seed", type=int, default=101)
    ap.add_argument("--skip-timing", action="store_true")
    ap.add_argument("--skip-table", action="store_true")
    ap.add_argument("--json", metavar="OUT", help="write every figure and run as JSON")
    ap.add_argument("--pairs", action="store_true",
                    help="also hide two effects at once (the pairs of PAIRS, --first-seed)")
    ap.add_argument("--other", action="store_true",
                    help="also hide each effect of OTHER_FORMS (magnitudes and forms outside "
                         "the table) alone, on --first-seed")
    ap.add_argument("--outside", action="store_true",
                    help="also write each force of OUTSIDE_FORMS (physics outside the "
                         "library) onto an effect-free campaign of --first-seed")
    ap.add_argument("--beside", metavar="EFFECT", choices=sorted(S.ALL_MAGNITUDES),
                    help="with --outside: write the forces onto a campaign with this effect "
                         "hidden (realistic) instead of an effect-free one")
    ap.add_argument("--record-cycles", type=int, default=3, metavar="N",
                    help="cycles recorded (and analysed) per test of the confusion table "
                         "(default 3)")
    ap.add_argument("--effects", metavar="A,B",
                    help="confusion rows to run (effect names, 'none' for the effect-free "
                         "campaigns; default: every row)")
    args = ap.parse_args()
    # one BLAS thread, as `rig fit` and `rig diagnose` run
    from threadpoolctl import threadpool_limits

    from rig.executor import BLAS_THREADS

    threadpool_limits(limits=BLAS_THREADS)
    doc: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        if not args.skip_timing:
            print("timing: Table 1 campaign (54 tests, 2 kHz, 5 recorded cycles), 1 ms delay "
                  "hidden")
            t = timing(tmp)
            doc["timing"] = t
            print(f"  tests {t['tests']}, samples analysed {t['samples']}")
            print(f"  rig fit (NVEP per test, the baseline)  {t['rig_fit_s']:7.1f} s")
            print(f"  rig diagnose, load + baseline fits     {t['load_and_baseline_s']:7.1f} s")
            print(f"  rig diagnose, total                    {t['diagnose_total_s']:7.1f} s   "
                  f"target {TARGET_S:.0f} s   ratio {t['diagnose_total_s'] / TARGET_S:.2f}   "
                  f"vs rig fit {t['diagnose_total_s'] / t['rig_fit_s']:.1f}x")
            print(f"  rig diagnose --workers {t['pool_workers']}, total         "
                  f"{t['diagnose_pool_s']:7.1f} s   speed-up "
                  f"{t['diagnose_total_s'] / t['diagnose_pool_s']:.2f}x   same report: "
                  f"{t['pool_same_report']}")
            print(f"  named {t['named']} {t['parameters']}; force error "
                  f"{100 * t['force_error_before']:.2f} % -> {100 * t['force_error_after']:.2f} %")
        if not args.skip_table:
            seeds = list(range(args.first_seed, args.first_seed + args.seeds))
            print(f"confusion table: seeds {seeds} (effect-free: twice as many)")
            wanted = [e.strip() for e in args.effects.split(",")] if args.effects else None
            unknown = sorted(set(wanted or []) - {*S.ALL_MAGNITUDES, "none"})
            if unknown:
                print(f"--effects: unknown row(s) {', '.join(unknown)} (expected some of "
                      f"{', '.join([*S.ALL_MAGNITUDES, 'none'])})", file=sys.stderr)
                return 2
            c = confusion(seeds, tmp, wanted, args.record_cycles)
            doc["confusion"] = c
            print()
            print(table(c["rows"]))
        # the modes on --first-seed: (wanted, title, run, key, summary line)
        modes: list[tuple[bool, str, Callable[[int, Path], dict[str, Any]], str,
                          Callable[[dict[str, Any]], str]]] = [
            (args.pairs, "pairs: seed {}, realistic magnitudes", pairs, "pairs",
             lambda r: f"both named: {r['both']} of {r['of']}; one named and the other "
                       f"reported as not separable from it: {r['reported']}"),
            (args.other, "other magnitudes and forms: seed {}", other_forms, "other",
             lambda r: f"named alone: {r['alone']} of {r['of']}; within the tolerance: "
                       f"{r['within_tolerance']} of {r['of']}"),
            (args.outside, "physics outside the library: seed {}"
             + (f", beside {args.beside}" if args.beside else ""),
             partial(outside, beside=args.beside), "outside",
             lambda r: f"right {r['right']}, missed {r['missed']} (fewer names than due), false "
                       f"{r['false']} of {r['of']}"),
        ]
        for wanted_mode, title, run, key, summary in modes:
            if wanted_mode:
                print(title.format(args.first_seed))
                doc[key] = run(args.first_seed, tmp)
                print("  " + summary(doc[key]))
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2, default=str) + "\n")
    if "pairs" in doc and doc["pairs"]["both"] + doc["pairs"]["reported"] < doc["pairs"]["of"]:
        print(f"MISSED: {doc['pairs']['of'] - doc['pairs']['both'] - doc['pairs']['reported']} "
              "pair(s) neither both named nor reported as not separable")
        return 1
    if "outside" in doc and doc["outside"]["false"]:
        print(f"MISSED: {doc['outside']['false']} force(s) outside the library given a name "
              "that is not that physics")
        return 1
    if "timing" in doc and not doc["timing"]["pool_same_report"]:
        print("MISSED: the report on the pool differs from the serial one")
        return 1
    if "timing" in doc and not doc["timing"]["diagnose_total_s"] <= TARGET_S:
        print(f"MISSED the target: rig diagnose {doc['timing']['diagnose_total_s']:.1f} s > "
              f"{TARGET_S:.0f} s")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
