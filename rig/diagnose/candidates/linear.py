"""The linear candidates: inertia, gas spring, seal friction, within-test heating.

Each adds force regressors whose cost is an exact quadratic in their coefficients
(:func:`rig.diagnose.candidates.fitting.quad_forms`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import partial
from typing import Any

import numpy as np

from rig.diagnose import model as M
from rig.diagnose.candidates.base import Candidate, Param
from rig.diagnose.candidates.fitting import (
    POLYTROPIC,
    Regressor,
    grid_profile,
    linear_profile,
    on_view,
    quad_forms,
    quad_forms_many,
    refit_q,
)
from rig.diagnose.cases import Case
from rig.diagnose.profile import Array, Context, Option, Profile, QuadProfile, log_score


# the regressors of the linear candidates: module-level, so that a worker process of
# ``rig diagnose --workers`` can be sent them (functools.partial binds their parameters)
def acceleration_column(case: Case, vw: M.View, q: Array, idx: Array) -> Array:
    """The rod's acceleration (a moving mass)."""
    return vw.a[:, None]


def gas_column(case: Case, vw: M.View, q: Array, idx: Array, kappa: float, n: float) -> Array:
    """The gas spring's shape at polytropic index ``n`` and volume ratio ``kappa``."""
    return M.gas_shape(vw.x, kappa, n)[:, None]


def reversal_column(case: Case, vw: M.View, q: Array, idx: Array, vs: float) -> Array:
    """A step at every velocity reversal, smoothed over ``vs``."""
    return np.tanh(vw.v / vs)[:, None]


def heating_column(case: Case, vw: M.View, q: Array, idx: Array) -> Array:
    """The viscous force thinned by the within-test heating."""
    visc, _yld = M.nvep_parts(q, vw.x, vw.v)
    return (-on_view(case, vw, case.heat, idx) * visc)[:, None]


#: a moving mass and a gas spring both act in phase with x on a sine (-m w^2 x against k x):
#: at several frequencies they separate only when fitted together, so each is profiled with
#: the other (when in the model) re-adjusted, and :func:`rig.diagnose.select.forward_select`
#: tries them as a pair when neither is accepted alone
SPRING_MASS = ("accumulator", "inertia")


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
        """Exact quadratic profile in m (a gas spring in the model re-adjusted with it)."""
        qp = quad_forms(ctx, acceleration_column, ("m",), np.array([0.0]), np.array([50.0]),
                        readjust=SPRING_MASS)
        return linear_profile(ctx, [qp], ["mass"])


POLYTROPIC_INDICES = (1.0, 1.2, 1.4)  # isothermal to adiabatic nitrogen
# relative gas-volume change over half the stroke (kappa x_max) tried, either sign
GAS_VOLUME_CHANGES = (0.03, 0.07, 0.12, 0.18, 0.26, 0.36)


