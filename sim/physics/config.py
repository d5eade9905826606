"""Configuration of the plant (``[plant]`` of a sim config): damper model, effects, sensors.

Every quantity carries its unit in its key (``gap_mm``, ``mass_kg``, ``pressure_bar``); the plant
converts to SI. Each optional effect has its own table with ``enabled`` (default ``false``) and
physically sensible defaults, so ``enabled = true`` in ``[plant.friction]`` switches on 30 N of seal
friction. ``docs/physics.md`` gives every equation.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

EFFECTS: tuple[str, ...] = (
    "accumulator", "inertia", "friction", "thermal_drift", "field_lag", "remanence",
    "compliance", "sensor_delay", "backlash", "cavitation", "asymmetry", "end_stop",
    "stroke_friction", "reversal_travel", "unexplained",
)

DamperModel = Literal["nvep", "hysteretic_biviscous", "bouc_wen"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Law(_Strict):
    """A damper parameter as a smooth function of coil current and frequency.

    ``P(I, f) = (at_0A + (at_1A - at_0A) s(I)) (f / f_ref)^freq_exp`` with the magnetic
    saturation ``s(I) = tanh(I / I_sat) / tanh(1 A / I_sat)`` (so ``s(0) = 0``, ``s(1 A) = 1``).
    Values are in the parameter's SI unit (N, m, s).
    """

    at_0A: float = Field(allow_inf_nan=False)
    at_1A: float = Field(allow_inf_nan=False)
    freq_exp: float = Field(default=0.0, allow_inf_nan=False)


def _law(a0: float, a1: float, fe: float = 0.0) -> Law:
    return Law(at_0A=a0, at_1A=a1, freq_exp=fe)


class NvepLaws(_Strict):
    """NVEP parameters (eqs 15-23): Kve N/m, Cve and Cvi N s/m, Fc N, vy, eps_y, eps_c m/s."""

    Kve: Law = Field(default_factory=lambda: _law(5.0e3, 3.0e4, 0.2))
    Cve: Law = Field(default_factory=lambda: _law(1.0e3, 3.0e3, -0.3))
    Cvi: Law = Field(default_factory=lambda: _law(1.0e3, 2.7e3, -0.1))
    Fc: Law = Field(default_factory=lambda: _law(60.0, 1450.0, 0.05))
    vy: Law = Field(default_factory=lambda: _law(0.020, 0.030, 0.5))
    eps_y: Law = Field(default_factory=lambda: _law(0.004, 0.005))
    eps_c: Law = Field(default_factory=lambda: _law(0.003, 0.004))


class HystereticBiviscousLaws(_Strict):
    """Hysteretic biviscous parameters (eqs 13-14): Fy N, Cpo and Cpr N s/m, v0 m/s."""

    Fy: Law = Field(default_factory=lambda: _law(70.0, 1500.0, 0.05))
    Cpo: Law = Field(default_factory=lambda: _law(1.0e3, 2.7e3, -0.1))
    Cpr: Law = Field(default_factory=lambda: _law(8.0e3, 5.0e4, -0.2))
    v0: Law = Field(default_factory=lambda: _law(0.004, 0.010, 0.3))


class BoucWenLaws(_Strict):
    """Modified Bouc-Wen parameters (Spencer et al. 1997, converted to SI and to 0-1 A)."""

    alpha: Law = Field(default_factory=lambda: _law(1.4e4, 1.70e5))
    beta: Law = Field(default_factory=lambda: _law(3.63e6, 3.63e6))
    gamma: Law = Field(default_factory=lambda: _law(3.63e6, 3.63e6))
    A: Law = Field(default_factory=lambda: _law(301.0, 301.0))
    n: Law = Field(default_factory=lambda: _law(2.0, 2.0))
    c0: Law = Field(default_factory=lambda: _law(2.1e3, 2.9e3, -0.1))
    c1: Law = Field(default_factory=lambda: _law(2.83e4, 2.90e4))
    k0: Law = Field(default_factory=lambda: _law(4.69e3, 4.69e3))
    k1: Law = Field(default_factory=lambda: _law(500.0, 500.0))
    x0: Law = Field(default_factory=lambda: _law(0.0, 0.0))


class DamperConfig(_Strict):
    """The MR damper: force model, its parameter laws, and the geometry the effects use."""

    model: DamperModel = "nvep"
    current_saturation_A: float = Field(default=0.8, gt=0)
    frequency_ref_Hz: float = Field(default=2.0, gt=0)
    bore_mm: float = Field(default=38.0, gt=0)
    rod_diameter_mm: float = Field(default=10.0, gt=0)
    nvep: NvepLaws = Field(default_factory=NvepLaws)
    hysteretic_biviscous: HystereticBiviscousLaws = Field(default_factory=HystereticBiviscousLaws)
    bouc_wen: BoucWenLaws = Field(default_factory=BoucWenLaws)

    @model_validator(mode="after")
    def _check(self) -> DamperConfig:
        if self.rod_diameter_mm >= self.bore_mm:
            raise ValueError("field 'rod_diameter_mm': must be smaller than bore_mm")
        nv = self.nvep
        for name in ("vy", "eps_y", "eps_c"):
            law: Law = getattr(nv, name)
            if min(law.at_0A, law.at_1A) <= 0:
                raise ValueError(f"field 'nvep.{name}': at_0A and at_1A must be > 0 (m/s)")
        hb = self.hysteretic_biviscous
        for end in ("at_0A", "at_1A"):
            if getattr(hb.Cpr, end) <= getattr(hb.Cpo, end):
                raise ValueError(f"field 'hysteretic_biviscous.Cpr': {end} must exceed Cpo's "
                                 "(preyield damping above postyield, eq 12)")
        bw = self.bouc_wen
        for end in ("at_0A", "at_1A"):
            if getattr(bw.c0, end) + getattr(bw.c1, end) <= 0:
                raise ValueError(f"field 'bouc_wen.c1': c0 + c1 must be > 0 ({end})")
        return self


class ActuatorConfig(_Strict):
    """The dyno actuator: position servo following the commanded sine.

    ``mode = "ideal"`` follows the command exactly (with the amplitude ramp); ``"servo"`` runs a
    proportional position loop with velocity feed-forward, a first-order servo-valve, a valve
    velocity limit and the load-flow force capability ``v = v_cmd sqrt(1 - F/F_stall)``.
    """

    mode: Literal["servo", "ideal"] = "servo"
    bandwidth_Hz: float = Field(default=20.0, gt=0)
    velocity_feedforward: float = Field(default=1.0, ge=0, le=1.5)
    valve_bandwidth_Hz: float = Field(default=100.0, gt=0)
    max_velocity_mm_s: float = Field(default=1000.0, gt=0)
    stall_force_N: float = Field(default=25000.0, gt=0)
    ramp_cycles: float = Field(default=1.0, ge=0)


class CoilConfig(_Strict):
    """The damper coil on its supply: ``L dI/dt = V - R I`` with ``V = R I_cmd`` limited."""

    resistance_Ohm: float = Field(default=5.0, gt=0)
    inductance_H: float = Field(default=0.1, ge=0)
    compliance_voltage_V: float = Field(default=12.0, gt=0)


class LvdtConfig(_Strict):
    """Displacement transducer: white noise, ADC over +-range with ``bits`` (0 = no ADC)."""

    noise_mm: float = Field(default=0.005, ge=0)
    range_mm: float = Field(default=50.0, gt=0)
    bits: int = Field(default=16, ge=0, le=32)


class LoadCellConfig(_Strict):
    """Load cell: white noise, ADC over +-range with ``bits`` (0 = no ADC)."""

    noise_N: float = Field(default=2.0, ge=0)
    range_N: float = Field(default=10000.0, gt=0)
    bits: int = Field(default=16, ge=0, le=32)


class CurrentSensorConfig(_Strict):
    """Coil current monitor: white noise, ADC over +-range with ``bits`` (0 = no ADC)."""

    noise_A: float = Field(default=0.002, ge=0)
    range_A: float = Field(default=5.0, gt=0)
    bits: int = Field(default=16, ge=0, le=32)


class ThermocoupleConfig(_Strict):
    """Damper body thermocouple: white noise, readings rounded to ``resolution_C`` (0 = none)."""

    noise_C: float = Field(default=0.05, ge=0)
    resolution_C: float = Field(default=0.01, ge=0)


class SensorsConfig(_Strict):
    """Sensor noise and quantisation; ``enabled = false`` gives the exact plant values."""

    enabled: bool = True
    lvdt: LvdtConfig = Field(default_factory=LvdtConfig)
    load_cell: LoadCellConfig = Field(default_factory=LoadCellConfig)
    current: CurrentSensorConfig = Field(default_factory=CurrentSensorConfig)
    thermocouple: ThermocoupleConfig = Field(default_factory=ThermocoupleConfig)


class AccumulatorConfig(_Strict):
    """Nitrogen accumulator: gas force ``(p(x) - p_atm) A_rod``, ``p V^n`` constant.

    The gas data are also what :class:`CavitationConfig` works from, enabled or not.
    """

    enabled: bool = False
    pressure_bar: float = Field(default=20.0, gt=0, description="gauge charge at mid-stroke")
    gas_volume_cm3: float = Field(default=20.0, gt=0, description="gas volume at mid-stroke")
    polytropic_index: float = Field(default=1.4, ge=1.0, le=1.67)
    atmosphere_bar: float = Field(default=1.01325, gt=0)
    tared: bool = False


class InertiaConfig(_Strict):
    """Moving mass between the load cell and the damper piston."""

    enabled: bool = False
    mass_kg: float = Field(default=3.0, gt=0)


class FrictionConfig(_Strict):
    """Seal Coulomb friction ``Fs tanh(v / v_s)``, independent of current."""

    enabled: bool = False
    force_N: float = Field(default=30.0, ge=0)
    smoothing_mm_s: float = Field(default=1.0, gt=0)


class ThermalDriftConfig(_Strict):
    """Lumped heat balance ``C dT/dt = F v - G (T - T_amb)``; viscosity and yield fall with T."""

    enabled: bool = False
    ambient_C: float = 25.0
    initial_C: float | None = None
    reference_C: float = 25.0
    heat_capacity_J_K: float = Field(default=600.0, gt=0)
    cooling_W_K: float = Field(default=1.5, ge=0)
    viscosity_per_K: float = Field(default=0.02, ge=0)
    yield_per_K: float = Field(default=0.002, ge=0)
    record_temperature: bool = True


class FieldLagConfig(_Strict):
    """First-order (eddy current) lag of the field behind the coil current."""

    enabled: bool = False
    time_constant_ms: float = Field(default=15.0, gt=0)


class RemanenceConfig(_Strict):
    """Remanent magnetisation: an equivalent current ``fraction x peak`` at zero coil current."""

    enabled: bool = False
    fraction: float = Field(default=0.05, ge=0, lt=1)
    decay_s: float = Field(default=0.0, ge=0, description="0: the remanence persists")


class ComplianceConfig(_Strict):
    """Series stiffness of the fixture and load cell between actuator and damper."""

    enabled: bool = False
    stiffness_N_mm: float = Field(default=5000.0, gt=0)


class SensorDelayConfig(_Strict):
    """Force channel lagging the displacement: pure delay or first-order low-pass."""

    enabled: bool = False
    mode: Literal["delay", "lowpass"] = "delay"
    delay_ms: float = Field(default=1.0, ge=0)
    cutoff_Hz: float = Field(default=150.0, gt=0)


class BacklashConfig(_Strict):
    """Freeplay in the fixture: no force is transmitted over ``gap_mm`` of relative travel."""

    enabled: bool = False
    gap_mm: float = Field(default=0.2, gt=0)
    contact_stiffness_N_mm: float = Field(default=1.0e5, gt=0)


class UnexplainedConfig(_Strict):
    """The open-world term ``rig diagnose`` reports (``sim.physics.unexplained``).

    ``terms_N`` maps library terms (``rig.diagnose.openworld``) to their coefficients [N];
    ``x_ref_mm`` and ``v_ref_mm_s`` are the campaign scales of the terms marked ``@``.
    """

    enabled: bool = False
    terms_N: dict[str, float] = Field(default_factory=dict)
    x_ref_mm: float = Field(default=25.0, gt=0)
    v_ref_mm_s: float = Field(default=100.0, gt=0)

    @model_validator(mode="after")
    def _check_terms(self) -> UnexplainedConfig:
        from rig.analysis.terms import known_term

        bad = [k for k in self.terms_N if not known_term(k)]
        if bad:
            raise ValueError(f"field 'unexplained.terms_N': unknown term {bad[0]!r}")
        return self


class ReversalTravelConfig(_Strict):
    """A force over the travel since the last velocity reversal (``rig.analysis.reversal``).

    In the direction of motion, piecewise linear through ``force_N[j] + force_per_A_N[j] I`` at
    the travels ``travel_mm[j]`` since the reversal (increasing, from 0), zero from the last
    travel on (its forces must be 0). The default: the yield force 150 N/A short over the first
    0.3 mm after every reversal, recovered by 0.5 mm (the fluid re-forming its chains after the
    flow reverses). Added on the load cell's signal, as the diagnosis models it.
    """

    enabled: bool = False
    travel_mm: list[float] = Field(default_factory=lambda: [0.0, 0.05, 0.3, 0.5])
    force_N: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    force_per_A_N: list[float] = Field(default_factory=lambda: [-150.0, -150.0, -150.0, 0.0])

    @model_validator(mode="after")
    def _check_profile(self) -> ReversalTravelConfig:
        s = self.travel_mm
        if len(s) < 2 or s[0] != 0.0 or any(not b > a for a, b in itertools.pairwise(s)):
            raise ValueError("field 'reversal_travel.travel_mm': expected two or more travels, "
                             "increasing from 0")
        for name in ("force_N", "force_per_A_N"):
            vals = getattr(self, name)
            if len(vals) != len(s):
                raise ValueError(f"field 'reversal_travel.{name}': expected {len(s)} values "
                                 "(one per travel_mm)")
            if not all(math.isfinite(v) for v in vals) or vals[-1] != 0.0:
                raise ValueError(f"field 'reversal_travel.{name}': expected finite forces, "
                                 "0 at the last travel (the profile's end)")
        return self


class CavitationConfig(_Strict):
    """Force saturation when the low-pressure chamber reaches vapour pressure."""

    enabled: bool = False
    vapour_pressure_bar: float = Field(default=0.03, ge=0)
    softness_N: float = Field(default=20.0, gt=0)
    stroke: Literal["compression", "rebound"] = "compression"


class AsymmetryConfig(_Strict):
    """Compression and rebound differ: the fluid force x ``(1 + a sgn v)`` (yield and viscous).

    A single-rod damper's valve pressure acts on the full piston in one stroke and on the
    annulus in the other, so both parts of the force differ by about the same ratio; the two
    coefficients may also be set apart (a check valve in one stroke, say).
    """

    enabled: bool = False
    yield_asymmetry: float = Field(default=0.15, gt=-0.9, lt=0.9,
                                   description="a: yield force x (1 + a) in compression, "
                                               "x (1 - a) in rebound")
    damping_asymmetry: float = Field(default=0.15, gt=-0.9, lt=0.9,
                                     description="the same for the viscous part")


class EndStopConfig(_Strict):
    """Bump stops near the stroke ends: a stiff spring beyond ``position_mm`` with a smooth onset.

    ``F = k w softplus((x - x_c) / w)`` past the compression stop's contact point ``x_c`` and
    ``-k w softplus((-x - x_r) / w)`` past the rebound stop's (``w`` the onset width).
    """

    enabled: bool = False
    compression_mm: float = Field(default=22.0, gt=0,
                                  description="contact point of the compression stop (from "
                                              "mid-stroke)")
    rebound_mm: float = Field(default=22.0, gt=0,
                              description="contact point of the rebound stop (from mid-stroke)")
    stiffness_N_mm: float = Field(default=150.0, gt=0)
    onset_mm: float = Field(default=1.0, gt=0, description="width of the smooth onset")
    ends: Literal["both", "compression", "rebound"] = "both"


class StrokeFrictionConfig(_Strict):
    """Seal friction varying along the stroke (side load, seal wear).

    ``max(F0 + F1 x + F2 x^2, 0) tanh(v / v_s)``: unlike ``friction``, not the same everywhere.
    """

    enabled: bool = False
    force_N: float = Field(default=20.0, ge=0, description="F0, at mid-stroke")
    slope_N_mm: float = Field(default=0.8, description="F1")
    curvature_N_mm2: float = Field(default=0.03, description="F2")
    smoothing_mm_s: float = Field(default=1.0, gt=0)


class SolverConfig(_Strict):
    """Integration: the largest internal step (samples are split into substeps)."""

    max_step_us: float = Field(default=250.0, gt=0, le=10000)


class PlantConfig(_Strict):
    """Plant settings: the damper, the dyno around it, its sensors and the optional effects."""

    damper: DamperConfig = Field(default_factory=DamperConfig)
    actuator: ActuatorConfig = Field(default_factory=ActuatorConfig)
    coil: CoilConfig = Field(default_factory=CoilConfig)
    sensors: SensorsConfig = Field(default_factory=SensorsConfig)
    accumulator: AccumulatorConfig = Field(default_factory=AccumulatorConfig)
    inertia: InertiaConfig = Field(default_factory=InertiaConfig)
    friction: FrictionConfig = Field(default_factory=FrictionConfig)
    thermal_drift: ThermalDriftConfig = Field(default_factory=ThermalDriftConfig)
    field_lag: FieldLagConfig = Field(default_factory=FieldLagConfig)
    remanence: RemanenceConfig = Field(default_factory=RemanenceConfig)
    compliance: ComplianceConfig = Field(default_factory=ComplianceConfig)
    sensor_delay: SensorDelayConfig = Field(default_factory=SensorDelayConfig)
    backlash: BacklashConfig = Field(default_factory=BacklashConfig)
    cavitation: CavitationConfig = Field(default_factory=CavitationConfig)
    unexplained: UnexplainedConfig = Field(default_factory=UnexplainedConfig)
    asymmetry: AsymmetryConfig = Field(default_factory=AsymmetryConfig)
    end_stop: EndStopConfig = Field(default_factory=EndStopConfig)
    stroke_friction: StrokeFrictionConfig = Field(default_factory=StrokeFrictionConfig)
    reversal_travel: ReversalTravelConfig = Field(default_factory=ReversalTravelConfig)
    solver: SolverConfig = Field(default_factory=SolverConfig)

    @model_validator(mode="after")
    def _check_gas(self) -> PlantConfig:
        acc = self.accumulator
        rod_area = math.pi * (self.damper.rod_diameter_mm * 1e-3) ** 2 / 4
        if acc.gas_volume_cm3 * 1e-6 <= rod_area * 0.2:
            raise ValueError("field 'accumulator.gas_volume_cm3': too small for the rod volume "
                             "displaced over a 0.2 m stroke")
        return self

    def enabled_effects(self) -> tuple[str, ...]:
        """Names of the effects switched on, in :data:`EFFECTS` order."""
        return tuple(e for e in EFFECTS if getattr(self, e).enabled)

    def with_effects(self, names: Iterable[str]) -> PlantConfig:
        """A copy with exactly the named effects on (their other settings kept)."""
        wanted = set(names)
        unknown = sorted(wanted - set(EFFECTS))
        if unknown:
            raise ValueError(f"unknown effect(s) {', '.join(unknown)} "
                             f"(expected some of {', '.join(EFFECTS)})")
        update = {
            e: getattr(self, e).model_copy(update={"enabled": e in wanted}) for e in EFFECTS
        }
        return self.model_copy(update=update)


def parse_effects(text: str) -> tuple[str, ...]:
    """Parse ``--effects``: ``none``, ``all``, or a comma-separated list of effect names."""
    text = text.strip()
    if text in ("", "none"):
        return ()
    if text == "all":
        return EFFECTS
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in EFFECTS]
    if unknown:
        raise ValueError(f"unknown effect(s) {', '.join(unknown)} "
                         f"(expected 'all', 'none' or some of {', '.join(EFFECTS)})")
    return names
