"""Each optional effect against its own physics, on an exact (noise-free) plant.

Most tests run the same motion with the effect off and on and check the difference against
the effect's law, computed here from the config numbers (not through the plant).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from phys_helpers import AMP, FS, config, first_harmonic, sine, steady

from rig.analysis.models import Motion, nvep
from sim.physics.plant import PhysicsPlant

ROD_AREA = math.pi * 0.010**2 / 4          # default rod, 10 mm
PISTON_AREA = math.pi * 0.038**2 / 4       # default bore, 38 mm
P_ATM = 1.01325e5


def gas_law(x: np.ndarray | float, gauge_bar: float = 20.0, vol_cm3: float = 20.0,
            n: float = 1.4) -> np.ndarray:
    """Polytropic nitrogen spring: p V^n = const, force (p - p_atm) A_rod."""
    v0 = vol_cm3 * 1e-6
    p = (gauge_bar * 1e5 + P_ATM) * (v0 / (v0 - ROD_AREA * np.asarray(x))) ** n
    return (p - P_ATM) * ROD_AREA


# ----------------------------------------------------------------------------- accumulator


def test_accumulator_gas_force_is_polytropic() -> None:
    off = sine(config(), current=0.4, freq=2.0)
    on = sine(config(("accumulator",)), current=0.4, freq=2.0)
    x = on.trace.x_d
    dF = on.trace.F - off.trace.F
    assert np.max(np.abs(dF - gas_law(x))) < 1e-9 * 200
    # at full compression (x = +25.4 mm): 20 bar on 20 cm3, 1.99 cm3 displaced, n = 1.4
    k = int(np.argmax(x))
    assert x[k] == pytest.approx(AMP, abs=1e-6)
    assert dF[k] == pytest.approx(183.23, abs=0.02)
    assert dF[k] == pytest.approx(float(gas_law(AMP)), rel=1e-9)
    # preload at mid-stroke is the charge on the rod area; full extension is softer
    assert float(gas_law(0.0)) == pytest.approx(20e5 * ROD_AREA, rel=1e-12)  # 157.08 N
    assert dF[int(np.argmin(x))] == pytest.approx(float(gas_law(-AMP)), rel=1e-9)
    # isothermal charge (n = 1) is exactly Boyle's law
    iso = sine(config(("accumulator",), accumulator={"polytropic_index": 1.0}), 0.4, 2.0)
    dF1 = iso.trace.F - off.trace.F
    assert dF1[k] == pytest.approx(float(gas_law(AMP, n=1.0)), rel=1e-9)


def test_accumulator_tared_removes_the_preload_only() -> None:
    off = sine(config(), current=0.0, freq=1.0)
    on = sine(config(("accumulator",), accumulator={"tared": True}), current=0.0, freq=1.0)
    x = on.trace.x_d
    dF = on.trace.F - off.trace.F
    assert np.max(np.abs(dF - (gas_law(x) - gas_law(0.0)))) < 1e-9 * 200
    k = int(np.argmax(x))
    assert dF[k] == pytest.approx(183.23 - 157.08, abs=0.02)


# ----------------------------------------------------------------------------- inertia


def test_inertia_adds_mass_times_acceleration() -> None:
    freq = 3.0
    off = sine(config(), current=0.6, freq=freq)
    on = sine(config(("inertia",), inertia={"mass_kg": 4.0}), current=0.6, freq=freq)
    late = steady(on, freq, 1.0)
    dF = on.trace.F - off.trace.F
    w = 2 * math.pi * freq
    # after the ramp the motion is x = A sin(wt), so a = -w^2 x
    expect = 4.0 * (-(w**2)) * on.trace.x_a
    assert np.max(np.abs(dF[late] - expect[late])) < 1e-9 * 4.0 * w**2 * AMP
    assert np.max(dF[late]) == pytest.approx(4.0 * w**2 * AMP, rel=1e-4)  # 36.1 N
    assert np.allclose(dF, on.trace.F_inertia, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- friction


@pytest.mark.parametrize("current", [0.0, 1.0])
def test_friction_is_a_current_independent_coulomb_step(current: float) -> None:
    off = sine(config(), current=current, freq=2.0)
    on = sine(config(("friction",), friction={"force_N": 45.0}), current=current, freq=2.0)
    v = on.trace.v_d
    dF = on.trace.F - off.trace.F
    moving = np.abs(v) > 0.01  # 10 smoothing widths
    assert np.max(np.abs(dF[moving] - 45.0 * np.sign(v[moving]))) < 1e-6
    # the step from -Fs to +Fs happens within a few mm/s of the velocity reversal
    assert np.all(np.abs(dF[np.abs(v) < 2e-5]) < 1.0)


# ----------------------------------------------------------------------------- thermal drift


def _postyield_slope(F: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Least squares F = C v + Fy sgn(v) over |v| > 0.25 m/s (NVEP post-yield branch)."""
    m = np.abs(v) > 0.25
    A = np.column_stack([v[m], np.sign(v[m])])
    (c, fy), *_ = np.linalg.lstsq(A, F[m], rcond=None)
    return float(c), float(fy)


