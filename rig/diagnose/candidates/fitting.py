"""How candidates fill their profiles: closed-form quadratic forms and grids of refits.

* **linear** candidates add force regressors ``Z beta``; with the NVEP shape parameters at the
  current model's values the cost of every test is an exact quadratic in ``beta`` after
  projecting out the NVEP's linear columns (variable projection): :func:`quad_forms`;
* **grid** candidates change the kinematics or the force map; the per-test NVEP is refitted at
  every grid point (warm-started along the grid, with a projected restart), then the grid is
  refined around its best point: :func:`grid_profile`, :func:`refine_grid`,
  :func:`pattern_search`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from rig.diagnose import model as M
from rig.diagnose.cases import Case
from rig.diagnose.parallel import map_cases
from rig.diagnose.profile import (
    Array,
    Context,
    GridProfile,
    Option,
    Profile,
    QuadProfile,
    merge,
    vertex,
)

POLYTROPIC = 1.4  # adiabatic nitrogen: the polytropic index assumed where none is fitted


def linear_profile(ctx: Context, opts: list[Option], labels: list[str]) -> Profile:
    """A profile of linear options, costed on every sample."""
    n = np.array([float(c.n) for c in ctx.cases])
    return Profile(opts, labels, ctx.null_full, ctx.neff, n)


def grid_result(ctx: Context, opts: list[Option], labels: list[str]) -> Profile:
    """A profile of grid options, costed on the profile samples."""
    return Profile(opts, labels, ctx.null, ctx.neff, ctx.n_sub)


Regressor = Callable[[Case, M.View, Array, Array], Array]


def on_view(case: Case, vw: M.View, arr: Array, idx: Array) -> Array:
    """A per-sample array of the test on the view's samples."""
    return arr if len(vw.x) == case.n else arr[idx]


def fit_rows(vw: M.View) -> Array:
    """The samples of a view the NVEP is fitted on: its picked ones, less those it leaves out."""
    rows = np.ones(len(vw.x), dtype=bool)
    if vw.pick is not None:
        rows[:] = False
        rows[vw.pick] = True
    if vw.fit is not None:
        rows &= vw.fit
    return rows


def quad_forms(
    ctx: Context, regress: Regressor, keys: tuple[str, ...],
    lower: Array, upper: Array, fixed: dict[str, float] | None = None, shapes: bool = False,
    readjust: tuple[str, ...] = (),
) -> QuadProfile:
    """Per-test quadratic forms of regressors with the NVEP linear columns projected out.

    ``shapes``: the NVEP's shape parameters (vy, eps_y, eps_c) projected out too, by their
    local derivative columns: the form is then the joint linearisation (a Gauss-Newton step
    in the effect and the per-test NVEP together). ``readjust``: the effects of these names
    already in the model re-adjust with the candidate (their shift's regressors appended:
    :func:`shift_regressors`; the profile's ``shift_keys``).
    """
    return quad_forms_many(ctx, [regress], keys, lower, upper, [fixed or {}], shapes,
                           readjust)[0]


def quad_forms_many(
    ctx: Context, regressors: Sequence[Regressor], keys: tuple[str, ...],
    lower: Array, upper: Array, fixed: Sequence[dict[str, float]], shapes: bool = False,
    readjust: tuple[str, ...] = (),
) -> list[QuadProfile]:
    """:func:`_quad_forms` for several regressors of the same keys (one projection per test)."""
    k, m = len(keys), len(regressors)
    partners = {e: ctx.effects[e] for e in readjust if e in ctx.effects}
    rows = map_cases(_quad_row, ctx.cases,
                     [(q, ctx.effects, float(nf), tuple(regressors), k, shapes, partners)
                      for q, nf in zip(ctx.q, ctx.null_full, strict=True)])
    c0 = np.array([r[0] for r in rows])
    g = np.stack([r[1] for r in rows], axis=1)  # (m, n, k + shifts)
    H = np.stack([r[2] for r in rows], axis=1)  # (m, n, k + shifts, k + shifts)
    skeys, slo, shi = rows[0][3] if rows else ((), [], [])
    lo = np.concatenate([lower, slo]) if skeys else lower
    hi = np.concatenate([upper, shi]) if skeys else upper
    return [QuadProfile(keys, c0.copy(), g[j], H[j], lo, hi, dict(fixed[j]), tuple(skeys))
            for j in range(m)]


