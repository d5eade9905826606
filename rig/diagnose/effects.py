"""The candidate library: one model per effect, with physically bounded shared parameters.

Every candidate is fitted on top of the current model (the NVEP refitted per test, plus the
effects accepted so far). Its shared parameters are profiled over all tests at once, and the
profile is kept per test so that held-out splits and the bootstrap cost nothing more:

* **linear** candidates (inertia, accumulator, friction, thermal drift) add force regressors
  ``Z beta``; with the NVEP shape parameters at the current model's values the cost of every
  test is an exact quadratic in ``beta`` after projecting out the NVEP's linear columns
  (variable projection), so ``beta`` has a closed form for any weighting of the tests;
* **grid** candidates (sensor delay or low-pass, compliance, backlash, cavitation) change the
  kinematics or the force map; the per-test NVEP is refitted at every grid point (warm-started
  along the grid, with a projected restart), then the grid is refined around its best point.

A profile's costs are on a decimated copy of each test (about 400 samples); the evidence
(:mod:`rig.diagnose.select`) re-evaluates the chosen point on every sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rig.diagnose import model as M
from rig.diagnose.cases import Case

Array = np.ndarray
Point = tuple[int, Any]  # (option, point within the option)


@dataclass(frozen=True)
class Param:
    """One shared parameter: model key (SI), reported name and scale, physical bounds (SI)."""

    key: str
    out: str
    scale: float
    lower: float
    upper: float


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


def _score(costs: Array, null: Array, w: Array, neff: Array) -> float:
    """Evidence-weighted log cost ratio of a point (negative: better than the null)."""
    ok = w > 0
    return float(np.sum(w[ok] * neff[ok] * np.log(np.maximum(costs[ok], 1e-300)
                                                     / np.maximum(null[ok], 1e-300))))


@dataclass
class GridProfile:
    """Per-test costs of an option over a list of evaluated parameter points."""

    points: list[dict[str, float]]
    C: Array  # (tests, points)

    def best(self, null: Array, w: Array, neff: Array) -> tuple[int, float]:
        """The point with the lowest weighted score."""
        s = [_score(self.C[:, j], null, w, neff) for j in range(len(self.points))]
        j = int(np.argmin(s))
        return j, s[j]

    def costs(self, j: int) -> Array:
        """Per-test costs at point j."""
        return np.asarray(self.C[:, j])

    def interpolated(
        self, j: int, key: str, null: Array, w: Array, neff: Array, log_scale: bool = True
    ) -> float:
        """Parameter ``key`` at the parabolic minimum near point j (for bootstrap intervals)."""
        base = {k: v for k, v in self.points[j].items() if k != key}
        v = _vertex(self, key, base, null, w, neff, log_scale, evaluated=False)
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
        k = len(self.keys)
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
        """Effect parameters at beta."""
        out = {k: float(b) for k, b in zip(self.keys, beta, strict=True)}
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

    def estimate(self, w: Array | None = None) -> Point:
        """The best (option, point) for test weights ``w`` (default: every test once)."""
        w = np.ones(len(self.null)) if w is None else w
        best: Point | None = None
        best_s = math.inf
        for o, opt in enumerate(self.options):
            if isinstance(opt, GridProfile):
                j, s = opt.best(self.null, w, self.neff)
                pt: Point = (o, j)
            else:
                beta = opt.solve(self.null, w, self.neff)
                s = _score(opt.costs_at(beta, self.null), self.null, w, self.neff)
                pt = (o, beta)
            if s < best_s:
                best, best_s = pt, s
        assert best is not None
        return best

    def costs(self, pt: Point) -> Array:
        """Per-test profile costs at a point."""
        opt = self.options[pt[0]]
        if isinstance(opt, GridProfile):
            return opt.costs(int(pt[1]))
        return opt.costs_at(np.asarray(pt[1]), self.null)

    def params(self, pt: Point) -> dict[str, float]:
        """Effect parameters at a point."""
        opt = self.options[pt[0]]
        if isinstance(opt, GridProfile):
            return opt.params(int(pt[1]))
        return opt.params(np.asarray(pt[1]))

    def value(self, pt: Point, key: str, w: Array | None = None) -> float:
        """Parameter ``key`` at a point, interpolated between grid points where there are any."""
        w = np.ones(len(self.null)) if w is None else w
        opt = self.options[pt[0]]
        if isinstance(opt, GridProfile):
            return opt.interpolated(int(pt[1]), key, self.null, w, self.neff)
        return float(self.params(pt).get(key, 0.0))

    def score(self, pt: Point, w: Array | None = None) -> float:
        """Weighted log cost ratio at a point."""
        w = np.ones(len(self.null)) if w is None else w
        return _score(self.costs(pt), self.null, w, self.neff)

    def option_score(self, o: int) -> float:
        """The best score reachable within option ``o`` (all tests)."""
        sub = Profile([self.options[o]], [self.labels[o]], self.null, self.neff, self.n_sub)
        return sub.score(sub.estimate())


# ----------------------------------------------------------------------------- candidates


class Candidate:
    """Base class: a named effect with bounded shared parameters."""

    name = ""
    linear = False  # a linear candidate's estimate is refined at the refitted shape parameters
    params: tuple[Param, ...] = ()
    primary: tuple[str, ...] = ()  # keys that must be away from the null and the bounds
    k = 1  # shared parameters counted by the information criterion
    summary = ""

    def blocked(self, ctx: Context) -> str | None:
        """Why the data cannot reveal this effect (None: they can)."""
        return None

    def profile(self, ctx: Context) -> Profile:  # pragma: no cover - abstract
        """Fit the candidate's shared parameters on top of the current model."""
        raise NotImplementedError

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


