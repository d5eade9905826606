"""Profile numerics: per-test costs of a candidate over its shared parameters.

A candidate's shared parameters are profiled over all tests at once and the profile is kept per
test, so that held-out splits and the bootstrap cost nothing more:

* a :class:`QuadProfile` holds, per test, the exact quadratic cost change of linear force
  regressors ``Z beta`` (the NVEP's linear columns projected out): ``beta`` has a closed form
  for any weighting of the tests;
* a :class:`GridProfile` holds per-test costs over a list of evaluated parameter points (the
  per-test NVEP refitted at each), with the quadratic forms of the linear effects already in
  the model so that they can re-adjust;
* a :class:`Profile` is a candidate's options (modes, smoothing widths, strokes) of either kind.

A grid profile's costs are on a decimated copy of each test (:func:`profile_indices`); the
evidence (:mod:`rig.diagnose.select`) re-evaluates the chosen point on every sample. The
candidates themselves are in :mod:`rig.diagnose.candidates`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rig.diagnose.cases import Case

Array = np.ndarray
Point = tuple[int, Any]  # (option, point within the option)

# ----------------------------------------------------------------------------- context


@dataclass
class Context:
    """The current model over the steady tests, as the candidates see it."""

    cases: list[Case]
    effects: dict[str, dict[str, float]]
    q: list[Array]  # per-test NVEP coordinates of the current model
    idx: list[Array]  # per-test profile samples
    null: Array  # per-test cost of the current model on the profile samples
    neff: Array  # per-test effective samples of the current model's residual (all samples)
    n_sub: Array  # profile samples per test
    null_full: Array  # per-test cost of the current model on every sample
    frequencies: int  # distinct drive frequencies among the tests
    log: Callable[[str], None] = field(default=lambda s: None)

    def with_effect(self, name: str, params: Mapping[str, float]) -> dict[str, dict[str, float]]:
        """The current effects plus (or with replaced) ``name``."""
        out = {k: dict(v) for k, v in self.effects.items()}
        out[name] = dict(params)
        return out


def profile_indices(case: Case, target: int = 500) -> Array:
    """The samples a grid profile runs on: the middle steady cycle, at most ``target`` of them.

    One whole cycle at (nearly) the full rate keeps the sharp yield transitions that the
    kinematic effects change; decimating every cycle instead would step over them.
    """
    cyc = case.analysis.cycles
    if cyc:
        c = cyc[len(cyc) // 2]
        a, b = c.start - case.analysis.window.start, c.stop - case.analysis.window.start
    else:
        a, b = 0, case.n
    step = max(1, (b - a) // target)
    return np.arange(a, b, step)


# ----------------------------------------------------------------------------- profiles


def log_score(costs: Array, null: Array, w: Array, neff: Array) -> float:
    """Evidence-weighted log cost ratio of a point (negative: better than the null)."""
    ok = w > 0
    return float(np.sum(w[ok] * neff[ok] * np.log(np.maximum(costs[ok], 1e-300)
                                                     / np.maximum(null[ok], 1e-300))))


@dataclass
class GridProfile:
    """Per-test costs of an option over a list of evaluated parameter points.

    With linear effects already in the model, ``G`` and ``HH`` hold each test's quadratic cost
    change for a shift of their shared parameters at every point, so the profile lets them
    re-adjust (a spring that absorbed part of a delay gives it back when the delay is tried).
    """

    points: list[dict[str, float]]
    C: Array  # (tests, points)
    G: Array | None = None  # (tests, points, k)
    HH: Array | None = None  # (tests, points, k, k)
    shift_keys: tuple[tuple[str, str], ...] = ()
    shift_lower: Array | None = None
    shift_upper: Array | None = None
    Q: Array | None = None  # (tests, points, NVEP coordinates) found at each point

    def adjusted(self, j: int, null: Array, w: Array, neff: Array,
                 delta: Array | None = None) -> tuple[Array, Array | None]:
        """Per-test costs at point j with the linear effects' shift (optimised unless given)."""
        c = np.asarray(self.C[:, j])
        if self.G is None or self.HH is None:
            return c, None
        g, H = self.G[:, j], self.HH[:, j]
        if delta is None:
            assert self.shift_lower is not None and self.shift_upper is not None
            qp = QuadProfile(tuple(f"{a}.{b}" for a, b in self.shift_keys), c, g, H,
                             self.shift_lower, self.shift_upper)
            delta = qp.solve(np.maximum(c, 1e-300), w, neff)
        d = -2.0 * g @ delta + np.einsum("i,tij,j->t", delta, H, delta)
        return np.maximum(c + d, 1e-9 * c), delta

    def best(self, null: Array, w: Array, neff: Array) -> tuple[int, float, Array | None]:
        """The point with the lowest weighted score (and the linear effects' shift there)."""
        best: tuple[int, float, Array | None] = (0, math.inf, None)
        for j in range(len(self.points)):
            c, dl = self.adjusted(j, null, w, neff)
            s = log_score(c, null, w, neff)
            if s < best[1]:
                best = (j, s, dl)
        return best

    def costs(self, j: int, delta: Array | None = None) -> Array:
        """Per-test costs at point j (with a given shift of the linear effects)."""
        if delta is None or self.G is None:
            return np.asarray(self.C[:, j])
        ones = np.ones(len(self.C))
        return self.adjusted(j, ones, ones, ones, delta)[0]

    def interpolated(
        self, j: int, key: str, null: Array, w: Array, neff: Array, log_scale: bool = True
    ) -> float:
        """Parameter ``key`` at the parabolic minimum near point j (for bootstrap intervals)."""
        base = {k: v for k, v in self.points[j].items() if k != key}
        v = vertex(self, key, base, null, w, neff, log_scale, evaluated=False)
        return float(self.points[j][key]) if v is None else v

    def params(self, j: int) -> dict[str, float]:
        """Effect parameters at point j."""
        return dict(self.points[j])


