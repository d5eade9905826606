"""Evidence for a candidate effect, and forward selection of the effects the data demand.

A candidate fitted on top of the current model (:mod:`rig.diagnose.candidates`) is **accepted**
only when every one of these holds:

1. **information criterion**: ``dBIC = sum_i n_eff,i ln(RSS1_i / RSS0_i) + k ln(sum_i n_eff,i)
   < -BIC_MIN`` with the residual sums of squares of the refitted model on every sample and
   ``n_eff,i`` the AR(1) effective sample count of test i's residual under the candidate (a
   residual that is smooth over 50 samples counts as a few samples, not 50);
2. **held-out tests**: the tests, sorted by current and frequency, are split alternately into two
   halves; the shared parameters fitted on either half must lower the cost of the other half;
   with a validation set, the parameters fitted on all identification tests must lower the
   validation cost (per-test NVEP refitted, shared parameters held);
3. **bounds**: the primary parameters lie inside their physical range and not at its ends or at
   the null (the estimate is not a grid edge);
4. **stability**: over ``BOOT`` bootstrap resamples of the tests (seeded), at most 10 % of the
   re-estimates land at the null or a bound, and the 90 % interval of each primary parameter is
   narrower than its estimate.

Forward selection adds the accepted candidate with the most negative dBIC, refits, and tries the
rest again on top, until none is accepted.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from rig.analysis.fitting import effective_samples
from rig.diagnose import model as M
from rig.diagnose.candidates import CANDIDATES, Candidate
from rig.diagnose.candidates.linear import SPRING_MASS
from rig.diagnose.cases import Case
from rig.diagnose.locate import describe, locate
from rig.diagnose.parallel import map_cases
from rig.diagnose.profile import Context, Point, Profile, profile_indices

Array = np.ndarray

BIC_MIN = 10.0
BOOT = 50
BAD_FRACTION = 0.10
MODE_BIC = 10.0  # BIC difference below which two modes of an effect are not told apart
#: least share of the residual sum of squares a named effect must remove: with 10^5 samples
#: an information criterion passes a force far below the load cell's resolution (a 12 g
#: "inertia" of 0.04 N on a 1 kN damper); an effect worth naming explains more than that
MATERIAL_COST_SHARE = 0.005
#: beside accepted effects, the largest change a candidate makes to the predicted force (net
#: of the per-test NVEP refit) must reach this many times the test's force noise somewhere:
#: a smaller one is as likely what an accepted effect's model leaves (its estimate is never
#: exact: an end stop's contact 12 um off, a 2.5 ms delay 0.6 % long) as physics of its own
MAGNITUDE_NOISES = 3.0


@dataclass
class State:
    """A model over a set of tests: effects and the per-test evaluations."""

    cases: list[Case]
    effects: dict[str, dict[str, float]]
    evals: list[M.Evaluation]

    @property
    def costs(self) -> Array:
        """Per-test residual sums of squares."""
        return np.array([e.cost for e in self.evals])

    def force_errors(self) -> list[float]:
        """Per-test eq (27) errors."""
        return [e.force_error(c) for c, e in zip(self.cases, self.evals, strict=True)]

    def damping_errors(self) -> list[float]:
        """Per-test damping errors."""
        return [e.damping_error(c) for c, e in zip(self.cases, self.evals, strict=True)]

    def force_error(self) -> float:
        """Mean eq (27) error over the tests."""
        return float(np.mean(self.force_errors())) if self.cases else math.nan

    def damping_error(self) -> float:
        """Mean damping error over the tests."""
        return float(np.nanmean(self.damping_errors())) if self.cases else math.nan

    def residuals(self) -> list[Array]:
        """Per-test residuals (recording minus model)."""
        return [c.F - e.Fhat for c, e in zip(self.cases, self.evals, strict=True)]

    def neff(self) -> Array:
        """Per-test AR(1) effective sample counts of the residuals."""
        return np.array([effective_samples(r) for r in self.residuals()])


def _refit_one(case: Case, effects: M.Effects, q: Array, start: Array | None) -> M.Evaluation:
    ev = M.evaluate(case, effects, q)
    if start is not None:
        ev2 = M.evaluate(case, effects, start)
        if ev2.cost < ev.cost:
            ev = ev2
    return ev


def refit(state: State, effects: dict[str, dict[str, float]],
          starts: Sequence[Array] | None = None) -> State:
    """The same tests under other effects (per-test NVEP refitted, warm-started).

    With ``starts`` each test is also refitted from those coordinates and the lower cost kept.
    """
    st = list(starts) if starts is not None else [None] * len(state.cases)
    evals = map_cases(_refit_one, state.cases,
                      [(effects, e.q, s0) for e, s0 in zip(state.evals, st, strict=True)])
    return State(state.cases, {k: dict(v) for k, v in effects.items()}, evals)


def _evaluate(case: Case, effects: M.Effects, q: Array, idx: Array | None, iters: int,
              restart: bool) -> M.Evaluation:
    return M.evaluate(case, effects, q, idx, iters=iters, restart=restart)


def _cost(case: Case, effects: M.Effects, q: Array, idx: Array | None, iters: int,
          restart: bool) -> float:
    return _evaluate(case, effects, q, idx, iters, restart).cost


def null_state(state: State, new: State) -> State:
    """``state``'s model with each test also refitted from ``new``'s per-test NVEP.

    A candidate's refit may land a test's NVEP in a better basin than the current model's fit
    found; that gain belongs to the current model, not to the candidate effect: per test the
    lower-cost fit of the two is the null.
    """
    again = map_cases(_evaluate, state.cases, [(state.effects, e.q, None, 2, False)
                                               for e in new.evals])
    evals = [b if b.cost < a.cost else a for a, b in zip(state.evals, again, strict=True)]
    return State(state.cases, state.effects, evals)


def _baseline_one(case: Case) -> M.Evaluation:
    return M.evaluate(case, {}, case.q0)


def baseline(cases: Sequence[Case]) -> State:
    """The NVEP fitted per test, no effects."""
    cs = list(cases)
    return State(cs, {}, map_cases(_baseline_one, cs, [()] * len(cs)))


def distinct_frequencies(cases: Sequence[Case], tol: float = 0.02) -> int:
    """How many drive frequencies the tests span (within ``tol``, relative)."""
    fs = sorted(c.frequency_hz for c in cases)
    n = 0
    last = -math.inf
    for f in fs:
        if f > last * (1 + tol):
            n += 1
            last = f
    return n


def context(state: State, log: Callable[[str], None]) -> Context:
    """The candidates' view of the current model (profile samples, null costs, n_eff)."""
    idx = [profile_indices(c) for c in state.cases]
    null = np.array(map_cases(_cost, state.cases, [(state.effects, e.q, i, 1, True)
                                                   for e, i in zip(state.evals, idx,
                                                                   strict=True)]))
    return Context(
        cases=state.cases, effects={k: dict(v) for k, v in state.effects.items()},
        q=[e.q for e in state.evals], idx=idx, null=null, neff=state.neff(),
        n_sub=np.array([len(i) for i in idx], dtype=float), null_full=state.costs,
        frequencies=distinct_frequencies(state.cases), log=log,
    )


