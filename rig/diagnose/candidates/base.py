"""The candidate base class and its bounded shared parameters."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rig.diagnose.cases import Case
from rig.diagnose.profile import Context, Profile


@dataclass(frozen=True)
class Param:
    """One shared parameter: model key (SI), reported name and scale, physical bounds (SI)."""

    key: str
    out: str
    scale: float
    lower: float
    upper: float



class Candidate:
    """Base class: a named effect with bounded shared parameters."""

    name = ""
    linear = False  # a linear candidate's estimate is refined at the refitted shape parameters
    params: tuple[Param, ...] = ()
    primary: tuple[str, ...] = ()  # keys that must be away from the null and the bounds
    k = 1  # shared parameters counted by the information criterion
    summary = ""
    #: when blocked, whether the open-world term is held back too (a term fitted to what is
    #: left could be this effect under another name)
    blocked_masks_term = True
    #: the candidates whose model this one contains (a special case of it): once one of them
    #: is in the model, what this one still gains tests its own extra part, so the two are
    #: not reported as not separable; once this one is in, they are not tried (its own
    #: parameters take them up)
    generalizes: tuple[str, ...] = ()
    #: effects whose models, approximate where this one acts, leave a residual this one's
    #: model takes up (the series spring's at the reversals, for a force of the travel since
    #: them): accepted beside one of them, this one is reported as not separable from it
    #: instead of named
    confounded_by: tuple[str, ...] = ()

    def blocked(self, ctx: Context) -> str | None:
        """Why the data cannot reveal this effect (None: they can)."""
        return None

    def profile(self, ctx: Context) -> Profile:  # pragma: no cover - abstract
        """Fit the candidate's shared parameters on top of the current model."""
        raise NotImplementedError

    def checks(self, prof: Profile, cases: Sequence[Case], ev: dict[str, Any]) -> list[str]:
        """Effect-specific evidence (adds to ``ev``); returns the reasons it fails."""
        return []

    def materiality(self, state0: Any, state1: Any, ev: dict[str, Any]) -> list[str]:
        """Why the model change from ``state0`` to ``state1`` (select.State) is too small.

        Effect-specific (adds to ``ev``); the default: no test of its own.
        """
        return []

    def derived(self, p: Mapping[str, float]) -> dict[str, float]:
        """Quantities of the parameters the bootstrap holds to, as a primary parameter.

        Reported name -> value (reported units); each one's 90 % interval over the resamples
        must be narrower than its estimate. For a candidate whose single coefficients trade
        off (none primary), what they do together. Default: none.
        """
        return {}

    def describe(self, p: Mapping[str, float], cases: Sequence[Case]) -> str | None:
        """A sentence for the report when the parameters alone do not read (None: none)."""
        return None

    def interval(self, key: str, lo: float, hi: float) -> tuple[str, list[float]]:
        """A bootstrap interval of model parameter ``key`` in reported units."""
        q = self.param(key)
        return q.out, [lo * q.scale, hi * q.scale]

    def param(self, key: str) -> Param:
        """The parameter with model key ``key``."""
        for p in self.params:
            if p.key == key:
                return p
        raise KeyError(key)

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Parameters in reported units."""
        return {q.out: float(p[q.key]) * q.scale for q in self.params if q.key in p}

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """A primary parameter at (or outside) a physical bound, or at the null."""
        for key in self.primary:
            q = self.param(key)
            val = p[key]
            if not (q.lower <= val <= q.upper):
                return f"{q.out} = {val * q.scale:.4g} outside its physical range"
            for bnd, which in ((q.lower, "lower"), (q.upper, "upper")):
                if abs(val - bnd) <= 1e-9 * max(1.0, abs(bnd)):
                    return f"{q.out} at its {which} bound ({val * q.scale:.4g})"
            if val == 0.0:
                return f"{q.out} at the null (0)"
        return None
