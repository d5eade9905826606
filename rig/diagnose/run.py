"""The whole diagnosis: baseline, locate, select effects, field lag, remanence, summary.

:func:`diagnose` returns a :class:`Diagnosis` whose :meth:`Diagnosis.to_json` is the report of
``rig diagnose --json`` (schema in ``docs/diagnose.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rig.diagnose import laws, openworld
from rig.diagnose import model as M
from rig.diagnose.candidates import (
    BETWEEN_CANDIDATES,
    CANDIDATES,
    BetweenCandidate,
    BetweenInput,
    BetweenResult,
    Candidate,
)
from rig.diagnose.cases import Case
from rig.diagnose.floor import noise_floor
from rig.diagnose.locate import describe, locate
from rig.diagnose.select import (
    Selection,
    State,
    Trial,
    baseline,
    confounded,
    distinct_frequencies,
    forward_select,
    refit,
    where,
)

Array = np.ndarray

EFFECT_NAMES = ("accumulator", "inertia", "friction", "thermal_drift", "field_lag", "remanence",
                "compliance", "sensor_delay", "backlash", "cavitation", "asymmetry", "end_stop",
                "stroke_friction", "reversal_travel")


def _mean(xs: Sequence[float]) -> float | None:
    v = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else None


@dataclass
class Diagnosis:
    """Everything the diagnosis found (``to_json`` is the report)."""

    baseline: dict[str, Any]
    effects: list[dict[str, Any]]
    final: dict[str, Any]
    not_identifiable: list[dict[str, Any]]
    rejected: list[dict[str, Any]]
    tests: list[dict[str, Any]]
    located: dict[str, Any]
    located_after: dict[str, Any]
    skipped: list[dict[str, str]] = field(default_factory=list)
    # internals for the report and --write-sim
    start: State | None = None
    end: State | None = None
    effects_si: dict[str, dict[str, float]] = field(default_factory=dict)
    lag_ms: float | None = None
    remanence: float | None = None
    step_before: list[Array] = field(default_factory=list)
    step_after: list[Array] = field(default_factory=list)
    step_cases: list[Case] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The JSON report."""
        return {
            "baseline": self.baseline, "effects": self.effects, "final": self.final,
            "not_identifiable": self.not_identifiable, "rejected": self.rejected,
            "located": self.located, "located_after": self.located_after, "tests": self.tests,
            "skipped": self.skipped,
        }


def _evidence_json(ev: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in ev.items() if k not in ("validation_state", "where")}


def _step_errors(models: Sequence[laws.StepModel], tau: float) -> list[float]:
    out = []
    for m in models:
        _F, cost = m.predict(tau)
        out.append(math.sqrt(cost / m.case.n) / m.case.fmax)
    return out


