"""Displacement programs: rendering, the envelope over the whole program, waveform blocks."""

import numpy as np
import pytest

from rig.analysis.timedomain import constant_velocity_forces
from rig.core.config import Limits
from rig.core.errors import LimitError
from rig.recording import write_recording
from sequences.programs import (
    Chirp,
    FileHistory,
    Random,
    Triangle,
    check_program,
    render,
    waveform_blocks,
)

LIMITS = Limits(max_force_N=5000.0, max_stroke_mm=30.0, max_velocity_m_s=0.6,
                max_current_A=2.0, max_temperature_C=80.0)


def test_triangle_holds_each_velocity_and_recovers_the_force_velocity_curve() -> None:
    vels = [0.01, 0.05, 0.1, 0.25, 0.5]
    t, x = render(Triangle(velocities_m_s=vels, stroke_mm=20.0), 2000.0)
    v = np.gradient(x, t)
    assert np.max(np.abs(x)) <= 0.020 + 0.5 / 2000.0 and x[0] == 0.0 and abs(x[-1]) < 1e-9
    # a Bingham damper: the F-v curve is Fy + Cpo v; read it off the constant-velocity strokes
    F = 300.0 * np.sign(v) + 2500.0 * v + 40.0
    curve = constant_velocity_forces(v, F, vels)
    for c, vel in zip(curve, vels, strict=True):
        assert c["force_N"] == pytest.approx(300.0 + 2500.0 * vel, rel=1e-3)
        assert c["offset_N"] == pytest.approx(40.0, abs=0.5)
    peaks = check_program(t, x, LIMITS, max_accel_m_s2=25.0)
    assert peaks["velocity_m_s"] == pytest.approx(0.5, rel=1e-3)


def test_triangle_that_cannot_reverse_in_its_stroke_is_refused() -> None:
    with pytest.raises(LimitError, match="cannot reverse within the stroke"):
        render(Triangle(velocities_m_s=[1.0], stroke_mm=10.0, turn_accel_m_s2=20.0), 1000.0)


def test_chirp_random_and_file_programs() -> None:
    t, x = render(Chirp(amplitude_mm=2.0, f0_hz=0.5, f1_hz=15.0, duration_s=30.0), 1000.0)
    assert np.max(np.abs(x)) <= 0.002 + 1e-12 and len(t) == 30000
    _t1, x1 = render(Random(rms_mm=3.0, band_hz=10.0, duration_s=20.0, seed=7), 500.0)
    _t2, x2 = render(Random(rms_mm=3.0, band_hz=10.0, duration_s=20.0, seed=7), 500.0)
    assert np.array_equal(x1, x2) and np.std(x1) == pytest.approx(0.003, rel=1e-9)
    spec = np.abs(np.fft.rfft(x1))
    f = np.fft.rfftfreq(len(x1), 1 / 500.0)
    assert spec[f > 12.0].max() < 0.05 * spec.max()
    _, x3 = render(Random(rms_mm=3.0, band_hz=10.0, duration_s=20.0, seed=8), 500.0)
    assert not np.allclose(x1, x3)


def test_file_history_is_read_resampled_and_centred(tmp_path) -> None:
    ts = np.arange(0, 10, 0.01)
    path = write_recording(tmp_path / "quake.csv", ts,
                           {"x_mm": 5.0 + 4.0 * np.sin(ts), "F_N": np.zeros_like(ts)})
    t, x = render(FileHistory(path=str(path)), 200.0)
    assert t[1] == pytest.approx(0.005) and x[0] == 0.0 and abs(x[-1]) < 1e-9
    assert np.max(x) - np.min(x) == pytest.approx(0.008, rel=1e-3)
    tw, xw = render(FileHistory(path=str(path), start_s=2.0, end_s=6.0), 200.0)
    assert tw[-1] == pytest.approx(3.995) and xw[0] == 0.0
    with pytest.raises(LimitError, match="is shorter than 1 s"):
        render(FileHistory(path=str(path), start_s=2.0, end_s=2.5), 200.0)
    with pytest.raises(LimitError, match="no such file"):
        render(FileHistory(path=str(tmp_path / "nope.csv")), 200.0)


