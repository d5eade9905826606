"""The on-line path: a stream cut into cycles, each fitted on its own."""

import math

import numpy as np

from rig.analysis.models import Motion, nvep
from rig.analysis.online import CycleSplitter, fit_cycle


def stream(freq: float = 2.0, fs: float = 2000.0, seconds: float = 3.0, mid: float = 0.002,
           ramp_cycles: float = 1.0):
    t = np.arange(0, seconds, 1 / fs)
    X = 0.0254
    ramp = np.clip(t / (ramp_cycles / freq), 0, 1)
    w = 2 * math.pi * freq * 1.01  # the drive runs 1 % fast
    x = mid + X * ramp * np.sin(w * t)
    v = np.gradient(x, t)
    p = {"Kve": 2e4, "Cve": 3e3, "Cvi": 2000.0, "Fc": 700.0, "vy": 0.03, "eps_y": 0.005,
         "eps_c": 0.004}
    F = nvep(Motion(t, x - mid, v, np.gradient(v, t)), p)
    F = F + np.random.default_rng(3).normal(0, 5, len(t))
    return t, x, F


def test_splitter_cuts_whole_cycles_across_block_boundaries() -> None:
    t, x, F = stream()
    sp = CycleSplitter(2.0, 2000.0, midline_m=0.002)
    cycles = []
    for a in range(0, len(t), 137):  # awkward block size
        cycles += sp.push(t[a:a + 137], x[a:a + 137], F[a:a + 137])
    period = 1 / (2.0 * 1.01)
    # upward crossings at 0.495, 0.99, ... 2.97 s: five whole cycles (the ramp-in is before)
    assert len(cycles) == 5
    for c in cycles:
        assert abs(c["t"][-1] - c["t"][0] + 1 / 2000.0 - period) < 2 / 2000.0
        assert abs(0.5 * (c["x"].max() - c["x"].min()) - 0.0254) < 2e-4
    starts = [c["t"][0] for c in cycles]
    assert np.allclose(np.diff(starts), period, atol=1e-3)


def test_fit_cycle_measures_frequency_and_fits() -> None:
    t, x, F = stream()
    sp = CycleSplitter(2.0, 2000.0, midline_m=0.002)
    c = sp.push(t, x, F)[1]
    cf = fit_cycle(c["t"], c["x"], c["F"], 2.0)
    assert abs(cf.frequency_hz - 2.02) < 2e-3
    assert cf.fits["nvep"].force_error < 0.02
    assert abs(cf.fits["nvep"].params["Fc"] - 700.0) < 35.0
    rec = cf.record("T1", 1)
    assert rec.models["nvep"]["converged"] is True and rec.latency_s > 0


def test_splitter_drops_cycles_below_the_amplitude_floor() -> None:
    t, x, F = stream(ramp_cycles=2.5)
    sp = CycleSplitter(2.0, 2000.0, midline_m=0.002, min_amplitude_m=0.95 * 0.0254)
    cycles = sp.push(t, x, F)
    assert len(cycles) == 3  # the two ramp cycles are left out
    assert all(0.5 * (c["x"].max() - c["x"].min()) > 0.95 * 0.0254 for c in cycles)
