"""Candidates for physics that depends on the stroke: its direction and the position along it.

* :class:`Asymmetry`: compression and rebound differ, the yield part ``Fc tanh(v / 4 eps_c)``
  and/or the viscous part of the NVEP force larger on one stroke by a ratio (a single-rod
  damper's valve pressure acts on the full piston in one stroke and on the annulus in the
  other);
* :class:`EndStop`: bump stops near the stroke ends, a stiff spring beyond a contact point with
  a smooth onset, at fixed positions of the rod (so only the tests whose stroke reaches them
  see them);
* :class:`StrokeFriction`: a seal friction whose amplitude varies along the stroke (side load,
  seal wear), ``(F0 + F1 x + F2 x^2) tanh(v / vs)``, unlike ``friction``, the same everywhere.

All three are linear in their amplitudes for given shape parameters (contact points, onset,
smoothing), so each is a set of exact quadratic profiles over a small grid of those.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np
from scipy.optimize import minimize

from rig.diagnose import model as M
from rig.diagnose.candidates.base import Candidate, Param
from rig.diagnose.candidates.fitting import (
    Regressor,
    grid_profile,
    linear_profile,
    pattern_search,
    quad_forms_many,
    refit_q,
)
from rig.diagnose.cases import Case
from rig.diagnose.profile import (
    Array,
    Context,
    GridProfile,
    Option,
    Profile,
    QuadProfile,
    log_score,
    merge,
)


def _nonzero_inside(cand: Candidate, p: Mapping[str, float]) -> str | None:
    """At least one primary parameter away from zero, none at (or outside) its bounds."""
    live = [k for k in cand.primary if p.get(k, 0.0) != 0.0]
    if not live:
        return "every amplitude at the null (0)"
    for key in live:
        q = cand.param(key)
        val = p[key]
        if not (q.lower < val < q.upper):
            return f"{q.out} = {val * q.scale:.4g} at or outside its physical range"
    return None


# the regressors of the stroke candidates: module-level, so that a worker process of
# ``rig diagnose --workers`` can be sent them (functools.partial binds their parameters)
def asymmetry_column(case: Case, vw: M.View, q: Array, idx: Array, part: str) -> Array:
    """The yield part (``ay``), the viscous part (``ac``) or both (``a``), signed by stroke."""
    ya, va = M.asymmetry_parts(q, vw.x, vw.v)
    return {"ay": ya, "ac": va, "a": ya + va}[part][:, None]


def stop_columns(case: Case, vw: M.View, q: Array, idx: Array, xc: float, xr: float, w: float,
                 form: str) -> Array:
    """The end stops' shapes: compression, rebound or both (two columns)."""
    sc, sr = M.end_stop_shapes(vw.x, xc, xr, w)
    if form == "compression":
        return sc[:, None]
    if form == "rebound":
        return sr[:, None]
    return np.column_stack([sc, sr])


def stroke_friction_columns(case: Case, vw: M.View, q: Array, idx: Array, vs: float,
                            keys: tuple[str, ...]) -> Array:
    """Friction steps at the reversals growing with the rod position (``F0``, ``F1``, ``F2``)."""
    s = np.tanh(vw.v / vs)
    cols = {"F0": s, "F1": vw.x * s, "F2": vw.x * vw.x * s}
    return np.column_stack([cols[k] for k in keys])