@dataclass
class QuadProfile:
    """Per-test quadratic cost change ``-2 g.beta + beta'H beta`` of linear regressors."""

    keys: tuple[str, ...]
    c0: Array  # (tests,) cost at beta = 0 with the shape parameters held
    g: Array  # (tests, k)
    H: Array  # (tests, k, k)
    lower: Array
    upper: Array
    fixed: dict[str, float] = field(default_factory=dict)
    # linear effects already in the model re-adjusted with the candidate (the last entries of
    # beta, g, H and the bounds): the joint profile of a mass beside a spring and vice versa
    shift_keys: tuple[tuple[str, str], ...] = ()

    def costs_at(self, beta: Array, null: Array) -> Array:
        """Per-test costs at beta (the cost at beta = 0 plus the quadratic change, floored).

        The cost at beta = 0 is the current model's (``null``) or, with the shape parameters
        of a refit, the projected cost at those shapes when that is higher (conservative).
        """
        d = -2.0 * self.g @ beta + np.einsum("i,tij,j->t", beta, self.H, beta)
        base = np.maximum(self.c0, null)
        return np.maximum(base + d, 1e-9 * base)

    def solve(self, null: Array, w: Array, neff: Array) -> Array:
        """Minimise the weighted relative cost within the bounds (exact for k <= 2)."""
        wt = w * neff / np.maximum(null, 1e-300)
        G = np.einsum("t,ti->i", wt, self.g)
        Hs = np.einsum("t,tij->ij", wt, self.H)
        k = self.g.shape[1]  # the keys and the re-adjusted effects' shifts
        cands: list[Array] = []
        try:
            cands.append(np.linalg.solve(Hs + 1e-12 * np.trace(Hs) * np.eye(k), G))
        except np.linalg.LinAlgError:
            pass
        for i in range(k):  # one parameter pinned at a bound, the others free
            for bnd in (self.lower[i], self.upper[i]):
                if not math.isfinite(bnd):
                    continue
                free = [j for j in range(k) if j != i]
                b = np.zeros(k)
                b[i] = bnd
                if free:
                    rhs = G[free] - Hs[np.ix_(free, [i])][:, 0] * bnd
                    try:
                        b[free] = np.linalg.solve(Hs[np.ix_(free, free)], rhs)
                    except np.linalg.LinAlgError:
                        continue
                cands.append(b)
        cands.append(np.clip(np.zeros(k), self.lower, self.upper))
        best, best_v = None, math.inf
        for b in cands:
            if np.any(b < self.lower - 1e-12 * np.abs(self.lower)) or np.any(
                    b > self.upper + 1e-12 * np.abs(self.upper)):
                continue
            val = -2.0 * G @ b + b @ Hs @ b
            if val < best_v:
                best, best_v = b, val
        assert best is not None
        return np.clip(best, self.lower, self.upper)

    def params(self, beta: Array) -> dict[str, float]:
        """Effect parameters at beta (without the re-adjusted effects' shift)."""
        out = {k: float(b) for k, b in zip(self.keys, beta[:len(self.keys)], strict=True)}
        out.update(self.fixed)
        return out