def test_thermal_drift_heats_by_dissipated_energy_and_thins_the_fluid() -> None:
    freq = 3.0
    cfg = config(("thermal_drift",), thermal_drift={"cooling_W_K": 0.0})
    run = sine(cfg, current=1.0, freq=freq, cycles=21)
    tr, b = run.trace, run.block
    # energy dissipated, from the recorded channels: integral of F dx
    v = np.gradient(b.x_m, b.t)
    energy = float(np.sum(0.5 * (b.F_N[1:] * v[1:] + b.F_N[:-1] * v[:-1]) * np.diff(b.t)))
    rise = tr.T[-1] - 25.0
    assert rise > 5.0
    assert rise == pytest.approx(energy / 600.0, rel=0.01)
    assert rise * 600.0 == pytest.approx(tr.energy[-1], rel=1e-9)
    # post-yield damping measured from the data, first steady cycle against the last
    per = round(FS / freq)
    i1 = slice(per * 2, per * 3)
    i2 = slice(per * 20, per * 21)
    c1, fy1 = _postyield_slope(b.F_N[i1], v[i1])
    c2, fy2 = _postyield_slope(b.F_N[i2], v[i2])
    dT = float(np.mean(tr.T[i2]) - np.mean(tr.T[i1]))
    assert c2 < c1
    assert c2 / c1 == pytest.approx(math.exp(-0.02 * dT), rel=0.01)
    assert fy2 / fy1 == pytest.approx(1 - 0.002 * dT / (1 - 0.002 * (np.mean(tr.T[i1]) - 25)),
                                      rel=0.005)
    # and the loop's own parameters follow the laws
    p = PhysicsPlant(cfg).damper_params(1.0, freq, temperature_c=float(tr.T[-1]))
    assert tr.params["Cvi"][-1] == pytest.approx(p["Cvi"], rel=1e-4)  # T of the substep start


def test_thermal_drift_cools_exponentially_at_rest() -> None:
    cfg = config(("thermal_drift",))  # C = 600 J/K, G = 1.5 W/K: tau = 400 s
    run = sine(cfg, current=1.0, freq=3.0, cycles=9)
    plant = run.plant
    plant.set_drive(AMP, 3.0, False)
    plant.run(plant.t + np.arange(1, 601) / 1000.0)
    plant.set_current(0.0)
    T0 = plant.temperature_c
    assert T0 > 27.0
    plant.rest(400.0)
    assert plant.temperature_c - 25.0 == pytest.approx((T0 - 25.0) * math.exp(-1.0), rel=1e-4)


def test_temperature_channel_can_be_hidden() -> None:
    cfg = config(("thermal_drift",), thermal_drift={"record_temperature": False})
    run = sine(cfg, current=1.0, freq=3.0, cycles=6)
    assert run.trace.T[-1] > 26.0
    assert np.all(run.block.T_C == 25.0)  # the thermocouple reads the room, not the damper


# ----------------------------------------------------------------------------- field lag


def _step_run(cfg, i0: float, i1: float, t_step: float, after: float):  # type: ignore[no-untyped-def]
    p = PhysicsPlant(cfg)
    p.set_current(i0)
    p.set_drive(AMP, 1.0, True)
    b1 = p.run(np.arange(1, round(t_step * FS) + 1) / FS)
    tr1 = p.trace
    p.set_current(i1)
    b2 = p.run(t_step + np.arange(1, round(after * FS) + 1) / FS)
    return b1, tr1, b2, p.trace


