"""The loose rod behind a freeplay (rig.diagnose.rod): its motion in the gap, with and without mass.

A viscous damper (``F = c v``: the NVEP with equal pre- and postyield damping, no yield force,
no spring) behind a 2 mm gap, the actuator on a 25 mm, 2 Hz sine. In the gap the rod is free:
massless it stops at once (``c v = 0``); with a moving mass m it coasts, ``m dv/dt = -c v``,
its speed falling by ``exp(-c dt / m)`` per sample; and the gap opens when the link force,
``c v_a + m a_a``, reaches zero, before the actuator's reversal.
"""

from __future__ import annotations

import math

import numpy as np

from rig.diagnose.rod import MAX_STEP_S, loose_rod

C = 60.0  # N s/m
GAP = 2e-3
DT = 1e-3


def run(mass: float) -> tuple[np.ndarray, ...]:
    t = np.arange(0.0, 0.5, DT)
    w = 2.0 * math.pi * 2.0
    xa, va, aa = 0.025 * np.sin(w * t), 0.025 * w * np.cos(w * t), -0.025 * w * w * np.sin(w * t)
    q = np.array([0.0, C, C, 0.0, math.log(0.01), math.log(0.001), math.log(0.001), 0.0])
    ext = np.array([0.0, 0.0, 0.0, 1e-3, mass])
    xd, vd, side = loose_rod(xa, va, aa, DT, q, ext, GAP, MAX_STEP_S)
    return xa, va, aa, xd, vd, side


def test_a_massless_rod_stops_in_the_gap() -> None:
    _xa, _va, _aa, _xd, vd, side = run(0.0)
    # the sample at which the gap opens keeps the actuator's motion; from the next one on
    inside = (side == 0.0) & (np.roll(side, 1) == 0.0)
    assert inside.sum() >= 5
    assert np.max(np.abs(vd[inside])) < 1e-9


def test_a_rod_with_mass_coasts_in_the_gap_and_opens_it_on_the_link_force() -> None:
    m = 3.0
    _xa, va, aa, _xd, vd, side = run(m)
    gap = np.nonzero(side == 0.0)[0]
    assert len(gap) >= 5
    # the speed decays as exp(-c t / m) from sample to sample in the gap (backward Euler on
    # 0.25 ms substeps: 1e-4 relative per sample)
    pairs = [(i, i + 1) for i in gap[:-1] if side[i + 1] == 0.0 and abs(vd[i]) > 1e-6]
    assert len(pairs) >= 4
    ratios = np.array([vd[j] / vd[i] for i, j in pairs])
    assert np.max(np.abs(ratios / math.exp(-C * DT / m) - 1.0)) < 1e-3, ratios
    assert np.min(np.abs(vd[gap])) > 1e-3  # it coasts: not stopped as a massless rod is
    # the gap opens once the link force c v_a + m a_a has left the loaded side, while the
    # actuator still moves that way
    first = gap[0]
    s = side[first - 1]
    assert s * (C * va[first] + m * aa[first]) <= 0.0
    assert s * (C * va[first - 1] + m * aa[first - 1]) > 0.0
    assert s * va[first] > 0.0