Option = GridProfile | QuadProfile


@dataclass
class Profile:
    """A candidate's profile: one or more options (modes, smoothing widths, strokes)."""

    options: list[Option]
    labels: list[str]
    null: Array
    neff: Array
    n_sub: Array  # samples per test the costs are counted on
    # per-test NVEP coordinates the profile was taken at, when not the current model's (a
    # refit starts from them too)
    q_start: list[Array] | None = None

    def estimate(self, w: Array | None = None, option: int | None = None) -> Point:
        """The best (option, point) for test weights ``w`` (default: every test once).

        ``option`` holds the structural choice (delay or low-pass, a cavitation stroke...) to
        the one given, as the held-out halves do: the form is chosen once on every test, the
        halves then test whether its parameters carry over.
        """
        w = np.ones(len(self.null)) if w is None else w
        best: Point | None = None
        best_s = math.inf
        # a form with more free coefficients pays for them (BIC): nested forms (a friction
        # linear along the stroke, or linear + quadratic) would otherwise always pick the
        # largest, whose superfluous coefficient the bootstrap then finds unstable
        kmin = min((len(o.keys) for o in self.options if isinstance(o, QuadProfile)), default=0)
        per_coef = math.log(max(float(np.sum(w * self.neff)), 2.0))
        for o, opt in enumerate(self.options):
            if option is not None and o != option:
                continue
            if isinstance(opt, GridProfile):
                j, s, dl = opt.best(self.null, w, self.neff)
                pt: Point = (o, (j, dl))
            else:
                beta = opt.solve(self.null, w, self.neff)
                s = log_score(opt.costs_at(beta, self.null), self.null, w, self.neff)
                s += (len(opt.keys) - kmin) * per_coef
                pt = (o, beta)
            if s < best_s:
                best, best_s = pt, s
        assert best is not None
        return best

    def costs(self, pt: Point) -> Array:
        """Per-test profile costs at a point."""
        opt = self.options[pt[0]]
        if isinstance(opt, GridProfile):
            j, dl = pt[1]
            return opt.costs(int(j), dl)
        return opt.costs_at(np.asarray(pt[1]), self.null)

    def params(self, pt: Point) -> dict[str, float]:
        """Effect parameters at a point."""
        opt = self.options[pt[0]]
        if isinstance(opt, GridProfile):
            return opt.params(int(pt[1][0]))
        return opt.params(np.asarray(pt[1]))

    def shift(self, pt: Point) -> dict[tuple[str, str], float]:
        """The change of the linear effects' parameters that goes with a point."""
        opt = self.options[pt[0]]
        if isinstance(opt, QuadProfile):
            beta = np.asarray(pt[1])[len(opt.keys):]
            return {k: float(d) for k, d in zip(opt.shift_keys, beta, strict=True)}
        if pt[1][1] is None:
            return {}
        return {k: float(d) for k, d in zip(opt.shift_keys, pt[1][1], strict=True)}

    def value(self, pt: Point, key: str, w: Array | None = None) -> float:
        """Parameter ``key`` at a point, interpolated between grid points where there are any."""
        w = np.ones(len(self.null)) if w is None else w
        opt = self.options[pt[0]]
        if isinstance(opt, GridProfile):
            return opt.interpolated(int(pt[1][0]), key, self.null, w, self.neff)
        return float(self.params(pt).get(key, 0.0))

    def score(self, pt: Point, w: Array | None = None) -> float:
        """Weighted log cost ratio at a point."""
        w = np.ones(len(self.null)) if w is None else w
        return log_score(self.costs(pt), self.null, w, self.neff)

    def option_score(self, o: int) -> float:
        """The best score reachable within option ``o`` (all tests)."""
        sub = Profile([self.options[o]], [self.labels[o]], self.null, self.neff, self.n_sub)
        return sub.score(sub.estimate())