def test_field_lag_delays_the_force_by_its_time_constant() -> None:
    coil = {"inductance_H": 0.0}  # the supply forces the coil current instantly
    tau = 0.015
    lag = config(("field_lag",), coil=coil)
    # step 0.2 A -> 1.0 A at t = 1 s, just after the ramp: x = 0, peak velocity
    _, _, b2, tr2 = _step_run(lag, 0.2, 1.0, 1.0, 0.2)
    k = round(tau * FS) - 1  # sample at t_step + tau
    assert tr2.I[0] == 1.0
    assert tr2.I_field[k] == pytest.approx(0.2 + 0.8 * (1 - math.exp(-1)), rel=1e-9)
    # the force at t_step + tau is the steady force at 63.2 % of the current step ...
    i63 = 0.2 + 0.8 * (1 - math.exp(-1))
    _, _, b63, _ = _step_run(config(coil=coil), i63, i63, 1.0, 0.2)
    assert b2.F_N[k] == pytest.approx(b63.F_N[k], rel=1e-9)
    # ... while without field lag the force is at its new value at the first sample
    _, _, bnow, _ = _step_run(config(coil=coil), 0.2, 1.0, 1.0, 0.2)
    _, _, bfull, _ = _step_run(config(coil=coil), 1.0, 1.0, 1.0, 0.2)
    assert bnow.F_N[0] == pytest.approx(bfull.F_N[0], rel=1e-12)
    # the lagged force approaches it as 1 - exp(-t / tau) in field current
    assert b2.F_N[0] < bnow.F_N[0] - 500.0
    assert b2.F_N[10 * round(tau * FS)] == pytest.approx(bfull.F_N[10 * round(tau * FS)],
                                                          rel=1e-3)


# ----------------------------------------------------------------------------- remanence


def test_remanence_leaves_a_residual_yield_after_a_high_current_test() -> None:
    cfg = config(("remanence",))  # fraction 0.05
    fresh = sine(cfg, current=0.0, freq=2.0)
    used = PhysicsPlant(cfg)
    sine(cfg, current=1.0, freq=2.0, plant=used)
    used.set_drive(AMP, 2.0, False)
    used.run(used.t + np.arange(1, 601) / 1000.0)
    used.set_current(0.0)
    used.rest(30.0)
    after = sine(cfg, current=0.0, freq=2.0, plant=used)
    late = steady(after, 2.0, 1.0)
    # the coil is at zero but the steel keeps 5 % of the 1 A peak as an equivalent current
    assert np.max(np.abs(after.trace.I[late])) < 1e-9
    assert np.allclose(after.trace.I_mag[late], 0.05, rtol=1e-9)
    p = PhysicsPlant(cfg)
    p0, pr = p.damper_params(0.0, 2.0), p.damper_params(0.05, 2.0)
    assert after.trace.params["Fc"][-1] == pytest.approx(pr["Fc"], rel=1e-9)
    assert pr["Fc"] - p0["Fc"] > 80.0  # residual yield of ~100 N on a 60 N zero-field yield
    # the force difference is the model at the remanent current minus the model at zero
    tr = after.trace
    m = Motion(tr.t, tr.x_d, tr.v_d, tr.a_d)
    expect = nvep(m, pr) - nvep(m, p0)
    dF = after.block.F_N - fresh.block.F_N
    assert np.max(np.abs(dF[late] - expect[late])) < 1e-6 * np.max(np.abs(expect))
    # without remanence the history leaves no trace
    plain = PhysicsPlant(config())
    sine(config(), current=1.0, freq=2.0, plant=plain)
    plain.set_drive(AMP, 2.0, False)
    plain.run(plain.t + np.arange(1, 601) / 1000.0)
    plain.set_current(0.0)
    plain.rest(30.0)
    again = sine(config(), current=0.0, freq=2.0, plant=plain)
    assert np.max(np.abs(again.block.F_N[late] - sine(config(), 0.0, 2.0).block.F_N[late])) < 1e-6


# ----------------------------------------------------------------------------- compliance