def halves(cases: Sequence[Case]) -> tuple[Array, Array]:
    """Alternate split of the tests sorted by current, then frequency (both halves span both)."""
    order = sorted(range(len(cases)), key=lambda i: (cases[i].current_a or 0.0,
                                                      cases[i].frequency_hz))
    a = np.zeros(len(cases))
    b = np.zeros(len(cases))
    for r, i in enumerate(order):
        (a if r % 2 == 0 else b)[i] = 1.0
    return a, b


def delta_bic(c0: Array, c1: Array, neff: Array, k: int) -> float:
    """Information-criterion change counted on effective samples (negative favours c1)."""
    ok = (c0 > 0) & (c1 > 0)
    return float(np.sum(neff[ok] * np.log(c1[ok] / c0[ok])) + k * math.log(max(neff.sum(), 2.0)))


@dataclass
class Trial:
    """A candidate fitted on top of the current model, with its evidence."""

    name: str
    candidate: Candidate
    params: dict[str, float]
    option: str
    state: State | None
    evidence: dict[str, Any]
    accepted: bool
    reasons: list[str] = field(default_factory=list)
    profile: Profile | None = None
    point: Point | None = None


def _primary_values(cand: Candidate, p: dict[str, float]) -> dict[str, float]:
    keys = [k for k in cand.primary if abs(p.get(k, 0.0)) > 0] or list(cand.primary[:1])
    return {k: p.get(k, 0.0) for k in keys}


def _change(cand: Candidate, a: Mapping[str, float], b: Mapping[str, float]) -> float:
    """Largest relative change of the primary parameters (of all, when it names none)."""
    return max((abs(b[k] - a[k]) / max(abs(a[k]), 1e-300) for k in cand.primary or tuple(a)),
               default=0.0)


def largest_change(state0: State, state1: State) -> tuple[float, float]:
    """The largest change of the predicted force between two models, and that test's noise.

    Over every test, relative to its force noise: (change [N], noise [N]) of the test where
    the change is the most noises.
    """
    best, noise, ratio = 0.0, 0.0, -1.0
    for c, a, b in zip(state0.cases, state0.evals, state1.evals, strict=True):
        if a.Fhat.shape != b.Fhat.shape:
            continue
        d = float(np.max(np.abs(b.Fhat - a.Fhat)))
        r = d / max(c.noise_n, 1e-12)
        if r > ratio:
            best, noise, ratio = d, c.noise_n, r
    return best, noise


def _shifted(ctx: Context, name: str, params: Mapping[str, float],
             shift: Mapping[tuple[str, str], float]) -> dict[str, dict[str, float]]:
    """The model's effects with ``name`` at ``params`` and the linear effects re-adjusted."""
    effects = ctx.with_effect(name, params)
    for (ename, key), d in shift.items():
        effects[ename][key] = effects[ename].get(key, 0.0) + d
    return effects


