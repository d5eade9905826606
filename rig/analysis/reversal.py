"""Force localised in the travel since the last velocity reversal (``reversal_travel``).

Real MR dampers (the UTFSM loops, docs/physics.md) show, after every reversal, a preyield force
governed by the distance the rod has moved since it turned, not by its velocity: the force
climbs to a plateau within a few hundredths of a mm and reaches the postyield force only after
a few tenths of a mm. Whatever the mechanism (the particle chains re-forming in the new flow
direction, a seal rolling over before it slides), its signature is a force of the travel ``s``
since the last reversal, in the direction of the motion ``d = tanh(v / 0.05 v_peak)``
(continuous through the reversal, as the damper models' own yield step)::

    F_rev = d * P(s),   P(s) = piecewise linear through (s_j, F_j + G_j I), 0 from s_J on

``I`` the coil current in amperes, ``F_j`` [N] and ``G_j`` [N/A] the profile's force at the
travels ``s_j`` (:data:`KNOTS_M`, the last one its end). A force of this form is zero once the
rod is past the profile's end, so it cannot stand for a friction, a spring or a damping of the
whole stroke; its coefficients are forces at named travels, which a test engineer can read.

:mod:`rig.diagnose.candidates.reversal` fits the coefficients; ``sim.physics.plant`` adds the
same force to the simulated load cell (``[plant.reversal_travel]``). Both use this module.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

Array = np.ndarray

__all__ = ["KNOTS_M", "ReversalTracker", "direction", "hats", "keys", "knot_forces", "profile_at",
           "reversal_columns", "reversal_force", "travel_since_reversal"]

#: the diagnosis' knots [m]: the profile's force is fitted at each but the last (its end)
KNOTS_M = (0.0, 0.05e-3, 0.1e-3, 0.2e-3, 0.3e-3, 0.4e-3, 0.6e-3, 0.8e-3)
CURRENT_SUFFIX = " I"
SIGN_WIDTH = 0.05  # the direction's smoothing, as a fraction of the peak speed


def keys(with_current: bool, knots: Sequence[float] = KNOTS_M) -> tuple[str, ...]:
    """The coefficient names, the force at each knot but the end: ``"0.1 mm"``, ``"0.1 mm I"``."""
    out = []
    for k in knots[:-1]:
        out.append(f"{k * 1e3:g} mm")
        if with_current:
            out.append(f"{k * 1e3:g} mm{CURRENT_SUFFIX}")
    return tuple(out)


def direction(v: Array, v_peak: float) -> Array:
    """The direction of motion, smoothed over 5 % of the peak speed (``d`` of the profile)."""
    return np.tanh(v / (SIGN_WIDTH * max(v_peak, 1e-12)))


def hats(s: Array, knots: Sequence[float]) -> Array:
    """Piecewise-linear basis over the travel: column j is 1 at knot j, 0 at its neighbours.

    Column 0 is 1 from the reversal (s <= knots[0]) on; the last knot is the profile's end
    (no column: the force is zero there and beyond).
    """
    kn = np.asarray(knots, dtype=float)
    H = np.zeros((len(s), len(kn) - 1))
    for j in range(len(kn) - 1):
        up = np.clip((kn[j + 1] - s) / (kn[j + 1] - kn[j]), 0.0, 1.0)
        if j == 0:
            H[:, j] = up
        else:
            H[:, j] = np.where(s < kn[j], np.clip((s - kn[j - 1]) / (kn[j] - kn[j - 1]), 0.0,
                                                  1.0), up)
    return H


def reversal_columns(names: Sequence[str], s: Array, d: Array, current_a: float,
                     knots: Sequence[float] = KNOTS_M) -> Array:
    """The columns of the coefficients ``names`` (N per newton) at travel ``s`` [m]."""
    H = hats(s, knots) * d[:, None]
    index = {f"{k * 1e3:g} mm": j for j, k in enumerate(knots[:-1])}
    Z = np.empty((len(s), len(names)))
    for i, name in enumerate(names):
        times_i = name.endswith(CURRENT_SUFFIX)
        j = index[name[: -len(CURRENT_SUFFIX)] if times_i else name]
        Z[:, i] = H[:, j] * current_a if times_i else H[:, j]
    return Z


def knot_forces(coef: Mapping[str, float]) -> tuple[list[float], list[float]]:
    """The diagnosis' coefficients as the profile's points at :data:`KNOTS_M`.

    The forces at no current [N] and per ampere [N/A], 0 at the end, as :func:`profile_at`
    takes them.
    """
    names = keys(False)
    return ([float(coef.get(k, 0.0)) for k in names] + [0.0],
            [float(coef.get(k + CURRENT_SUFFIX, 0.0)) for k in names] + [0.0])


def reversal_force(coef: Mapping[str, float], s: Array, d: Array, current_a: float) -> Array:
    """The force [N] of the diagnosis' coefficients ``coef`` (keys of :func:`keys`)."""
    f, g = knot_forces(coef)
    return d * profile_at(KNOTS_M, f, g, s, current_a)