def _quad_row(
    case: Case, q: Array, effects: M.Effects, null_full: float,
    regressors: Sequence[Regressor], k: int, shapes: bool = False,
    partners: Mapping[str, Mapping[str, float]] | None = None,
) -> tuple[float, Array, Array, tuple[tuple[tuple[str, str], ...], list[float], list[float]]]:
    """One test's null cost and, per regressor, Z'r and Z'Z with the NVEP columns projected out.

    With ``partners`` (linear effects in the model) their shift's regressors are appended to
    every regressor's (returned: their keys and bounds).
    """
    m = len(regressors)
    idx = np.arange(case.n)
    vw = M.view(case, effects, None, q)
    skeys: list[tuple[str, str]] = []
    scols: list[Array] = []
    slo: list[float] = []
    shi: list[float] = []
    if partners:
        skeys, scols, slo, shi = shift_regressors(partners, case, vw, q, idx)
    shift = (tuple(skeys), slo, shi)
    ks = k + len(skeys)
    g = np.zeros((m, ks))
    H = np.zeros((m, ks, ks))
    rows = fit_rows(vw)
    if rows.sum() < 12:
        return null_full, g, H, shift
    other = np.ones(len(vw.x), dtype=bool) if vw.pick is None else np.isin(
        np.arange(len(vw.x)), vw.pick)
    other &= ~rows
    y = M.target(vw, q)[rows]
    A = M.nvep_columns(q, vw.x[rows], vw.v[rows])
    if shapes:
        A = np.column_stack([A, M.nvep_shape_columns(q, vw.x[rows], vw.v[rows])])
    Q, _ = np.linalg.qr(A)
    yp = y - Q @ (Q.T @ y)
    c0 = float(yp @ yp)
    if other.any():  # the samples the NVEP is not fitted on count at the model's prediction
        r_all = case.F - M.predict(case, vw, q)
        c0 += float(r_all[other] @ r_all[other])
    S = np.column_stack(scols)[rows] if scols else None
    for j, regress in enumerate(regressors):
        Z = regress(case, vw, q, idx)[rows]
        if S is not None:
            Z = np.column_stack([Z, S])
        Zp = Z - Q @ (Q.T @ Z)
        g[j] = Zp.T @ yp
        H[j] = Zp.T @ Zp
    return c0, g, H, shift


LINEAR_EFFECTS = ("accumulator", "inertia", "friction", "thermal_drift", "asymmetry", "end_stop",
                  "stroke_friction")


def shift_regressors(
    effects: Mapping[str, Mapping[str, float]], case: Case, vw: M.View, q: Array, idx: Array
) -> tuple[list[tuple[str, str]], list[Array], list[float], list[float]]:
    """Force regressors of the linear effects in the model, for a shift of their parameters.

    Returns the (effect, key) names, the columns, and the shifts' bounds (keeping each
    parameter within its physical range).
    """
    keys: list[tuple[str, str]] = []
    cols: list[Array] = []
    lo: list[float] = []
    hi: list[float] = []
    if "accumulator" in effects:
        acc = effects["accumulator"]
        k = acc.get("k", 0.0)
        kappa = acc.get("kappa", 0.0)
        if kappa != 0.0:
            keys.append(("accumulator", "k"))
            cols.append(M.gas_shape(vw.x, kappa, acc.get("n", POLYTROPIC)))
            lo.append(-k)
            hi.append(1e6 - k)
        else:
            keys += [("accumulator", "k"), ("accumulator", "k2")]
            cols += [vw.x, vw.x * vw.x]
            lo += [-k, -1e8]
            hi += [1e6 - k, 1e8]
    if "inertia" in effects:
        m = effects["inertia"].get("m", 0.0)
        keys.append(("inertia", "m"))
        cols.append(vw.a)
        lo.append(-m)
        hi.append(50.0 - m)
    if "friction" in effects:
        f = effects["friction"]
        keys.append(("friction", "Fs"))
        cols.append(np.tanh(vw.v / max(f.get("vs", 1e-3), 1e-7)))
        lo.append(-f.get("Fs", 0.0))
        hi.append(1000.0 - f.get("Fs", 0.0))
    if "thermal_drift" in effects:
        visc, _yld = M.nvep_parts(q, vw.x, vw.v)
        b = effects["thermal_drift"].get("beta", 0.0)
        keys.append(("thermal_drift", "beta"))
        cols.append(-on_view(case, vw, case.heat, idx) * visc)
        lo.append(-b)
        hi.append(0.2 - b)
    _stroke_shifts(effects, vw, q, keys, cols, lo, hi)
    return keys, cols, lo, hi