def merge(a: GridProfile, b: GridProfile) -> GridProfile:
    """Two evaluated point lists of the same option as one."""
    if not b.points:
        return a
    G = HH = None
    if a.G is not None and b.G is not None and a.HH is not None and b.HH is not None:
        G = np.concatenate([a.G, b.G], axis=1)
        HH = np.concatenate([a.HH, b.HH], axis=1)
    Q = np.concatenate([a.Q, b.Q], axis=1) if a.Q is not None and b.Q is not None else None
    return GridProfile(a.points + b.points, np.hstack([a.C, b.C]), G, HH,
                       a.shift_keys or b.shift_keys,
                       a.shift_lower if a.shift_lower is not None else b.shift_lower,
                       a.shift_upper if a.shift_upper is not None else b.shift_upper, Q)


def vertex(
    gp: GridProfile, key: str, base: Mapping[str, float], null: Array, w: Array, neff: Array,
    log_scale: bool, evaluated: bool = True,
) -> float | None:
    """Vertex of the parabola through the best point and its neighbours (None: no interior one).

    With ``evaluated`` the vertex must differ from every point already evaluated.
    """
    same = [i for i, p in enumerate(gp.points) if all(p.get(k) == v for k, v in base.items())]
    if len(same) < 3:
        return None
    sv = np.array([gp.points[i][key] for i in same])
    o = np.argsort(sv)
    scores = np.array([log_score(gp.C[:, same[i]], null, w, neff) for i in o])
    b = int(np.argmin(scores))
    if not 0 < b < len(o) - 1:
        return None
    xs = sv[o][b - 1:b + 2]
    use_log = log_scale and bool(np.all(xs > 0))
    xt = np.log(xs) if use_log else xs
    ys = scores[b - 1:b + 2]
    den = (xt[0] - xt[1]) * (xt[0] - xt[2]) * (xt[1] - xt[2])
    if den == 0:
        return None
    A = (xt[2] * (ys[1] - ys[0]) + xt[1] * (ys[0] - ys[2]) + xt[0] * (ys[2] - ys[1])) / den
    B = (xt[2] ** 2 * (ys[0] - ys[1]) + xt[1] ** 2 * (ys[2] - ys[0])
         + xt[0] ** 2 * (ys[1] - ys[2])) / den
    if not A > 0:
        return None
    xv = -B / (2 * A)
    if not xt[0] < xv < xt[2]:
        return None
    v = float(math.exp(xv) if use_log else xv)
    if evaluated and any(abs(v - u) <= 1e-3 * max(abs(u), 1e-30) for u in sv):
        return None
    return v

