"""The travel since the last reversal and the piecewise-linear profile over it.

Offline (the diagnosis) and causal (the simulator) travel agree on a sine wherever the motion
has gone past the causal tracker's hysteresis; before a window's first extreme the offline
travel is measured from the reversal before it (a window that starts mid-stroke: the bug found
this session measured it from the window's first sample). The profile interpolates its knots.
"""

from __future__ import annotations

import numpy as np
import pytest

from rig.analysis.reversal import (
    KNOTS_M,
    ReversalTracker,
    keys,
    reversal_force,
    travel_since_reversal,
)


@pytest.mark.parametrize("phase", [0.3, 2.0, -1.2, np.pi / 2])
def test_offline_travel_is_measured_from_the_last_extreme(phase: float) -> None:
    t = np.arange(0.0, 2.13, 1e-3)
    X = 2e-3
    x = X * np.sin(2 * np.pi * 2.0 * t + phase)
    s, d = travel_since_reversal(x, 1e-6)
    # the last extreme before each sample: the sine's own turning points
    th = 2 * np.pi * 2.0 * t + phase
    rising = np.cos(th) > 0
    exact = np.where(rising, x + X, X - x)
    away = np.abs(np.cos(th)) > 0.02  # the turning samples themselves: s = 0 from either side
    assert np.max(np.abs(s - exact)[away]) < 1e-7
    assert np.min(s) < 1e-6
    assert np.all(d[rising & away] == 1.0)
    assert np.all(d[~rising & away] == -1.0)


def test_causal_tracker_agrees_past_its_hysteresis_across_blocks() -> None:
    t = np.arange(0.0, 2.0, 1e-3)
    x = 5e-3 * np.sin(2 * np.pi * 1.5 * t)
    tr = ReversalTracker(hysteresis_m=1e-6)
    s_c = np.concatenate([tr.step(x[:333])[0], tr.step(x[333:1200])[0], tr.step(x[1200:])[0]])
    s_o, _d = travel_since_reversal(x, 1e-6)
    past = (np.arange(len(x)) > 200) & (s_o > 2e-6)  # after the first reversal
    assert np.max(np.abs(s_c - s_o)[past]) < 1e-9


def test_noise_below_the_hysteresis_makes_no_reversal() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 1.0, 1e-3)
    x = 3e-3 * np.sin(2 * np.pi * 2.0 * t) + 2e-6 * rng.standard_normal(len(t))
    s, _d = travel_since_reversal(x, 1.5e-5)
    # two reversals a cycle: the travel resets to ~0 four times in two cycles
    resets = np.sum((s[1:] < 2e-5) & (s[:-1] > 1e-3))
    assert resets == 4


def test_profile_interpolates_its_knots_and_ends_at_the_last() -> None:
    coef = {k: float(10 * (j + 1)) for j, k in enumerate(keys(True))}
    s = np.array([*KNOTS_M[:-1], KNOTS_M[-1], 2e-3])
    one = np.ones_like(s)
    f0 = reversal_force(coef, s, one, 0.0)
    f1 = reversal_force(coef, s, one, 1.0)
    expect0 = [coef[f"{k * 1e3:g} mm"] for k in KNOTS_M[:-1]] + [0.0, 0.0]
    per_a = [coef[f"{k * 1e3:g} mm I"] for k in KNOTS_M[:-1]] + [0.0, 0.0]
    assert f0 == pytest.approx(expect0)
    assert f1 - f0 == pytest.approx(per_a)
    # halfway between two knots: the mean of their forces; against the motion: the opposite
    mid = np.array([0.5 * (KNOTS_M[2] + KNOTS_M[3])])
    assert reversal_force(coef, mid, -np.ones(1), 0.0)[0] == pytest.approx(
        -0.5 * (coef["0.1 mm"] + coef["0.2 mm"]))