def _stroke_shifts(
    effects: Mapping[str, Mapping[str, float]], vw: M.View, q: Array,
    keys: list[tuple[str, str]], cols: list[Array], lo: list[float], hi: list[float],
) -> None:
    """:func:`shift_regressors` of asymmetry, end stops and friction along the stroke."""
    if "asymmetry" in effects:
        a = effects["asymmetry"]
        ya, va = M.asymmetry_parts(q, vw.x, vw.v)
        for key, col in (("ay", ya), ("ac", va), ("a", ya + va)):
            if a.get(key, 0.0) != 0.0:
                keys.append(("asymmetry", key))
                cols.append(col)
                lo.append(-0.9 - a[key])
                hi.append(0.9 - a[key])
    if "end_stop" in effects:
        e = effects["end_stop"]
        sc, sr = M.end_stop_shapes(vw.x, e.get("xc", 1.0), e.get("xr", 1.0),
                                   max(e.get("w", 1e-3), 1e-6))
        for key, col in (("kc", sc), ("kr", sr)):
            if e.get(key, 0.0) > 0.0:
                keys.append(("end_stop", key))
                cols.append(col)
                lo.append(-e[key])
                hi.append(1e8 - e[key])
    if "stroke_friction" in effects:
        f = effects["stroke_friction"]
        sgn = np.tanh(vw.v / max(f.get("vs", 1e-3), 1e-7))
        for key, col, bound in (("F0", sgn, 1e3), ("F1", vw.x * sgn, 1e5),
                                ("F2", vw.x * vw.x * sgn, 1e8)):
            if key == "F0" or f.get(key, 0.0) != 0.0:
                keys.append(("stroke_friction", key))
                cols.append(col)
                lo.append(-bound - f.get(key, 0.0))
                hi.append(bound - f.get(key, 0.0))


def shift_forms(
    effects: Mapping[str, Mapping[str, float]], case: Case, q: Array, idx: Array
) -> tuple[list[tuple[str, str]], Array, Array, list[float], list[float]]:
    """The linear effects' regressors' Z'r and Z'Z (NVEP columns projected out)."""
    vw = M.view(case, effects, idx, q)
    keys, cols, lo, hi = shift_regressors(effects, case, vw, q, idx)
    rows = fit_rows(vw)
    if not keys or rows.sum() < 12:
        k = len(keys)
        return keys, np.zeros(k), np.zeros((k, k)), lo, hi
    y = M.target(vw, q)[rows]
    A = M.nvep_columns(q, vw.x[rows], vw.v[rows])
    r = y - A @ np.concatenate([q[:4], [q[7]]])
    Z = np.column_stack(cols)[rows]
    Q, _ = np.linalg.qr(A)
    Zp = Z - Q @ (Q.T @ Z)
    rp = r - Q @ (Q.T @ r)
    return keys, Zp.T @ rp, Zp.T @ Zp, lo, hi


def grid_profile(
    ctx: Context, name: str, points: Sequence[dict[str, float]],
    skip: Callable[[int, dict[str, float]], bool] | None = None, restart: bool = True,
    near: tuple[GridProfile, int] | None = None,
) -> GridProfile:
    """Evaluate ``points`` (in order, warm-starting along the list) on every test.

    The first point starts from the current model's per-test NVEP, or with ``near = (gp, j)``
    from the per-test NVEP ``gp`` found at its point j (a point added near it: the per-test fit
    of a profile runs few iterations, and from the current model's coordinates it can stop
    short where the effect is large; seen on a 2.5 ms delay, whose refined point scored worse
    than its neighbours and left the estimate on the grid). With linear effects in the model
    their shift's quadratic forms are kept per point (see :class:`GridProfile`).
    """
    n, m = len(ctx.cases), len(points)
    effs = [ctx.with_effect(name, p) for p in points]
    lin = [e for e in LINEAR_EFFECTS if e in ctx.effects]
    starts = list(ctx.q)
    if near is not None and near[0].Q is not None:
        starts = [near[0].Q[t, near[1]] for t in range(n)]
    args = [(q, idx, effs, [skip is not None and skip(t, p) for p in points], ctx.null[t],
             restart, bool(lin))
            for t, (q, idx) in enumerate(zip(starts, ctx.idx, strict=True))]
    rows = map_cases(_grid_row, ctx.cases, args)
    C = np.array([r[0] for r in rows]).reshape(n, m)
    Q = np.array([r[5] for r in rows])
    last = next((r for r in reversed(rows) if r[1]), None)  # the bounds of the last point tried
    if not lin or last is None:
        return GridProfile(list(points), C, Q=Q)
    keys, k = last[1], len(last[1])
    G = np.array([r[2] if r[1] else np.zeros((m, k)) for r in rows])
    HH = np.array([r[3] if r[1] else np.zeros((m, k, k)) for r in rows])
    lo, hi = last[4]
    return GridProfile(list(points), C, G, HH, tuple(keys), np.array(lo), np.array(hi), Q)


