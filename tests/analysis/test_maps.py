"""Parameter maps over current x frequency and the validation prediction (paper section XI)."""

import math

import numpy as np
import pytest

from rig.analysis.maps import ParameterMap, predict_test
from rig.analysis.pipeline import analyse_recording, prepare_test
from rig.core.errors import AnalysisError
from rig.recording import Recording


def law(current: float, freq: float) -> dict[str, float]:
    return {"Fy": 100 + 1200 * current, "Cpo": 900 + 400 * current - 50 * freq,
            "Cpr": 2e4 + 1e4 * current, "v0": 0.01}


def recording(current: float, freq: float, seed: int) -> Recording:
    from rig.analysis.models import Motion, hysteretic_biviscous
    fs, X = 1000.0, 0.0254
    t = np.arange(0, 3 / freq, 1 / fs)
    w = 2 * math.pi * freq
    m = Motion(t, X * np.sin(w * t), X * w * np.cos(w * t), -X * w * w * np.sin(w * t))
    F = hysteretic_biviscous(m, law(current, freq))
    F = F + np.random.default_rng(seed).normal(0, 3, len(t))
    return Recording(f"I{current}_f{freq}", t, m.x, F, metadata={"current_A": current,
                                                                 "frequency_Hz": freq})


def test_grid_map_interpolates_linear_laws_and_predicts_offset_tests() -> None:
    tests = [analyse_recording(recording(i, f, k), ("hysteretic_biviscous",))
             for k, (i, f) in enumerate((i, f) for i in (0.0, 0.5, 1.0) for f in (1.0, 2.0, 3.0))]
    pmap = ParameterMap.from_tests(tests, "hysteretic_biviscous")
    p = pmap.predict(0.25, 1.5)
    want = law(0.25, 1.5)
    for k in ("Fy", "Cpo", "Cpr"):
        assert p[k] == pytest.approx(want[k], rel=0.03), k  # the laws are linear in I and f
    pred = predict_test(pmap, prepare_test(recording(0.25, 1.5, 99)))
    assert pred.force_error < 0.02 and pred.damping_error < 0.03
    with pytest.raises(AnalysisError, match="outside the identified range"):
        pmap.predict(1.5, 2.0)
