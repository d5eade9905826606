"""The open-world term: a small interpretable force for a residual no named effect explains.

When no candidate of the library passes the evidence but the residual repeats from cycle to
cycle, :class:`Unexplained` fits a sparse sum of terms from a fixed library of functions of the
kinematics, each optionally times the coil current (``I / 1 A``)::

    F_unexplained = sum_j c_j phi_j(x / X, v / V) [I / 1 A]

with ``X``, ``V`` the test's own amplitude and peak speed, or (terms marked ``@``) the largest
amplitude and peak speed of the campaign (``x_ref``, ``v_ref``: a term that grows with the
stroke). The library (:data:`TERMS`, 18 functions, x 2 normalisations x 2 with or without the
current: 72 columns) covers the four symmetry classes (even or odd in x, even or odd in v):
powers of x, v, ``sgn(v) = tanh(v / 0.05)``, ``|v|`` and their products, plus a force that acts
only just after each velocity reversal.

Selection: greedy forward selection (orthogonal matching pursuit on the same projected quadratic
forms as the linear candidates: the per-test NVEP's linear columns are projected out first), at
most :data:`MAX_TERMS`, a term entering only when it lowers the information criterion by more
than ``ln N + 2 ln L`` (L the library's size: the price of choosing it among L); then terms whose
coefficient the tests do not agree on (a seeded bootstrap over tests: 90 % interval wider than
the estimate) are dropped, the worst first. The chosen set is then a linear candidate like any
other and goes through the same evidence (:func:`rig.diagnose.select.assess`: dBIC on effective
samples, held-out halves, the validation set, bootstrap), plus two gates of its own
(:func:`try_unexplained`): the current model's residual must repeat from cycle to cycle
(repeatable error at least :data:`REPEATS` times the non-repeatable one), and the term must
remove at least :data:`MATERIAL_SHARE` of the repeatable residual. The terms are chosen on the
identification tests only; the held-out halves re-fit their coefficients, not the choice.

The coefficients are in newtons. :func:`describe` turns a fitted term into a sentence for a test
engineer; ``sim/physics/unexplained.py`` adds it to the simulated load cell (``--write-sim``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

import numpy as np

from rig.analysis.terms import (
    BY_KEY,
    CAMPAIGN_PREFIX,
    CURRENT_SUFFIX,
    REF_KEYS,
    REVERSAL_WIDTH,
    library,
    term_columns,
)
from rig.diagnose import model as M
from rig.diagnose.candidates.base import Candidate, Param
from rig.diagnose.candidates.fitting import linear_profile, quad_forms
from rig.diagnose.cases import Case
from rig.diagnose.floor import mean_split
from rig.diagnose.profile import Context, Profile, QuadProfile
from rig.diagnose.select import MAGNITUDE_NOISES

Array = np.ndarray

NAME = "unexplained"
MAX_TERMS = 5
MATERIAL_SHARE = 0.10  # least share of the repeatable residual the term must remove
REPEATS = 0.5  # repeatable error at least this times the non-repeatable one


def references(cases: Sequence[Case]) -> dict[str, float]:
    """The campaign's scales: the largest amplitude and peak speed of the tests [m, m/s]."""
    return {"x_ref": max(abs(c.amplitude_m) for c in cases),
            "v_ref": max(2.0 * math.pi * c.frequency_hz * abs(c.amplitude_m) for c in cases)}


def normalised(case: Case, x: Array, v: Array) -> tuple[Array, Array]:
    """The test's kinematics over its own amplitude and peak velocity."""
    X = max(abs(case.amplitude_m), 1e-9)
    V = max(2.0 * math.pi * case.frequency_hz * X, 1e-12)
    return x / X, v / V


def columns(case: Case, keys: Sequence[str], x: Array, v: Array,
            refs: Mapping[str, float] | None = None) -> Array:
    """The library columns ``keys`` on samples (x, v) of ``case`` (N per newton coefficient)."""
    return term_columns(keys, x, v, float(case.current_a or 0.0), case.amplitude_m,
                        case.frequency_hz, refs)


