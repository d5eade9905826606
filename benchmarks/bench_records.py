"""Benchmark: time-domain identification and prediction of the real non-periodic records.

    python benchmarks/bench_records.py [--no-baseline] [--skip-utfsm]

Dyke / NEES-2012-1158 (Spencer's prototype damper, white noise, voltage input): Spencer's
modified Bouc-Wen model with its first-order voltage filter is identified on ``ranran_50.csv``
and predicts ``ransim_u.csv``, and vice versa. Reference: Spencer's published parameters
(SOURCE.md, Table 1 of Spencer et al. 1997) on the same scored samples, with the same fitted
force offset. Targets (issue 14): the identified model predicts the other record with a
correlation >= the published parameters' and a lower force error (eq 27); fit time <= 10 s per
record. The time is measured beside the baseline (scipy's trust-region reflective least squares
with a finite-difference Jacobian, from the same start) and the ratio printed.

UTFSM (maurel-sine): the 60 sine tests are identified (``rig fit`` pipeline, paper models +
Bouc-Wen) and the chirp and earthquake validation records predicted from them (paper models
from the parameter map at the record's current and dominant frequency; Bouc-Wen from the sine
tests at the nearest frequency, interpolated in current). Printed per record and model: force
error and correlation. No target: these are the figures the issue asks to state.

Exit status 1 on a missed Dyke target.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
DYKE = REAL / "dyke_nees_2012_1158"
UTFSM = REAL / "maurel-sine"
FIT_LIMIT_S = 10.0


def dyke(baseline: bool) -> bool:
    import numpy as np

    from rig.analysis import spencer
    from rig.analysis import timedomain as td
    from rig.recording import read_recording

    recs = {n: td.prepare_record(read_recording(DYKE / n)) for n in ("ranran_50.csv",
                                                                      "ransim_u.csv")}
    # the BLAS limit of ``rig fit`` (its executors run every fit with one BLAS thread: many
    # skinny products, where a spinning thread pool costs more than it gives on a busy machine)
    from threadpoolctl import threadpool_limits

    from rig.executor import BLAS_THREADS

    limits = threadpool_limits(limits=BLAS_THREADS)
    # warm every compiled kernel the fit uses (compile time is not fit time; numba caches it
    # after a first run) on the first 4 s of a record
    short = recs["ransim_u.csv"]
    keep = short.t < short.t[0] + 4.0
    td.fit_records([td.TimeRecord(**{k: (v[keep] if isinstance(v, np.ndarray)
                                         and v.shape == short.t.shape else v)
                                     for k, v in short.__dict__.items()})], "spencer",
                   max_nfev=2)
    pub = spencer.spencer_1997_si()
    ok = True
    print("| identified on | predicts | model | force error | correlation | published: force "
          "error | published: correlation | fit time [s] | baseline fit time [s] | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for a, b in (("ranran_50.csv", "ransim_u.csv"), ("ransim_u.csv", "ranran_50.csv")):
        t0 = time.perf_counter()
        rf = td.fit_records([recs[a]], "spencer")
        t_fit = time.perf_counter() - t0
        t_base = float("nan")
        if baseline:
            t0 = time.perf_counter()
            bf = td.fit_records([recs[a]], "spencer", baseline=True)
            t_base = time.perf_counter() - t0
            print(f"  (baseline on {a}: force error {100 * bf.fit.force_error:.2f} %, "
                  f"rig: {100 * rf.fit.force_error:.2f} %)", file=sys.stderr)
        pr = td.predict_record(recs[b], "spencer", rf.fit.params)
        pp = td.predict_record(recs[b], "spencer", pub)
        self_pub = td.predict_record(recs[a], "spencer", pub)
        print(f"| {a} ({100 * rf.fit.force_error:.1f} %, r {rf.correlation:.3f}; published "
              f"{100 * self_pub.force_error:.1f} %, r {self_pub.correlation:.3f}) | {b} | spencer "
              f"| {100 * pr.force_error:.2f} % | {pr.correlation:.4f} | "
              f"{100 * pp.force_error:.2f} % | {pp.correlation:.4f} | {t_fit:.1f} | "
              f"{t_base:.1f} | {t_base / t_fit:.1f} |")
        miss = []
        if not pr.correlation >= pp.correlation:
            miss.append("correlation below the published parameters'")
        if not pr.force_error < pp.force_error:
            miss.append("force error not below the published parameters'")
        if t_fit > FIT_LIMIT_S:
            miss.append(f"fit time {t_fit:.1f} s > {FIT_LIMIT_S:g} s")
        if not rf.fit.converged:
            miss.append("fit did not converge")
        for m in miss:
            print(f"MISS ({a} -> {b}): {m}", file=sys.stderr)
        ok = ok and not miss
    for n, r in recs.items():
        print(f"{n}: {r.exclusions.describe()}")
    limits.restore_original_limits()
    return ok


def utfsm() -> None:
    import json

    from rig.analysis import timedomain as td
    from rig.analysis.pipeline import analyse_recording
    from rig.analysis.records import predict_records
    from rig.core.files import json_safe
    from rig.recording import read_recording

    sines = sorted(p for p in UTFSM.glob("maurel_*mm_*Hz_*A*.csv") if "chirp" not in p.name)
    t0 = time.perf_counter()
    tests = [analyse_recording(read_recording(f)) for f in sines]
    doc = json.loads(json.dumps(json_safe({"tests": [t.to_json() for t in tests]})))
    print(f"\nUTFSM: {len(tests)} sine tests identified in {time.perf_counter() - t0:.0f} s")
    recs = [td.prepare_record(read_recording(f)) for f in sorted(UTFSM.glob("*_val.csv"))]
    preds, errors = predict_records(doc, recs, ("nvep", "hysteretic_biviscous", "bouc_wen"))
    models = ("nvep", "hysteretic_biviscous", "bouc_wen")
    print("| record | " + " | ".join(f"{m}: error / r" for m in models) + " |")
    print("|---|" + "---|" * len(models))
    for r in recs:
        cells = []
        for m in models:
            p = next((p for p in preds if p.source == r.source and p.model == m), None)
            cells.append("-" if p is None else f"{100 * p.force_error:.1f} % / "
                         f"{p.correlation:.3f}")
        print(f"| {Path(r.source).name} | " + " | ".join(cells) + " |")
    for e in errors:
        print(f"not predicted: {Path(e['source']).name} {e['model']}: {e['error']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-baseline", action="store_true", help="skip the baseline fits")
    ap.add_argument("--skip-utfsm", action="store_true", help="only the Dyke records")
    args = ap.parse_args()
    if not DYKE.exists():
        print(f"no real data at {REAL}", file=sys.stderr)
        return 1
    ok = dyke(not args.no_baseline)
    if not args.skip_utfsm:
        utfsm()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
