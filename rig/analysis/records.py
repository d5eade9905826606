"""Non-periodic records: time-domain fits and predictions from parameters identified elsewhere.

Used by ``rig fit`` (a record that is not a sinusoidal test is identified over the whole record;
``--validate`` predicts such records) and by ``rig predict MODEL.json RECORD...``.

Where predicted parameters come from (``origin`` of every prediction):

* a sine campaign (the ``tests`` of a ``rig fit --json`` document): the paper's models from their
  parameter map over current x frequency (:class:`rig.analysis.maps.ParameterMap`), evaluated at
  the record's current and at its dominant frequency (velocity-power-weighted mean), clipped into
  the identified frequency range; Bouc-Wen, whose per-test parameters do not interpolate
  smoothly in frequency, from the tests at the identified frequency nearest the dominant one,
  interpolated linearly in current between the two identified currents around the record's;
* other records (the ``records`` of a ``rig fit --json`` document): the parameters fitted on the
  record with the nearest current (the same input kind for Spencer's model), never the record
  itself when another is available.

A document with both takes the sine campaign for every model it has (a folder of sine tests
beside a few chirps predicts the chirps from the sine map, as the paper does), the records for
the rest (Spencer's model).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rig.analysis.timedomain import (
    RECORD_MODELS,
    RecordPrediction,
    TimeRecord,
    fit_record,
    predict_record,
    prepare_record,
    record_models,
)
from rig.core.errors import AnalysisError, InputError, RecordingError
from rig.recording import Recording, read_recording


def condition(rec: Recording) -> TimeRecord:
    """Condition one non-periodic record (RecordingError names the file)."""
    try:
        return prepare_record(rec)
    except AnalysisError as err:
        raise RecordingError(rec.source, str(err)) from None


def load_record(path: str | Path) -> TimeRecord:
    """Read and condition one non-periodic record (RecordingError names the file)."""
    return condition(read_recording(path))


def record_model_list(models: Sequence[str]) -> list[str]:
    """The models to fit on records: the requested ones, plus Spencer's with Bouc-Wen."""
    out = [m for m in models if m in RECORD_MODELS]
    if "bouc_wen" in out and "spencer" not in out:
        out.append("spencer")
    return out


def fit_record_entry(rec: TimeRecord, models: Sequence[str], offset: bool) -> dict[str, Any]:
    """The ``records`` entry of ``rig fit --json`` for one record."""
    todo, skipped = record_models(rec, record_model_list(models))
    fits = fit_record(rec, todo, offset)
    return {**rec.to_json(), "models": {m: f.to_json() for m, f in fits.items()},
            "not_fitted": skipped}


# ----------------------------------------------------------------------------- parameter sources