def view_columns(case: Case, vw: M.View, q: Array, idx: Array, keys: Sequence[str],
                 refs: Mapping[str, float]) -> Array:
    """:func:`columns` on a view's samples: the term's regressor (see rig.diagnose.parallel)."""
    return columns(case, keys, vw.x, vw.v, refs)


def force(case: Case, params: Mapping[str, float], x: Array, v: Array, a: Array) -> Array:
    """The open-world term's force on samples of ``case`` (the model's additive hook)."""
    keys = [k for k in params if k in BY_KEY]
    if not keys:
        return np.zeros_like(x)
    refs = {k: float(params[k]) for k in REF_KEYS} if "x_ref" in params else None
    return columns(case, keys, x, v, refs) @ np.array([float(params[k]) for k in keys])


M.EXTRA_FORCES[NAME] = force


def repeats(cases: Sequence[Case], residuals: Sequence[Array]) -> str | None:
    """Why the residual is no case for a term of the cycle (None: it repeats)."""
    rep = mean_split(cases, residuals)
    if rep is None:
        return ("no test has two whole steady cycles: whether the residual repeats from "
                "cycle to cycle cannot be told")
    if not rep[0] >= REPEATS * rep[1]:
        return (f"the residual does not repeat from cycle to cycle (repeatable "
                f"{100 * rep[0]:.2f} % of the peak force against {100 * rep[1]:.2f} % that "
                "does not): no term of the cycle can explain it")
    return None


def repeatable_share(state0: Any, state1: Any, ev: dict[str, Any], least: float,
                     power: int = 1) -> list[str]:
    """Why the step from ``state0`` to ``state1`` removes too little of what repeats (or []).

    The share is of the repeatable force error (``power`` 1) or of its square (2: energy).
    """
    r0 = mean_split(state0.cases, state0.residuals())
    r1 = mean_split(state1.cases, state1.residuals())
    if r0 is None or r1 is None:
        return []
    share = 1.0 - (r1[0] / r0[0]) ** power if r0[0] > 0 else 0.0
    what = "repeatable residual" + (" energy" if power == 2 else "")
    ev["repeatable_removed" + ("_energy" if power == 2 else "")] = share
    if not share >= least:
        return [f"materiality: it removes {100 * share:.1f} % of the {what} "
                f"(needs {100 * least:.0f} %)"]
    return []