def assess(
    cand: Candidate, ctx: Context, state: State, validation: State | None, seed: int = 0,
) -> Trial:
    """Fit one candidate on top of ``state`` and weigh the evidence for it."""
    reasons: list[str] = []
    prof = cand.profile(ctx)
    pt = prof.estimate()
    params = prof.params(pt)
    option = prof.labels[pt[0]]
    pscore = prof.score(pt)
    shift = prof.shift(pt)
    if not pscore < 0:
        # the best point does not even lower the cost on the profile samples: no refit needed
        ev0: dict[str, Any] = {"delta_bic": pscore + cand.k * math.log(max(ctx.neff.sum(), 2.0)),
                               "delta_bic_from": "profile", "option": option}
        reasons.append("information criterion: no point of the profile lowers the cost")
        return Trial(cand.name, cand, params, option, None, ev0, False, reasons, prof, pt)
    effects = _shifted(ctx, cand.name, params, shift)
    new = refit(state, effects, prof.q_start)
    if cand.linear:
        # the quadratic profile holds the NVEP shape parameters at the current model's values,
        # which absorbed part of the effect: re-solve at the refitted shapes until it settles
        for _ in range(3):
            ctx1 = replace(ctx, q=[e.q for e in new.evals])
            p1 = cand.profile(ctx1)
            pt1 = p1.estimate()
            params1 = p1.params(pt1)
            change = _change(cand, params, params1)
            params, option, prof, pt = params1, p1.labels[pt1[0]], p1, pt1
            shift = prof.shift(pt)
            effects = _shifted(ctx, cand.name, params, shift)
            new = refit(new, effects, prof.q_start)
            if change < 0.01:
                break
    # the null model refitted from the candidate's per-test NVEP too: a gain that only comes
    # from a better basin of the per-test fit (restarts) is the null model's, not the effect's
    null = null_state(state, new)
    c0, c1 = null.costs, new.costs
    neff1 = new.neff()
    dbic = delta_bic(c0, c1, neff1, cand.k)
    ev: dict[str, Any] = {
        "delta_bic": dbic, "effective_samples": float(neff1.sum()),
        "raw_samples": int(sum(c.n for c in state.cases)), "shared_parameters": cand.k,
        "option": option,
    }
    if shift:
        ev["readjusted"] = {f"{e}.{k}": effects[e][k] for (e, k) in shift}
    if not dbic < -BIC_MIN:
        reasons.append(f"information criterion: dBIC = {dbic:.1f} (needs < {-BIC_MIN:g})")
    share = 1.0 - float(np.sum(c1)) / max(float(np.sum(c0)), 1e-300)
    ev["residual_share_removed"] = share
    if dbic < -BIC_MIN and not share >= MATERIAL_COST_SHARE:
        reasons.append(f"materiality: it removes {100 * share:.2f} % of the residual sum of "
                       f"squares (needs {100 * MATERIAL_COST_SHARE:g} %)")
    # against the null refitted from the candidate's fits too: a test whose NVEP fit jumped
    # to a better basin changes its prediction however small the effect (a 0.05 kg mass beside
    # a 2.5 ms delay moved one test's prediction by 50 noises, the other eight's by 2 or less)
    change, noise = largest_change(null, new)
    ev["largest_change_N"] = {"change": change, "force_noise": noise}
    if not change >= MAGNITUDE_NOISES * noise:
        beside = f"beside {', '.join(state.effects)} " if state.effects else ""
        reasons.append(f"magnitude: {beside}it changes the predicted force by at most "
                       f"{change:.3g} N, within {MAGNITUDE_NOISES:g} times the force noise "
                       f"({noise:.3g} N)")
    # held-out halves: where the effect acts in both halves (its score at the full-data
    # estimate below -BIC_MIN on each), the parameters fitted on either must improve the other
    wa, wb = halves(state.cases)
    ho: dict[str, Any] = {}
    ok_halves = True
    acts = {n: prof.score(pt, w) < -BIC_MIN for n, w in (("A", wa), ("B", wb))}
    tested = 0
    for name, other, wfit, wtest in (("A", "B", wa, wb), ("B", "A", wb, wa)):
        if wfit.sum() == 0 or wtest.sum() == 0:
            continue
        p_h = prof.estimate(wfit, option=pt[0])  # the form chosen on every test
        gain = prof.score(p_h, wtest)
        cost = prof.costs(p_h)
        fe0 = [math.sqrt(prof.null[i] / prof.n_sub[i]) / c.fmax
               for i, c in enumerate(state.cases) if wtest[i]]
        fe1 = [math.sqrt(cost[i] / prof.n_sub[i]) / c.fmax
               for i, c in enumerate(state.cases) if wtest[i]]
        ho[f"fit_on_{name}"] = {
            "params": cand.report(prof.params(p_h), state.cases), "gain_on_other": gain,
            "acts_on_both": bool(acts[name] and acts[other]),
            "force_error_before": float(np.mean(fe0)), "force_error_after": float(np.mean(fe1)),
        }
        if acts[name] and acts[other]:
            tested += 1
            if not gain < 0:
                ok_halves = False
    acting = int(acts["A"]) + int(acts["B"])
    ev["heldout"] = ho
    # validation set: the shared parameters held, the NVEP refitted per test
    val_state = None
    val_ok: bool | None = None
    if validation is not None and validation.cases:
        val_state = refit(validation, effects)
        g = delta_bic(null_state(validation, val_state).costs, val_state.costs, val_state.neff(), 0)
        change = sum(float(np.sum((a.Fhat - b.Fhat) ** 2))
                     for a, b in zip(validation.evals, val_state.evals, strict=True))
        noise = sum(c.n * c.noise_n**2 for c in validation.cases)
        exercised = change > 0.1 * noise
        ev["validation"] = {"gain": g, "exercised": bool(exercised),
                            "force_error_before": validation.force_error(),
                            "force_error_after": val_state.force_error()}
        if exercised:
            val_ok = g < 0
            if not val_ok:
                reasons.append(f"validation: the validation cost does not fall (gain {g:.1f})")
    if not ok_halves:
        reasons.append("held-out: parameters fitted on one half of the tests do not improve "
                       "the other half")
    elif tested == 0:
        if acting == 1 and val_ok:
            ev["heldout"]["note"] = ("the effect acts in one half of the tests only; the "
                                     "validation set is the held-out evidence")
        else:
            reasons.append(f"held-out: the effect acts in {acting} of the two halves of the "
                           "tests" + ("" if val_ok else " and no validation set shows it"))
    reasons += cand.checks(prof, state.cases, ev)
    # bounds
    bp = cand.bound_problem(params)
    ev["bounds"] = bp or "inside"
    if bp:
        reasons.append(f"bounds: {bp}")
    # bootstrap over tests
    rng = np.random.default_rng(seed)
    n = len(state.cases)
    prim = _primary_values(cand, params)
    draws: dict[str, list[float]] = {k: [] for k in prim}
    derived = cand.derived(params)
    dvals: dict[str, list[float]] = {k: [] for k in derived}
    bad = 0
    opts: dict[str, int] = {}
    for _ in range(BOOT):
        w = rng.multinomial(n, np.full(n, 1.0 / n)).astype(float)
        pb = prof.estimate(w)
        pp = prof.params(pb)
        opts[prof.labels[pb[0]]] = opts.get(prof.labels[pb[0]], 0) + 1
        if cand.bound_problem(pp) or not prof.score(pb, w) < 0:
            bad += 1
        for k in draws:
            draws[k].append(prof.value(pb, k, w) if k in pp else 0.0)
        for k, val in cand.derived(pp).items():
            dvals[k].append(val)
    boot: dict[str, Any] = {"resamples": BOOT, "at_null_or_bound": bad / BOOT,
                            "options": opts, "interval_90": {}}
    stable = bad / BOOT <= BAD_FRACTION
    for k, vals in draws.items():
        lo, hi = np.percentile(vals, [5, 95])
        name, iv = cand.interval(k, float(lo), float(hi))
        boot["interval_90"][name] = iv
        if not (hi - lo) <= abs(prim[k]):
            stable = False
    for k, vals in dvals.items():  # held to as a primary parameter is, in reported units
        lo, hi = np.percentile(vals, [5, 95])
        boot["interval_90"][k] = [float(lo), float(hi)]
        if not (hi - lo) <= abs(derived[k]):
            stable = False
    boot["stable"] = stable
    ev["bootstrap"] = boot
    if not stable:
        reasons.append(f"bootstrap: unstable ({100 * bad / BOOT:.0f}% of resamples at the null "
                       "or a bound, or the 90% interval wider than the estimate)")
    if len(prof.options) > 1:
        ev["option_scores"] = {lab: prof.option_score(o) for o, lab in enumerate(prof.labels)}
    reasons += cand.materiality(state, new, ev)
    tr = Trial(cand.name, cand, params, option, new, ev, not reasons, reasons, prof, pt)
    tr.evidence["validation_state"] = val_state
    return tr