def test_compliance_lowers_the_stroke_the_damper_sees() -> None:
    cfg = config(("compliance",))  # 5 kN/mm
    run = sine(cfg, current=1.0, freq=2.0)
    tr = run.trace
    late = steady(run, 2.0, 1.0)
    k = 5.0e6
    # the link stretches by F / k: the damper moves x_a - F / k
    assert np.max(np.abs((tr.x_a - tr.x_d) - tr.F / k)) < 1e-12 + 1e-9 * AMP
    lost = np.ptp(tr.x_a[late]) - np.ptp(tr.x_d[late])
    assert lost > 0.2e-3
    # and the damper itself still obeys its model along its own (smaller) motion
    params = {n: float(v[-1]) for n, v in tr.params.items()}
    F_model = nvep(Motion(tr.t, tr.x_d, tr.v_d, tr.a_d), params)
    assert np.max(np.abs(tr.F[late] - F_model[late])) < 1e-6 * np.max(np.abs(tr.F))
    assert run.plant.node_failures == 0
    # the LVDT still measures the actuator's full stroke
    assert np.ptp(run.block.x_m[late]) == pytest.approx(2 * AMP, rel=1e-6)


# ----------------------------------------------------------------------------- sensor delay


def test_sensor_delay_shifts_the_force_channel_by_exactly_the_delay() -> None:
    off = sine(config(), current=0.6, freq=2.0)
    on = sine(config(("sensor_delay",), sensor_delay={"delay_ms": 1.5}), current=0.6, freq=2.0)
    shift = 3  # 1.5 ms at 2 kHz
    assert np.array_equal(on.block.x_m, off.block.x_m)
    err = on.block.F_N[shift:] - off.block.F_N[:-shift]
    assert np.max(np.abs(err)) < 1e-9 * np.max(np.abs(off.block.F_N))
    # a delay that is not a whole number of samples interpolates between them
    half = sine(config(("sensor_delay",), sensor_delay={"delay_ms": 0.25}), 0.6, 2.0)
    mid = 0.5 * (off.block.F_N[1:] + off.block.F_N[:-1])
    assert np.max(np.abs(half.block.F_N[1:] - mid)) < 1e-9 * np.max(np.abs(mid))


def test_sensor_delay_is_the_same_however_the_samples_are_blocked() -> None:
    cfg = config(("sensor_delay",), sensor_delay={"delay_ms": 2.0})
    whole = sine(cfg, current=0.6, freq=2.0, cycles=2)
    p = PhysicsPlant(cfg)
    p.set_current(0.6)
    p.set_drive(AMP, 2.0, True)
    t = np.arange(1, len(whole.t) + 1) / FS
    parts = [p.run(t[i:i + 7]).F_N for i in range(0, len(t), 7)]
    assert np.array_equal(np.concatenate(parts), whole.block.F_N)


def test_sensor_lowpass_lags_the_fundamental_by_its_phase() -> None:
    freq, fc = 3.0, 50.0
    off = sine(config(), current=0.6, freq=freq, cycles=4)
    on = sine(config(("sensor_delay",), sensor_delay={"mode": "lowpass", "cutoff_Hz": fc}),
              current=0.6, freq=freq, cycles=4)
    late = steady(on, freq, 2.0)
    t = on.t[late]
    ratio = first_harmonic(t, on.block.F_N[late], freq) / first_harmonic(
        t, off.block.F_N[late], freq)
    expect = 1 / (1 + 1j * freq / fc)
    assert abs(ratio) == pytest.approx(abs(expect), rel=2e-4)
    assert np.angle(ratio) == pytest.approx(np.angle(expect), abs=2e-4)  # -3.43 degrees


# ----------------------------------------------------------------------------- backlash


def _flat_travel(run, freq: float, level: float = 1.0) -> float:  # type: ignore[no-untyped-def]
    """Actuator travel after the compression reversal over which |F| stays below ``level``."""
    tr = run.trace
    late = np.flatnonzero(steady(run, freq, 1.0))
    k = late[0] + int(np.argmax(tr.x_a[late]))
    i = k + int(np.argmax(np.abs(tr.F[k:]) <= level))  # first unloaded sample
    j = i + int(np.argmax(np.abs(tr.F[i:]) > level))  # loaded again
    if i > k + len(late) // 4:  # never unloaded near the reversal
        return 0.0
    return float(0.5 * (tr.x_a[i - 1] + tr.x_a[i]) - 0.5 * (tr.x_a[j - 1] + tr.x_a[j]))