class Asymmetry(Candidate):
    """Compression and rebound differ: ``F + a |yield| + b |viscous|`` (a, b: ratios).

    The yield force is ``Fc (1 + a)`` in compression and ``Fc (1 - a)`` in rebound, the
    viscous force likewise with ``b``; three forms: the yield part alone, the viscous part
    alone, or both by the same ratio (an area ratio acts on both).
    """

    name = "asymmetry"
    linear = True
    params = (Param("ay", "yield_asymmetry", 1.0, -0.9, 0.9),
              Param("ac", "damping_asymmetry", 1.0, -0.9, 0.9),
              Param("a", "asymmetry", 1.0, -0.9, 0.9))
    primary = ("ay", "ac", "a")
    k = 1
    summary = "the compression and rebound strokes' forces differing by a ratio"

    def profile(self, ctx: Context) -> Profile:
        """Exact quadratic profiles of the three forms at the current NVEP coordinates."""
        lo, hi = np.array([-0.9]), np.array([0.9])
        opts: list[Option] = []
        for key, fixed in (("ay", {"ac": 0.0, "a": 0.0}), ("ac", {"ay": 0.0, "a": 0.0}),
                           ("a", {"ay": 0.0, "ac": 0.0})):
            opts += quad_forms_many(ctx, [partial(asymmetry_column, part=key)], (key,), lo, hi,
                                    [fixed])
        return linear_profile(ctx, opts, ["yield force", "damping", "yield force and damping"])

    def checks(self, prof: Profile, cases: Sequence[Case], ev: dict[str, Any]) -> list[str]:
        """The force the asymmetry adds must stand out of the force noise somewhere.

        With tens of thousands of samples a ratio of a few thousandths passes the information
        criterion on whatever the model leaves at the reversals; the largest force it adds
        (``a Fc`` and ``b`` x the viscous force, at the test where they are largest) must be at
        least three times the force noise.
        """
        p = prof.params(prof.estimate())
        ay = abs(p.get("ay", 0.0) + p.get("a", 0.0))
        ac = abs(p.get("ac", 0.0) + p.get("a", 0.0))
        best, noise = 0.0, 0.0
        for c in cases:
            ya, va = M.asymmetry_parts(c.q0, c.x, c.v)
            f = float(np.max(ay * ya + ac * va))
            if f > best:
                best, noise = f, c.noise_n
        ev["largest_force_N"] = {"asymmetry": best, "force_noise": noise}
        if not best >= 3.0 * noise:
            return [f"magnitude: the asymmetry adds at most {best:.3g} N, within three times "
                    f"the force noise ({noise:.3g} N)"]
        return []

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """A ratio away from zero and inside (-0.9, 0.9)."""
        return _nonzero_inside(self, p)

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """The two ratios and which stroke is the stronger."""
        ay = float(p.get("ay", 0.0) + p.get("a", 0.0))
        ac = float(p.get("ac", 0.0) + p.get("a", 0.0))
        main = ay if abs(ay) >= abs(ac) else ac
        return {"yield_asymmetry": ay, "damping_asymmetry": ac,
                "form": ("yield force and damping" if p.get("a", 0.0) else
                         "yield force" if p.get("ay", 0.0) else "damping"),
                "stronger_stroke": "compression" if main > 0 else "rebound"}

    def interval(self, key: str, lo: float, hi: float) -> tuple[str, list[float]]:
        """Intervals of the ratio fitted."""
        return self.param(key).out, [lo, hi]


END_STOP_POSITIONS = (0.6, 0.75, 0.85, 0.92, 0.97)  # contact point / largest excursion
END_STOP_ONSETS = (0.015, 0.05)  # onset width / largest excursion
END_STOP_K_MAX = 1.0e8  # N/m (100 kN/mm: a steel stop)
# Nelder-Mead evaluations per coordinate, at most: the stops moved together, then each free
END_STOP_VALLEY_EVALS = 50
END_STOP_VALLEY_EVALS_FREE = 30


#: the largest test stroke must exceed the smallest by this factor for a stop to be identifiable
END_STOP_STROKES = 1.25


