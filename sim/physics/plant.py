"""The physics plant: an MR damper on a servo dynamometer, with the effects real rigs show.

:class:`PhysicsPlant` implements the :class:`sim.plant.Plant` protocol, so the device emulators
can drive it exactly as they drive :class:`sim.plant.SimplePlant`. Time is whatever the caller
passes to :meth:`PhysicsPlant.run`; each sample interval is split into substeps no longer than
``solver.max_step_us`` and integrated by the compiled loop in :mod:`sim.physics.kernel`.
Sensor noise comes from one seeded ``numpy`` generator drawn in sample order, so a plant built
with the same config and seed and driven the same way gives the same readings, bit for bit,
however the sample times are split into blocks.

Besides the protocol it offers :meth:`PhysicsPlant.rest` (advance with the actuator stopped,
cheaply, for cooling pauses), :meth:`PhysicsPlant.damper_params` (the parameter laws) and
:attr:`PhysicsPlant.trace` (every internal channel of the last :meth:`run`, for tests and for
the answer key that ``rig sim record`` writes).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from rig.analysis.reversal import ReversalTracker, direction, profile_at
from sim.physics import kernel as K
from sim.physics import unexplained
from sim.physics.config import Law, PlantConfig
from sim.plant import PlantState, SensorBlock

Array = np.ndarray

# parameter names of each model, in the order of rig.analysis.models.MODELS, with the way
# temperature acts on them (viscous: exp(-beta dT); yield: 1 - alpha dT; none)
MODEL_PARAMS: dict[str, tuple[tuple[str, int], ...]] = {
    "nvep": (
        ("Kve", K.TH_YIELD), ("Cve", K.TH_VISCOUS), ("Cvi", K.TH_VISCOUS), ("Fc", K.TH_YIELD),
        ("vy", K.TH_NONE), ("eps_y", K.TH_NONE), ("eps_c", K.TH_NONE),
    ),
    "hysteretic_biviscous": (
        ("Fy", K.TH_YIELD), ("Cpo", K.TH_VISCOUS), ("Cpr", K.TH_VISCOUS), ("v0", K.TH_NONE),
    ),
    "bouc_wen": (
        ("alpha", K.TH_YIELD), ("beta", K.TH_NONE), ("gamma", K.TH_NONE), ("A", K.TH_NONE),
        ("n", K.TH_NONE), ("c0", K.TH_VISCOUS), ("c1", K.TH_VISCOUS), ("k0", K.TH_NONE),
        ("k1", K.TH_NONE), ("x0", K.TH_NONE),
    ),
}

_REST_FINE_S = 0.5  # rest(): simulated in full for this long, then advanced in closed form


@dataclass(frozen=True)
class Trace:
    """Internal channels of the last :meth:`PhysicsPlant.run`, SI units, noise-free.

    ``x_a`` is the actuator (what the LVDT measures), ``x_d`` the damper rod (they differ by
    the fixture compliance and backlash). ``F`` is the force through the load cell,
    ``F_sensor`` after the force channel's lag (before noise); ``F_fluid``, ``F_friction``,
    ``F_gas`` and ``F_inertia`` are its parts. ``I`` is the coil current, ``I_field`` the
    lagged field current, ``I_mag`` the magnetising current with remanence (what the
    parameter laws see). ``energy`` is the cumulative energy dissipated in the damper [J].
    """

    t: Array
    ref: Array
    x_a: Array
    v_a: Array
    a_a: Array
    x_d: Array
    v_d: Array
    a_d: Array
    F: Array
    F_sensor: Array
    F_fluid: Array
    F_friction: Array
    F_gas: Array
    F_inertia: Array
    I: Array  # noqa: E741 - the paper's symbol for current
    I_field: Array
    I_mag: Array
    T: Array
    power: Array
    energy: Array
    params: Mapping[str, Array]


def saturation(current_a: float | Array, i_sat: float) -> float | Array:
    """Magnetic saturation ``s(I) = tanh(I / I_sat) / tanh(1 A / I_sat)``."""
    return np.tanh(np.abs(current_a) / i_sat) / math.tanh(1.0 / i_sat)


class PhysicsPlant:
    """The damper on the dyno (see ``docs/physics.md``); implements :class:`sim.plant.Plant`."""

    def __init__(self, config: PlantConfig | None = None, seed: int = 0) -> None:
        self.config = config or PlantConfig()
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        c = self.config
        self.model = c.damper.model
        self.param_names = tuple(n for n, _ in MODEL_PARAMS[self.model])
        self._laws: list[tuple[Law, int]] = [
            (getattr(getattr(c.damper, self.model), n), cls) for n, cls in MODEL_PARAMS[self.model]
        ]
        self.P = np.zeros(K.NP)
        self.S = np.zeros(K.NS)
        self.LAW = np.zeros((K.NPAR_MAX, 3))
        self._fill_parameters()
        self._freq = 0.0
        self._set_frequency(c.damper.frequency_ref_Hz)
        self.P[K.P_FREQ] = 0.0
        t0 = c.thermal_drift.initial_C
        self.S[K.S_TEMP] = c.thermal_drift.ambient_C if t0 is None else t0
        self.S[K.S_FCHAIN] = self._rest_force()
        self.S[K.S_FLP] = self.S[K.S_FCHAIN]
        self.S[K.S_FGAS] = self.S[K.S_FCHAIN]
        self.S[K.S_HLAST] = -1.0
        self._invalidate_params()
        K._update_params(self.P, self.LAW, self.S)
        self._hist_t = np.empty(0)
        self._hist_F = np.empty(0)
        self._travel = ReversalTracker()  # the travel since the last reversal (reversal_travel)
        self._ref = np.zeros(1)   # the program table (P_PROG_ON)
        self.P[K.P_PROG_STOP] = -1.0
        self.trace: Trace | None = None
        self._last = self._state_now()

    # ------------------------------------------------------------------ setup

    def _fill_parameters(self) -> None:
        c = self.config
        P = self.P
        d = c.damper
        P[K.P_MODEL] = K.MODEL_CODES[self.model]
        P[K.P_NPAR] = len(self._laws)
        a = c.actuator
        P[K.P_ACT_IDEAL] = 1.0 if a.mode == "ideal" else 0.0
        P[K.P_KP] = 2.0 * math.pi * a.bandwidth_Hz
        P[K.P_FF] = a.velocity_feedforward
        P[K.P_TAU_V] = 1.0 / (2.0 * math.pi * a.valve_bandwidth_Hz)
        P[K.P_VMAX] = a.max_velocity_mm_s * 1e-3
        P[K.P_FSTALL] = a.stall_force_N
        P[K.P_COIL_R] = c.coil.resistance_Ohm
        P[K.P_COIL_L] = c.coil.inductance_H
        P[K.P_VCOMP] = c.coil.compliance_voltage_V
        P[K.P_ISAT] = d.current_saturation_A
        P[K.P_SNORM] = math.tanh(1.0 / d.current_saturation_A)
        acc = c.accumulator
        P[K.P_ACC_ON] = float(acc.enabled)
        P[K.P_AROD] = math.pi * (d.rod_diameter_mm * 1e-3) ** 2 / 4.0
        P[K.P_APIST] = math.pi * (d.bore_mm * 1e-3) ** 2 / 4.0
        P[K.P_VGAS] = acc.gas_volume_cm3 * 1e-6
        P[K.P_PATM] = acc.atmosphere_bar * 1e5
        P[K.P_PABS0] = (acc.pressure_bar + acc.atmosphere_bar) * 1e5
        P[K.P_NPOLY] = acc.polytropic_index
        P[K.P_TARE] = acc.pressure_bar * 1e5 * P[K.P_AROD] if acc.tared else 0.0
        P[K.P_INERTIA_ON] = float(c.inertia.enabled)
        P[K.P_MASS] = c.inertia.mass_kg
        P[K.P_FRIC_ON] = float(c.friction.enabled)
        P[K.P_FRIC_F] = c.friction.force_N
        P[K.P_FRIC_VS] = c.friction.smoothing_mm_s * 1e-3
        th = c.thermal_drift
        P[K.P_TH_ON] = float(th.enabled)
        P[K.P_T_AMB] = th.ambient_C
        P[K.P_T_REF] = th.reference_C
        P[K.P_C_TH] = th.heat_capacity_J_K
        P[K.P_G_TH] = th.cooling_W_K
        P[K.P_BETA_VISC] = th.viscosity_per_K
        P[K.P_ALPHA_YIELD] = th.yield_per_K
        P[K.P_FL_ON] = float(c.field_lag.enabled)
        P[K.P_TAU_F] = c.field_lag.time_constant_ms * 1e-3
        P[K.P_REM_ON] = float(c.remanence.enabled)
        P[K.P_REM_FRAC] = c.remanence.fraction
        P[K.P_REM_DECAY] = c.remanence.decay_s
        P[K.P_COMP_ON] = float(c.compliance.enabled)
        P[K.P_KS] = c.compliance.stiffness_N_mm * 1e3
        P[K.P_BL_ON] = float(c.backlash.enabled)
        P[K.P_HALF_GAP] = 0.5 * c.backlash.gap_mm * 1e-3
        P[K.P_KCONTACT] = c.backlash.contact_stiffness_N_mm * 1e3
        cav = c.cavitation
        P[K.P_CAV_ON] = float(cav.enabled)
        P[K.P_PVAP] = cav.vapour_pressure_bar * 1e5
        P[K.P_CAV_SOFT] = cav.softness_N
        P[K.P_CAV_SIGN] = 1.0 if cav.stroke == "compression" else -1.0
        sd = c.sensor_delay
        P[K.P_LP_ON] = float(sd.enabled and sd.mode == "lowpass")
        P[K.P_TAU_LP] = 1.0 / (2.0 * math.pi * sd.cutoff_Hz)
        asym = c.asymmetry
        P[K.P_ASYM_ON] = float(asym.enabled)
        P[K.P_ASYM_Y] = asym.yield_asymmetry
        P[K.P_ASYM_C] = asym.damping_asymmetry
        es = c.end_stop
        P[K.P_ES_ON] = float(es.enabled)
        P[K.P_ES_XC] = es.compression_mm * 1e-3
        P[K.P_ES_XR] = es.rebound_mm * 1e-3
        P[K.P_ES_KC] = es.stiffness_N_mm * 1e3 if es.ends in ("both", "compression") else 0.0
        P[K.P_ES_KR] = es.stiffness_N_mm * 1e3 if es.ends in ("both", "rebound") else 0.0
        P[K.P_ES_W] = es.onset_mm * 1e-3
        sf = c.stroke_friction
        P[K.P_SF_ON] = float(sf.enabled)
        P[K.P_SF_F0] = sf.force_N
        P[K.P_SF_F1] = sf.slope_N_mm * 1e3
        P[K.P_SF_F2] = sf.curvature_N_mm2 * 1e6
        P[K.P_SF_VS] = sf.smoothing_mm_s * 1e-3
        P[K.P_HMAX] = c.solver.max_step_us * 1e-6
        P[K.P_BW_H] = self._bouc_wen_step()

    def _bouc_wen_step(self) -> float:
        """Largest stable RK4 step of the Bouc-Wen z equation over the plant's range."""
        if self.model != "bouc_wen":
            return 1.0
        bw = self.config.damper.bouc_wen

        def hi(law: Law) -> float:
            return max(law.at_0A, law.at_1A) * 1.2

        bg = max(min(bw.beta.at_0A, bw.beta.at_1A) + min(bw.gamma.at_0A, bw.gamma.at_1A), 1e-30)
        n = min(bw.n.at_0A, bw.n.at_1A)
        zmax = (hi(bw.A) / bg) ** (1.0 / n)
        vmax = self.config.actuator.max_velocity_mm_s * 1e-3
        c01 = max(min(bw.c0.at_0A, bw.c0.at_1A) + min(bw.c1.at_0A, bw.c1.at_1A), 1e-30)
        rate = n * bg * vmax * zmax ** (n - 1.0) + hi(bw.A) * hi(bw.alpha) / c01
        return 1.7 / rate

    def _invalidate_params(self) -> None:
        """Make the loop recompute the damper parameters at its next substep."""
        self.S[K.S_PAR_I] = math.nan

    def _set_frequency(self, f: float) -> None:
        """Apply the frequency factors of the parameter laws for drive frequency ``f``."""
        d = self.config.damper
        fe = f if f > 0 else d.frequency_ref_Hz
        for k, (law, cls) in enumerate(self._laws):
            ff = (fe / d.frequency_ref_Hz) ** law.freq_exp
            self.LAW[k, 0] = law.at_0A * ff
            self.LAW[k, 1] = law.at_1A * ff
            self.LAW[k, 2] = cls
        self._freq = f
        self._invalidate_params()

    def _rest_force(self) -> float:
        """Force through the chain with everything at rest at mid-stroke (the gas preload)."""
        if not self.config.accumulator.enabled:
            return 0.0
        return float(K.gas_force(self.P, 0.0) - self.P[K.P_TARE])

    # ------------------------------------------------------------------ protocol

    @property
    def t(self) -> float:
        """Virtual time of the last computed sample [s]."""
        return float(self.S[K.S_T])

    def set_drive(self, amplitude_m: float, frequency_hz: float, running: bool) -> None:
        """Command the actuator: sine amplitude [m] and frequency [Hz], motion on or off.

        A motion started from rest begins at phase zero (``x = 0``, moving into compression)
        and ramps its amplitude in over ``actuator.ramp_cycles``; stopping ramps it out.
        """
        amplitude_m = float(amplitude_m)
        frequency_hz = float(frequency_hz)
        if not (math.isfinite(amplitude_m) and amplitude_m >= 0):
            raise ValueError(f"amplitude must be a finite value >= 0 m, got {amplitude_m}")
        if not (math.isfinite(frequency_hz) and frequency_hz >= 0):
            raise ValueError(f"frequency must be a finite value >= 0 Hz, got {frequency_hz}")
        P, S = self.P, self.S
        if P[K.P_PROG_ON] > 0.0:
            if not running:
                self.stop_program()
                return
            P[K.P_PROG_ON] = 0.0   # a sine ends the program
        if running and S[K.S_AMP] == 0.0 and P[K.P_RUNNING] == 0.0:
            S[K.S_PHASE] = 0.0
        if frequency_hz > 0 and frequency_hz != self._freq:
            self._set_frequency(frequency_hz)
        P[K.P_AMP_CMD] = amplitude_m
        P[K.P_FREQ] = frequency_hz
        P[K.P_RUNNING] = 1.0 if running else 0.0
        cycles = self.config.actuator.ramp_cycles
        span = max(amplitude_m, float(S[K.S_AMP]))
        P[K.P_RAMP_RATE] = span * frequency_hz / cycles if cycles > 0 and frequency_hz > 0 else 0.0

    def set_program(self, x_m: Array, rate_hz: float) -> None:
        """Follow a displacement history from now (points ``1 / rate_hz`` apart).

        Through the servo: its position loop, valve lag and velocity limit, as for the sine.

        A program has no drive frequency: the parameter laws are taken at
        ``damper.frequency_ref_Hz`` while it plays.
        """
        x = np.ascontiguousarray(x_m, dtype=float).copy()
        if x.ndim != 1 or len(x) < 1 or not np.all(np.isfinite(x)):
            raise ValueError("a program is a 1-d array of finite positions")
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"program rate must be positive, got {rate_hz}")
        P, S = self.P, self.S
        f_ref = self.config.damper.frequency_ref_Hz
        if self._freq != f_ref:
            self._set_frequency(f_ref)
        self._ref = x
        P[K.P_PROG_ON] = 1.0
        P[K.P_PROG_T0] = self.t
        P[K.P_PROG_RATE] = float(rate_hz)
        P[K.P_PROG_STOP] = -1.0
        P[K.P_RUNNING] = 0.0
        P[K.P_AMP_CMD] = 0.0
        S[K.S_AMP] = 0.0

    def stop_program(self) -> None:
        """Freeze the program's reference where it is now."""
        P = self.P
        if P[K.P_PROG_ON] > 0.0 and P[K.P_PROG_STOP] < 0.0:
            P[K.P_PROG_STOP] = max(0.0, self.t - float(P[K.P_PROG_T0]))

    def set_current(self, current_a: float) -> None:
        """Command the coil supply output current [A] (0 when the output is off)."""
        current_a = float(current_a)
        if not math.isfinite(current_a):
            raise ValueError(f"current must be finite, got {current_a}")
        self.P[K.P_I_CMD] = current_a

    def run(self, t: Array) -> SensorBlock:
        """Advance through the strictly increasing sample times ``t`` (all > ``self.t``)."""
        t = np.ascontiguousarray(t, dtype=float)
        if t.ndim != 1:
            raise ValueError("sample times must be a 1-d array")
        n = len(t)
        if n == 0:
            e = np.empty(0)
            return SensorBlock(t, e, e.copy(), e.copy(), e.copy())
        if not t[0] > self.t or (n > 1 and np.any(np.diff(t) <= 0)):
            raise ValueError(f"sample times must be strictly increasing and after t = {self.t}")
        out = np.empty((n, K.NC))
        K.advance(t, self.P, self.LAW, self.S, out, self._ref)
        self.trace = self._make_trace(t, out)
        self._last = self._state_now()
        return self._sensors(t, out)

    def state(self) -> PlantState:
        """The state at ``self.t`` (noise-free: actuator position and velocity, load-cell force)."""
        return self._last

    # ------------------------------------------------------------------ extras

    def rest(self, duration_s: float) -> None:
        """Advance ``duration_s`` with the actuator stopped (a cooling pause).

        The first 0.5 s are simulated in full at 1 kHz (coil, field and servo transients);
        the rest is advanced in closed form: the body cools exponentially toward ambient, the
        coil current sits at its command, the remanence decays if it is set to.
        """
        if duration_s < 0:
            raise ValueError("rest duration must be >= 0 s")
        P, S = self.P, self.S
        if P[K.P_RUNNING] > 0 or S[K.S_AMP] > 0:
            raise ValueError("rest() needs the actuator stopped and its ramp-down finished")
        fine = min(duration_s, _REST_FINE_S)
        nfine = math.ceil(fine * 1000.0)
        if nfine:
            self.run(self.t + fine * np.arange(1, nfine + 1) / nfine)
        left = duration_s - fine
        if left <= 0:
            return
        c = self.config
        th = c.thermal_drift
        if th.enabled and th.cooling_W_K > 0:
            decay = math.exp(-left * th.cooling_W_K / th.heat_capacity_J_K)
            S[K.S_TEMP] = th.ambient_C + (S[K.S_TEMP] - th.ambient_C) * decay
        lim = c.coil.compliance_voltage_V / c.coil.resistance_Ohm
        itgt = min(max(float(P[K.P_I_CMD]), -lim), lim)
        if c.coil.inductance_H > 0:
            tau = c.coil.inductance_H / c.coil.resistance_Ohm
            S[K.S_I] = itgt + (S[K.S_I] - itgt) * math.exp(-left / tau)
        else:
            S[K.S_I] = itgt
        if c.field_lag.enabled:
            tau_f = c.field_lag.time_constant_ms * 1e-3
            S[K.S_IF] = S[K.S_I] + (S[K.S_IF] - S[K.S_I]) * math.exp(-left / tau_f)
        else:
            S[K.S_IF] = S[K.S_I]
        ia = abs(float(S[K.S_IF]))
        if c.remanence.enabled:
            if ia >= S[K.S_IPK]:
                S[K.S_IPK] = ia
            elif c.remanence.decay_s > 0:
                S[K.S_IPK] = ia + (S[K.S_IPK] - ia) * math.exp(-left / c.remanence.decay_s)
            pk = float(S[K.S_IPK])
            S[K.S_IMAG] = ia + c.remanence.fraction * pk * (1 - ia / pk) if pk > 0 else ia
        else:
            S[K.S_IMAG] = ia
        self._invalidate_params()
        K._update_params(P, self.LAW, S)
        S[K.S_T] += left
        if len(self._hist_t):
            self._hist_t = np.array([self.t])
            self._hist_F = self._hist_F[-1:].copy()
        self._last = self._state_now()

    def damper_params(
        self, current_a: float, frequency_hz: float, temperature_c: float | None = None
    ) -> dict[str, float]:
        """The damper model's parameters from their laws (``temperature_c`` needs thermal drift).

        ``current_a`` is the magnetising current (the coil current when field lag and
        remanence are off).
        """
        d = self.config.damper
        s = float(saturation(current_a, d.current_saturation_A))
        th = self.config.thermal_drift
        fv = fy = 1.0
        if th.enabled and temperature_c is not None:
            dT = temperature_c - th.reference_C
            fv = math.exp(-th.viscosity_per_K * dT)
            fy = max(0.0, 1.0 - th.yield_per_K * dT)
        out = {}
        for (name, cls), (law, _) in zip(MODEL_PARAMS[self.model], self._laws, strict=True):
            val = (law.at_0A + (law.at_1A - law.at_0A) * s) * (
                frequency_hz / d.frequency_ref_Hz
            ) ** law.freq_exp
            if cls == K.TH_VISCOUS:
                val *= fv
            elif cls == K.TH_YIELD:
                val *= fy
            out[name] = val
        return out

    def gas_force(self, x_m: float) -> float:
        """Gas spring force at rod compression ``x_m`` (tare applied if configured)."""
        return float(K.gas_force(self.P, float(x_m)) - self.P[K.P_TARE])

    @property
    def temperature_c(self) -> float:
        """True damper body temperature [°C]."""
        return float(self.S[K.S_TEMP])

    @property
    def node_failures(self) -> int:
        """Substeps where the fixture force balance could not be bracketed (should stay 0)."""
        return int(self.S[K.S_NODE_FAIL])

    # ------------------------------------------------------------------ internals

    def _state_now(self) -> PlantState:
        S = self.S
        running = bool(self.P[K.P_RUNNING] > 0 or S[K.S_AMP] > 0
                       or (self.P[K.P_PROG_ON] > 0 and self.P[K.P_PROG_STOP] < 0))
        return PlantState(
            float(S[K.S_T]), float(S[K.S_XA]), float(S[K.S_VA]), float(S[K.S_FCHAIN]),
            float(S[K.S_I]), float(S[K.S_TEMP]), running,
        )

    def _make_trace(self, t: Array, out: Array) -> Trace:
        params = {name: out[:, K.C_PAR0 + k] for k, name in enumerate(self.param_names)}
        return Trace(
            t=t, ref=out[:, K.C_REF], x_a=out[:, K.C_XA], v_a=out[:, K.C_VA],
            a_a=out[:, K.C_AA], x_d=out[:, K.C_XD], v_d=out[:, K.C_VD], a_d=out[:, K.C_AD],
            F=out[:, K.C_F], F_sensor=out[:, K.C_FSENS], F_fluid=out[:, K.C_FFL],
            F_friction=out[:, K.C_FFR], F_gas=out[:, K.C_FGAS], F_inertia=out[:, K.C_FIN],
            I=out[:, K.C_I], I_field=out[:, K.C_IF], I_mag=out[:, K.C_IMAG], T=out[:, K.C_TEMP],
            power=out[:, K.C_POWER], energy=out[:, K.C_ENERGY], params=params,
        )

    def _delayed(self, t: Array, F: Array) -> Array:
        sd = self.config.sensor_delay
        if not (sd.enabled and sd.mode == "delay" and sd.delay_ms > 0):
            return F
        d = sd.delay_ms * 1e-3
        if len(self._hist_t):
            ct = np.concatenate([self._hist_t, t])
            cF = np.concatenate([self._hist_F, F])
        else:  # before the first sample the channel reads the first force (np.interp clamps)
            ct, cF = t, F
        keep = max(0, int(np.searchsorted(ct, t[-1] - d)) - 2)
        self._hist_t = ct[keep:].copy()
        self._hist_F = cF[keep:].copy()
        return np.interp(t - d, ct, cF)

    def _sensors(self, t: Array, out: Array) -> SensorBlock:
        c = self.config
        n = len(t)
        x = out[:, K.C_XA].copy()
        F = self._delayed(t, out[:, K.C_FSENS].copy())
        cur = out[:, K.C_I].copy()
        rt = c.reversal_travel
        if rt.enabled:
            s_m, _d = self._travel.step(out[:, K.C_XA])
            v_peak = 2.0 * math.pi * float(self.P[K.P_FREQ]) * float(self.P[K.P_AMP_CMD])
            v_peak = v_peak if v_peak > 0 else float(np.max(np.abs(out[:, K.C_VA])))
            F = F + direction(out[:, K.C_VA], v_peak) * profile_at(
                [v * 1e-3 for v in rt.travel_mm], rt.force_N, rt.force_per_A_N, s_m, cur)
        if c.unexplained.enabled:
            F = F + unexplained.force(c.unexplained, out[:, K.C_XA], out[:, K.C_VA], cur,
                                      float(self.P[K.P_AMP_CMD]), float(self.P[K.P_FREQ]))
        th = c.thermal_drift
        if th.enabled and th.record_temperature:
            T = out[:, K.C_TEMP].copy()
        else:
            T = np.full(n, th.ambient_C)  # a thermocouple that does not see the damper body
        s = c.sensors
        if s.enabled:
            z = self._rng.standard_normal((n, 4))  # one row per sample: block-split invariant
            x = _adc(x + s.lvdt.noise_mm * 1e-3 * z[:, 0], s.lvdt.range_mm * 1e-3, s.lvdt.bits)
            F = _adc(F + s.load_cell.noise_N * z[:, 1], s.load_cell.range_N, s.load_cell.bits)
            cur = _adc(cur + s.current.noise_A * z[:, 2], s.current.range_A, s.current.bits)
            T = T + s.thermocouple.noise_C * z[:, 3]
            if s.thermocouple.resolution_C > 0:
                T = np.round(T / s.thermocouple.resolution_C) * s.thermocouple.resolution_C
        return SensorBlock(t, x, F, cur, T)


def _adc(v: Array, full_scale: float, bits: int) -> Array:
    """Quantise to a bipolar ADC of ``bits`` over +-full_scale (clipped); bits = 0: no ADC."""
    if bits <= 0:
        return v
    lsb = 2.0 * full_scale / 2.0**bits
    return np.clip(np.round(v / lsb) * lsb, -full_scale, full_scale - lsb)


def warm_up() -> None:
    """Compile (or load from numba's cache) the plant's kernels now.

    The device emulators run the plant in their threads; a first call there would compile
    ``advance`` while holding the GIL for tens of seconds, and every emulator in the process
    would miss its reply deadlines. :func:`sim.devices.rig.start_simulated_rig` calls this
    before it starts them (``rig run`` earlier, beside the fitter's warm-up). Cheap once done.
    """
    global _WARM
    if _WARM:
        return
    plant = PhysicsPlant()
    plant.set_current(0.5)
    plant.set_drive(0.005, 2.0, True)
    plant.run(plant.t + np.arange(1, 41) / 2000.0)
    plant.gas_force(0.001)
    _WARM = True


_WARM = False