# ---- linear candidates


def linear_profile(ctx: Context, opts: list[Option], labels: list[str]) -> Profile:
    """A profile of linear options, costed on every sample."""
    n = np.array([float(c.n) for c in ctx.cases])
    return Profile(opts, labels, ctx.null_full, ctx.neff, n)


def grid_result(ctx: Context, opts: list[Option], labels: list[str]) -> Profile:
    """A profile of grid options, costed on the profile samples."""
    return Profile(opts, labels, ctx.null, ctx.neff, ctx.n_sub)


Regressor = Callable[[Case, M.View, Array, Array], Array]


def _on_view(case: Case, vw: M.View, arr: Array, idx: Array) -> Array:
    """A per-sample array of the test on the view's samples."""
    return arr if len(vw.x) == case.n else arr[idx]


def _quad_forms(
    ctx: Context, regress: Regressor, keys: tuple[str, ...],
    lower: Array, upper: Array, fixed: dict[str, float] | None = None,
) -> QuadProfile:
    """Per-test quadratic forms of regressors with the NVEP linear columns projected out."""
    n, k = len(ctx.cases), len(keys)
    c0 = np.zeros(n)
    g = np.zeros((n, k))
    H = np.zeros((n, k, k))
    for t, (case, q) in enumerate(zip(ctx.cases, ctx.q, strict=True)):
        idx = np.arange(case.n)
        vw = M.view(case, ctx.effects, None, q)
        rows = np.ones(len(vw.x), dtype=bool)
        if vw.pick is not None:
            rows[:] = False
            rows[vw.pick] = True
        if vw.fit is not None:
            rows &= vw.fit
        if rows.sum() < 12:
            c0[t] = ctx.null_full[t]
            continue
        r_all = case.F - M.predict(case, vw, q)
        other = np.ones(len(vw.x), dtype=bool) if vw.pick is None else np.isin(
            np.arange(len(vw.x)), vw.pick)
        other &= ~rows
        y = M.target(vw, q)[rows]
        A = M.nvep_columns(q, vw.x[rows], vw.v[rows])
        Z = regress(case, vw, q, idx)[rows]
        Q, _ = np.linalg.qr(A)
        yp = y - Q @ (Q.T @ y)
        Zp = Z - Q @ (Q.T @ Z)
        c0[t] = float(yp @ yp) + float(r_all[other] @ r_all[other])
        g[t] = Zp.T @ yp
        H[t] = Zp.T @ Zp
    return QuadProfile(keys, c0, g, H, lower, upper, dict(fixed or {}))


