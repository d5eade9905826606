"""The effects that act between tests or on current steps, as candidates like the rest.

They are not fitted on the per-test profiles of :mod:`rig.diagnose.profile` but on what the
per-test fits leave: the field lag on the current-step tests (:mod:`rig.diagnose.laws`), the
remanence on the per-test yield forces against the run's current history, the thermal drift
between tests on the per-test viscous coefficients in run order (:mod:`rig.diagnose.between`).
Each runs after the forward selection on its final model and returns an accepted effect, a
rejected one, or nothing, plus what the report needs (:class:`BetweenResult`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rig.diagnose import between, laws
from rig.diagnose.cases import Case
from rig.diagnose.locate import describe, locate

if TYPE_CHECKING:
    from rig.diagnose.select import State

Array = np.ndarray


def _mean(xs: Sequence[float]) -> float | None:
    v = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else None


@dataclass
class BetweenInput:
    """What a between-test candidate sees: the tests and the selection's final models."""

    steady: list[Case]
    steps: list[Case]
    vsteps: list[Case]
    end: State
    vend: State | None
    nulled: set[str]  # per-test effects the polish sweep re-fitted to their null
    seed: int
    say: Callable[[str], None]
    not_ident: list[dict[str, Any]]  # what the data cannot reveal (appended to)


@dataclass
class BetweenResult:
    """What a between-test candidate found.

    ``entry``: an accepted effect (with ``name``), a rejected one (``{"rejected": ...}``), or
    None; ``extra`` holds what the report and ``--write-sim`` need.
    """

    entry: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class BetweenCandidate:
    """Base class: an effect found from the per-test fits (after the forward selection)."""

    name = ""
    summary = ""

    def run(self, inp: BetweenInput) -> BetweenResult:  # pragma: no cover - abstract
        """Fit, weigh the evidence, and report."""
        raise NotImplementedError


class FieldLag(BetweenCandidate):
    """A first-order lag of the field behind the coil current, on current-step tests."""

    name = "field_lag"
    summary = "the force following a current step later than the coil current"

    def run(self, inp: BetweenInput) -> BetweenResult:
        """The lag fitted on the step tests, checked on the validation step tests."""
        steps, vsteps = inp.steps, inp.vsteps
        end, vend, seed, say = inp.end, inp.vend, inp.seed, inp.say
        not_ident = inp.not_ident
        step_before: list[Array] = []
        step_after: list[Array] = []
        lag_ms = None
        lag_entry: dict[str, Any] | None = None
        step_models: list[laws.StepModel] = []
        if not steps:
            not_ident.append({"effect": "field_lag", "reason": (
                "the current is constant within every test: a lag of the field behind the coil "
                "current shows only when the current changes (current-step tests)")})
        else:
            problems: list[str] = []
            step_models = laws.step_models(steps, end.cases, [e.q for e in end.evals],
                                           end.effects, problems)
            if not step_models:
                not_ident.append({"effect": "field_lag", "reason": "; ".join(problems)})
            else:
                lf = laws.fit_field_lag(step_models, seed)
                ev = dict(lf.evidence)
                vmods: list[laws.StepModel] = []
                if vsteps and vend is not None:
                    vmods = laws.step_models(vsteps, vend.cases, [e.q for e in vend.evals],
                                             vend.effects, [])
                    if vmods:
                        c0 = np.array([m.predict(0.0)[1] for m in vmods])
                        c1 = np.array([m.predict(lf.tau)[1] for m in vmods])
                        ev["validation"] = {"ratio": float(np.sum(c1) / np.sum(c0))}
                        if not np.sum(c1) < np.sum(c0):
                            lf.reasons.append(
                                "validation: the validation step tests do not improve")
                            lf.accepted = False
                say(f"  field_lag      dBIC {ev['delta_bic']:10.1f}  "
                    f"{'accepted' if lf.accepted else 'rejected: ' + '; '.join(lf.reasons)}")
                step_before, step_after = lf.fhat0, lf.fhat1
                if lf.accepted:
                    lag_ms = lf.tau * 1e3
                    diff = [a - b for a, b in zip(lf.fhat1, lf.fhat0, strict=True)]
                    loc = locate([m.case for m in step_models], diff)
                    loc["summary"] = describe(loc)
                    lag_entry = {"name": "field_lag",
                                 "parameters": {"time_constant_ms": lag_ms},
                                 "where": loc, "evidence": ev, "vmods": vmods}
                else:
                    lag_entry = {"rejected": {"name": "field_lag", "parameters":
                                              {"time_constant_ms": lf.tau * 1e3},
                                              "evidence": ev, "reasons": lf.reasons}}
        return BetweenResult(lag_entry, {"step_models": step_models, "step_before": step_before,
                                         "step_after": step_after, "lag_ms": lag_ms})