class Unexplained(Candidate):
    """A sparse force over the open-world library (see the module docs)."""

    name = NAME
    linear = True
    summary = "a force pattern the named effects do not describe"
    #: the rod models (a series spring, a freeplay) are approximate just after each reversal
    #: (the series stiffness comes out 1.35-1.81x at 1 kHz): a term fitted to what they leave
    #: would take up their leftovers, and their kinematics diverge at some trial fits (the
    #: freeplay's loose rod with no damping). Not tried beside them
    confounded_by = ("compliance", "backlash")

    def __init__(self) -> None:
        self.terms: tuple[str, ...] | None = None
        self.refs: dict[str, float] = {}
        self.params = ()
        self.primary = ()
        self.k = 1
        self.selection: list[dict[str, Any]] = []

    def _forms(self, ctx: Context, keys: tuple[str, ...]) -> QuadProfile:
        big = np.full(len(keys), np.inf)
        refs = self.refs
        return quad_forms(ctx, partial(view_columns, keys=keys, refs=refs), keys,
                          -big, big, dict(refs))

    def _select(self, ctx: Context, seed: int = 0) -> tuple[str, ...]:
        """Greedy forward selection, then the terms the tests do not agree on are dropped."""
        with_i = len({round(float(c.current_a or 0.0), 3) for c in ctx.cases}) >= 2
        keys = tuple(k for k, *_ in library(with_i))
        L = len(keys)
        qp = self._forms(ctx, keys)
        null = ctx.null_full
        n_total = max(float(ctx.neff.sum()), 2.0)
        price = math.log(n_total) + 2.0 * math.log(L)
        nt = len(null)

        def fit(S: list[int], w: Array) -> tuple[float, Array]:
            sub = QuadProfile(tuple(keys[i] for i in S), qp.c0, qp.g[:, S],
                              qp.H[:, S][:, :, S], np.full(len(S), -np.inf),
                              np.full(len(S), np.inf))
            beta = sub.solve(null, w, ctx.neff)
            c1 = sub.costs_at(beta, null)
            return float(np.sum(w * ctx.neff * np.log(c1 / np.maximum(null, 1e-300)))), beta

        # each column's largest force per newton of coefficient, in force noises (the test
        # where that is the most): a term whose force stays within MAGNITUDE_NOISES of the
        # noise everywhere is as likely what the NVEP leaves as physics, and is not taken
        reach = np.zeros(L)
        for c in ctx.cases:
            cols = columns(c, keys, c.x, c.v, self.refs)
            reach = np.maximum(reach, np.max(np.abs(cols), axis=0) / max(c.noise_n, 1e-12))

        def small(S: Sequence[int], beta: Array) -> Array:
            return np.abs(beta) * reach[list(S)] < MAGNITUDE_NOISES

        chosen: list[int] = []
        score = 0.0
        self.selection = []
        for _ in range(MAX_TERMS):
            best: tuple[float, int] | None = None
            for j in range(L):
                if j in chosen:
                    continue
                S = [*chosen, j]
                # a near-duplicate of a chosen column: skip (ill-conditioned)
                Hs = np.einsum("t,tij->ij", 1.0 / np.maximum(null, 1e-300),
                               qp.H[:, S][:, :, S])
                d = np.sqrt(np.maximum(np.diag(Hs), 1e-300))
                if not np.linalg.cond(Hs / np.outer(d, d)) < 1e6:
                    continue
                s, b = fit(S, np.ones(nt))
                if small(S, b)[-1]:
                    continue
                if best is None or s < best[0]:
                    best = (s, j)
            if best is None or not best[0] < score - price:
                break
            chosen.append(best[1])
            self.selection.append({"term": keys[best[1]], "score": best[0]})
            score = best[0]
        # a term whose coefficient the tests do not agree on (bootstrap over tests: the 90 %
        # interval wider than the estimate) is dropped, the weakest first, and the rest refitted
        rng = np.random.default_rng(seed)
        W = [rng.multinomial(nt, np.full(nt, 1.0 / nt)).astype(float) for _ in range(50)]
        while chosen:
            _s, beta = fit(chosen, np.ones(nt))
            tiny = small(chosen, beta)
            if tiny.any():  # refitted beside the others, a term can shrink to the noise
                worst = int(np.argmin(np.abs(beta) * reach[chosen]))
                self.selection.append({"dropped": keys[chosen[worst]],
                                       "largest_force_in_noises":
                                       float(abs(beta[worst]) * reach[chosen[worst]])})
                chosen.pop(worst)
                continue
            draws = np.array([fit(chosen, w)[1] for w in W])
            lo, hi = np.percentile(draws, [5, 95], axis=0)
            spread = (hi - lo) / np.maximum(np.abs(beta), 1e-300)
            worst = int(np.argmax(spread))
            if spread[worst] <= 1.0:
                break
            self.selection.append({"dropped": keys[chosen[worst]],
                                   "interval_over_estimate": float(spread[worst])})
            chosen.pop(worst)
        if chosen and not fit(chosen, np.ones(nt))[0] < -price:
            chosen = []
        return tuple(keys[i] for i in chosen)

    def profile(self, ctx: Context) -> Profile:
        """Choose the terms once (greedy), then an exact quadratic profile in their coefficients."""
        if self.terms is None:
            self.refs = references(ctx.cases)
            self.terms = self._select(ctx)
            fcap = 10.0 * max(c.fmax for c in ctx.cases)
            self.params = tuple(Param(k, k, 1.0, -fcap, fcap) for k in self.terms)
            self.primary = self.terms
            self.k = max(1, len(self.terms))
        keys = self.terms or ("sgn(v)",)
        qp = self._forms(ctx, keys)
        if not self.terms:
            # nothing worth a term: a zero profile (scores 0, rejected by the criterion)
            qp = QuadProfile(keys, qp.c0, np.zeros_like(qp.g), qp.H, np.zeros(1), np.zeros(1),
                             dict(self.refs))
        return linear_profile(ctx, [qp], ["library"])

    def drop(self, key: str, spread: float) -> None:
        """Take the chosen term ``key`` out (its bootstrap interval over its estimate)."""
        assert self.terms is not None
        self.terms = tuple(k for k in self.terms if k != key)
        self.params = tuple(p for p in self.params if p.key != key)
        self.primary = self.terms
        self.k = max(1, len(self.terms))
        self.selection.append({"dropped": key, "interval_over_estimate": spread,
                               "judged_on": "the evidence's bootstrap"})

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """No term chosen, a coefficient at zero, or one larger than ten peak forces."""
        if not self.terms:
            return "no library term lowers the information criterion by more than its price"
        return super().bound_problem(p)

    def checks(self, prof: Profile, cases: Sequence[Case], ev: dict[str, Any]) -> list[str]:
        """The term must remove a material share of the residual that repeats."""
        ev["selection"] = list(self.selection)
        ev["library_terms"] = len(library(True))
        return []

    def materiality(self, state0: Any, state1: Any, ev: dict[str, Any]) -> list[str]:
        """Share of the repeatable residual the accepted term removes (``state``: select.State)."""
        return repeatable_share(state0, state1, ev, MATERIAL_SHARE)

    def describe(self, p: Mapping[str, float], cases: Sequence[Case]) -> str | None:
        """See :func:`describe`."""
        return describe(p, cases)

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """The coefficient of each chosen term in newtons."""
        out: dict[str, Any] = {"terms_N": {k: float(p[k]) for k in (self.terms or ()) if k in p},
                               "normalisation": "x / amplitude, v / (2 pi f amplitude), I / 1 A;"
                               " terms marked @: x / x_ref, v / v_ref"}
        if "x_ref" in p:
            out["x_ref_mm"] = float(p["x_ref"]) * 1e3
            out["v_ref_mm_s"] = float(p["v_ref"]) * 1e3
        return out