class Inertia(Candidate):
    """Moving mass between the load cell and the piston: ``F += m a``."""

    name = "inertia"
    linear = True
    params = (Param("m", "mass_kg", 1.0, 0.0, 50.0),)
    primary = ("m",)
    k = 1
    summary = "force in phase with the acceleration (-m w^2 x at the drive frequency)"

    def blocked(self, ctx: Context) -> str | None:
        """One drive frequency: a mass and a gas spring both act in phase with x."""
        if ctx.frequencies < 2:
            return ("one drive frequency only: a moving mass (-m w^2 x) and a spring (k x) act "
                    "alike in phase with the displacement; tests at two or more frequencies "
                    "tell them apart")
        return None

    def profile(self, ctx: Context) -> Profile:
        """Exact quadratic profile in m."""
        qp = _quad_forms(ctx, lambda c, vw, q, i: vw.a[:, None], ("m",), np.array([0.0]),
                         np.array([50.0]))
        return linear_profile(ctx, [qp], ["mass"])


class Accumulator(Candidate):
    """Nitrogen gas spring on the rod: ``F += k x + k2 x^2`` about mid-stroke."""

    name = "accumulator"
    linear = True
    params = (Param("k", "stiffness_N_mm", 1e-3, 0.0, 1.0e6),
              Param("k2", "quadratic_N_mm2", 1e-6, -1.0e8, 1.0e8))
    primary = ("k",)
    k = 2
    summary = "a stiffening spring over the whole stroke, independent of current and frequency"

    def blocked(self, ctx: Context) -> str | None:
        """One drive frequency: see :class:`Inertia`."""
        return Inertia().blocked(ctx)

    def profile(self, ctx: Context) -> Profile:
        """Exact quadratic profile in (k, k2)."""
        qp = _quad_forms(ctx, lambda c, vw, q, i: np.column_stack([vw.x, vw.x * vw.x]),
                         ("k", "k2"), np.array([0.0, -1.0e8]), np.array([1.0e6, 1.0e8]))
        return linear_profile(ctx, [qp], ["gas spring"])

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Stiffness, quadratic term and the equivalent gas data (n = 1.4, 10 mm rod)."""
        out = super().report(p, cases)
        out.update(gas_from_spring(p["k"], p.get("k2", 0.0)))
        return out


ROD_AREA_M2 = math.pi * 0.010**2 / 4.0  # the simulated rig's default rod (docs/physics.md)
POLYTROPIC = 1.4


def gas_from_spring(k: float, k2: float, rod_area_m2: float = ROD_AREA_M2) -> dict[str, float]:
    """Charge pressure and gas volume of a polytropic accumulator with spring ``k x + k2 x^2``.

    ``k = n p A^2 / V`` and ``k2 = n (n + 1) p A^3 / (2 V^2)`` (Taylor series of
    ``p (V / (V - A x))^n A``); when k2 does not fix V (not positive, or V beyond 1 litre) the
    volume is left at 20 cm^3 and only the pressure follows from k.
    """
    A, n = rod_area_m2, POLYTROPIC
    V = 20e-6
    if k2 > 0 and k > 0:
        kappa = 2.0 * k2 / ((n + 1.0) * k)  # = A / V
        if kappa > A / 1e-3:
            V = A / kappa
    p_abs = k * V / (n * A * A)
    return {"pressure_bar": p_abs / 1e5 - 1.01325, "gas_volume_cm3": V * 1e6,
            "polytropic_index": n, "rod_area_mm2": A * 1e6}


FRICTION_WIDTHS = (0.25e-3, 0.5e-3, 1.0e-3, 2.0e-3, 4.0e-3)


class Friction(Candidate):
    """Seal Coulomb friction, the same in every test: ``F += Fs tanh(v / vs)``."""

    name = "friction"
    linear = True
    params = (Param("Fs", "force_N", 1.0, 0.0, 1000.0),
              Param("vs", "smoothing_mm_s", 1e3, FRICTION_WIDTHS[0], FRICTION_WIDTHS[-1]))
    primary = ("Fs",)
    k = 2
    summary = "a current-independent step at every velocity reversal, sharper than the yield"

    def profile(self, ctx: Context) -> Profile:
        """A quadratic profile in Fs for each smoothing width."""
        opts: list[Option] = []
        for vs in FRICTION_WIDTHS:
            def z(c: Case, vw: M.View, q: Array, i: Array, vs: float = vs) -> Array:
                return np.tanh(vw.v / vs)[:, None]

            opts.append(_quad_forms(ctx, z, ("Fs",), np.array([0.0]), np.array([1000.0]),
                                    {"vs": vs}))
        return linear_profile(ctx, opts, [f"vs={vs * 1e3:g} mm/s" for vs in FRICTION_WIDTHS])

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """Fs away from zero, and a smoothing sharper than the widest tried."""
        msg = super().bound_problem(p)
        if msg:
            return msg
        if p["vs"] >= FRICTION_WIDTHS[-1]:
            return ("smoothing at the widest value tried (4 mm/s): a friction this smooth is "
                    "the per-test yield force Fc")
        return None


class ThermalDrift(Candidate):
    """Within-test heating: viscous part x (1 - beta dT), yield part x (1 - alpha dT)."""

    name = "thermal_drift"
    linear = True
    params = (Param("beta", "viscosity_per_K", 1.0, 0.0, 0.2),
              Param("alpha", "yield_per_K", 1.0, 0.0, 0.05))
    primary = ("beta",)
    k = 2
    summary = "the force amplitude falling from cycle to cycle as the damper heats"

    def _scaled(self, ctx: Context) -> tuple[Param, Param]:
        if all(c.heat_unit == "K" for c in ctx.cases):
            return self.params[0], self.params[1]
        # without a temperature channel the law is per joule dissipated (C unknown)
        return (Param("beta", "viscosity_per_kJ", 1e3, 0.0, 1e-3),
                Param("alpha", "yield_per_kJ", 1e3, 0.0, 2.5e-4))

    def blocked(self, ctx: Context) -> str | None:
        """Mixed tests with and without a temperature channel."""
        units = {c.heat_unit for c in ctx.cases}
        if len(units) > 1:
            return "some tests record the temperature and some do not: one law cannot serve both"
        return None

    def profile(self, ctx: Context) -> Profile:
        """Exact quadratic profile in (beta, alpha) at the current NVEP coordinates."""
        pb, pa = self._scaled(ctx)
        self.params = (pb, pa)

        def z(case: Case, vw: M.View, q: Array, idx: Array) -> Array:
            visc, yld = M.nvep_parts(q, vw.x, vw.v)
            h = _on_view(case, vw, case.heat, idx)
            return np.column_stack([-h * visc, -h * yld])

        qp = _quad_forms(ctx, z, ("beta", "alpha"), np.array([pb.lower, pa.lower]),
                         np.array([pb.upper, pa.upper]))
        return linear_profile(ctx, [qp], ["heating"])


# ---- grid candidates


def grid_profile(
    ctx: Context, name: str, points: Sequence[dict[str, float]],
    skip: Callable[[int, dict[str, float]], bool] | None = None,
) -> GridProfile:
    """Evaluate ``points`` (in order, warm-starting along the list) on every test."""
    C = np.zeros((len(ctx.cases), len(points)))
    for t, (case, q, idx) in enumerate(zip(ctx.cases, ctx.q, ctx.idx, strict=True)):
        qs = q
        for j, p in enumerate(points):
            if skip is not None and skip(t, p):
                C[t, j] = ctx.null[t]
                continue
            ev = M.evaluate(case, ctx.with_effect(name, p), qs, idx, iters=1)
            C[t, j] = ev.cost
            qs = ev.q
    return GridProfile(list(points), C)


def _vertex(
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
    scores = np.array([_score(gp.C[:, same[i]], null, w, neff) for i in o])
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


def refine_grid(
    ctx: Context, name: str, gp: GridProfile, key: str, log_scale: bool,
    skip: Callable[[int, dict[str, float]], bool] | None = None,
) -> GridProfile:
    """Add midpoints around the best point and the vertex of a parabola through the best three."""
    w = np.ones(len(ctx.cases))
    j, _ = gp.best(ctx.null, w, ctx.neff)
    vals = [p[key] for p in gp.points]
    order = np.argsort(vals)
    pos = int(np.flatnonzero(order == j)[0])
    new: list[float] = []

    def mid(a: float, b: float) -> float:
        return math.sqrt(a * b) if (log_scale and a > 0 and b > 0) else 0.5 * (a + b)

    for nb in (pos - 1, pos + 1):
        if 0 <= nb < len(order):
            new.append(mid(vals[j], vals[order[nb]]))
    base = {k: v for k, v in gp.points[j].items() if k != key}
    pts = [{**base, key: v} for v in new]
    extra = grid_profile(ctx, name, pts, skip) if pts else GridProfile([], np.zeros((len(w), 0)))
    merged = GridProfile(gp.points + extra.points, np.hstack([gp.C, extra.C]))
    # parabola through the best point and its two neighbours on the parameter axis (twice)
    for _ in range(2):
        v = _vertex(merged, key, base, ctx.null, w, ctx.neff, log_scale)
        if v is None:
            break
        ex = grid_profile(ctx, name, [{**base, key: v}], skip)
        merged = GridProfile(merged.points + ex.points, np.hstack([merged.C, ex.C]))
    return merged


def pattern_search(
    ctx: Context, name: str, gp: GridProfile, steps: Mapping[str, float],
    log_scale: Mapping[str, bool], skip: Callable[[int, dict[str, float]], bool] | None = None,
    halvings: int = 4,
) -> GridProfile:
    """Compass search from the best grid point over correlated parameters (all points kept)."""
    w = np.ones(len(ctx.cases))
    j, best = gp.best(ctx.null, w, ctx.neff)
    cur = dict(gp.points[j])
    st = dict(steps)
    for _ in range(halvings):
        moved = True
        while moved:
            moved = False
            for key in st:
                for sgn in (1.0, -1.0):
                    p = dict(cur)
                    p[key] = (cur[key] * math.exp(sgn * st[key]) if log_scale[key]
                              else cur[key] + sgn * st[key])
                    ex = grid_profile(ctx, name, [p], skip)
                    gp = GridProfile(gp.points + ex.points, np.hstack([gp.C, ex.C]))
                    sc = _score(ex.C[:, 0], ctx.null, w, ctx.neff)
                    if sc < best - 1e-9 * abs(best):
                        best, cur, moved = sc, p, True
        st = {k: v / 2.0 for k, v in st.items()}
    return gp


class SensorDelay(Candidate):
    """The force channel lags the LVDT: a pure delay ``d`` or a first-order low-pass ``tau``."""

    name = "sensor_delay"
    params = (Param("d", "delay_ms", 1e3, 0.0, 0.010),
              Param("tau", "time_constant_ms", 1e3, 0.0, 0.010))
    primary = ("d", "tau")
    k = 1
    summary = "force lagging the displacement by a phase growing with frequency"
    GRID = (0.1e-3, 0.2e-3, 0.4e-3, 0.7e-3, 1.2e-3, 2.0e-3, 3.5e-3, 6.0e-3)

    def profile(self, ctx: Context) -> Profile:
        """Both modes over the same grid of time constants, refined."""
        opts: list[Option] = []
        for key, other in (("d", "tau"), ("tau", "d")):
            pts = [{key: v, other: 0.0} for v in self.GRID]
            gp = grid_profile(ctx, self.name, pts)
            opts.append(refine_grid(ctx, self.name, gp, key, True))
        return grid_result(ctx, opts, ["delay", "lowpass"])

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """The active mode's time constant away from 0 and 10 ms."""
        key = "d" if p.get("d", 0.0) > 0 else "tau"
        q = self.param(key)
        val = p.get(key, 0.0)
        if val <= self.GRID[0] * 0.999:
            return f"{q.out} at the smallest value tried ({val * 1e3:.3g} ms)"
        if val >= self.GRID[-1]:
            return f"{q.out} at the largest value tried ({val * 1e3:.3g} ms)"
        return None

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Mode, delay or cutoff."""
        if p.get("d", 0.0) > 0:
            return {"mode": "delay", "delay_ms": p["d"] * 1e3}
        tau = p.get("tau", 0.0)
        return {"mode": "lowpass", "time_constant_ms": tau * 1e3,
                "cutoff_Hz": 1.0 / (2.0 * math.pi * tau) if tau > 0 else math.inf}


class Compliance(Candidate):
    """Series stiffness between the LVDT and the rod: ``x_d = x_a - F / k_s``."""

    name = "compliance"
    params = (Param("c", "stiffness_N_mm", 1.0, 1.0e-9, 2.0e-6),)
    primary = ("c",)
    k = 1
    summary = "a force-proportional lag of the rod behind the actuator (tilted loops)"
    GRID_KN_MM = (200.0, 60.0, 25.0, 12.0, 6.0, 3.5, 2.0, 1.0)

    def profile(self, ctx: Context) -> Profile:
        """Grid over the series stiffness, refined (in 1/k)."""
        pts = [{"c": 1.0 / (k * 1e6)} for k in self.GRID_KN_MM]
        gp = grid_profile(ctx, self.name, pts)
        return grid_result(ctx, [refine_grid(ctx, self.name, gp, "c", True)], ["series spring"])

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """Stiffness inside the grid (not the stiffest or softest value tried)."""
        c = p["c"]
        if c <= 1.0 / (self.GRID_KN_MM[0] * 1e6) * 1.001:
            return f"stiffness at the stiffest value tried ({self.GRID_KN_MM[0]:g} kN/mm)"
        if c >= 1.0 / (self.GRID_KN_MM[-1] * 1e6) * 0.999:
            return f"stiffness at the softest value tried ({self.GRID_KN_MM[-1]:g} kN/mm)"
        return None

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Series stiffness in N/mm."""
        return {"stiffness_N_mm": 1.0 / p["c"] * 1e-3}


