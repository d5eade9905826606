"""Synthetic sinusoidal motions for the analysis tests."""

import math

import numpy as np

from rig.analysis.models import Motion


def sine_motion(freq_hz: float = 2.0, amp_m: float = 0.0254, fs: float = 2000.0,
                cycles: int = 1) -> Motion:
    t = np.arange(round(cycles * fs / freq_hz)) / fs
    w = 2 * math.pi * freq_hz
    return Motion(t, amp_m * np.sin(w * t), amp_m * w * np.cos(w * t),
                  -amp_m * w * w * np.sin(w * t))