class Accumulator(Candidate):
    """Nitrogen gas spring on the rod, polytropic: ``F = p0 A (V0 / (V0 - A x))^n``.

    About mid-stroke (the constant ``p0 A`` goes to each test's offset) this is
    ``k ((1 - kappa x)^-n - 1) / (n kappa)``: ``k`` the stiffness at mid-stroke,
    ``kappa = A / V0`` how fast the gas volume shrinks, ``n`` the polytropic index. For each
    (n, kappa) on a grid (and a linear spring, kappa = 0) the cost is an exact quadratic in k;
    the grid of kappa is refined around the best point. n changes the force only in third
    order in kappa x: it is reported, and declared not identifiable unless its options differ.
    """

    name = "accumulator"
    linear = True
    params = (Param("k", "stiffness_N_mm", 1e-3, 0.0, 1.0e6),
              Param("kappa", "kappa_per_m", 1.0, -1.0e3, 1.0e3),
              Param("n", "polytropic_index", 1.0, 1.0, 1.4))
    primary = ("k",)
    k = 2
    summary = "a stiffening spring over the whole stroke, independent of current and frequency"

    def blocked(self, ctx: Context) -> str | None:
        """One drive frequency: see :class:`Inertia`."""
        return Inertia().blocked(ctx)

    def profile(self, ctx: Context) -> Profile:
        """Exact quadratic profiles in k over a refined grid of (n, kappa)."""
        xmax = max(float(np.max(np.abs(c.x))) for c in ctx.cases) or 1.0
        pts = [(1.4, 0.0)] + [(n, sg * dv / xmax) for n in POLYTROPIC_INDICES
                              for sg in (1.0, -1.0) for dv in GAS_VOLUME_CHANGES]
        opts = self._options(ctx, pts)
        nul = ctx.null_full
        ones = np.ones(len(nul))
        scores = [log_score(o.costs_at(o.solve(nul, ones, ctx.neff), nul), nul, ones, ctx.neff)
                  for o in opts]
        j = int(np.argmin(scores))
        n_b, kap_b = pts[j]
        # the baseline NVEP may have taken up part of the spring (a preyield spring Kve spread
        # over the whole stroke by a wide transition): a quadratic profile at its shapes then
        # sees only the rest. Stiffer springs are tried with the NVEP refitted (restarts);
        # where one fits better, the profile is taken at the shapes it leads to.
        k_lin = float(opts[j].solve(nul, ones, ctx.neff)[0])
        starts: list[Array] | None = None
        if k_lin > 0:
            trial = [{"k": k_lin * m, "k2": 0.0, "kappa": kap_b, "n": n_b}
                     for m in (1.0, 1.5, 2.2, 3.2)]
            gp = grid_profile(ctx, self.name, trial)
            jb = gp.best(ctx.null, ones, ctx.neff)[0]
            if jb > 0:
                eff = ctx.with_effect(self.name, trial[jb])
                qn = refit_q(ctx, eff)
                ctx = Context(ctx.cases, ctx.effects, qn, ctx.idx, ctx.null, ctx.neff,
                              ctx.n_sub, ctx.null_full, ctx.frequencies, ctx.log)
                opts = self._options(ctx, pts)
                starts = qn
        if kap_b != 0.0:
            same = sorted(abs(kp) for nn, kp in pts if nn == n_b and kp * kap_b > 0)
            pos = same.index(abs(kap_b))
            extra = [math.sqrt(abs(kap_b) * same[i]) * math.copysign(1.0, kap_b)
                     for i in (pos - 1, pos + 1) if 0 <= i < len(same)]
            if pos == 0:
                extra.append(kap_b / 2.0)
            more = [(nn, kp) for kp in extra for nn in POLYTROPIC_INDICES]
            pts += more
            opts += self._options(ctx, more)
        labels = ["linear spring" if kp == 0.0 else f"n={nn:g}, kappa={kp:.3g}/m"
                  for nn, kp in pts]
        prof = linear_profile(ctx, list[Option](opts), labels)
        prof.q_start = starts
        return prof

    @staticmethod
    def _options(ctx: Context, pts: Sequence[tuple[float, float]]) -> list[QuadProfile]:
        regs: list[Regressor] = [partial(gas_column, kappa=kp, n=nn) for nn, kp in pts]
        return quad_forms_many(ctx, regs, ("k",), np.array([0.0]), np.array([1.0e6]),
                                [{"kappa": kp, "n": nn, "k2": 0.0} for nn, kp in pts],
                                readjust=SPRING_MASS)

    def checks(self, prof: Profile, cases: Sequence[Case], ev: dict[str, Any]) -> list[str]:
        """Whether the polytropic index is told apart (reported, never a reason to reject)."""
        pt = prof.estimate()
        best = prof.params(pt)
        by_n: dict[float, float] = {}
        for o, opt in enumerate(prof.options):
            if not isinstance(opt, QuadProfile) or opt.fixed.get("kappa", 0.0) == 0.0:
                continue
            sc = prof.option_score(o)
            nn = opt.fixed["n"]
            by_n[nn] = min(by_n.get(nn, math.inf), sc)
        if by_n:
            vals = sorted(by_n.values())
            ev["polytropic_index"] = {
                "scores": {f"{k:g}": v for k, v in by_n.items()},
                "identified": bool(len(vals) > 1 and vals[1] - vals[0] >= 10.0
                                   and best.get("kappa", 0.0) != 0.0)}
        return []

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """Stiffness positive, and a gas charge above the atmosphere."""
        msg = super().bound_problem(p)
        if msg:
            return msg
        gas = gas_from_spring(p["k"], p.get("k2", 0.0), kappa=p.get("kappa", 0.0),
                              n=p.get("n", POLYTROPIC))
        if gas["pressure_bar"] < 0.3:
            return (f"the spring implies a gas charge of {gas['pressure_bar']:.2f} bar (gauge, "
                    f"{gas['gas_volume_cm3']:.3g} cm^3): an accumulator is charged above the "
                    "atmosphere")
        return None

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Stiffness at mid-stroke, kappa, n, the gas force and the gas data (10 mm rod)."""
        out: dict[str, Any] = {"stiffness_N_mm": float(p["k"]) * 1e-3}
        kappa = float(p.get("kappa", 0.0))
        n = float(p.get("n", POLYTROPIC))
        if kappa != 0.0:
            xmax = max((float(np.max(np.abs(c.x))) for c in cases), default=0.0)
            out.update({"kappa_per_m": kappa, "polytropic_index": n,
                        "gas_force_mid_stroke_N": float(p["k"]) / (n * abs(kappa)),
                        "gas_volume_change_over_stroke": 2.0 * abs(kappa) * xmax})
        else:
            out["quadratic_N_mm2"] = float(p.get("k2", 0.0)) * 1e-6
        out.update(gas_from_spring(float(p["k"]), float(p.get("k2", 0.0)), kappa=kappa, n=n))
        return out


ROD_AREA_M2 = math.pi * 0.010**2 / 4.0  # the simulated rig's default rod (docs/physics.md)


def gas_from_spring(k: float, k2: float, rod_area_m2: float = ROD_AREA_M2,
                    kappa: float = 0.0, n: float = POLYTROPIC) -> dict[str, float]:
    """Charge pressure and gas volume of a polytropic accumulator with spring ``k x + k2 x^2``.

    ``k = n p A^2 / V`` and ``k2 = n (n + 1) p A^3 / (2 V^2)`` (Taylor series of
    ``p (V / (V - A x))^n A``); when k2 does not fix V (not positive, or V beyond 1 litre) the
    volume is left at 20 cm^3 and only the pressure follows from k. With the polytropic form's
    ``kappa = A / V`` given, V follows from it.
    """
    A = rod_area_m2
    V = 20e-6
    if kappa != 0.0:
        V = A / abs(kappa)
    elif k2 > 0 and k > 0:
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
            opts.append(quad_forms(ctx, partial(reversal_column, vs=vs), ("Fs",),
                                   np.array([0.0]), np.array([1000.0]), {"vs": vs}))
        return linear_profile(ctx, opts, [f"vs={vs * 1e3:g} mm/s" for vs in FRICTION_WIDTHS])

    def checks(self, prof: Profile, cases: Sequence[Case], ev: dict[str, Any]) -> list[str]:
        """A seal friction does not depend on the current.

        The lowest- and the highest-current third of the tests, each fitted on its own, must
        find it within a factor of two of each other; when they do not, the reason given is
        that one of them shows none (a score above -10) if so. (Until session 17 a score above
        -10 in either rejected it even when the two agreed.)
        """
        cur = np.array([abs(c.current_a or 0.0) for c in cases])
        lo_cut, hi_cut = np.percentile(cur, [100 / 3, 200 / 3])
        out = {}
        for name, w in (("low_current", cur <= lo_cut), ("high_current", cur >= hi_cut)):
            if w.sum() == 0:
                return []
            pt = prof.estimate(w.astype(float))
            out[name] = {"force_N": prof.params(pt)["Fs"],
                         "tests": int(w.sum()), "score": prof.score(pt, w.astype(float))}
        ev["current_independence"] = out
        a, b = out["low_current"]["force_N"], out["high_current"]["force_N"]
        weak = [k for k, v in out.items() if not v["score"] < -10.0]
        if a > 0 and b > 0 and 0.5 <= b / a <= 2.0:
            # the same friction in both, if not significant in one on its own: another force
            # this model leaves there (a spring growing with the current) makes its residual
            # correlated and its effective samples few (19-64 of 2500), not the friction absent
            return []
        if weak:
            return [f"current dependence: the {' and '.join(k.replace('_', '-') for k in weak)} "
                    "tests on their own show no friction (score above -10); a seal friction "
                    "acts at every current"]
        return [f"current dependence: the friction found in the low-current tests "
                f"({a:.3g} N) and in the high-current tests ({b:.3g} N) differ by more than "
                "a factor of two; a seal friction does not depend on the current"]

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
    """Within-test heating: the viscous part of the damper force x (1 - beta dT).

    The yield part's coefficient (the simulated rig's ``alpha``, about a tenth of ``beta`` for
    an MR fluid) trades off against ``beta`` within tests this short: one coefficient is fitted
    and carries both (``alpha`` reported as not identifiable).
    """

    name = "thermal_drift"
    linear = True
    params = (Param("beta", "viscosity_per_K", 1.0, 0.0, 0.2),)
    primary = ("beta",)
    k = 1
    summary = "the force amplitude falling from cycle to cycle as the damper heats"

    def _scaled(self, ctx: Context) -> Param:
        if all(c.heat_unit == "K" for c in ctx.cases):
            return Param("beta", "viscosity_per_K", 1.0, 0.0, 0.2)
        # without a temperature channel the law is per joule dissipated (C unknown)
        return Param("beta", "viscosity_per_kJ", 1e3, 0.0, 1e-3)

    def blocked(self, ctx: Context) -> str | None:
        """Mixed tests with and without a temperature channel."""
        units = {c.heat_unit for c in ctx.cases}
        if len(units) > 1:
            return "some tests record the temperature and some do not: one law cannot serve both"
        return None

    def profile(self, ctx: Context) -> Profile:
        """Exact quadratic profile in beta at the current NVEP coordinates."""
        pb = self._scaled(ctx)
        self.params = (pb,)

        qp = quad_forms(ctx, heating_column, ("beta",), np.array([pb.lower]), np.array([pb.upper]),
                         {"alpha": 0.0})
        return linear_profile(ctx, [qp], ["heating"])

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """The viscous coefficient (per kelvin with a temperature channel, else per kJ)."""
        q = self.params[0]
        return {q.out: float(p["beta"]) * q.scale}

