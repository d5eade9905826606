"""Actuator servo, coil, sensors and the Plant protocol of the physics plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from phys_helpers import AMP, FS, config, first_harmonic, sine, steady

from sim.physics.config import EFFECTS, PlantConfig
from sim.physics.plant import PhysicsPlant
from sim.plant import Plant, SimplePlant

STIFF = {"stall_force_N": 1e9, "max_velocity_mm_s": 1e6}


def test_servo_follows_the_closed_loop_response() -> None:
    """Proportional loop, no feed-forward: x/r = Kp / (tau s^2 + s + Kp)."""
    bw, valve = 4.0, 60.0
    act = {**STIFF, "bandwidth_Hz": bw, "velocity_feedforward": 0.0, "valve_bandwidth_Hz": valve}
    freq = 2.0
    run = sine(config(ideal=False, actuator=act), current=0.0, freq=freq, cycles=8)
    late = steady(run, freq, 5.0)
    t, tr = run.t[late], run.trace
    h = first_harmonic(t, tr.x_a[late], freq) / first_harmonic(t, tr.ref[late], freq)
    s = 2j * math.pi * freq
    kp, tau = 2 * math.pi * bw, 1 / (2 * math.pi * valve)
    expect = kp / (tau * s**2 + s + kp)
    assert abs(h) == pytest.approx(abs(expect), rel=2e-3)  # 0.80
    assert np.angle(h) == pytest.approx(np.angle(expect), abs=2e-3)  # -0.66 rad


def test_servo_with_feedforward_tracks_closely() -> None:
    run = sine(config(ideal=False), current=1.0, freq=3.0, cycles=4)
    late = steady(run, 3.0, 2.0)
    tr = run.trace
    err = np.max(np.abs(tr.x_a[late] - tr.ref[late]))
    # a 25 kN actuator pushing 2.7 kN loses 1 - sqrt(1 - 2.7/25) = 5.5 % of its flow at peak
    # velocity; the 20 Hz loop makes that up with an error of 0.055 v / Kp = 0.21 mm
    assert 1.5e-4 < err < 3.5e-4


def test_servo_velocity_limit() -> None:
    act = {"max_velocity_mm_s": 300.0}
    run = sine(config(ideal=False, actuator=act), current=0.4, freq=3.0, cycles=4)
    tr = run.trace
    # full valve opening gives 300 mm/s at no load, less against the damper's force
    bound = 0.300 * np.sqrt(1 + np.abs(tr.F) / 25000.0)
    assert np.all(np.abs(tr.v_a) <= bound + 1e-12)
    assert np.max(np.abs(tr.v_a)) > 0.28
    assert np.max(np.abs(np.gradient(tr.ref, run.t))) > 0.45  # the command asks for 479 mm/s
    assert np.ptp(tr.x_a[steady(run, 3.0, 2.0)]) < 0.9 * 2 * AMP


def test_servo_force_capability_stalls_the_actuator() -> None:
    """The load-flow law v = v_cmd sqrt(1 - F/F_stall): the load never exceeds F_stall."""
    act = {"stall_force_N": 1000.0}
    run = sine(config(ideal=False, actuator=act), current=1.0, freq=2.0, cycles=4)
    F = run.trace.F
    assert np.max(np.abs(F)) < 1000.0
    assert np.max(np.abs(F)) > 990.0
    # a 1450 N yield force cannot be pushed through: the actuator creeps a few millimetres
    assert np.ptp(run.trace.x_a[steady(run, 2.0, 2.0)]) < 0.1 * 2 * AMP
    assert run.plant.node_failures == 0


def test_coil_follows_its_supply_through_l_over_r() -> None:
    p = PhysicsPlant(config(coil={"resistance_Ohm": 5.0, "inductance_H": 0.1}))
    p.set_current(1.0)
    p.run(np.arange(1, 401) / FS)
    tr = p.trace
    assert tr is not None
    k = round(0.020 * FS) - 1  # tau = L/R = 20 ms
    assert tr.I[k] == pytest.approx(1 - math.exp(-1), rel=1e-9)
    assert tr.I[-1] == pytest.approx(1.0, abs=1e-4)
    # a supply with 3 V of compliance cannot push 1 A through 5 ohm
    q = PhysicsPlant(config(coil={"compliance_voltage_V": 3.0}))
    q.set_current(1.0)
    q.run(np.arange(1, 2001) / FS)
    assert q.state().I_A == pytest.approx(0.6, rel=1e-6)


def test_amplitude_ramps_in_and_out() -> None:
    cfg = config(actuator={"mode": "ideal", "ramp_cycles": 2.0})
    p = PhysicsPlant(cfg)
    p.set_drive(AMP, 1.0, True)
    b = p.run(np.arange(1, 5001) / FS)
    # first peak at t = 0.25 s: amplitude ramped to 0.25/2 of A
    assert b.x_m[round(0.25 * FS) - 1] == pytest.approx(AMP * 0.125, rel=1e-9)
    assert np.max(np.abs(b.x_m[round(2.0 * FS):])) == pytest.approx(AMP, rel=1e-6)
    assert p.state().running
    p.set_drive(AMP, 1.0, False)
    b2 = p.run(p.t + np.arange(1, 5001) / FS)
    assert np.all(b2.x_m[round(2.0 * FS):] == 0.0)
    assert not p.state().running
    p.rest(10.0)
    assert p.t == pytest.approx(2.5 + 2.5 + 10.0)


def test_protocol_and_bad_input() -> None:
    plant: Plant = PhysicsPlant()  # the device emulators use it through the protocol
    assert plant.t == 0.0
    with pytest.raises(ValueError, match="strictly increasing"):
        plant.run(np.array([0.0, 0.1]))
    plant.run(np.array([0.1, 0.2]))
    with pytest.raises(ValueError, match="strictly increasing"):
        plant.run(np.array([0.3, 0.3]))
    with pytest.raises(ValueError, match="amplitude"):
        plant.set_drive(-1.0, 1.0, True)
    assert len(plant.run(np.empty(0)).t) == 0
    st = plant.state()
    assert (st.t, st.x_m, st.running) == (0.2, 0.0, False)
    # SimplePlant still implements the same protocol
    sp: Plant = SimplePlant()
    sp.set_drive(AMP, 2.0, True)
    assert len(sp.run(np.arange(1, 11) / FS).F_N) == 10


def test_sensor_noise_and_quantisation() -> None:
    exact = sine(config(), current=0.4, freq=2.0, cycles=3)
    noisy_cfg = config(sensors={"enabled": True})
    noisy = sine(noisy_cfg, current=0.4, freq=2.0, cycles=3, seed=11)
    lsb_F = 2 * 10000.0 / 2**16
    lsb_x = 2 * 0.050 / 2**16
    assert np.allclose(noisy.block.F_N / lsb_F, np.round(noisy.block.F_N / lsb_F), atol=1e-6)
    assert np.allclose(noisy.block.x_m / lsb_x, np.round(noisy.block.x_m / lsb_x), atol=1e-6)
    dF = noisy.block.F_N - exact.block.F_N
    dx = noisy.block.x_m - exact.block.x_m
    # white noise plus quantisation noise (lsb^2 / 12)
    assert np.std(dF) == pytest.approx(math.sqrt(2.0**2 + lsb_F**2 / 12), rel=0.05)
    assert np.std(dx) == pytest.approx(math.sqrt(5e-6**2 + lsb_x**2 / 12), rel=0.05)
    assert abs(np.mean(dF)) < 0.1
    # a saturating load cell clips at its range
    small = sine(config(sensors={"enabled": True, "load_cell": {"range_N": 500.0}}), 1.0, 2.0)
    assert np.max(small.block.F_N) == pytest.approx(500.0 - 1000.0 / 2**16)


def test_deterministic_for_a_seed_however_blocked() -> None:
    cfg = PlantConfig().with_effects(EFFECTS)
    t = np.arange(1, 4001) / FS

    def drive(seed: int, blocks: int) -> np.ndarray:
        p = PhysicsPlant(cfg, seed=seed)
        p.set_current(0.8)
        p.set_drive(AMP, 2.0, True)
        parts = [p.run(part) for part in np.array_split(t, blocks)]
        return np.column_stack([np.concatenate([getattr(b, c) for b in parts])
                                for c in ("x_m", "F_N", "I_A", "T_C")])

    a = drive(5, 1)
    assert np.array_equal(a, drive(5, 1))
    assert np.array_equal(a, drive(5, 13))
    assert not np.array_equal(a, drive(6, 1))


def test_everything_on_stays_physical() -> None:
    """All effects, servo, sensors, the hardest Table 1 test: finite, bounded, no solver trouble."""
    cfg = PlantConfig().with_effects(EFFECTS)
    run = sine(cfg, current=1.0, freq=3.0, cycles=6)
    b, tr = run.block, run.trace
    for arr in (b.x_m, b.F_N, b.I_A, b.T_C):
        assert np.all(np.isfinite(arr))
    late = steady(run, 3.0, 3.0)
    assert run.plant.node_failures == 0
    assert 2000.0 < np.max(np.abs(b.F_N[late])) < 3500.0
    assert np.ptp(tr.x_d[late]) < np.ptp(tr.x_a[late])  # compliance and freeplay
    assert tr.T[-1] > 26.0
    assert np.ptp(b.x_m[late]) == pytest.approx(2 * AMP, rel=0.01)