def _grid_row(
    case: Case, q: Array, idx: Array, effs: Sequence[M.Effects], skips: Sequence[bool],
    null: float, restart: bool, lin: bool,
) -> tuple[Array, tuple[tuple[str, str], ...], Array | None, Array | None,
           tuple[list[float], list[float]], Array]:
    """One test's row of a grid profile: the points in order, each warm-started from the last.

    Returns the costs, and with linear effects in the model the keys, gradients and Hessians
    of their shift's quadratic forms (zero at skipped points) and the keys' bounds; and the
    NVEP coordinates found at each point.
    """
    m = len(effs)
    C = np.zeros(m)
    Qs = np.tile(q, (m, 1))
    G = HH = None
    keys: tuple[tuple[str, str], ...] = ()
    lo: list[float] = []
    hi: list[float] = []
    qs = q
    for j, eff in enumerate(effs):
        if skips[j]:
            C[j] = null
            continue
        ev = M.evaluate(case, eff, qs, idx, iters=1, restart=restart)
        C[j] = ev.cost
        qs = Qs[j] = ev.q
        if lin:
            kk, g, H, lo, hi = shift_forms(eff, case, ev.q, idx)
            keys = tuple(kk)
            if G is None or HH is None:
                G = np.zeros((m, len(kk)))
                HH = np.zeros((m, len(kk), len(kk)))
            G[j] = g
            HH[j] = H
    return C, keys, G, HH, (list(lo), list(hi)), Qs


def _refit_q(case: Case, eff: M.Effects, q: Array) -> Array:
    return M.evaluate(case, eff, q).q


def refit_q(ctx: Context, eff: M.Effects) -> list[Array]:
    """Every test's NVEP refitted under ``eff`` (on every sample), from the context's."""
    return map_cases(_refit_q, ctx.cases, [(eff, q) for q in ctx.q])


#: vertices of the parabola :func:`refine_grid` tries at most
REFINE_VERTICES = 5


def refine_grid(
    ctx: Context, name: str, gp: GridProfile, key: str, log_scale: bool,
    skip: Callable[[int, dict[str, float]], bool] | None = None,
) -> GridProfile:
    """Add midpoints around the best point and the vertex of a parabola through the best three."""
    w = np.ones(len(ctx.cases))
    j = gp.best(ctx.null, w, ctx.neff)[0]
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
    merged = gp
    for p in pts:  # each from the best point's per-test fit
        merged = merge(merged, grid_profile(ctx, name, [p], skip, near=(gp, j)))
    # parabola through the best point and its two neighbours on the parameter axis, until it
    # lands on a point already tried (within 0.1 %): a residual error of the estimate is left
    # for the next candidate to take up (a delay 2 % long reads as a moving mass)
    for _ in range(REFINE_VERTICES):
        v = vertex(merged, key, base, ctx.null, w, ctx.neff, log_scale)
        if v is None:
            break
        jb = merged.best(ctx.null, w, ctx.neff)[0]
        merged = merge(merged, grid_profile(ctx, name, [{**base, key: v}], skip,
                                            near=(merged, jb)))
    return merged


def pattern_search(
    ctx: Context, name: str, gp: GridProfile, steps: Mapping[str, float],
    log_scale: Mapping[str, bool], skip: Callable[[int, dict[str, float]], bool] | None = None,
    halvings: int = 4,
) -> GridProfile:
    """Compass search from the best grid point over correlated parameters (all points kept)."""
    w = np.ones(len(ctx.cases))
    j, best, _dl = gp.best(ctx.null, w, ctx.neff)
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
                    ex = grid_profile(ctx, name, [p], skip,
                                      near=(gp, gp.points.index(cur)))
                    gp = merge(gp, ex)
                    sc = ex.best(ctx.null, w, ctx.neff)[1]
                    if sc < best - 1e-9 * abs(best):
                        best, cur, moved = sc, p, True
        st = {k: v / 2.0 for k, v in st.items()}
    return gp

