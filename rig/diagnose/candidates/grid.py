"""The grid candidates: force-channel lag, series compliance, freeplay, cavitation.

Each changes the kinematics or the force map; the per-test NVEP is refitted at every grid point
(:func:`rig.diagnose.candidates.fitting.grid_profile`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from rig.diagnose import model as M
from rig.diagnose.candidates.base import Candidate, Param
from rig.diagnose.candidates.fitting import (
    grid_profile,
    grid_result,
    pattern_search,
    refine_grid,
)
from rig.diagnose.cases import Case
from rig.diagnose.profile import Context, Option, Profile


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

    def checks(self, prof: Profile, cases: Sequence[Case], ev: dict[str, Any]) -> list[str]:
        """A force-channel lag does not depend on the damper's state.

        The lowest- and the highest-current third of the tests must each show it on their own
        (score below -10), in the mode chosen on every test, with time constants within a
        factor of 1.5:
        a lag that only the high-current tests want is taking up something else (the residual
        a compliance model leaves at the sharp yield transitions, say).
        """
        cur = np.array([abs(c.current_a or 0.0) for c in cases])
        lo_cut, hi_cut = np.percentile(cur, [100 / 3, 200 / 3])
        out: dict[str, Any] = {}
        # the mode is chosen once on every test, as for the held-out halves: at these
        # frequencies a delay and a low-pass of about the same time are the same phase lag,
        # and a third of the tests may prefer the other by chance
        mode_opt = prof.estimate()[0]
        for name, w in (("low_current", cur <= lo_cut), ("high_current", cur >= hi_cut)):
            if w.sum() == 0 or w.all():
                return []
            pt = prof.estimate(w.astype(float), option=mode_opt)
            p = prof.params(pt)
            mode = "delay" if p.get("d", 0.0) > 0 else "lowpass"
            out[name] = {"mode": mode, "time_constant_ms": 1e3 * p["d" if mode == "delay"
                                                                   else "tau"],
                         "tests": int(w.sum()), "score": prof.score(pt, w.astype(float))}
        ev["current_independence"] = out
        weak = [k for k, v in out.items() if not v["score"] < -10.0]
        if weak:
            return [f"current dependence: the {' and '.join(k.replace('_', '-') for k in weak)} "
                    "tests on their own show no lag (score above -10)"]
        a, b = out["low_current"], out["high_current"]
        ratio = b["time_constant_ms"] / max(a["time_constant_ms"], 1e-12)
        if a["mode"] != b["mode"] or not 1 / 1.5 <= ratio <= 1.5:
            return [f"current dependence: the low-current tests want a {a['mode']} of "
                    f"{a['time_constant_ms']:.3g} ms, the high-current tests a {b['mode']} of "
                    f"{b['time_constant_ms']:.3g} ms; a force-channel lag is the same in every "
                    "test"]
        return []

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """The active mode's time constant away from 0 and 10 ms."""
        key = "d" if p.get("d", 0.0) > 0 else "tau"
        q = self.param(key)
        val = p.get(key, 0.0)
        if val <= self.GRID[0] * 1.001:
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

    def interval(self, key: str, lo: float, hi: float) -> tuple[str, list[float]]:
        """The interval of the compliance as one of the stiffness (N/mm)."""
        vals = sorted(1e-3 / v if v > 0 else math.inf for v in (lo, hi))
        return "stiffness_N_mm", vals


class Backlash(Candidate):
    """Freeplay ``b`` in the fixture: no force while the actuator crosses the gap."""

    name = "backlash"
    params = (Param("b", "gap_mm", 1e3, 0.0, 2.0e-3),)
    primary = ("b",)
    k = 1
    summary = "flat zero-force spans after every force reversal"
    GRID = (0.01e-3, 0.025e-3, 0.05e-3, 0.1e-3, 0.18e-3, 0.3e-3, 0.5e-3, 0.8e-3, 1.5e-3)
    #: ``creep``: see :meth:`profile`; ``play``: no force in the gap; ``held``: the rod held by
    #: its seals in the gap, the load cell reading the damper's force at rest there
    MODES: ClassVar[dict[float, str]] = {0.0: "rod creeps", 1.0: "play operator",
                                         2.0: "rod held, force at rest kept"}

    def profile(self, ctx: Context) -> Profile:
        """Grid over the gap for each mode, refined.

        ``creep``: the unloaded rod moves so that its damper force is zero while the gap is
        open (an NVEP's preyield spring pushes it); ``play``: the piston stays where the
        actuator left it (a play operator), the fixture transmits no force until contact.
        """
        opts: list[Option] = []
        for mode in self.MODES:
            pts = [{"b": b, "play": mode} for b in self.GRID]
            gp = grid_profile(ctx, self.name, pts)
            opts.append(refine_grid(ctx, self.name, gp, "b", True))
        return grid_result(ctx, opts, [f"gap, {self.MODES[m]}" for m in self.MODES])

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Gap and mode."""
        return {"gap_mm": p["b"] * 1e3, "mode": self.MODES[float(p.get("play", 0.0))]}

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
    k = 4  # cap, its slope along the stroke, its knee, and the stroke
    summary = "the force flattening at a cap on one stroke only, in the high-force tests"
    LEVELS = (0.98, 0.94, 0.89, 0.83, 0.75, 0.65, 0.55, 0.45, 0.35)
    KAPPAS = (-6.0, -2.0, 0.0, 2.0, 5.0, 9.0)
    SOFT_N = (20.0,)  # the knee's width on the coarse grid; the compass search moves it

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
            pts = [{"cap": lv * top, "kappa": kappa, "side": side, "soft": soft}
                   for kappa in self.KAPPAS for lv in self.LEVELS for soft in self.SOFT_N]

            def skip(t: int, p: dict[str, float], side: float = side) -> bool:
                lowest = p["cap"] * max(1.0 + abs(p["kappa"]) * xmax[t], 0.05) ** -1.4
                return bool(peaks[side][t] < lowest - 4.0 * p.get("soft", 20.0))

            # the censoring does not move the NVEP's basin: no restarts on the coarse grid
            gp = grid_profile(ctx, self.name, pts, skip, restart=False)
            if gp.best(ctx.null, np.ones(len(ctx.cases)), ctx.neff)[1] < 0:
                gp = pattern_search(ctx, self.name, gp,
                                    {"cap": 0.04, "kappa": 1.5, "soft": 0.7},
                                    {"cap": True, "kappa": False, "soft": True}, skip)
            opts.append(gp)
            labels.append("compression" if side > 0 else "rebound")
        return grid_result(ctx, opts, labels)

    def bound_problem(self, p: Mapping[str, float]) -> str | None:
        """A cap that clips: below the largest force tried."""
        return None

    def report(self, p: Mapping[str, float], cases: Sequence[Case]) -> dict[str, Any]:
        """Cap at mid-stroke, its slope, and the stroke."""
        return {"cap_N": p["cap"], "kappa_per_m": p.get("kappa", 0.0),
                "knee_N": p.get("soft", M.CAVITATION_SOFTNESS_N),
                "stroke": "compression" if p.get("side", 1.0) > 0 else "rebound"}