class EndStop(Candidate):
    """Bump stops: ``kc w softplus((x - xc)/w) - kr w softplus((-x - xr)/w)``.

    The contact points ``xc`` (compression) and ``xr`` (rebound, from mid-stroke) are fixed
    positions of the rod, on a grid of fractions of the largest excursion over all tests; the
    stiffnesses have a closed form at each. Forms: a compression stop, a rebound stop, both.
    """

    name = "end_stop"
    linear = True
    params = (Param("kc", "compression_stiffness_N_mm", 1e-3, 0.0, END_STOP_K_MAX),
              Param("kr", "rebound_stiffness_N_mm", 1e-3, 0.0, END_STOP_K_MAX),
              Param("xc", "compression_contact_mm", 1e3, 0.0, 1.0),
              Param("xr", "rebound_contact_mm", 1e3, 0.0, 1.0),
              Param("w", "onset_mm", 1e3, 0.0, 1.0))
    primary = ("kc", "kr")
    k = 4  # stiffness and contact point of each stop (the onset on a coarse grid)
    summary = "a stiff force engaging only near the stroke ends, in the tests that reach them"
    # blocked at one stroke, it does not hold the open-world term back: the term's description
    # says when it resembles a stop, and the term is not a stop at a fixed rod position
    blocked_masks_term = False

    def __init__(self) -> None:
        self._centre: tuple[str, float, float, float] | None = None

    def blocked(self, ctx: Context) -> str | None:
        """Every test at one stroke: a stop at a fixed rod position is not told apart.

        A bump stop acts in the tests that reach it and not in those that do not; when every
        test reaches the same excursion, whatever the model leaves at each stroke reversal (a
        gas spring's curvature, a loose joint, a compliance) has the same footprint.
        """
        amps = [abs(c.amplitude_m) for c in ctx.cases if abs(c.amplitude_m) > 0]
        if not amps or max(amps) < END_STOP_STROKES * min(amps):
            return ("every test at one stroke: a stop at a fixed rod position and a force at "
                    "every stroke reversal act alike; tests at two or more strokes (one short of "
                    "the stop) tell them apart")
        return None

    def profile(self, ctx: Context) -> Profile:
        """Exact quadratic profiles in the stiffnesses over a grid of contact points, onsets.

        The baseline NVEP takes up part of a stop (its preyield spring and transition widths
        bend to follow the stroke ends), and the quadratic profile at its shapes sees only the
        rest: stiffer stops of the best geometry are tried with the NVEP refitted (restarts);
        where one fits better, the profile is taken again at the shapes it leads to.
        """
        if self._centre is not None:
            # a re-profile at the shapes the search led to (the evidence's refinement): its fine
            # grid about the point found, without searching again
            return self._profile(ctx, self._centre)
        prof = self._profile(ctx)
        ones = np.ones(len(ctx.cases))
        p = prof.params(prof.estimate())
        if max(p.get("kc", 0.0), p.get("kr", 0.0)) <= 0.0:
            return prof
        # the best form and onset, every coarse contact point, the stiffness found there and
        # stiffer ones (the baseline's bent shapes bias both the contact point and stiffness)
        xc_max = max(float(np.max(c.x)) for c in ctx.cases)
        xr_max = max(float(np.max(-c.x)) for c in ctx.cases)
        trial = [dict(p)]
        for f in END_STOP_POSITIONS:
            g = dict(p)
            if p.get("kc", 0.0) > 0:
                g["xc"] = f * xc_max
            if p.get("kr", 0.0) > 0:
                g["xr"] = f * xr_max
            for m in (1.0, 2.0, 4.0, 8.0):
                trial.append({**g, "kc": p.get("kc", 0.0) * m, "kr": p.get("kr", 0.0) * m})
        gp = grid_profile(ctx, self.name, trial)
        if not gp.best(ctx.null, ones, ctx.neff)[1] < 0:
            return prof
        # then a compass search over the geometry and the stiffnesses, the NVEP refitted at
        # every point; the quadratic profile is taken again at the shapes its best point gives,
        # its fine grid centred there
        active = [k for k in ("kc", "kr") if p.get(k, 0.0) > 0]
        steps = {k: 0.5 for k in active}
        steps.update({"xc" if k == "kc" else "xr": 0.04 for k in active})
        steps["w"] = 0.4
        gp = pattern_search(ctx, self.name, gp, steps, dict.fromkeys(steps, True), halvings=3)
        gp = self._valley(ctx, gp, list(steps), xc_max, xr_max)
        jb = gp.best(ctx.null, ones, ctx.neff)[0]
        best = gp.points[jb]
        eff = ctx.with_effect(self.name, best)
        qn = refit_q(ctx, eff)
        form = "both" if len(active) == 2 else ("compression" if active == ["kc"] else "rebound")
        self._centre = (form, best.get("xc", 1.0), best.get("xr", 1.0), best["w"])
        prof = self._profile(replace(ctx, q=qn), self._centre)
        prof.q_start = qn
        return prof

    def _valley(self, ctx: Context, gp: GridProfile, keys: list[str], xc_max: float,
                xr_max: float) -> GridProfile:
        """Nelder-Mead from the compass search's best point, over the stiffnesses and geometry.

        The optimum is a narrow valley along which contact point, onset and stiffness move
        together (a later contact wants a stiffer stop and a wider onset); the compass search
        moves one coordinate at a time and stops short of it (on our plant: the contact 0.6-2.2
        mm early, the stiffness 0.22-0.67x, at 5-20x the true stop's cost). Every point has the
        NVEP refitted (``grid_profile``), in log coordinates: first the two stops moved together
        (one factor on both contact points, one on both stiffnesses, the onset), then each
        coordinate free.
        """
        ones = np.ones(len(ctx.cases))
        start = dict(gp.points[gp.best(ctx.null, ones, ctx.neff)[0]])
        if any(start.get(k, 0.0) <= 0.0 for k in keys):
            return gp
        hi = {"kc": END_STOP_K_MAX, "kr": END_STOP_K_MAX, "xc": xc_max, "xr": xr_max,
              "w": math.inf}
        found: list[GridProfile] = []
        # groups of coordinates moved by one factor each
        stiff = [k for k in keys if k in ("kc", "kr")]
        contact = [k for k in keys if k in ("xc", "xr")]
        stages = [([stiff, contact, ["w"]], END_STOP_VALLEY_EVALS),
                  ([[k] for k in keys], END_STOP_VALLEY_EVALS_FREE)]

        def point(base: dict[str, float], groups: list[list[str]], z: np.ndarray
                  ) -> dict[str, float]:
            p = dict(base)
            for grp, v in zip(groups, z, strict=True):
                for k in grp:
                    p[k] = min(base[k] * math.exp(float(v)), hi[k])
            return p

        base = start
        for groups, evals in stages:
            def score(z: np.ndarray, groups: list[list[str]] = groups,
                      base: dict[str, float] = base) -> float:
                ex = grid_profile(ctx, self.name, [point(base, groups, z)])
                found.append(ex)
                return float(ex.best(ctx.null, ones, ctx.neff)[1])

            z0 = np.zeros(len(groups))
            step = np.diag([0.5 if g[0] in ("kc", "kr") else (0.4 if g[0] == "w" else 0.03)
                            for g in groups])
            res = minimize(score, z0, method="Nelder-Mead",
                           options={"initial_simplex": np.vstack([z0, z0 + step]),
                                    "xatol": 1e-3, "fatol": 1e-6,
                                    "maxfev": evals * len(groups)})
            base = point(base, groups, res.x)
        for ex in found:
            gp = merge(gp, ex)
        return gp

    def _profile(self, ctx: Context,
                 centre: tuple[str, float, float, float] | None = None) -> Profile:
        """Coarse grid of geometries, then a finer one around the best (closed-form stiffness).

        ``centre`` (form, contact points, onset) centres the fine grid instead of the coarse
        grid's best point.
        """
        xc_max = max(float(np.max(c.x)) for c in ctx.cases)
        xr_max = max(float(np.max(-c.x)) for c in ctx.cases)
        span = max(xc_max, xr_max, 1e-6)
        specs: list[tuple[str, float, float, float]] = []  # form, xc, xr, w
        for w_rel in END_STOP_ONSETS:
            for f in END_STOP_POSITIONS:
                specs += [("compression", f * xc_max, 1.0, w_rel * span),
                          ("rebound", 1.0, f * xr_max, w_rel * span),
                          ("both", f * xc_max, f * xr_max, w_rel * span)]
        coarse = self._options(ctx, specs)
        ones = np.ones(len(ctx.cases))
        scores = [log_score(o.costs_at(o.solve(ctx.null_full, ones, ctx.neff), ctx.null_full),
                            ctx.null_full, ones, ctx.neff) for o in coarse]
        form, xc, xr, w = centre or specs[int(np.argmin(scores))]
        fine: list[tuple[str, float, float, float]] = []
        dfs = np.linspace(-0.06, 0.06, 9) if centre is None else np.linspace(-0.02, 0.02, 5)
        mws = (0.6, 0.8, 1.0, 1.25, 1.6) if centre is None else (0.8, 0.9, 1.0, 1.1, 1.25)
        for df in dfs:
            for mw in mws:
                c_ = xc + df * xc_max if form != "rebound" else 1.0
                r_ = xr + df * xr_max if form != "compression" else 1.0
                fine.append((form, c_, r_, w * mw))
        opts = coarse + self._options(ctx, fine)
        labels = [f"{fm}, contact {a * 1e3:.3g}/{b * 1e3:.3g} mm, onset {ww * 1e3:.2g} mm"
                  for fm, a, b, ww in specs + fine]
        return linear_profile(ctx, list[Option](opts), labels)

    @staticmethod
    def _options(ctx: Context, specs: Sequence[tuple[str, float, float, float]]
                 ) -> list[QuadProfile]:
        """One quadratic profile per geometry (form, contact points, onset)."""
        out: list[QuadProfile | None] = [None] * len(specs)
        for form, keys in (("compression", ("kc",)), ("rebound", ("kr",)),
                           ("both", ("kc", "kr"))):
            js = [j for j, sp in enumerate(specs) if sp[0] == form]
            if not js:
                continue
            regs: list[Regressor] = []
            fixed: list[dict[str, float]] = []
            for j in js:
                _f, xc, xr, w = specs[j]
                regs.append(partial(stop_columns, xc=xc, xr=xr, w=w, form=form))
                fx = {"xc": xc, "xr": xr, "w": w}
                if form == "compression":
                    fx["kr"] = 0.0
                elif form == "rebound":
                    fx["kc"] = 0.0
                fixed.append(fx)
            lo, hi = np.zeros(len(keys)), np.full(len(keys), END_STOP_K_MAX)
            for j, qp in zip(js, quad_forms_many(ctx, regs, keys, lo, hi, fixed), strict=True):
                out[j] = qp
        return [o for o in out if o is not None]

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """A stop with a stiffness, not at the innermost contact point tried."""
        msg = _nonzero_inside(self, p)
        if msg:
            return msg
        return None

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Each stop present: stiffness (N/mm) and contact point (mm from mid-stroke)."""
        out: dict[str, Any] = {"onset_mm": float(p.get("w", 0.0)) * 1e3}
        ends = []
        if p.get("kc", 0.0) > 0:
            out["compression_stiffness_N_mm"] = float(p["kc"]) * 1e-3
            out["compression_contact_mm"] = float(p["xc"]) * 1e3
            ends.append("compression")
        if p.get("kr", 0.0) > 0:
            out["rebound_stiffness_N_mm"] = float(p["kr"]) * 1e-3
            out["rebound_contact_mm"] = float(p["xr"]) * 1e3
            ends.append("rebound")
        out["ends"] = " and ".join(ends) or "none"
        return out


STROKE_FRICTION_WIDTHS = (0.25e-3, 0.5e-3, 1.0e-3, 2.0e-3, 4.0e-3)
STROKE_VARIATION_MIN = 10.0  # score gain over a constant friction needed to name the variation
#: the slowest and the fastest tests' variations along the stroke agree within this factor
STROKE_SPEED_RATIO = 2.0


class StrokeFriction(Candidate):
    """Seal friction varying along the stroke: ``(F0 + F1 x + F2 x^2) tanh(v / vs)``.

    Forms: linear (F2 = 0), quadratic (F1 = 0), both; each for a grid of smoothing widths.
    Named only when the variation along the stroke, not its mean (``friction``), carries the
    evidence.
    """

    name = "stroke_friction"
    linear = True
    generalizes = ("friction",)  # F1 = F2 = 0
    #: in sinusoidal tests the stroke ends are where the velocity reverses, and a freeplay's
    #: model is approximate just after each reversal: a friction that changes towards the ends
    #: takes up what it leaves (the foreign plant's 0.78 mm freeplay: a quadratic friction,
    #: 26 N at mid-stroke and -6 N at the ends, passed every piece of evidence beside it)
    confounded_by = ("backlash",)
    params = (Param("F0", "force_mid_stroke_N", 1.0, -1000.0, 1000.0),
              Param("F1", "slope_N_mm", 1e-3, -1.0e5, 1.0e5),
              Param("F2", "curvature_N_mm2", 1e-6, -1.0e8, 1.0e8),
              Param("vs", "smoothing_mm_s", 1e3, STROKE_FRICTION_WIDTHS[0],
                    STROKE_FRICTION_WIDTHS[-1]))
    primary = ("F1", "F2")
    k = 4
    summary = "a friction step at every reversal whose size changes along the stroke"
    FORMS: tuple[tuple[str, tuple[str, ...]], ...] = (
        ("linear", ("F0", "F1")), ("quadratic", ("F0", "F2")),
        ("linear + quadratic", ("F0", "F1", "F2")))

    def profile(self, ctx: Context) -> Profile:
        """Exact quadratic profiles in (F0, F1, F2) per form and smoothing width."""
        opts: list[Option] = []
        labels: list[str] = []
        for vs in STROKE_FRICTION_WIDTHS:
            for form, keys in self.FORMS:
                z = partial(stroke_friction_columns, vs=vs, keys=keys)
                lo = np.array([self.param(k).lower for k in keys])
                hi = np.array([self.param(k).upper for k in keys])
                fixed = {"vs": vs, **{k: 0.0 for k in ("F1", "F2") if k not in keys}}
                opts += quad_forms_many(ctx, [z], keys, lo, hi, [fixed])
                labels.append(f"{form}, vs={vs * 1e3:g} mm/s")
        return linear_profile(ctx, opts, labels)

    def checks(self, prof: Profile, cases: Sequence[Case], ev: dict[str, Any]) -> list[str]:
        """The variation along the stroke must beat a constant friction of the same width."""
        pt = prof.estimate()
        opt = prof.options[pt[0]]
        if not isinstance(opt, QuadProfile):
            return []
        ones = np.ones(len(prof.null))
        full = prof.score(pt)
        # the constant part alone (the F0 column) at the same smoothing width
        const = QuadProfile(("F0",), opt.c0, opt.g[:, :1], opt.H[:, :1, :1], opt.lower[:1],
                            opt.upper[:1])
        b0 = const.solve(prof.null, ones, prof.neff)
        s0 = log_score(const.costs_at(b0, prof.null), prof.null, ones, prof.neff)
        ev["variation_along_stroke"] = {"score": full, "constant_friction_score": s0,
                                        "gain": full - s0}
        if not full - s0 < -STROKE_VARIATION_MIN:
            return [f"no variation along the stroke: a constant friction scores {s0:.1f}, "
                    f"the varying one {full:.1f} (needs {STROKE_VARIATION_MIN:g} better); "
                    "that is `friction`"]
        return self._speed_independence(prof, pt[0], cases, ev)

    @staticmethod
    def _speed_independence(prof: Profile, option: int, cases: Sequence[Case],
                            ev: dict[str, Any]) -> list[str]:
        """A friction does not depend on the speed.

        On a sine a force of the speed is a force along the stroke too (``v^2 = w^2 (X^2 -
        x^2)``: an orifice's ``v|v|`` is a friction falling towards the ends); a friction's
        variation is the same in the slowest and the fastest third of the tests. Fitted on each
        (the form held), the variation over the smallest test stroke must agree in sign and
        within a factor of :data:`STROKE_SPEED_RATIO`. Not checked when the peak speeds span
        less than that factor.
        """
        speed = np.array([c.vmax for c in cases])
        if not len(speed) or not speed.max() > STROKE_SPEED_RATIO * speed.min():
            return []
        xs = np.linspace(-1.0, 1.0, 21) * min(abs(c.amplitude_m) for c in cases)
        lo_cut, hi_cut = np.percentile(speed, [100 / 3, 200 / 3])
        var: dict[str, Array] = {}
        for name, w in (("low_speed", speed <= lo_cut), ("high_speed", speed >= hi_cut)):
            p = prof.params(prof.estimate(w.astype(float), option=option))
            var[name] = p.get("F1", 0.0) * xs + p.get("F2", 0.0) * xs * xs
            var[name] = var[name] - var[name].mean()
        a, b = (float(np.sqrt(np.mean(var[k] ** 2))) for k in ("low_speed", "high_speed"))
        agree = float(var["low_speed"] @ var["high_speed"]) > 0.0
        ev["speed_independence"] = {"low_speed_variation_N": a, "high_speed_variation_N": b}
        if not (agree and a > 0 and 1 / STROKE_SPEED_RATIO <= b / a <= STROKE_SPEED_RATIO):
            return [f"speed dependence: along the stroke the slowest tests want a friction "
                    f"varying by {a:.3g} N RMS, the fastest {b:.3g} N"
                    f"{'' if agree else ' of the other sign'}; a friction does not depend on "
                    "the speed (a force along the stroke that grows with it is a damping)"]
        return []

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """A variation away from zero, inside its range; a smoothing sharper than the widest."""
        msg = _nonzero_inside(self, p)
        if msg:
            return msg
        if p.get("vs", 0.0) >= STROKE_FRICTION_WIDTHS[-1]:
            return ("smoothing at the widest value tried (4 mm/s): a friction this smooth is "
                    "the per-test yield force Fc")
        return None

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """F0, F1, F2, the smoothing, and the friction at the largest excursions."""
        out = {q.out: float(p.get(q.key, 0.0)) * q.scale for q in self.params}
        xs = [float(np.max(c.x)) for c in cases] + [float(np.min(c.x)) for c in cases]
        for name, x in (("force_at_compression_end_N", max(xs, default=0.0)),
                        ("force_at_rebound_end_N", min(xs, default=0.0))):
            out[name] = float(p.get("F0", 0.0) + p.get("F1", 0.0) * x + p.get("F2", 0.0) * x * x)
        return out