def diagnose(
    cases: Sequence[Case], validation: Sequence[Case] | None = None,
    against: Any | None = None, against_name: str = "", seed: int = 0,
    log: Callable[[str], None] | None = None,
    candidates: Sequence[type[Candidate]] = CANDIDATES,
    between_candidates: Sequence[type[BetweenCandidate]] = BETWEEN_CANDIDATES,
) -> Diagnosis:
    """Diagnose the recordings ``cases`` (see the package docs and ``docs/diagnose.md``)."""
    say = log or (lambda s: None)
    steady = [c for c in cases if c.kind == "steady"]
    steps = [c for c in cases if c.kind == "step"]
    vsteady = [c for c in (validation or []) if c.kind == "steady"]
    vsteps = [c for c in (validation or []) if c.kind == "step"]
    not_ident: list[dict[str, Any]] = []
    # ---- baseline
    start = baseline(steady)
    vstart = baseline(vsteady) if vsteady else None
    model_name = "nvep per test"
    sim_errors: list[float] | None = None
    if against is not None:
        from rig.diagnose.simconfig import effects_from_sim, sim_coordinates

        sim_eff = effects_from_sim(against)
        sim_errors = []
        for c in steady:
            qs = sim_coordinates(against, c)
            vw = M.view(c, sim_eff, None, qs)
            Fh = M.predict(c, vw, qs)
            Fh = Fh + float(np.mean(c.F - Fh))  # the load cell's tare is not physics
            sim_errors.append(math.sqrt(float(np.mean((c.F - Fh) ** 2))) / c.fmax)
        model_name = f"simulation {against_name}".strip()
        # the diagnosis proper refits the NVEP per test with the simulation's effects held
        start = refit(start, sim_eff) if sim_eff else start
        if vstart is not None and sim_eff:
            vstart = refit(vstart, sim_eff)
    say(f"baseline ({model_name}): {len(steady)} steady tests, {len(steps)} step tests, "
        f"force error {start.force_error():.4f}")
    located = locate(start.cases, start.residuals()) if steady else {}
    if located:
        located["summary"] = describe(located)
        say(f"residual: {located['summary']}")
    # ---- per-test effects
    sel: Selection = forward_select(start, vstart, say, seed, candidates=candidates) if steady \
        else Selection([], [start], [vstart], {}, {}, [])
    masks = {c.name for c in candidates if c.blocked_masks_term}
    masking = {k: v for k, v in sel.blocked.items() if k in masks}
    if steady and not sel.steps and masking:
        # a candidate the data cannot reveal (one frequency: spring or mass) may be what is
        # left: an open-world term would name it under another name
        not_ident.append({"effect": openworld.NAME, "reason": (
            "not tried: " + ", ".join(sorted(masking)) + " could not be tried on these "
            "tests, and a term fitted to what is left could be that effect")})
    elif steady and (beside := confounded(openworld.Unexplained(), sel.states[-1])):
        not_ident.append({"effect": openworld.NAME, "reason": (
            f"not tried beside {beside}: its model is approximate just after each reversal, "
            "and a term fitted to what is left would take up the leftovers")})
    elif steady:  # what no named effect explains: a term of the cycle, if it repeats
        s0, v0 = sel.states[-1], sel.validation_states[-1]
        ow, why = openworld.try_unexplained(s0, v0, say, seed)
        if why:
            not_ident.append({"effect": openworld.NAME, "reason": why})
        if ow is not None and ow.accepted and ow.state is not None:
            ow.evidence["where"] = where(s0, ow.state)
            sel.steps.append(ow)
            sel.states.append(ow.state)
            sel.validation_states.append(ow.evidence.get("validation_state") or v0)
        elif ow is not None:
            sel.rejected[ow.name] = ow
    end = sel.states[-1]
    vend = sel.validation_states[-1]
    # an effect the polish sweep re-fitted to its null (another effect took its part) adds
    # nothing to the model: it is not named
    nulled = {tr.name for tr in sel.steps if tr.candidate.primary and all(
        float(end.effects.get(tr.name, {}).get(k, 0.0)) == 0.0 for k in tr.candidate.primary)}
    for name, why in sel.blocked.items():
        not_ident.append({"effect": name, "reason": why})
    not_ident.extend(sel.ambiguities)
    if distinct_frequencies(steady) >= 2:
        amb = _spring_mass_ambiguity(end)
        if amb:
            not_ident.append(amb)
    if "thermal_drift" in end.effects:
        not_ident.append({"effect": "thermal_drift.yield_per_K", "reason": (
            "within tests this short the heating's effect on the yield force trades off "
            "against its effect on the viscosity: one coefficient (viscosity_per_K) carries "
            "both")})
    fr = sel.rejected.get("friction")
    if fr is not None and any("widest value" in r for r in fr.reasons):
        not_ident.append({"effect": "friction", "reason": (
            "a current-independent force is found, but no sharper than the yield force's own "
            "smoothing: with the yield force free per test it cannot be told from Fc")})
    # ---- the candidates that act between tests or on current steps
    binp = BetweenInput(steady, steps, vsteps, end, vend, nulled, seed, say, not_ident)
    found = {cls.name: cls().run(binp) for cls in between_candidates}
    lag_res = found.get("field_lag", BetweenResult())
    rem_res = found.get("remanence", BetweenResult())
    lag_entry = lag_res.entry
    step_models: list[laws.StepModel] = lag_res.extra.get("step_models", [])
    step_before: list[Array] = lag_res.extra.get("step_before", [])
    step_after: list[Array] = lag_res.extra.get("step_after", [])
    lag_ms: float | None = lag_res.extra.get("lag_ms")
    rem_entry = rem_res.entry
    rem: float | None = rem_res.extra.get("rem")
    rem_mode: str = rem_res.extra.get("rem_mode", "largest_so_far")
    thermal_entry = found["thermal_drift"].entry if "thermal_drift" in found else None
    # ---- assemble
    def errors(state: State, tau: float) -> list[float]:
        out = state.force_errors()
        if step_models:
            out += _step_errors(step_models, tau)
        return out

    def verrors(vstate: State | None, tau: float, vm: Sequence[laws.StepModel]) -> float | None:
        if vstate is None and not vm:
            return None
        out = vstate.force_errors() if vstate is not None else []
        if vm:
            out += _step_errors(vm, tau)
        return _mean(out)

    def vpred(state: State, vstate: State | None, r: float) -> float | None:
        if vstate is None or not vstate.cases or len(state.cases) < 3:
            return None
        return _mean(laws.predict_tests(state.cases, [e.q for e in state.evals], vstate.cases,
                                        state.effects, r, rem_mode))

    vm_lag: list[laws.StepModel] = lag_entry.get("vmods", []) if lag_entry else []
    base_fe = errors(start, 0.0)
    baseline_json = {
        "model": model_name, "force_error": _mean(base_fe),
        "validation_force_error": verrors(vstart, 0.0, vm_lag),
        "damping_error": _mean(start.damping_errors()),
        "validation_prediction_error": vpred(start, vstart, 0.0),
        "tests": len(cases), "steady_tests": len(steady), "step_tests": len(steps),
    }
    baseline_json.update(noise_floor(start.cases, start.residuals()))
    if sim_errors is not None:
        baseline_json["simulation_force_error"] = _mean(sim_errors)
        baseline_json["note"] = ("force_error is the simulation's own force for each "
                                 "recording's kinematics; the effects below are fitted on top of "
                                 "the NVEP refitted per test with the simulation's effects held "
                                 f"(force error {_mean(base_fe):.4g})")
        baseline_json["force_error"] = _mean(sim_errors)
        baseline_json["refit_force_error"] = _mean(base_fe)
    effects_json = []
    for k, tr in enumerate(sel.steps):
        if tr.name in nulled:
            continue
        st, vst = sel.states[k + 1], sel.validation_states[k + 1]
        ej = _effect_json(tr, st, vst, errors(st, 0.0), verrors(vst, 0.0, vm_lag),
                          vpred(st, vst, 0.0))
        # parameters as in the final model (a later effect may re-adjust an earlier one)
        ej["parameters_when_added"] = tr.candidate.report(st.effects[tr.name], st.cases)
        ej["parameters"] = tr.candidate.report(end.effects[tr.name], end.cases)
        dsc = tr.candidate.describe(end.effects[tr.name], end.cases)
        if dsc:
            ej["description"] = dsc
        effects_json.append(ej)
    tau_final = (lag_ms or 0.0) * 1e-3
    if lag_entry and "name" in lag_entry:
        e: dict[str, Any] = {k: v for k, v in lag_entry.items() if k != "vmods"}
        e["evidence"] = _evidence_json(e["evidence"])
        e["force_error"] = _mean(errors(end, tau_final))
        e["validation_force_error"] = verrors(vend, tau_final, vm_lag)
        e["damping_error"] = _mean(end.damping_errors())
        e["validation_prediction_error"] = vpred(end, vend, 0.0)
        effects_json.append(e)
    if thermal_entry and "name" in thermal_entry:
        e = dict(thermal_entry)
        e["force_error"] = _mean(errors(end, tau_final))
        e["validation_force_error"] = verrors(vend, tau_final, vm_lag)
        e["damping_error"] = _mean(end.damping_errors())
        e["validation_prediction_error"] = vpred(end, vend, 0.0)
        effects_json.append(e)
    if rem_entry and "name" in rem_entry:
        e = dict(rem_entry)
        e["force_error"] = _mean(errors(end, tau_final))
        e["validation_force_error"] = verrors(vend, tau_final, vm_lag)
        e["damping_error"] = _mean(end.damping_errors())
        e["validation_prediction_error"] = vpred(end, vend, rem or 0.0)
        effects_json.append(e)
    final = {
        "force_error": _mean(errors(end, tau_final)),
        "validation_force_error": verrors(vend, tau_final, vm_lag),
        "damping_error": _mean(end.damping_errors()),
        "validation_prediction_error": vpred(end, vend, rem or 0.0),
        "model": "nvep per test" + "".join(f" + {e['name']}" for e in effects_json),
    }
    final.update(noise_floor(end.cases, end.residuals()))
    rejected: list[dict[str, Any]] = []
    for tr in sel.rejected.values():
        rejected.append({"name": tr.name,
                         "parameters": tr.candidate.report(tr.params, end.cases),
                         "evidence": _evidence_json(tr.evidence), "reasons": tr.reasons})
    for tr in sel.steps:
        if tr.name in nulled:
            rejected.append({"name": tr.name,
                             "parameters": tr.candidate.report(tr.params, end.cases),
                             "evidence": _evidence_json(tr.evidence), "reasons": [
                                 "polish: re-fitted with the other effects held it goes to its "
                                 "null; the others carry what it took up"]})
    for entry in (lag_entry, rem_entry, thermal_entry):
        if entry and "rejected" in entry:
            r: dict[str, Any] = dict(entry["rejected"])
            r["evidence"] = _evidence_json(r["evidence"])
            rejected.append(r)
    tests = []
    for c, e0, e1 in zip(start.cases, start.evals, end.evals, strict=True):
        tests.append({"source": c.source, "kind": c.kind, "current_A": c.current_a,
                      "frequency_Hz": c.frequency_hz, "run_index": c.run_index,
                      "force_error_before": e0.force_error(c),
                      "force_error_after": e1.force_error(c),
                      "damping_error_before": e0.damping_error(c),
                      "damping_error_after": e1.damping_error(c)})
    for m, b, a in zip(step_models, _step_errors(step_models, 0.0),
                       _step_errors(step_models, tau_final), strict=True):
        tests.append({"source": m.case.source, "kind": "step", "current_A": m.case.current_a,
                      "frequency_Hz": m.case.frequency_hz, "run_index": m.case.run_index,
                      "force_error_before": b, "force_error_after": a,
                      "damping_error_before": None, "damping_error_after": None})
    located_after = locate(end.cases, end.residuals()) if steady else {}
    if located_after:
        located_after["summary"] = describe(located_after)
    return Diagnosis(
        baseline=baseline_json, effects=effects_json, final=final,
        not_identifiable=not_ident, rejected=rejected, tests=tests, located=located,
        located_after=located_after, start=start, end=end,
        effects_si={k: dict(v) for k, v in end.effects.items() if k not in nulled},
        lag_ms=lag_ms,
        remanence=rem if rem_mode == "largest_so_far" else None, step_before=step_before,
        step_after=step_after,
        step_cases=[m.case for m in step_models],
    )