def where(state0: State, state1: State) -> dict[str, Any]:
    """Where an effect acts: the decomposition of the model change it brings."""
    diff = [e1.Fhat - e0.Fhat for e0, e1 in zip(state0.evals, state1.evals, strict=True)]
    loc = locate(state0.cases, diff)
    r0 = sum(float(r @ r) for r in state0.residuals())
    r1 = sum(float(r @ r) for r in state1.residuals())
    loc["residual_energy_removed"] = 1.0 - r1 / r0 if r0 > 0 else 0.0
    loc["summary"] = describe(loc)
    return loc


@dataclass
class Selection:
    """The outcome of forward selection over the per-test candidates."""

    steps: list[Trial]
    states: list[State]  # state after each accepted step (states[0]: the start)
    validation_states: list[State | None]
    rejected: dict[str, Trial]
    blocked: dict[str, str]
    ambiguities: list[dict[str, Any]]


def forward_select(
    state: State, validation: State | None = None, log: Callable[[str], None] | None = None,
    seed: int = 0, max_effects: int = 4, candidates: Sequence[type[Candidate]] = CANDIDATES,
) -> Selection:
    """Add accepted effects one at a time (most negative dBIC first) until none is accepted."""
    say = log or (lambda s: None)
    steps: list[Trial] = []
    states = [state]
    vstates: list[State | None] = [validation]
    rejected: dict[str, Trial] = {}
    blocked: dict[str, str] = {}
    ambiguities: list[dict[str, Any]] = []
    hopeless: set[str] = set()
    traded: dict[str, tuple[Trial, tuple[str, ...]]] = {}
    small: dict[str, tuple[Trial, tuple[str, ...]]] = {}  # failed the magnitude alone
    unsettled: dict[str, tuple[Trial, tuple[str, ...]]] = {}  # gains, yet the error rises
    rounds: list[dict[str, float]] = []  # every round's in-sample gains (dBIC) by candidate
    paired = False  # the spring-mass pair tried (once)

    def _step(t: Trial, state: State, validation: State | None,
              how: str = "") -> tuple[State, State | None]:
        """Name ``t``: the model after it, and the validation tests' refit under it."""
        rejected.pop(t.name, None)
        assert t.state is not None
        t.evidence["where"] = where(state, t.state)
        steps.append(t)
        states.append(t.state)
        validation = t.evidence.get("validation_state") or validation
        vstates.append(validation)
        say(f"accepted {t.name} ({t.option}){how}: {t.candidate.report(t.params, t.state.cases)}")
        return t.state, validation

    nested = {(c.name, g) for c in candidates for g in c.generalizes}
    nested |= {(g, c) for c, g in nested}  # either way round
    for _ in range(max_effects):
        ctx = context(state, say)
        trials = []
        for cls in candidates:
            cand = cls()
            if cand.name in state.effects:
                continue
            if any(cand.name in t.candidate.generalizes for t in steps):
                # an accepted effect contains this one's model (friction inside friction along
                # the stroke): its parameters take this one up, the polish re-fits them
                continue
            if cand.name in hopeless:
                # a grid candidate none of whose points lowered the cost in an earlier round
                # is not profiled again (linear candidates are cheap and always are)
                continue
            why = cand.blocked(ctx)
            if why:
                blocked[cand.name] = why
                continue
            t0 = time.perf_counter()
            tr = assess(cand, ctx, state, validation, seed)
            tr.evidence["time_s"] = time.perf_counter() - t0
            say(f"  [{tr.evidence['time_s']:.1f} s]"
                f"  {cand.name:14s} dBIC {tr.evidence['delta_bic']:10.1f}  "
                f"{'accepted' if tr.accepted else 'rejected: ' + '; '.join(tr.reasons)}")
            trials.append(tr)
            if not cand.linear and tr.evidence.get("delta_bic_from") == "profile":
                hopeless.add(cand.name)
        rounds.append({t.name: float(t.evidence["delta_bic"]) for t in trials})
        ok = [t for t in trials if t.accepted]
        for t in trials:
            if not t.accepted:
                rejected[t.name] = t
                if state.effects and t.name not in traded and _bootstrap_only(t):
                    # the first round it traded off: with the effects then in the model
                    traded[t.name] = (t, tuple(state.effects))
                if t.name not in small and _small_only(t):
                    small[t.name] = (t, tuple(state.effects))
                if t.name not in unsettled and _unsettled(t):
                    unsettled[t.name] = (t, tuple(state.effects))
        if not ok and not paired:
            # a spring and a mass that lower the cost only together (_pair)
            paired = True
            ok = _pair(state, validation, {c.name: c for c in candidates}, blocked, rejected,
                       seed, say)
            if len(ok) == 2:
                for t in ok:
                    state, validation = _step(t, state, validation, " in a pair")
                state, validation = polish(steps, state, validation, say)
                states[-1] = state
                vstates[-1] = validation
                continue
        if not ok:
            break
        for t, others in [(t, confounded(t.candidate, state)) for t in ok]:
            if not others:
                continue
            # accepted on its own evidence, but beside an effect whose model leaves its
            # leftovers where this one acts: reported as not separable, not named, not retried
            ok.remove(t)
            hopeless.add(t.name)
            why = (f"beside {others} it passes every piece of evidence (dBIC "
                   f"{t.evidence['delta_bic']:.0f}), but it acts where the {others} model is "
                   f"approximate: whether {t.name} acts too or takes up what that model leaves "
                   "cannot be told from these tests")
            _not_named(t, others, why, ambiguities, rejected)
            say(f"  {t.name} not named: not separable from {others}")
        if not ok:
            break
        best = min(ok, key=lambda t: t.evidence["delta_bic"])
        best = _simplest(best, ok, rejected, say)
        # (not a candidate containing the accepted one, or contained in it: a stable special
        # case is the better name for what the unstable general one gains)
        big = [t for t in trials if not t.accepted and _bootstrap_only(t)
               and (t.name, best.name) not in nested
               and t.evidence["delta_bic"] < DOMINANT * best.evidence["delta_bic"]]
        if big and state.effects:
            # beside the effects named so far, a structure several times larger than the best
            # accepted effect's, which a named effect explains in sample but not stably, is
            # still in the residual: a smaller effect added now would take up part of it (a
            # delay beside an unresolved freeplay). In the first round the best stable
            # explanation is named; the unstable one, if it stays so beside it, is reported
            # as not separable from it (trades_off)
            u = min(big, key=lambda t: t.evidence["delta_bic"])
            du, db = u.evidence["delta_bic"], best.evidence["delta_bic"]
            why = (f"it passes every piece of evidence (dBIC {db:.0f}), but {u.name} gains "
                   f"{du / db:.1f} times as much (dBIC {du:.0f}) and fails only the bootstrap: "
                   f"while that structure is left in the model's residual, {best.name} could "
                   "be taking up part of it")
            _not_named(best, u.name, why, ambiguities, rejected)
            say(f"  {best.name} not named: {u.name} gains {du / db:.1f} times as much and "
                "is unstable")
            break
        scores = best.evidence.get("option_scores")
        if best.name == "sensor_delay" and scores:
            vals = sorted(scores.values())
            if len(vals) > 1 and vals[1] - vals[0] < MODE_BIC:
                ambiguities.append({
                    "effect": "sensor_delay", "what": "mode (delay or low-pass)",
                    "reason": (f"a pure delay and a first-order low-pass fit equally well "
                               f"(scores {', '.join(f'{k} {v:.1f}' for k, v in scores.items())}"
                               f"); at these frequencies both are a phase lag"),
                })
        state, validation = _step(best, state, validation)
        if len(steps) >= 2:
            # the effects accepted before re-fitted beside this one before the next round: a
            # form chosen while another effect's structure was in the residual (a friction
            # linear along the stroke, chosen before the gas spring it curves beside) would
            # leave the next candidate a remainder to take up
            state, validation = polish(steps, state, validation, say)
            states[-1] = state
            vstates[-1] = validation
    ambiguities.extend(taken_up(rounds, [t.name for t in steps], nested))
    ambiguities.extend(trades_off(traded, [t.name for t in steps], nested,
                                  {a["effect"] for a in ambiguities}))
    ambiguities.extend(reported(small, [t.name for t in steps],
                                {a["effect"] for a in ambiguities}, _small_reason))
    ambiguities.extend(reported(unsettled, [t.name for t in steps],
                                {a["effect"] for a in ambiguities}, _unsettled_reason))
    return Selection(steps, states, vstates, rejected, blocked, ambiguities)