def describe(params: Mapping[str, float], cases: Sequence[Case]) -> str:
    """A sentence for a test engineer: variables, symmetry, where in the cycle, scaling, kin."""
    keys = [k for k in params if k in BY_KEY and float(params[k]) != 0.0]
    if not keys:
        return "no term"
    # the term's force over one cycle of the largest stroke, at the campaign's mean current
    ph = np.linspace(0.0, 2.0 * math.pi, 720, endpoint=False)
    xn, vn = np.sin(ph), np.cos(ph)
    curs = [abs(float(c.current_a or 0.0)) for c in cases]
    i_mean = float(np.mean(curs)) if curs else 0.0
    # what each test's NVEP takes up of a term whatever it is (its offset: the term's mean;
    # its viscous coefficients together: v; its yield force: sgn(v)) is not what was found:
    # the symmetry, the place in the cycle and the scaling are of the rest
    basis = np.column_stack([np.ones_like(ph), vn, BY_KEY["sgn(v)"][0].f(xn, vn)])
    rest = np.eye(len(ph)) - basis @ np.linalg.pinv(basis)
    parts: dict[str, Array] = {}
    for k in keys:
        term, times_i, _camp = BY_KEY[k]
        parts[k] = float(params[k]) * (rest @ term.f(xn, vn)) * (i_mean if times_i else 1.0)
    total = sum(parts.values(), np.zeros_like(ph))
    energy = {k: float(np.mean(p**2)) for k, p in parts.items()}
    e_all = sum(energy.values()) or 1.0
    cls: dict[str, float] = {}
    for k, e in energy.items():
        t = BY_KEY[k][0]
        key = f"{t.x_parity} in x and {t.v_parity} in v"
        cls[key] = cls.get(key, 0.0) + e / e_all
    main = max(cls, key=lambda c: cls[c])
    vars_ = sorted(({"x" if "x" in k else "" for k in keys}
                    | {"v" if ("v" in k or "reversal" in k) else "" for k in keys}) - {""})
    if any(k.endswith(CURRENT_SUFFIX) for k in keys):
        vars_.append("current")
    rms = float(np.sqrt(np.mean(total**2)))
    peak = float(np.max(np.abs(total)))
    # where in the cycle: outer third of the stroke, and the first tenth of the speed
    e2: Array = total**2
    et = float(e2.sum()) or 1.0
    ends = float(e2[np.abs(xn) > 2.0 / 3.0].sum()) / et
    rev = float(e2[np.abs(vn) < 0.3].sum()) / et
    comp = float(e2[vn < 0].sum()) / et
    where = []
    if ends > 0.6:
        where.append(f"mostly near the stroke ends ({100 * ends:.0f} % of its energy in the "
                     "outer third of the stroke)")
    elif ends < 0.25:
        where.append(f"mostly mid-stroke ({100 * (1 - ends):.0f} % of its energy in the middle "
                     "two thirds)")
    else:
        where.append("spread along the stroke")
    if rev > 0.5:
        where.append(f"just after the velocity reversals ({100 * rev:.0f} % of its energy "
                     "below 30 % of the peak speed)")
    if abs(comp - 0.5) > 0.15:
        where.append(f"{'compression' if comp > 0.5 else 'extension'} carries "
                     f"{100 * max(comp, 1 - comp):.0f} % of it")
    # current and frequency scaling
    i_share = sum(energy[k] for k in keys if k.endswith(CURRENT_SUFFIX)) / e_all
    if i_share > 0.8:
        scale_i = "it grows in proportion to the coil current"
    elif i_share < 0.2:
        scale_i = "it does not depend on the current"
    else:
        scale_i = f"about {100 * i_share:.0f} % of it grows with the current"
    c_share = sum(energy[k] for k in keys if k.startswith(CAMPAIGN_PREFIX)) / e_all
    grows = "stroke and the speed" if any(
        "v" in k.split(" I")[0] for k in keys if k.startswith(CAMPAIGN_PREFIX)) else "stroke"
    if c_share > 0.8:
        scale_f = (f"it grows with the {grows} (the same function of x and v in every test: "
                   f"largest in the tests of largest {grows})")
    elif c_share < 0.2:
        scale_f = ("the same force pattern over the cycle at every frequency and amplitude (it "
                   "follows each test's own stroke and peak speed)")
    else:
        scale_f = (f"about {100 * c_share:.0f} % of it grows with the {grows}, the rest "
                   "follows each test's own stroke and peak speed")
    kin = []
    odd_v_even_x = cls.get("even in x and odd in v", 0.0)
    # of that class, the share in terms of the speed alone (v|v|, v^3, reversal): a damping
    # law, wherever in the stroke its departure from the NVEP's falls
    speed_only = sum(energy[k] for k in keys if "x" not in BY_KEY[k][0].name
                     and BY_KEY[k][0].v_parity == "odd") / e_all
    if odd_v_even_x > 0.3 and speed_only > 0.3 * odd_v_even_x:
        kin.append("a damping law the NVEP's viscous law does not follow (v|v|: orifice "
                   "flow; a fading friction after the reversals)")
    if odd_v_even_x > 0.3 and odd_v_even_x - speed_only > 0.3 * odd_v_even_x:
        if rev > 0.5:
            kin.append("a friction or a preyield plateau after the reversals (friction, "
                       "stick-slip of the seals)")
        elif ends > 0.5:
            kin.append("end_stop / stroke_friction (a force against the motion that grows "
                       "towards the stroke ends)")
        elif any(k.startswith(("sgn(v) x", "v x")) for k in keys):
            kin.append("stroke_friction (a friction that varies along the stroke)")
        else:
            kin.append("friction or a damping the NVEP's viscous law does not follow")
    if cls.get("odd in x and even in v", 0.0) > 0.3:
        kin.append("end_stop (a stiffening near the ends)" if ends > 0.5
                   else "accumulator (a spring along the stroke)")
    if cls.get("even in x and even in v", 0.0) > 0.3:
        e_v = sum(energy[k] for k in keys if BY_KEY[k][0].x_parity == "even"
                  and BY_KEY[k][0].v_parity == "even" and "v" in BY_KEY[k][0].name)
        e_x = sum(energy[k] for k in keys if BY_KEY[k][0].x_parity == "even"
                  and BY_KEY[k][0].v_parity == "even" and "v" not in BY_KEY[k][0].name)
        if e_v >= e_x:
            kin.append("asymmetry (compression and extension forces differ)")
        else:
            kin.append("a position-dependent force the same in both directions (the "
                       "accumulator's nonlinear part, a gas or magnetic force along the stroke)")
    if cls.get("odd in x and odd in v", 0.0) > 0.3:
        kin.append("sensor_delay / compliance (a force that turns with the loop, in phase "
                   "with x times the direction of motion)")
    terms = ", ".join(f"{params[k]:+.3g} N x {k}" for k in keys)
    at_i = f" at the campaign's mean current ({i_mean:.2g} A)" if any(
        k.endswith(CURRENT_SUFFIX) for k in keys) else ""
    of = (" (of the largest stroke and speed, for the @ terms)"
          if any(k.startswith(CAMPAIGN_PREFIX) for k in keys) else "")
    return (f"a force of {rms:.3g} N RMS ({peak:.3g} N peak) over one cycle{of}{at_i}, in "
            f"{', '.join(vars_)}; mostly {main} ({100 * cls[main]:.0f} % of its energy); "
            f"{'; '.join(where)}; {scale_i}; {scale_f}; it resembles "
            f"{' and '.join(kin) if kin else 'none of the named mechanisms'}. Terms: {terms} "
            "(x, v over the test's amplitude and peak speed, or with @ over x_ref and v_ref, "
            f"the largest of the campaign; sgn(v) = tanh(v / 0.05), reversal = sgn(v) "
            f"exp(-|v| / {REVERSAL_WIDTH}), I in A).")