def _sine_tests(doc: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return [t for t in doc.get("tests", []) if t.get("current_setpoint_A") is not None]


def _interp_current(points_in: Sequence[tuple[float, Mapping[str, float]]], current: float
                    ) -> dict[str, float]:
    """Linear interpolation of parameter sets in current (clamped to the identified range)."""
    points = sorted(points_in, key=lambda p: p[0])
    cur = [p[0] for p in points]
    names = list(points[0][1])
    c = min(max(current, cur[0]), cur[-1])
    return {k: float(np.interp(c, cur, [p[1][k] for p in points])) for k in names}


def params_from_sine(doc: Mapping[str, Any], model: str, current: float, freq: float
                     ) -> tuple[dict[str, float], str]:
    """Parameters of ``model`` for a record at ``current`` and dominant frequency ``freq``."""
    from rig.analysis.maps import ParameterMap
    from rig.analysis.models import MODELS

    tests = [t for t in _sine_tests(doc)
             if model in t.get("models", {}) and t["models"][model].get("converged")]
    if len(tests) < 2:
        raise AnalysisError(f"{model}: fewer than 2 identified sine tests with a known current")
    freqs = np.array([float(t["frequency_Hz"]) for t in tests])
    # clipped just inside the identified range (its edge is the triangulation's boundary)
    fmin, fmax = float(freqs.min()), float(freqs.max())
    fq = float(np.clip(freq, fmin * (1 + 1e-6), fmax * (1 - 1e-6)))
    if model != "bouc_wen":
        names = MODELS[model].params
        pmap = ParameterMap(model, np.array([float(t["current_setpoint_A"]) for t in tests]),
                            freqs, {k: np.array([float(t["models"][model]["params"][k])
                                                 for t in tests]) for k in names})
        lo, hi = float(pmap.currents.min()), float(pmap.currents.max())
        if not lo - 1e-6 <= current <= hi + 1e-6:
            raise AnalysisError(f"{model}: current {current:g} A outside the identified "
                                f"{lo:g}-{hi:g} A")
        c = min(max(current, lo), hi)
        # the identified frequencies differ slightly from current to current (measured, not
        # nominal), so the edge of the map is ragged: step inside by 1 % until it answers
        for k in range(6):
            f_try = fq * (1.0 - 0.01 * k) if freq >= fq else fq * (1.0 + 0.01 * k)
            try:
                return pmap.predict(c, f_try), (
                    f"sine map at {current:g} A, {f_try:.3g} Hz (dominant {freq:.3g} Hz)")
            except AnalysisError:
                if k == 5:
                    raise
        raise AssertionError("unreachable")
    # Bouc-Wen: the tests at the identified frequency nearest the dominant one, in current
    groups: dict[float, list[Mapping[str, Any]]] = {}
    for t in tests:
        key = round(float(np.log(float(t["frequency_Hz"]))), 1)
        groups.setdefault(key, []).append(t)
    key = min(groups, key=lambda k: abs(k - math.log(max(freq, 1e-9))))
    pts = [(float(t["current_setpoint_A"]), t["models"][model]["params"]) for t in groups[key]]
    by_cur: dict[float, list[Mapping[str, float]]] = {}
    for c, p in pts:
        by_cur.setdefault(round(c, 4), []).append(p)
    merged = [(c, {k: float(np.median([p[k] for p in ps])) for k in ps[0]})
              for c, ps in by_cur.items()]
    f_used = float(np.exp(key))
    return _interp_current(merged, current), (
        f"sine tests at {f_used:.3g} Hz, interpolated to {current:g} A")


def params_from_records(doc: Mapping[str, Any], model: str, rec: TimeRecord
                        ) -> tuple[dict[str, float], str]:
    """Parameters fitted on another record (nearest current; same input for Spencer)."""
    cands = [r for r in doc.get("records", []) if model in r.get("models", {})]
    if model == "spencer":
        cands = [r for r in cands if r.get("input") == rec.input_kind]
    others = [r for r in cands if Path(r["source"]).resolve() != Path(rec.source).resolve()]
    pool = others or cands
    if not pool:
        raise AnalysisError(f"{model}: no record in the model file was fitted with it")
    cur = rec.current_a

    def dist(r: Mapping[str, Any]) -> float:
        c = r.get("current_A")
        return 0.0 if cur is None or c is None else abs(float(c) - cur)

    src = min(pool, key=dist)
    label = "record" if others else "the same record"
    return dict(src["models"][model]["params"]), f"{label} {Path(src['source']).name}"


def predict_records(doc: Mapping[str, Any], recs: Sequence[TimeRecord], models: Sequence[str],
                    offset: bool = True) -> tuple[list[RecordPrediction], list[dict[str, Any]]]:
    """Predict every record with every model the document can supply; errors are listed."""
    preds: list[RecordPrediction] = []
    errors: list[dict[str, Any]] = []
    from_sine = {m for e in doc.get("tests") or [] for m in e.get("models", {})}
    from_records = {m for e in doc.get("records") or [] for m in e.get("models", {})}
    for rec in recs:
        for model in [m for m in record_model_list(models) if m in from_sine | from_records]:
            try:
                if model not in from_sine or model == "spencer":
                    if model not in from_records:
                        continue  # a sine campaign has no input dynamics to identify
                    p, origin = params_from_records(doc, model, rec)
                else:
                    if rec.current_a is None:
                        raise AnalysisError("the record's current is unknown")
                    p, origin = params_from_sine(doc, model, rec.current_a,
                                                 rec.dominant_frequency_hz())
                if model == "spencer" and rec.u is None:
                    continue
                preds.append(predict_record(rec, model, p, origin, offset))
            except AnalysisError as err:
                errors.append({"source": rec.source, "model": model, "error": str(err)})
    return preds, errors


def predictions_json(preds: Sequence[RecordPrediction], errors: Sequence[Mapping[str, Any]]
                     ) -> dict[str, Any]:
    """The ``validation_records`` part of ``rig fit --json`` / the ``rig predict`` JSON."""
    return {"predictions": [p.to_json() for p in preds], "errors": list(errors)}


def read_model_file(path: str) -> dict[str, Any]:
    """A ``rig fit --json`` document (InputError naming the file otherwise)."""
    import json

    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"{path}: not a rig fit --json document ({err})") from None
    if not isinstance(doc, dict) or not (doc.get("tests") or doc.get("records")):
        raise InputError(f"{path}: expected a rig fit --json document with 'tests' (a sine "
                         "campaign) or 'records' (fitted records)")
    return doc


def load_records(paths: Sequence[str]) -> list[TimeRecord]:
    """Condition every named record (files or folders); a bad one is an InputError."""
    from rig.recording import recording_paths

    return [load_record(f) for f in recording_paths(paths)]