def _pair(state: State, validation: State | None, cands: Mapping[str, type[Candidate]],
          blocked: Mapping[str, str], rejected: Mapping[str, Trial], seed: int,
          say: Callable[[str], None]) -> list[Trial]:
    """A gas spring and a moving mass (:data:`SPRING_MASS`) together, then each beside the other.

    On a sine both act in phase with x: ``k - m w^2`` changes sign over the frequencies when
    they are alike, and neither may lower the cost alone. The mass is profiled beside a linear
    spring seeded at zero, which re-adjusts with it (``quad_forms(..., readjust=...)``). Where
    that joint fit is accepted, the spring is assessed beside the mass found, and the mass again
    beside the spring found, each with the other re-adjusting. Both accepted: both are named
    (the spring first); otherwise neither. Tried only where one of the two alone gained in
    sample and was rejected. (Tried and not kept, session 18: a cavitation beside a spring
    seeded so; the joint floor is accepted, the spring beside it is not.)
    """
    spring, mass = SPRING_MASS
    if (spring not in cands or mass not in cands or {spring, mass} & set(state.effects)
            or {spring, mass} & set(blocked)):
        return []
    if not any(t is not None and t.evidence.get("delta_bic", 0.0) < -BIC_MIN
               for t in (rejected.get(spring), rejected.get(mass))):
        return []
    seed_eff = {**{k: dict(v) for k, v in state.effects.items()},
                spring: {"k": 0.0, "k2": 0.0, "kappa": 0.0, "n": 1.4}}
    s0 = State(state.cases, seed_eff, state.evals)  # the spring at zero: the same model

    def tell(what: str, tr: Trial) -> None:
        say(f"  pair: {what}: dBIC {tr.evidence['delta_bic']:.1f}, "
            + ("accepted" if tr.accepted else "rejected: " + "; ".join(tr.reasons)))

    joint = assess(cands[mass](), context(s0, say), s0, validation, seed)
    tell(f"{mass} beside a {spring} re-adjusting", joint)
    if not joint.accepted:
        return []
    s_mass = refit(state, {**state.effects, mass: dict(joint.params)})
    tr_s = assess(cands[spring](), context(s_mass, say), s_mass, validation, seed)
    tell(f"{spring} beside {mass}", tr_s)
    if not tr_s.accepted or tr_s.state is None:
        return []
    s_spring = refit(state, {k: v for k, v in tr_s.state.effects.items() if k != mass})
    tr_m = assess(cands[mass](), context(s_spring, say), s_spring, validation, seed)
    tell(f"{mass} beside {spring}", tr_m)
    if not tr_m.accepted:
        return []
    note = ("named as a pair with {0}: alone neither is accepted; its evidence is beside "
            "the {0}")
    tr_s.evidence["pair"] = note.format(mass)
    tr_m.evidence["pair"] = note.format(spring)
    # the spring's step is the model with the spring alone (its trial's state held both)
    tr_s.state = s_spring
    tr_s.params = dict(s_spring.effects[spring])
    tr_s.evidence["validation_state"] = (refit(validation, s_spring.effects)
                                         if validation is not None and validation.cases
                                         else None)
    return [tr_s, tr_m]


