"""Time-domain identification on synthetic non-periodic records with known parameters."""

import math

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from rig.analysis import spencer
from rig.analysis import timedomain as td
from rig.analysis.models import Motion, nvep
from rig.core.errors import RecordingError
from rig.recording import Recording

FS = 2000.0


def random_motion(seed: int, duration: float = 8.0, x_rms: float = 0.004,
                  band_hz: float = 8.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Band-limited random displacement (seeded) with exact derivatives by differencing."""
    rng = np.random.default_rng(seed)
    n = int(duration * FS)
    t = np.arange(n) / FS
    sos = butter(4, band_hz, fs=FS, output="sos")
    x = sosfiltfilt(sos, rng.normal(size=n))
    x *= x_rms / np.std(x)
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    return t, x, v, a


def square_input(seed: int, t: np.ndarray, high: float) -> np.ndarray:
    """Random on/off input held for multiples of 50 ms."""
    rng = np.random.default_rng(seed)
    hold = int(0.05 * FS)
    levels = rng.integers(0, 2, size=len(t) // hold + 1) * high
    return np.repeat(levels, hold)[: len(t)].astype(float)


def make_record(t, x, v, F, extra=None, meta=None, source="synthetic.csv") -> Recording:
    return Recording(source=source, t=t, x=x, F=F, v=v, metadata=meta or {},
                     extra=extra or {})


SP_TRUE = {"alpha_a": 1.4e4, "alpha_b": 6.0e4, "c0a": 2.1e3, "c0b": 400.0, "c1a": 2.8e4,
           "c1b": 3.0e3, "k0": 4.7e3, "k1": 500.0, "x0": 0.0, "gamma": 3.6e6, "beta": 3.6e6,
           "A": 301.0, "n": 2.0, "eta": 150.0}


def test_sensitivities_match_finite_differences() -> None:
    t, x, v, _ = random_motion(1, duration=1.0, x_rms=0.003)
    u = square_input(2, t, 2.0)
    F, dF = spencer.spencer_force_sens(t, x, v, u, SP_TRUE)
    assert np.allclose(F, spencer.spencer_force(t, x, v, u, SP_TRUE), rtol=0, atol=1e-9)
    for j, k in enumerate(spencer.SENS_PARAMS):
        h = 1e-6 * abs(SP_TRUE[k])
        hi, lo = dict(SP_TRUE), dict(SP_TRUE)
        hi[k] += h
        lo[k] -= h
        fd = (spencer.spencer_force(t, x, v, u, hi)
              - spencer.spencer_force(t, x, v, u, lo)) / (2 * h)
        scale = max(float(np.max(np.abs(fd))), 1e-12)
        assert float(np.max(np.abs(fd - dF[:, j]))) / scale < 1e-5, k


def test_published_spencer_parameters_convert_to_si() -> None:
    p = spencer.spencer_1997_si()
    assert p["c0a"] == pytest.approx(2100.0) and p["alpha_b"] == pytest.approx(69500.0)
    assert p["gamma"] == pytest.approx(3.63e6) and p["x0"] == pytest.approx(0.143)
    assert p["eta"] == 190.0 and p["A"] == 301.0


def test_spencer_fit_on_one_record_predicts_another() -> None:
    """Identified on one seeded record, Spencer's model predicts a different one."""
    recs = []
    for seed in (11, 12):
        t, x, v, _ = random_motion(seed)
        u = square_input(seed + 100, t, 2.25)
        F = spencer.spencer_force(t, x, v, u, SP_TRUE)
        F = F + 40.0 + np.random.default_rng(seed + 200).normal(0, 15.0, len(t))
        recs.append(td.prepare_record(make_record(t, x, v, F, {"V_cmd_V": u})))
    assert recs[0].input_kind == "voltage" and recs[0].varying_input
    rf = td.fit_records([recs[0]], "spencer")
    assert rf.fit.converged and rf.fit.force_error < 0.02 and rf.correlation > 0.999
    assert rf.fit.offset_N == pytest.approx(40.0, abs=15.0)
    assert rf.fit.stderr is not None and set(rf.fit.stderr) >= {"alpha_a", "eta", "F0"}
    pred = td.predict_record(recs[1], "spencer", rf.fit.params, "record 0")
    truth = td.predict_record(recs[1], "spencer", SP_TRUE, "truth")
    # the noise floor: the true parameters score ~15 N RMS; the identified ones nearly as well
    assert pred.force_error < 1.2 * truth.force_error + 0.003
    assert pred.correlation > 0.999
    assert rf.fit.params["eta"] == pytest.approx(150.0, rel=0.10)


def test_bouc_wen_recovered_from_a_random_record() -> None:
    p = {"alpha": 2.0e4, "beta": 2.0e6, "gamma": 1.0e6, "A": 301.0, "n": 2.0, "c0": 3.0e3,
         "c1": 4.0e4, "k0": 2.0e3, "k1": 300.0, "x0": 0.0}
    t, x, v, _ = random_motion(21)
    F = spencer.spencer_force(t, x, v, None, spencer.bouc_wen_params(p))
    F = F + np.random.default_rng(22).normal(0, 5.0, len(t))
    rec = td.prepare_record(make_record(t, x, v, F, meta={"current_A": 0.5}))
    assert rec.input_kind == "nominal current" and rec.current_a == 0.5
    rf = td.fit_records([rec], "bouc_wen")
    assert rf.fit.converged and rf.correlation > 0.999
    for k in ("alpha", "c0", "c1"):
        assert rf.fit.params[k] == pytest.approx(p[k], rel=0.05), k
    assert rf.fit.params["beta"] + rf.fit.params["gamma"] == pytest.approx(3.0e6, rel=0.05)


def test_nvep_recovered_from_a_random_record_within_5_percent() -> None:
    p = {"Kve": 2.0e4, "Cve": 3.0e3, "Cvi": 1.5e3, "Fc": 600.0, "vy": 0.03, "eps_y": 0.005,
         "eps_c": 0.004}
    t, x, v, a = random_motion(31, x_rms=0.006)
    F = nvep(Motion(t, x, v, a), p) + np.random.default_rng(32).normal(0, 3.0, len(t))
    rec = td.prepare_record(make_record(t, x, v, F))
    rf = td.fit_records([rec], "nvep")
    assert rf.fit.converged
    for k, val in p.items():
        assert rf.fit.params[k] == pytest.approx(val, rel=0.05), k
    assert math.isnan(rf.fit.damping_error)  # no cycle, no Ceq


def test_rest_saturation_and_clipped_tail_are_left_out_and_reported() -> None:
    t, x, v, _a = random_motion(41, duration=6.0, x_rms=0.004)
    n = len(t)
    ramp = np.clip(np.minimum(t - 1.0, 5.0 - t) / 0.2, 0.0, 1.0)  # rest 0-1 s, motion 1-5 s
    x = x * ramp
    v = np.gradient(x, t)
    F = 8e3 * v + np.random.default_rng(42).normal(0, 2.0, n)
    full = 0.9 * float(np.max(F[t < 3.0]))
    F = np.minimum(F, full)  # an ADC clipping the peaks
    n_sat = int(np.sum(F >= full))
    rec = td.prepare_record(make_record(t, x, v, F))
    ex = rec.exclusions
    assert ex.saturated == n_sat and ex.saturation_N == pytest.approx(full)
    assert 0.75 < ex.rest_head_s < 1.0 and 0.75 < ex.rest_tail_s < 1.0
    assert ex.clipped_tail_from_s is None
    assert not rec.mask[np.searchsorted(rec.t, t[np.argmax(F >= full)])]
    # the actuator runs onto a stop at 4.2 s: x held beyond its stroke while F clips
    x2, F2 = x.copy(), F.copy()
    k = int(np.searchsorted(t, 4.2))
    x2[k:] = 2.0 * float(np.max(x))
    F2[k + 20: k + 40] = full
    F2[k + 60: k + 80] = full
    rec2 = td.prepare_record(make_record(t, x2, np.gradient(x2, t), F2))
    assert rec2.exclusions.clipped_tail_from_s is not None
    assert 4.0 < rec2.exclusions.clipped_tail_from_s <= 4.2
    assert rec2.t[-1] < 4.2


def test_record_without_motion_is_refused() -> None:
    t = np.arange(2000) / FS
    rec = make_record(t, np.full_like(t, 0.01), np.zeros_like(t), np.ones_like(t))
    with pytest.raises(RecordingError, match="no motion"):
        td.prepare_record(rec)


def test_velocity_from_x_when_the_record_has_none() -> None:
    t, x, v, _ = random_motion(51)
    rec = Recording(source="nov.csv", t=t, x=x, F=1e3 * v)
    tr = td.prepare_record(rec)
    assert "Savitzky-Golay" in tr.velocity_source
    inner = slice(200, -200)
    assert np.max(np.abs(tr.v[inner] - v[tr.start:][: len(tr.v)][inner])) < 0.02 * np.max(np.abs(v))