def try_unexplained(state: Any, validation: Any, log: Callable[[str], None],
                    seed: int = 0) -> tuple[Any, str | None]:
    """Fit and weigh the open-world term on top of ``state`` (a :class:`select.State`).

    Returns the :class:`select.Trial` (accepted or not) and None, or None and why it is
    blocked (the residual does not repeat).
    """
    from rig.diagnose import select as S

    why = repeats(state.cases, state.residuals())
    if why:
        log(f"  unexplained    blocked: {why}")
        return None, why
    ctx = S.context(state, log)
    cand = Unexplained()
    tr = S.assess(cand, ctx, state, validation, seed)
    # the choice's bootstrap runs on the terms' quadratic forms at the current model's NVEP
    # shapes; the evidence's on the candidate's profile. A term that holds on the first and
    # not on the second is dropped, the least pinned down first, and the rest judged again
    while (not tr.accepted and cand.terms and len(cand.terms) > 1
           and any(r.startswith("bootstrap") for r in tr.reasons)):
        iv = tr.evidence["bootstrap"]["interval_90"]
        spread = {k: (iv[k][1] - iv[k][0]) / max(abs(float(tr.params.get(k, 0.0))), 1e-300)
                  for k in cand.terms if k in iv}
        worst = max(spread, key=lambda k: spread[k])
        if not spread[worst] > 1.0:
            break
        cand.drop(worst, spread[worst])
        log(f"  unexplained    {worst} dropped (90 % interval {spread[worst]:.2f} times its "
            "estimate)")
        tr = S.assess(cand, ctx, state, validation, seed)
    log(f"  unexplained    dBIC {tr.evidence['delta_bic']:10.1f}  terms "
        f"{', '.join(cand.terms or ()) or 'none'}  "
        f"{'accepted' if tr.accepted else 'rejected: ' + '; '.join(tr.reasons)}")
    return tr, None