def _simplest(best: Trial, ok: Sequence[Trial], rejected: dict[str, Trial],
              say: Callable[[str], None]) -> Trial:
    """The accepted special case of ``best`` when what ``best`` adds to it is within the noise.

    A candidate that contains another (``generalizes``: a friction along the stroke contains
    the friction) gains at least as much in sample; when the two models' predictions differ
    by less than ``MAGNITUDE_NOISES`` force noises everywhere, the general one's extra part is
    as likely what the models leave as physics (a breakaway friction that fades with speed
    took a 5 N curvature along the stroke), and the special case is the name.
    """
    simpler = [t for t in ok if t.name in best.candidate.generalizes and t.state is not None]
    if not simpler or best.state is None:
        return best
    s = min(simpler, key=lambda t: t.evidence["delta_bic"])
    assert s.state is not None
    change, noise = largest_change(s.state, best.state)
    if change >= MAGNITUDE_NOISES * noise:
        return best
    best.evidence["largest_change_N"] = {"change": change, "force_noise": noise,
                                         "beside": s.name}
    best.reasons.append(f"magnitude: its part beyond {s.name} changes the predicted force by "
                        f"at most {change:.3g} N, within {MAGNITUDE_NOISES:g} times the force "
                        f"noise ({noise:.3g} N): {s.name} is the name")
    best.accepted = False
    rejected[best.name] = best
    say(f"  {best.name} not named: beyond {s.name} it changes the force by {change:.2g} N, "
        f"within {MAGNITUDE_NOISES:g} noises")
    return s