@pytest.mark.parametrize("kwargs,match", [
    ({"x_scale": 2.0}, "exceeds limits.max_stroke_mm = 30"),
    ({"x_scale": 1.0, "limits": Limits(max_force_N=5000.0, max_stroke_mm=30.0,
                                       max_velocity_m_s=0.1, max_current_A=2.0,
                                       max_temperature_C=80.0)},
     "exceeds limits.max_velocity_m_s = 0.1"),
    ({"x_scale": 1.0, "max_accel_m_s2": 5.0}, "exceeds the actuator's 5 m/s\\^2"),
    ({"x_scale": 1.0, "damper_c_Ns_m": 2e4}, "beyond limits.max_force_N = 5000"),
])
def test_envelope_covers_the_whole_program(kwargs, match) -> None:
    t, x = render(Random(rms_mm=6.0, band_hz=5.0, duration_s=20.0, seed=3), 500.0)
    x = x * kwargs.pop("x_scale")
    limits = kwargs.pop("limits", LIMITS)
    with pytest.raises(LimitError, match=match) as e:
        check_program(t, x, limits, **kwargs)
    assert "\n" not in str(e.value) and "first at t = " in str(e.value)


def test_waveform_blocks_pin_registers_and_refuse_a_table_beyond_the_buffer() -> None:
    x = np.array([0.0, 1e-5, -1e-5, 0.0327, -0.0327])
    blocks = waveform_blocks(x, 1e-6, capacity=8, block=2)
    assert blocks == [(0, [0, 10]), (2, [0xFFF6, 32700]), (4, [(-32700) & 0xFFFF])]
    _t, xs = render(Chirp(amplitude_mm=2.0, f0_hz=1.0, f1_hz=5.0, duration_s=4.0), 500.0)
    full = waveform_blocks(xs, 1e-6, capacity=4096)
    assert all(len(b) <= 123 for _, b in full) and sum(len(b) for _, b in full) == len(xs)
    with pytest.raises(LimitError, match="waveform table of 2000 points exceeds the drive's "
                                         "buffer of 1024 points"):
        waveform_blocks(xs, 1e-6, capacity=1024)
    with pytest.raises(LimitError, match="does not fit the register"):
        waveform_blocks(np.array([0.04]), 1e-6, capacity=10)


@pytest.mark.parametrize("current_a", [0.0, 0.5])
def test_a_10_s_random_record_of_the_plant_gives_its_nvep_parameters_within_5_percent(
    current_a: float,
) -> None:
    """The physics plant follows a random program through its servo; the time-domain NVEP fit
    of the record (x and F only, velocity differentiated) recovers all seven parameters.

    Through the drivers (tests/engine/test_engine_programs.py, a 4 s record, the DAQ's noise
    and quantisation) the pre-yield damping Cve at 0.5 A is the weak one; 10 s hold enough
    samples below the yield velocity to pin it.
    """
    from rig.analysis.timedomain import fit_records, prepare_record
    from rig.recording import Recording
    from sequences.programs import Random
    from sim.physics.plant import PhysicsPlant

    plant = PhysicsPlant(seed=3)
    plant.set_current(current_a)
    plant.rest(1.0)
    prog = Random.model_validate({"rms_mm": 3.0, "band_hz": 4.0, "duration_s": 10.0,
                                  "seed": 11})
    _, x = render(prog, 1000.0)
    plant.set_program(x, 1000.0)
    b = plant.run(plant.t + np.arange(1, 21_001) / 2000.0)
    rec = Recording(source=f"random_{current_a}", t=b.t - b.t[0], x=b.x_m, F=b.F_N, I=b.I_A,
                    metadata={"current_A": current_a})
    fit = fit_records([prepare_record(rec)], "nvep").fit
    truth = plant.damper_params(current_a, plant.config.damper.frequency_ref_Hz)
    assert fit.converged and fit.force_error < 0.02
    for key in ("Kve", "Cve", "Cvi", "Fc", "vy", "eps_y", "eps_c"):
        assert fit.params[key] == pytest.approx(truth[key], rel=0.05), key