def test_backlash_holds_the_force_flat_over_the_gap() -> None:
    # a damper that stays where it is when unloaded (no preyield spring), so the rod waits in
    # the gap while the actuator crosses it; 10 kHz to resolve the gap in time
    no_spring = {"nvep": {"Kve": {"at_0A": 0.0, "at_1A": 0.0}}}
    gap = 0.5e-3
    fs = 10000.0
    loose = sine(config(("backlash",), damper=no_spring, backlash={"gap_mm": 0.5}),
                 current=1.0, freq=1.0, fs=fs)
    assert _flat_travel(loose, 1.0) == pytest.approx(gap, rel=0.01)
    # the same damper without freeplay is loaded again straight after the reversal
    tight = sine(config(damper=no_spring), current=1.0, freq=1.0, fs=fs)
    assert _flat_travel(tight, 1.0) < 0.002 * gap
    # inside the gap the load cell reads nothing at all, and after it the full damper force
    tr = loose.trace
    late = np.flatnonzero(steady(loose, 1.0, 1.0))
    k = late[0] + int(np.argmax(tr.x_a[late]))
    xa, F = tr.x_a[k:k + round(0.5 * fs)], tr.F[k:k + round(0.5 * fs)]  # half a cycle
    window = (xa < xa[0] - 0.05 * gap) & (xa > xa[0] - 0.95 * gap)
    assert window.sum() > 100
    assert np.max(np.abs(F[window])) == 0.0
    assert np.min(F) < -1400.0
    assert loose.plant.node_failures == 0
    # with the default damper the unloaded rod is pushed out by its own preyield spring
    # (Kve x at the end of the stroke) and runs ahead of the returning actuator, so the flat
    # span is longer than the gap
    creep = sine(config(("backlash",), backlash={"gap_mm": 0.5}), current=1.0, freq=1.0, fs=fs)
    assert gap < _flat_travel(creep, 1.0) < 2 * gap


# ----------------------------------------------------------------------------- cavitation


def test_cavitation_caps_the_compression_stroke_only() -> None:
    freq = 3.0
    off = sine(config(), current=1.0, freq=freq)
    on = sine(config(("cavitation",)), current=1.0, freq=freq)
    x = on.trace.x_d
    p_gas = (20e5 + P_ATM) * (20e-6 / (20e-6 - ROD_AREA * x)) ** 1.4
    cap = (p_gas - 0.03e5) * (PISTON_AREA - ROD_AREA)  # about 2.2 kN
    F_on, F_off = on.trace.F, off.trace.F
    assert np.max(F_off - cap) > 300.0  # this test would exceed it
    assert np.all(F_on <= cap + 1e-9)
    sat = F_off > cap + 200.0  # well into saturation: flat at the cap
    assert sat.sum() > 50
    assert np.max(np.abs(F_on[sat] - cap[sat])) < 0.1
    rebound = F_off < 0
    assert np.max(np.abs(F_on[rebound] - F_off[rebound])) < 1e-9
    # at low current the force never reaches the cap and nothing changes
    lo_off = sine(config(), current=0.2, freq=freq)
    lo_on = sine(config(("cavitation",)), current=0.2, freq=freq)
    assert np.max(np.abs(lo_on.trace.F - lo_off.trace.F)) < 1e-3


def test_cavitation_on_the_rebound_stroke_when_so_configured() -> None:
    off = sine(config(), current=1.0, freq=3.0)
    on = sine(config(("cavitation",), cavitation={"stroke": "rebound"}), current=1.0, freq=3.0)
    comp = off.trace.F > 0
    assert np.max(np.abs(on.trace.F[comp] - off.trace.F[comp])) < 1e-9
    x = on.trace.x_d
    p_gas = (20e5 + P_ATM) * (20e-6 / (20e-6 - ROD_AREA * x)) ** 1.4
    cap = (p_gas - 0.03e5) * PISTON_AREA  # the full piston face on the rebound stroke
    assert np.all(on.trace.F >= -cap - 1e-9)
    assert np.min(on.trace.F) > np.min(off.trace.F) + 100.0
