"""The reversal-travel candidate: a force localised in the travel since the last reversal.

``F = d P(s)``, ``P`` piecewise linear in the travel ``s`` since the reversal through the forces
``F_j + G_j I`` at the knots 0, 0.05, 0.1, 0.2, 0.3, 0.4 and 0.6 mm, zero from 0.8 mm on (see
:mod:`rig.analysis.reversal`), the coefficients shared by every test. Linear in them: one
exact quadratic profile (the per-test NVEP's linear columns projected out).

The coefficients are many (14 with two or more currents), and neighbouring ones trade off, so
no single one is held to by the bootstrap; the evidence is on what the profile does instead:
its force over the first millimetre after a reversal at the campaign's highest current (its
size must be stable over bootstrap resamples of the tests), and, as for the open-world term,
the residual must repeat from cycle to cycle (it is not tried otherwise) and the profile must
remove a material share (10 %) of the energy of what repeats.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np

from rig.analysis import reversal
from rig.diagnose import model as M
from rig.diagnose.candidates.base import Candidate, Param
from rig.diagnose.candidates.fitting import linear_profile, on_view, quad_forms, refit_q
from rig.diagnose.cases import Case
from rig.diagnose.profile import Array, Context, Profile

NAME = "reversal_travel"
#: travels at which the profile's force is reported and its size measured [m]
TRAVELS_M = np.linspace(0.0, 1.0e-3, 41)
MATERIAL_SHARE = 0.10  # of the repeatable residual's energy
JOINT_STEPS = 2  # Gauss-Newton steps in the profile and the per-test NVEP together


def reversal_view_columns(case: Case, vw: M.View, q: Array, idx: Array,
                          keys: tuple[str, ...]) -> Array:
    """The profile's columns on a view's samples (module level: sent to the pool's workers)."""
    s = on_view(case, vw, case.reversal_travel()[0], idx)
    return reversal.reversal_columns(keys, s, reversal.direction(vw.v, case.vmax),
                                     float(case.current_a or 0.0))


def profile_force(p: Mapping[str, float], current_a: float) -> Array:
    """The force [N] over :data:`TRAVELS_M` in the direction of motion, at ``current_a``."""
    return reversal.reversal_force(p, TRAVELS_M, np.ones_like(TRAVELS_M), current_a)


class ReversalTravel(Candidate):
    """A force over the first tenths of a mm after every reversal (see the module docs)."""

    name = NAME
    linear = True
    summary = ("a force over the first tenths of a mm of travel after every reversal, in the "
               "direction of motion, growing with the current")

    def __init__(self) -> None:
        self.keys: tuple[str, ...] = ()
        self.params = ()
        self.primary = ()
        self.k = 1
        self.i_max = 0.0

    #: blocked when the residual does not repeat, which blocks the open-world term too
    blocked_masks_term = False
    #: a series spring and a freeplay act over the same first tenths of a mm after each
    #: reversal, and their models are approximate there (at 1 kHz the series spring's stiffness
    #: comes out 1.35-1.81x; docs/diagnose.md): beside them the profile would take up their
    #: models' leftovers (seed 505 of the confusion table). A force-channel lag moves the
    #: yield transition after each reversal, and its estimate is biased by a fraction of a
    #: percent there (a 2.5 ms delay: 2.515-2.525 ms, the least-squares optimum on every
    #: sample): the profile took up the rest (a false 5 N RMS profile named beside it)
    confounded_by = ("compliance", "backlash", "sensor_delay")

    def blocked(self, ctx: Context) -> str | None:
        """The open-world term's gate: the current model's residual must repeat.

        A profile this flexible fitted to noise would only take up the damper model's own
        reversal shape.
        """
        from rig.diagnose.openworld import repeats

        res = [c.F - M.predict(c, M.view(c, ctx.effects, None, q), q)
               for c, q in zip(ctx.cases, ctx.q, strict=True)]
        return repeats(ctx.cases, res)

    def profile(self, ctx: Context) -> Profile:
        """One exact quadratic profile in the coefficients."""
        currents = {round(float(c.current_a or 0.0), 3) for c in ctx.cases}
        if not self.keys:
            self.keys = reversal.keys(len(currents) >= 2)
            fcap = 2.0 * max(c.fmax for c in ctx.cases)  # per knot: N, and N/A
            self.params = tuple(Param(k, k, 1.0, -fcap, fcap) for k in self.keys)
            self.k = len(self.keys)
            self.i_max = max(currents) if len(currents) >= 2 else 0.0
        lo = np.array([q.lower for q in self.params])
        hi = np.array([q.upper for q in self.params])
        cols = partial(reversal_view_columns, keys=self.keys)
        # the per-test NVEP's yield transition trades off with the profile near the reversal:
        # held at the current shapes, the estimate and the refit creep towards the joint
        # optimum over many rounds. Gauss-Newton steps in both (the shapes' derivatives
        # projected out too) reach it; the profile returned is the usual one (shapes held) at
        # the NVEP refitted there, whose estimate is that optimum (a fixed point), so the
        # evidence is conditional on the per-test NVEP as for every linear candidate.
        for _ in range(JOINT_STEPS):
            qj = quad_forms(ctx, cols, self.keys, lo, hi, shapes=True)
            ones = np.ones(len(ctx.cases))
            beta = qj.solve(ctx.null_full, ones, ctx.neff)
            eff = ctx.with_effect(self.name, dict(zip(self.keys, beta, strict=True)))
            q_new = refit_q(ctx, eff)
            ctx = replace(ctx, q=q_new)
        qp = quad_forms(ctx, cols, self.keys, lo, hi)
        prof = linear_profile(ctx, [qp], ["travel profile"])
        prof.q_start = list(ctx.q)
        return prof

    def size(self, p: Mapping[str, float]) -> float:
        """RMS force of the profile over the first mm at the highest current [N]."""
        return float(np.sqrt(np.mean(profile_force(p, self.i_max) ** 2)))

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """A coefficient at its bound (twice the peak force), or no force at all."""
        for q in self.params:
            val = float(p.get(q.key, 0.0))
            if not (q.lower < val < q.upper):
                return f"coefficient {q.key!r} = {val:.4g} N at its bound"
        if not self.size(p) > 0.0:
            return "no force over the travel after the reversal (at the null)"
        return None

    def derived(self, p: Mapping[str, float]) -> dict[str, float]:
        """The profile's size (RMS force over the first mm at the highest current) [N]."""
        return {"rms_force_N": self.size(p)}

    def materiality(self, state0: Any, state1: Any, ev: dict[str, Any]) -> list[str]:
        """Share of the repeatable residual's energy it removes.

        The open-world term's gate, on the squared error: a named effect's force is not held
        to a term's share of the RMS.
        """
        from rig.diagnose.openworld import repeatable_share

        return repeatable_share(state0, state1, ev, MATERIAL_SHARE, power=2)

    def describe(self, p: Mapping[str, float], cases: Sequence[Case]) -> str | None:
        """See :func:`describe` (at the campaign's highest current)."""
        return describe(p, self.i_max)

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Coefficients, and the force against the travel at no current and the highest."""
        out: dict[str, Any] = {"coefficients_N": {k: float(p.get(k, 0.0)) for k in self.keys}}
        currents = sorted({0.0, self.i_max})
        out["travel_mm"] = [round(float(s) * 1e3, 4) for s in TRAVELS_M[::4]]
        out["force_N"] = {f"{i:g} A": [round(float(f), 2) for f in profile_force(p, i)[::4]]
                          for i in currents}
        f_hi = profile_force(p, self.i_max)
        j = int(np.argmax(np.abs(f_hi)))
        out["peak_force_N"] = float(f_hi[j])
        out["peak_at_travel_mm"] = float(TRAVELS_M[j]) * 1e3
        big = np.nonzero(np.abs(f_hi) >= 0.1 * abs(f_hi[j]))[0] if f_hi[j] else np.array([0])
        out["extent_mm"] = float(TRAVELS_M[int(big[-1])]) * 1e3
        out["rms_force_N"] = self.size(p)
        out["at_current_A"] = self.i_max
        return out


def describe(p: Mapping[str, float], i_max: float) -> str:
    """One sentence for the report: where the profile is largest, its sign, how far it acts."""
    f = profile_force(p, i_max)
    f0 = profile_force(p, 0.0)
    j = int(np.argmax(np.abs(f)))
    big = np.nonzero(np.abs(f) >= 0.1 * abs(f[j]))[0] if f[j] else np.array([0])
    return (f"a force of the travel since each reversal: at {i_max:g} A the damper force is up "
            f"to {abs(f[j]):.0f} N {'larger' if f[j] > 0 else 'smaller'} than the NVEP's at "
            f"{TRAVELS_M[j] * 1e3:.2f} mm of travel, over the first "
            f"{TRAVELS_M[int(big[-1])] * 1e3:.2f} mm; at 0 A at most {np.max(np.abs(f0)):.0f} N")


__all__ = ["NAME", "ReversalTravel", "describe", "profile_force", "reversal_view_columns"]