def profile_at(knots: Sequence[float], force_n: Sequence[float], per_a_n: Sequence[float],
               s: Array, current_a: float | Array) -> Array:
    """A profile given by its points (the simulator's form): ``P(s)`` [N], zero from the end."""
    H = hats(s, knots)
    F = np.asarray(force_n[:-1], dtype=float)
    G = np.asarray(per_a_n[:-1], dtype=float)
    return H @ F + (H @ G) * current_a


def travel_since_reversal(x: Array, hysteresis_m: float,
                          periodic: bool = True) -> tuple[Array, Array]:
    """Travel since the last reversal ``s`` [m] and the direction since it ``d`` (+-1).

    The reversals are the extremes of ``x`` between which it moves by more than
    ``hysteresis_m`` (noise of that size makes no reversal). Offline: the extreme is found
    after the fact, so ``s`` is exact from the turning point on. Before the first extreme the
    motion is taken as periodic (the reversal before it is where the next extreme of the other
    kind is) unless
    ``periodic`` is False, when those samples get ``s = inf`` (no reversal force).
    """
    n = len(x)
    s = np.full(n, np.inf)
    d = np.zeros(n)
    if n < 2:
        return s, d
    ext: list[int] = []
    direction = 0
    ie = 0
    lo_i = hi_i = 0
    for i in range(1, n):
        xi = x[i]
        if direction == 0:  # not yet moved by more than the hysteresis
            # the lowest (highest) point so far is a reversal only if the record came down
            # (up) to it: the record's first sample is not one
            if xi > x[lo_i] + hysteresis_m:
                direction, ie = 1, i
                if x[0] > x[lo_i] + hysteresis_m:
                    ext.append(lo_i)
            elif xi < x[hi_i] - hysteresis_m:
                direction, ie = -1, i
                if x[0] < x[hi_i] - hysteresis_m:
                    ext.append(hi_i)
            else:
                lo_i = i if xi < x[lo_i] else lo_i
                hi_i = i if xi > x[hi_i] else hi_i
            continue
        if direction > 0:
            if xi >= x[ie]:
                ie = i
            elif xi < x[ie] - hysteresis_m:
                ext.append(ie)
                direction, ie = -1, i
        else:
            if xi <= x[ie]:
                ie = i
            elif xi > x[ie] + hysteresis_m:
                ext.append(ie)
                direction, ie = 1, i
    if not ext:
        return s, d
    e = np.array(ext)
    pos = np.searchsorted(e, np.arange(n), side="right") - 1
    have = pos >= 0
    last = e[np.maximum(pos, 0)]
    dx = x - x[last]
    s[have] = np.abs(dx[have])
    d[have] = np.sign(dx[have])
    if periodic and len(e) >= 2:
        # before the first extreme: from the reversal before it, of the other kind, taken
        # where the record's next extreme of that kind is (the motion repeats)
        head = ~have
        dxh = x[head] - x[e[1]]
        s[head] = np.abs(dxh)
        d[head] = np.sign(dxh)
    d[d == 0.0] = 1.0
    return s, d


class ReversalTracker:
    """Causal travel since the last reversal, block by block (the simulator's state).

    A reversal is taken once the motion has gone back by ``hysteresis_m`` from the extreme;
    until then the travel is measured from the reversal before (an error of at most that
    travel). The state carries over between blocks.
    """

    def __init__(self, hysteresis_m: float = 1e-6) -> None:
        self.h = hysteresis_m
        self.x_rev = np.nan  # position of the last reversal
        self.x_ext = np.nan  # extreme since it
        self.direction = 0.0

    def step(self, x: Array) -> tuple[Array, Array]:
        """``s`` [m] and ``d`` for the samples ``x`` of the next block."""
        n = len(x)
        s = np.empty(n)
        d = np.empty(n)
        h = self.h
        xr, xe, dr = self.x_rev, self.x_ext, self.direction
        for i in range(n):
            xi = float(x[i])
            if xe != xe:  # first sample ever: at rest, no reversal yet
                xr = xe = xi
            if dr >= 0.0 and xi > xe:
                xe = xi
                dr = 1.0 if xi > xr + h or dr > 0 else dr
            elif dr <= 0.0 and xi < xe:
                xe = xi
                dr = -1.0 if xi < xr - h or dr < 0 else dr
            if dr > 0.0 and xi < xe - h:
                xr, dr, xe = xe, -1.0, xi
            elif dr < 0.0 and xi > xe + h:
                xr, dr, xe = xe, 1.0, xi
            s[i] = abs(xi - xr)
            d[i] = dr if dr != 0.0 else 1.0
        self.x_rev, self.x_ext, self.direction = xr, xe, dr
        return s, d