def _not_named(tr: Trial, others: str, why: str, ambiguities: list[dict[str, Any]],
               rejected: dict[str, Trial]) -> None:
    """An accepted trial not named: reported as not separable from ``others``.

    Its evidence is listed under the rejected candidates, with that reason.
    """
    ambiguities.append({"effect": tr.name, "what": f"not separable from {others}",
                        "reason": why})
    tr.reasons.append(f"not separable from {others}: {why}")
    rejected[tr.name] = tr


def confounded(cand: Candidate, state: State) -> str:
    """The accepted effects (comma-separated, '' if none) that confound ``cand``."""
    return ", ".join(n for n in cand.confounded_by if n in state.effects)


#: a candidate not named whose in-sample gain was at least this share of the chosen effect's,
#: and that lost at least ``TAKEN_UP`` of it once that effect was in the model, is reported as
#: not told apart from it
ALIKE_SHARE = 0.5
TAKEN_UP = 0.7


#: after the first round, the best accepted effect is not named (and selection stops) when a
#: candidate that failed the bootstrap alone gains this many times as much (dBIC): the
#: unresolved structure dominates the residual
DOMINANT = 3.0


#: a candidate still gaining at least this much (dBIC) beside the accepted effects but rejected
#: by the bootstrap alone is reported as trading off with them
TRADE_DBIC = -100.0


def _bootstrap_only(tr: Trial) -> bool:
    """Whether a rejected trial gained at least ``TRADE_DBIC`` and failed the bootstrap alone."""
    d = float(tr.evidence.get("delta_bic", 0.0))
    return d <= TRADE_DBIC and bool(tr.reasons) and all(r.startswith("bootstrap")
                                                        for r in tr.reasons)


def _small_only(tr: Trial) -> bool:
    """Whether a rejected trial failed the magnitude beside accepted effects alone."""
    return bool(tr.reasons) and all(r.startswith("magnitude: beside") for r in tr.reasons)


def _small_reason(tr: Trial, beside: str) -> str:
    lc = tr.evidence.get("largest_change_N", {})
    return (f"beside {beside} it passes the evidence (dBIC "
            f"{float(tr.evidence['delta_bic']):.0f}) but changes the predicted force by at most "
            f"{float(lc.get('change', 0.0)):.2g} N, within {MAGNITUDE_NOISES:g} times the force "
            f"noise ({float(lc.get('force_noise', 0.0)):.2g} N): as likely what their models "
            "leave (no estimate is exact) as an effect of its own")


def _unsettled(tr: Trial) -> bool:
    """Whether a rejected trial gains at least ``TRADE_DBIC`` yet raises the squared error.

    The information criterion sums the log cost ratio over the tests: it gains where some
    tests' fits improve many-fold while others' get worse. Beside the effects in the model the
    candidate's per-test fits then land in different basins: the two cannot be fitted together.
    """
    d = float(tr.evidence.get("delta_bic", 0.0))
    return d <= TRADE_DBIC and float(tr.evidence.get("residual_share_removed", 0.0)) < 0.0


def _unsettled_reason(tr: Trial, beside: str) -> str:
    return (f"{'beside ' + beside if beside else 'on its own'} it gains dBIC "
            f"{float(tr.evidence['delta_bic']):.0f} summed over the tests' log costs, yet raises "
            f"the summed squared error by {-100 * float(tr.evidence['residual_share_removed']):.0f}"
            " %: the tests' fits land in different basins, and whether it acts cannot be told "
            "from these tests with this model")