class Backlash(Candidate):
    """Freeplay ``b`` in the fixture: no force while the actuator crosses the gap."""

    name = "backlash"
    params = (Param("b", "gap_mm", 1e3, 0.0, 2.0e-3),)
    primary = ("b",)
    k = 1
    summary = "flat zero-force spans after every force reversal"
    GRID = (0.01e-3, 0.025e-3, 0.05e-3, 0.1e-3, 0.18e-3, 0.3e-3, 0.5e-3, 0.8e-3, 1.5e-3)

    def profile(self, ctx: Context) -> Profile:
        """Grid over the gap, refined."""
        pts = [{"b": b} for b in self.GRID]
        gp = grid_profile(ctx, self.name, pts)
        return grid_result(ctx, [refine_grid(ctx, self.name, gp, "b", True)], ["gap"])

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """Gap inside the grid."""
        b = p["b"]
        if b <= self.GRID[0] * 1.001:
            return f"gap at the smallest value tried ({b * 1e3:.3g} mm)"
        if b >= self.GRID[-1] * 0.999:
            return f"gap at the largest value tried ({b * 1e3:.3g} mm)"
        return None


class Cavitation(Candidate):
    """One stroke's fluid force capped by the gas pressure: ``cap (1 - kappa x)^-1.4``."""

    name = "cavitation"
    params = (Param("cap", "cap_N", 1.0, 50.0, 1.0e5),
              Param("kappa", "kappa_per_m", 1.0, -12.0, 12.0))
    primary = ("cap",)
    k = 3  # cap, its slope along the stroke, and the stroke
    summary = "the force flattening at a cap on one stroke only, in the high-force tests"
    LEVELS = (0.98, 0.94, 0.9, 0.85, 0.8, 0.73, 0.65)
    KAPPAS = (-8.0, -5.0, -2.0, 0.0, 2.0, 4.0, 6.0, 9.0)

    def profile(self, ctx: Context) -> Profile:
        """For each stroke and slope a grid of caps below the largest force on that stroke."""
        opts: list[Option] = []
        labels = []
        peaks = {s: np.array([float(np.max(s * (c.F - q[7]))) for c, q in
                              zip(ctx.cases, ctx.q, strict=True)]) for s in (1.0, -1.0)}
        xmax = np.array([float(np.max(np.abs(c.x))) for c in ctx.cases])
        for side in (1.0, -1.0):
            top = float(peaks[side].max())
            if top <= 0:
                continue
            pts = [{"cap": lv * top, "kappa": kappa, "side": side}
                   for kappa in self.KAPPAS for lv in self.LEVELS]

            def skip(t: int, p: dict[str, float], side: float = side) -> bool:
                lowest = p["cap"] * max(1.0 + abs(p["kappa"]) * xmax[t], 0.05) ** -1.4
                return bool(peaks[side][t] < lowest - 4.0 * M.CAVITATION_SOFTNESS_N)

            gp = grid_profile(ctx, self.name, pts, skip)
            opts.append(pattern_search(ctx, self.name, gp, {"cap": 0.04, "kappa": 1.5},
                                       {"cap": True, "kappa": False}, skip))
            labels.append("compression" if side > 0 else "rebound")
        return grid_result(ctx, opts, labels)

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """A cap that clips: below the largest force tried."""
        return None

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Cap at mid-stroke, its slope, and the stroke."""
        return {"cap_N": p["cap"], "kappa_per_m": p.get("kappa", 0.0),
                "stroke": "compression" if p.get("side", 1.0) > 0 else "rebound"}


#: the per-test candidates, in the order they are tried
CANDIDATES: tuple[type[Candidate], ...] = (
    Accumulator, Inertia, Friction, ThermalDrift, Compliance, SensorDelay, Backlash, Cavitation,
)