def _effect_json(
    tr: Trial, st: State, vst: State | None, fe: list[float], vfe: float | None,
    vpe: float | None,
) -> dict[str, Any]:
    return {
        "name": tr.name,
        "parameters": tr.candidate.report(tr.params, st.cases),
        "where": tr.evidence.get("where", {}),
        "evidence": _evidence_json(tr.evidence),
        "force_error": _mean(fe),
        "validation_force_error": vfe,
        "damping_error": st.damping_error(),
        "validation_prediction_error": vpe,
    }


def _spring_mass_ambiguity(state: State) -> dict[str, Any] | None:
    """A stiffness and a mass both in phase with x: do the frequencies tell them apart."""
    H = np.zeros((2, 2))
    for c, e in zip(state.cases, state.evals, strict=True):
        vw = M.view(c, state.effects, None, e.q)
        A = M.nvep_columns(e.q, vw.x, vw.v)
        Z = np.column_stack([vw.x, vw.a])
        Q, _ = np.linalg.qr(A)
        Zp = Z - Q @ (Q.T @ Z)
        w = 1.0 / max(e.cost / c.n, 1e-12)
        H += w * (Zp.T @ Zp)
    rho = H[0, 1] / math.sqrt(max(H[0, 0] * H[1, 1], 1e-300))
    if abs(rho) > 0.995:
        return {"effect": "accumulator/inertia", "reason": (
            f"a spring and a moving mass are {100 * abs(rho):.1f}% correlated over these "
            "frequencies: their sum in phase with x is measured, not each")}
    return None