class Remanence(BetweenCandidate):
    """Remanent magnetisation: the largest current so far, or the previous test's."""

    name = "remanence"
    summary = "tests behaving as at a higher current after a higher one was run"

    def run(self, inp: BetweenInput) -> BetweenResult:
        """Both history modes on the per-test yield forces, the better accepted one kept."""
        steady, steps = inp.steady, inp.steps
        end, vend, seed, say = inp.end, inp.vend, inp.seed, inp.say
        not_ident = inp.not_ident
        rem = None
        rem_mode = "largest_so_far"
        rem_entry: dict[str, Any] | None = None
        fits: list[tuple[str, laws.RemanenceFit, dict[str, Any]]] = []
        whys: list[str] = []
        for mode in laws.HISTORY_MODES:
            rwhy = laws.remanence_blocked(steady + steps, mode) if steady else "no steady tests"
            if rwhy:
                whys.append(f"{mode.replace('_', ' ')}: {rwhy}")
                continue
            rf = laws.fit_remanence(end.cases, [e.q for e in end.evals], seed, mode)
            ev = dict(rf.evidence)
            if vend is not None and vend.cases and laws.history(vend.cases, mode) is not None:
                # held out: the yield-force law with and without r predicts the validation tests
                iq = [e.q for e in end.evals]
                vq = [e.q for e in vend.evals]
                le0 = laws.law_prediction_error(end.cases, iq, vend.cases, vq, 0.0, mode)
                le1 = laws.law_prediction_error(end.cases, iq, vend.cases, vq, rf.r, mode)
                p0 = laws.predict_tests(end.cases, iq, vend.cases, end.effects, 0.0, mode)
                p1 = laws.predict_tests(end.cases, iq, vend.cases, end.effects, rf.r, mode)
                ev["validation"] = {"yield_law_error_before": le0, "yield_law_error_after": le1,
                                    "prediction_error_before": _mean(p0),
                                    "prediction_error_after": _mean(p1)}
                if not le1 < le0:
                    rf.reasons.append("validation: the yield-force law does not predict the "
                                      "validation tests better")
                    rf.accepted = False
            say(f"  remanence ({mode}) dBIC {ev['delta_bic']:10.1f}  "
                f"{'accepted' if rf.accepted else 'rejected: ' + '; '.join(rf.reasons)}")
            fits.append((mode, rf, ev))
        if not fits:
            not_ident.append({"effect": "remanence", "reason": "; ".join(whys)})
        else:
            ok_fits = sorted([f for f in fits if f[1].accepted], key=lambda f: f[2]["delta_bic"])
            if ok_fits:
                mode, rf, ev = ok_fits[0]
                if len(ok_fits) > 1 and ok_fits[1][2]["delta_bic"] - ev["delta_bic"] < 10.0:
                    not_ident.append({"effect": "remanence", "what": "history", "reason": (
                        "a remanence following the largest current so far and one following the "
                        "previous test's current fit the yield forces equally well (dBIC "
                        + ", ".join(f"{m} {e['delta_bic']:.1f}" for m, _r, e in ok_fits)
                        + "); the run order does not tell them apart")})
                rem, rem_mode = rf.r, mode
                h = laws.history(end.cases, mode)
                assert h is not None
                moved = sorted(zip(rf.r * h, end.cases, strict=True), key=lambda t: -t[0])[:5]
                rem_entry = {"name": "remanence", "parameters": {"fraction": rf.r, "history": mode},
                             "evidence": ev,
                             "where": {"summary": (
                                 "across tests, not within one: tests run at a current below an "
                                 "earlier peak behave as at a higher current" if mode ==
                                 "largest_so_far" else "across tests, not within one: each test "
                                 "behaves as at a higher current by a fraction of the previous "
                                 "test's current"),
                                 "tests": [{"source": c.source, "current_A": c.current_a,
                                            "effective_current_A": float(c.current_a or 0) + d}
                                           for d, c in moved if d > 0]}}
            else:
                mode, rf, ev = min(fits, key=lambda f: f[2]["delta_bic"])
                rem_entry = {"rejected": {"name": "remanence",
                                          "parameters": {"fraction": rf.r, "history": mode},
                                          "evidence": ev, "reasons": rf.reasons}}
        return BetweenResult(rem_entry, {"rem": rem, "rem_mode": rem_mode})


class ThermalDriftBetween(BetweenCandidate):
    """Heating from test to test: the per-test viscous coefficients in run order."""

    name = "thermal_drift"
    summary = "the viscous coefficients falling with the heat taken up in earlier tests"

    def run(self, inp: BetweenInput) -> BetweenResult:
        """Only when no within-test heating was named."""
        steady = inp.steady
        end, vend, seed, say = inp.end, inp.vend, inp.seed, inp.say
        nulled = inp.nulled
        thermal_entry: dict[str, Any] | None = None
        if steady and ("thermal_drift" not in end.effects or "thermal_drift" in nulled):
            bwhy = between.blocked(end.cases)
            if bwhy is None:
                bval = ((vend.cases, [e.q for e in vend.evals])
                        if vend is not None and vend.cases else None)
                bf = between.fit_between(end.cases, [e.q for e in end.evals], seed, bval)
                say(f"  thermal_drift (between tests) dBIC {bf.evidence['delta_bic']:10.1f}  "
                    f"{'accepted' if bf.accepted else 'rejected: ' + '; '.join(bf.reasons)}")
                if bf.accepted:
                    thermal_entry = {"name": "thermal_drift", "parameters": bf.parameters(),
                                     "evidence": bf.evidence, "where": {"summary": (
                                         "across tests, not within one: the viscous coefficients "
                                         "fall with the heat the damper took up in the tests run "
                                         "before")}}
                else:
                    thermal_entry = {"rejected": {"name": "thermal_drift",
                                                  "parameters": bf.parameters(),
                                                  "evidence": bf.evidence,
                                                  "reasons": bf.reasons}}
        return BetweenResult(thermal_entry)


#: the between-test candidates, in the order they are tried
BETWEEN_CANDIDATES: tuple[type[BetweenCandidate], ...] = (FieldLag, Remanence,
                                                          ThermalDriftBetween)
