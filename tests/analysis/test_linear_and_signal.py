"""Analytic checks of the linear characterisation and the Fourier kinematics."""

import math

import numpy as np
import pytest
from analysis_synth import sine_motion

from rig.analysis.linear import characterise
from rig.analysis.signal import fourier_kinematics, steady_window
from rig.core.errors import AnalysisError


def test_pure_dashpot_gives_ceq_c_and_zero_storage() -> None:
    m = sine_motion(1.5, 0.0254, 2000.0)
    c = 3210.0
    lin = characterise(m.t, m.x, m.v, c * m.v, 1.5)
    assert lin.Ceq_Ns_m == pytest.approx(c, rel=1e-6)
    assert abs(lin.Kstorage_N_m) < 1e-6 * c * 2 * math.pi * 1.5
    assert lin.Kloss_N_m / (2 * math.pi * 1.5) == pytest.approx(c, rel=1e-9)  # eq 8
    assert lin.energy_J == pytest.approx(math.pi * c * 2 * math.pi * 1.5 * 0.0254**2, rel=1e-6)


def test_pure_spring_gives_k_storage_no_loss() -> None:
    m = sine_motion(2.5, 0.0254, 2000.0)
    k = 4.5e4
    lin = characterise(m.t, m.x, m.v, k * m.x, 2.5)
    assert lin.Kstorage_N_m == pytest.approx(k, rel=1e-9)
    assert abs(lin.Kloss_N_m) < 1e-9 * k
    assert abs(lin.Ceq_Ns_m) < 1e-6 * k / (2 * math.pi * 2.5)


def test_fourier_derivative_of_a_sine_is_exact() -> None:
    f, X = 2.25, 0.0254
    t = np.arange(0, 4 / f, 1 / 2000.0)
    w = 2 * math.pi * f
    kin = fourier_kinematics(t, 0.003 + X * np.sin(w * t + 0.4), f)
    np.testing.assert_allclose(kin.v, X * w * np.cos(w * t + 0.4), atol=1e-10 * X * w)
    np.testing.assert_allclose(kin.a, -X * w * w * np.sin(w * t + 0.4), atol=1e-9 * X * w * w)


def test_steady_window_skips_rest_and_ramps() -> None:
    fs, f, X = 1000.0, 1.7, 0.01
    t = np.arange(0, 12.0, 1 / fs)
    env = np.clip((t - 2.0) / (2 / f), 0, 1) * np.clip((10.0 - t) / (2 / f), 0, 1)
    x = -0.03 + X * env * np.sin(2 * math.pi * f * (t - 2.0))
    win = steady_window(t, x)
    assert win.frequency_hz == pytest.approx(f, rel=2e-4)
    assert win.amplitude_m == pytest.approx(X, rel=2e-3)
    t0, t1 = t[win.start], t[win.stop - 1]
    assert t0 >= 2.0 + 2 / f - 0.02 and t1 <= 10.0 - 2 / f + 0.02
    assert len(win.cycles) >= 8


def test_non_periodic_and_too_short_records_are_refused() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(0, 5, 1e-3)
    with pytest.raises(AnalysisError, match="not a sinusoidal test"):
        steady_window(t, np.cumsum(rng.normal(size=len(t))))
    with pytest.raises(AnalysisError, match="less than one whole cycle"):
        steady_window(t[:400], np.sin(2 * math.pi * 1.0 * t[:400]))


@pytest.mark.parametrize("phase", [0.0, 0.9, math.pi])
@pytest.mark.parametrize("cycles", [3, 5])
def test_every_whole_cycle_of_a_record_is_found_even_at_its_ends(phase: float,
                                                                  cycles: int) -> None:
    # a record cut at phase zero (rig export, rig sim record) starts and ends on a crossing
    f, rate = 2.0, 2000.0
    n = round(cycles * rate / f)
    t = np.arange(n + 1) / rate
    rng = np.random.default_rng(11)
    x = 0.0127 * np.sin(2 * math.pi * f * t + phase) + 2e-3 + rng.normal(0.0, 5e-6, len(t))
    win = steady_window(t, x)
    whole = cycles if phase == 0.0 else cycles - 1
    assert len(win.cycles) == whole
    for a, b in win.cycles:
        assert abs((t[b] - t[a]) - 1 / f) <= 2 / rate
    if phase == 0.0:
        assert win.cycles[0][0] == 0 and win.cycles[-1][1] == n
    assert abs(win.frequency_hz - f) < 1e-3 * f