def reported(found: Mapping[str, tuple[Trial, Sequence[str]]], chosen: Sequence[str],
             already: Collection[str], why: Callable[[Trial, str], str]
             ) -> list[dict[str, Any]]:
    """Rejected candidates one rule reports: not separable from the effects beside them.

    ``found`` holds each candidate's first trial the rule caught, with the effects then in the
    model: ``_small_only`` (every piece of evidence passed but the magnitude: so small a force
    is as likely what their models leave, ``MAGNITUDE_NOISES``) or ``_unsettled`` (a gain that
    raises the squared error; from the first round, with no effect beside it, "fits do not
    settle"). ``why`` words the reason. Not those chosen later or reported already.
    """
    out: list[dict[str, Any]] = []
    for name, (tr, beside) in found.items():
        if name in chosen or name in already:
            continue
        others = ", ".join(beside)
        out.append({"effect": name,
                    "what": f"not separable from {others}" if others else "fits do not settle",
                    "reason": why(tr, others)})
    return out


def trades_off(traded: Mapping[str, tuple[Trial, Sequence[str]]], chosen: Sequence[str],
               nested: Collection[tuple[str, str]], already: Collection[str]
               ) -> list[dict[str, Any]]:
    """Candidates a bootstrap rejected alone beside accepted effects: not separable from them.

    ``traded`` holds, per candidate, the first round's trial that failed the bootstrap alone
    with at least one effect in the model, and those effects. With them in the model such a
    candidate still pays for itself in sample and passes the held-out, validation and
    physical checks, but its estimate does not hold under resampling the tests: it trades off
    with what is already there (a series spring and a force delay both tilt the loops; a
    freeplay and a moving mass both act at the reversals). A later round may add more
    effects and other reasons: the first round is the one that tells.
    """
    out: list[dict[str, Any]] = []
    for name, (tr, beside) in traded.items():
        # beside the effect it contains (then or later: its gain was that effect's), what it
        # gains tests its own extra part
        if name in chosen or name in already or any((name, c) in nested
                                                     for c in (*beside, *chosen)):
            continue
        others = ", ".join(beside)
        d = float(tr.evidence["delta_bic"])
        out.append({
            "effect": name, "what": f"not separable from {others}",
            "reason": (f"beside {others} it still gains dBIC {d:.0f} and passes every "
                       "other piece of evidence, but its estimate does not hold when the "
                       f"tests are resampled: it trades off with {others} on these tests")})
    return out


def taken_up(rounds: Sequence[Mapping[str, float]], chosen: Sequence[str],
             nested: Collection[tuple[str, str]] = (),
             ) -> list[dict[str, Any]]:
    """The candidates whose gain an accepted effect took up: not separable from it here.

    Round k chose ``chosen[k]``; a candidate X not named that gained (dBIC) at least
    ``ALIKE_SHARE`` of the chosen effect's gain in round k and kept less than 1 - ``TAKEN_UP``
    of its own gain in round k + 1 acts on these tests like the chosen effect: whether X is
    present too cannot be told. ``nested`` holds (a, b) both ways round when a contains b.
    """
    out: list[dict[str, Any]] = []
    named = set(chosen)
    seen: set[str] = set()
    for k, best in enumerate(chosen):
        if k + 1 >= len(rounds) or best not in rounds[k]:
            continue
        gain = -rounds[k][best]
        for name, d in rounds[k].items():
            if name in named or name in seen or gain <= 0.0 or (name, best) in nested:
                continue
            before = -d
            after = -rounds[k + 1].get(name, 0.0)
            if before >= ALIKE_SHARE * gain and after <= (1.0 - TAKEN_UP) * before:
                seen.add(name)
                out.append({
                    "effect": name, "what": f"not separable from {best}",
                    "reason": (f"on its own it gained dBIC {d:.0f} ({best}: "
                               f"{rounds[k][best]:.0f}); with {best} in the model "
                               f"{-after:.0f}: {best} takes up what it explains, so whether "
                               f"{name} acts too cannot be told from these tests")})
    return out


def polish(
    steps: Sequence[Trial], state: State, validation: State | None, say: Callable[[str], None],
) -> tuple[State, State | None]:
    """Re-fit each accepted effect with the others held (one sweep; kept where it helps).

    An effect accepted early may have absorbed part of one accepted later (a spring taking up
    the in-phase part of a delay); the sweep gives it back.
    """
    for tr in steps:
        others = {k: dict(v) for k, v in state.effects.items() if k != tr.name}
        minus = refit(state, others)
        ctx = context(minus, say)
        prof = tr.candidate.profile(ctx)
        pt = prof.estimate()
        params = prof.params(pt)
        effects = ctx.with_effect(tr.name, params)
        for (ename, key), d in prof.shift(pt).items():
            effects[ename][key] = effects[ename].get(key, 0.0) + d
        new = refit(minus, effects, prof.q_start)
        if tr.candidate.linear:
            for _ in range(3):
                p1 = tr.candidate.profile(replace(ctx, q=[e.q for e in new.evals]))
                params1 = p1.params(p1.estimate())
                change = _change(tr.candidate, params, params1)
                params = params1
                effects[tr.name] = dict(params)
                new = refit(new, effects)
                if change < 0.01:
                    break
        if float(new.costs.sum()) < float(state.costs.sum()):
            say(f"polished {tr.name}: {tr.candidate.report(params, state.cases)}")
            state = new
            if validation is not None:
                validation = refit(validation, effects)
    for tr in steps:
        tr.params = dict(state.effects[tr.name])
    return state, validation
