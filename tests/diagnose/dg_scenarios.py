"""Concealed-effect scenarios for the diagnosis tests and its benchmark.

Each scenario is a small campaign (3 currents x 3 frequencies, 3 recorded cycles, 1 kHz) simulated
by ``rig sim record``'s own code with one effect (or a pair, or none) switched on at a given
magnitude. The answer key (``true_*`` metadata, the effect settings) is used only to score the
diagnosis afterwards, never by it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

from rig.analysis.reversal import profile_at
from rig.diagnose.candidates import CANDIDATES
from rig.diagnose.candidates.reversal import TRAVELS_M
from sequences.campaign import Campaign
from sim.config import SimConfig
from sim.physics.config import PlantConfig
from sim.record import record_campaign

ROD_AREA = math.pi * 0.010**2 / 4.0
PISTON_AREA = math.pi * 0.038**2 / 4.0

# the settings of each effect: realistic (the simulated rig's defaults) and weaker
MAGNITUDES: dict[str, dict[str, dict[str, Any]]] = {
    "accumulator": {"realistic": {"pressure_bar": 20.0}, "weak": {"pressure_bar": 8.0}},
    "inertia": {"realistic": {"mass_kg": 3.0}, "weak": {"mass_kg": 1.0}},
    "friction": {"realistic": {"force_N": 30.0}, "weak": {"force_N": 12.0}},
    "thermal_drift": {"realistic": {}, "weak": {"viscosity_per_K": 0.01, "yield_per_K": 0.001}},
    "field_lag": {"realistic": {"time_constant_ms": 15.0}, "weak": {"time_constant_ms": 6.0}},
    "remanence": {"realistic": {"fraction": 0.05}, "weak": {"fraction": 0.02}},
    "compliance": {"realistic": {"stiffness_N_mm": 5000.0},
                   "weak": {"stiffness_N_mm": 15000.0}},
    "sensor_delay": {"realistic": {"delay_ms": 1.0}, "weak": {"delay_ms": 0.3}},
    "backlash": {"realistic": {"gap_mm": 0.2}, "weak": {"gap_mm": 0.08}},
    # the cap follows the gas charge: a higher charge clips less
    "cavitation": {"realistic": {}, "weak": {"__accumulator": {"pressure_bar": 21.5}}},
}

# the physics real dampers show (issue 12): realistic (the simulated rig's defaults) and weaker
STROKE_MAGNITUDES: dict[str, dict[str, dict[str, Any]]] = {
    "asymmetry": {"realistic": {},
                  "weak": {"yield_asymmetry": 0.07, "damping_asymmetry": 0.07}},
    "end_stop": {"realistic": {}, "weak": {"stiffness_N_mm": 50.0, "compression_mm": 23.5,
                                           "rebound_mm": 23.5}},
    "stroke_friction": {"realistic": {},
                        "weak": {"force_N": 10.0, "slope_N_mm": 0.4, "curvature_N_mm2": 0.015}},
    # the default profile (-150 N/A over 0.3 mm, gone by 0.5 mm: knots the diagnosis does not
    # use) and a weaker one of another shape
    "reversal_travel": {"realistic": {},
                        "weak": {"travel_mm": [0.0, 0.15, 0.25], "force_N": [0.0, 0.0, 0.0],
                                 "force_per_A_N": [-80.0, -80.0, 0.0]}},
}
ALL_MAGNITUDES = {**MAGNITUDES, **STROKE_MAGNITUDES}

# one effect at a magnitude or in a form outside both rows above (issue 12: the acceptance
# check uses other magnitudes and forms): key -> (effect, settings). Written in session 15
# before the method was changed on seeds 701/702; every other seed is unseen
OTHER_FORMS: dict[str, tuple[str, dict[str, Any]]] = {
    "accumulator 35 bar, tared, isothermal": (
        "accumulator", {"pressure_bar": 35.0, "tared": True, "polytropic_index": 1.0}),
    "inertia 8 kg": ("inertia", {"mass_kg": 8.0}),
    "friction 60 N, 3 mm/s": ("friction", {"force_N": 60.0, "smoothing_mm_s": 3.0}),
    "thermal 0.03/K, no thermocouple": (
        "thermal_drift", {"viscosity_per_K": 0.03, "record_temperature": False}),
    "field lag 30 ms": ("field_lag", {"time_constant_ms": 30.0}),
    "remanence 0.10": ("remanence", {"fraction": 0.10}),
    "compliance 2.5 kN/mm": ("compliance", {"stiffness_N_mm": 2500.0}),
    "low-pass 80 Hz": ("sensor_delay", {"mode": "lowpass", "cutoff_Hz": 80.0}),
    "delay 2.5 ms": ("sensor_delay", {"delay_ms": 2.5}),
    "gap 0.5 mm": ("backlash", {"gap_mm": 0.5}),
    "cavitation on rebound": ("cavitation", {"stroke": "rebound"}),
    "asymmetry 25 %, yield only": (
        "asymmetry", {"yield_asymmetry": 0.25, "damping_asymmetry": 0.0}),
    "end stop on compression only": ("end_stop", {"ends": "compression"}),
    "stroke friction falling, linear": (
        "stroke_friction", {"slope_N_mm": -1.2, "curvature_N_mm2": 0.0}),
    "reversal +200 N/A over 0.2 mm": (
        "reversal_travel", {"travel_mm": [0.0, 0.1, 0.2], "force_N": [0.0, 0.0, 0.0],
                            "force_per_A_N": [200.0, 200.0, 0.0]}),
}


@dataclass(frozen=True)
class Scenario:
    """Effects hidden in a campaign, and how the campaign runs."""

    effects: dict[str, dict[str, Any]]
    seed: int
    rate_hz: float = 1000.0
    record_cycles: int = 3
    label: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        """The hidden effects."""
        return tuple(sorted(self.effects))


def single(effect: str, magnitude: str, seed: int) -> Scenario:
    """One effect at one magnitude."""
    return Scenario({effect: dict(ALL_MAGNITUDES[effect][magnitude])}, seed,
                    label=f"{effect} ({magnitude}, seed {seed})")


def campaign(sc: Scenario, validation: bool = False) -> Campaign:
    """The campaign a scenario runs: field lag needs current steps, remanence a run order."""
    data: dict[str, Any] = {
        "name": "diagnose-validation" if validation else "diagnose-identification",
        "amplitude_mm": 25.4,
        "currents_A": [0.25, 0.75] if validation else [0.0, 0.5, 1.0],
        "frequencies_Hz": [1.5, 2.5] if validation else [1.0, 2.0, 3.0],
        "settle_cycles": 2, "record_cycles": sc.record_cycles, "cooling_pause_s": 10.0,
    }
    if "field_lag" in sc.effects:
        f = 2.0
        data["current_steps"] = [
            {"from_A": 0.0, "to_A": 1.0, "frequency_Hz": f, "duration_s": 1.5},
            {"from_A": 1.0, "to_A": 0.0, "frequency_Hz": f, "duration_s": 1.5},
        ]
        if validation:  # steady tests at the step frequency to interpolate between
            data["currents_A"] = [0.0, 0.5, 1.0]
            data["frequencies_Hz"] = [f]
            data["current_steps"] = [
                {"from_A": 0.0, "to_A": 0.5, "frequency_Hz": f, "duration_s": 1.5},
                {"from_A": 1.0, "to_A": 0.5, "frequency_Hz": f, "duration_s": 1.5}]
    if not validation:
        data.update(sc.extra)
    elif "cavitation" in sc.effects:  # a validation set must reach the cap to show it
        data["currents_A"] = [0.75, 1.0]
        data["frequencies_Hz"] = [2.5, 3.0]
    if "remanence" in sc.effects:
        data.update(order="reference", reference_every=2, reference_current_A=0.0,
                    reference_frequency_Hz=2.0 if not validation else 1.5)
        if validation:
            data["currents_A"] = [0.0, 0.5, 1.0]
    return Campaign.model_validate(data)


def sim_config(sc: Scenario) -> SimConfig:
    """The simulated rig with the scenario's effects on (other settings default)."""
    plant: dict[str, Any] = {}
    for name, settings in sc.effects.items():
        own = {k: v for k, v in settings.items() if not k.startswith("__")}
        plant[name] = {"enabled": True, **own}
        for k, v in settings.items():
            if k.startswith("__"):
                plant.setdefault(k[2:], {}).update(v)
    return SimConfig(seed=sc.seed, record={"sample_rate_Hz": sc.rate_hz},
                     plant=PlantConfig.model_validate(plant))


def record(sc: Scenario, out: Path, validation: bool = False) -> Path:
    """Simulate the scenario's campaign into ``out`` (a folder of recording CSVs)."""
    cfg = sim_config(sc)
    if validation:
        cfg = cfg.model_copy(update={"seed": sc.seed + 1000})
    record_campaign(campaign(sc, validation), cfg, out)
    if "end_stop" in sc.effects and not validation:
        # a stop is identifiable only beside tests that stop short of it: four tests at a
        # shorter stroke, in the same folder (files s001_..., after the campaign's own)
        short = campaign(sc).model_copy(update={
            "name": "diagnose-identification-short", "amplitude_mm": 14.0,
            "currents_A": [0.5, 1.0], "frequencies_Hz": [1.0, 3.0]})
        tmp = out / "_short"
        record_campaign(Campaign.model_validate(short.model_dump()),
                        cfg.model_copy(update={"seed": sc.seed + 2000}), tmp)
        for f in sorted(tmp.glob("*.csv")):
            if f.name != "index.csv":
                f.rename(out / f"s{f.name}")
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()
    return out


def truth(sc: Scenario) -> dict[str, dict[str, float]]:
    """The hidden parameters in the diagnosis' reported units (for scoring only)."""
    cfg = sim_config(sc).plant
    out: dict[str, dict[str, float]] = {}
    acc = cfg.accumulator
    pabs = (acc.pressure_bar + acc.atmosphere_bar) * 1e5
    V = acc.gas_volume_cm3 * 1e-6
    n = acc.polytropic_index
    for name in sc.effects:
        if name == "accumulator":
            out[name] = {"stiffness_N_mm": n * pabs * ROD_AREA**2 / V * 1e-3}
        elif name == "inertia":
            out[name] = {"mass_kg": cfg.inertia.mass_kg}
        elif name == "friction":
            out[name] = {"force_N": cfg.friction.force_N}
        elif name == "thermal_drift":
            out[name] = {"viscosity_per_K": cfg.thermal_drift.viscosity_per_K}
        elif name == "field_lag":
            out[name] = {"time_constant_ms": cfg.field_lag.time_constant_ms}
        elif name == "remanence":
            out[name] = {"fraction": cfg.remanence.fraction}
        elif name == "compliance":
            out[name] = {"stiffness_N_mm": cfg.compliance.stiffness_N_mm}
        elif name == "sensor_delay":
            out[name] = {"delay_ms": cfg.sensor_delay.delay_ms}
        elif name == "backlash":
            out[name] = {"gap_mm": cfg.backlash.gap_mm}
        elif name == "cavitation":
            pv = cfg.cavitation.vapour_pressure_bar * 1e5
            out[name] = {"cap_N": (pabs - pv) * (PISTON_AREA - ROD_AREA)}
        elif name == "asymmetry":
            out[name] = {"yield_asymmetry": cfg.asymmetry.yield_asymmetry,
                         "damping_asymmetry": cfg.asymmetry.damping_asymmetry}
        elif name == "end_stop":
            es = cfg.end_stop
            out[name] = {"compression_stiffness_N_mm": es.stiffness_N_mm,
                         "rebound_stiffness_N_mm": es.stiffness_N_mm,
                         "compression_contact_mm": es.compression_mm,
                         "rebound_contact_mm": es.rebound_mm}
        elif name == "stroke_friction":
            sf = cfg.stroke_friction
            out[name] = {"force_mid_stroke_N": sf.force_N, "slope_N_mm": sf.slope_N_mm,
                         "curvature_N_mm2": sf.curvature_N_mm2}
        elif name == "reversal_travel":
            rt = cfg.reversal_travel
            f = profile_at([v * 1e-3 for v in rt.travel_mm], rt.force_N, rt.force_per_A_N,
                           TRAVELS_M, 1.0)
            out[name] = {"rms_force_N": float(np.sqrt(np.mean(f**2)))}
    return out


# relative tolerances on the recovered parameters: (low, high) bounds of found / true
TOLERANCE: dict[str, tuple[str, float, float]] = {
    "accumulator": ("stiffness_N_mm", 0.85, 1.15),
    "inertia": ("mass_kg", 0.9, 1.1),
    "friction": ("force_N", 0.8, 1.2),
    # a weak drift over one analysed cycle, and the yield coefficient folded into this one
    "thermal_drift": ("viscosity_per_K", 0.7, 1.45),
    "field_lag": ("time_constant_ms", 0.8, 1.2),
    "remanence": ("fraction", 0.65, 1.35),
    # errors in variables (the rod velocity comes from differentiating the measured force)
    # bias the series stiffness high
    "compliance": ("stiffness_N_mm", 0.8, 2.0),
    "sensor_delay": ("delay_ms", 0.9, 1.1),
    # the unloaded rod creeps while the gap is open: the effective gap is longer or shorter
    "backlash": ("gap_mm", 0.6, 1.6),
    "cavitation": ("cap_N", 0.95, 1.05),
    "asymmetry": ("yield_asymmetry", 0.85, 1.15),
    # the contact point, the onset width and the stiffness trade off near the stroke ends (a
    # narrow valley the candidate follows with a Nelder-Mead search)
    "end_stop": ("compression_stiffness_N_mm", 0.85, 1.15),
    "stroke_friction": ("slope_N_mm", 0.8, 1.2),
    # the profile's RMS force over the first mm at 1 A (0.945x on seed 77 since the joint
    # Gauss-Newton steps with the per-test NVEP; 0.42x before, the NVEP's yield transition
    # holding part of it)
    "reversal_travel": ("rms_force_N", 0.8, 1.2),
}


# ---------------------------------------------------------------- physics outside the library
#: a force on the load cell: (t [s], x / X, v [m/s], current [A]) -> N
ForceLaw = Callable[[np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]


@dataclass(frozen=True)
class Outside:
    """Physics no candidate models, written onto an effect-free campaign's recordings.

    ``allowed``: the right answers, sets of names (sorted; ``()`` where naming nothing is
    right: the campaign cannot show it, or no smooth term can follow it); ``force`` adds to
    the load cell, ``position`` maps the true x / X to the recorded one (a sensor's
    nonlinearity).
    """

    what: str
    allowed: tuple[tuple[str, ...], ...]
    force: ForceLaw | None = None
    position: Callable[[np.ndarray], np.ndarray] | None = None

    def verdict(self, named: Sequence[str], beside: str | None = None) -> str:
        """``right`` (an allowed set), ``missed`` (fewer names than a right answer holds and
        none it lacks: not false, the campaign may not show it) or ``false`` (a name that is
        not this physics).

        ``beside``: an effect hidden in the campaign too: the right answers are the allowed
        sets with it added (or, where a set holds a candidate that contains it, such as a
        friction along the stroke a constant one, that set alone); one of the two alone is
        ``missed`` (before session 18: ``false`` unless it was the hidden one).
        """
        got = tuple(sorted(named))
        right = set(self.allowed)
        if beside is not None:
            wider = {c.name for c in CANDIDATES if beside in c.generalizes}
            right = {tuple(sorted({*a, beside})) for a in self.allowed} | {
                a for a in self.allowed if wider & set(a)}
        if got in right:
            return "right"
        return "missed" if any(set(got) < set(a) for a in right) else "false"


def _tanh(v: np.ndarray, width: float) -> np.ndarray:
    return np.asarray(np.tanh(v / width))


#: the damping of OUTSIDE_FORMS["taper"], growing towards the stroke ends (a tapered bypass):
#: c (x / X)^2 v [N s/m]
TAPER_NS_M = 300.0
VERDICTS = ("right", "missed", "reported", "false")  # reported: missed, said not separable


def tally(verdicts: Sequence[str]) -> dict[str, int]:
    """How many of each :meth:`Outside.verdict`."""
    return {v: sum(x == v for x in verdicts) for v in VERDICTS}


# session 16: written before the method was changed; the changes were made on effect-free seeds
# 821-823 (the ripple's false mass was seen on 823); 824-825 first run on the final code
OUTSIDE_FORMS: dict[str, Outside] = {
    "orifice": Outside("turbulent orifice damping 400 N s^2/m^2 v|v|", (("unexplained",),),
                       force=lambda t, xn, v, cur: 400.0 * v * np.abs(v)),
    "taper": Outside(f"damping growing to the stroke ends {TAPER_NS_M:g} N s/m (x/X)^2 v",
                     (("unexplained",),), force=lambda t, xn, v, cur: TAPER_NS_M * xn**2 * v),
    "breakaway": Outside("40 N breakaway friction fading over 20 mm/s (Stribeck)",
                         (("friction",), ("reversal_travel",), ("unexplained",)),
                         force=lambda t, xn, v, cur: 40.0 * _tanh(v, 0.002)
                         * np.exp(-np.abs(v) / 0.02)),
    "current spring": Outside("a spring growing with the current 60 N I x/X",
                              (("unexplained",),), force=lambda t, xn, v, cur: 60.0 * cur * xn),
    "LVDT cubic": Outside("position sensor 1.5 % nonlinear at the range ends",
                          ((), ("unexplained",)), position=lambda xn: xn + 0.015 * xn**3),
    # (x / X) * 25.4 mm: the campaign's stroke
    "ripple": Outside("15 N ripple of 5 mm pitch along the stroke", ((), ("unexplained",)),
                      force=lambda t, xn, v, cur: 15.0 * np.sin(2 * np.pi * xn * 25.4 / 5.0)),
    "mains hum": Outside("5 N of 50 Hz on the force channel", ((),),
                         force=lambda t, xn, v, cur: 5.0 * np.sin(2 * np.pi * 50.0 * t + 0.3)),
    "V bearing": Outside("bearing friction 30 N |x|/X", (("stroke_friction",), ("unexplained",)),
                         force=lambda t, xn, v, cur: 30.0 * np.abs(xn) * _tanh(v, 0.001)),
    "yield along stroke": Outside(
        "yield force 80 N I (x/X)^2 (field not uniform): on one stroke a force of the speed",
        ((), ("stroke_friction",), ("unexplained",)),
        force=lambda t, xn, v, cur: 80.0 * cur * xn**2 * _tanh(v, 0.02)),
    "current friction": Outside("seal friction (10 + 30 I) N", (("friction",), ("unexplained",)),
                                force=lambda t, xn, v, cur: (10.0 + 30.0 * cur) * _tanh(v, 0.001)),
}


#: the foreign campaigns' stroke (amplitude) [m], for forces written in metres
FOREIGN_STROKE_M = 25.4e-3


def _gas_spring(xn: np.ndarray, p0_pa: float, v0_m3: float, n: float) -> np.ndarray:
    """A tared polytropic gas spring on a 12.7 mm rod: ``p0 A ((V0 / (V0 - A x))^n - 1)``."""
    area = math.pi * 0.25 * 12.7e-3**2
    return np.asarray(p0_pa * area * ((v0_m3 / (v0_m3 - area * xn * FOREIGN_STROKE_M)) ** n
                                      - 1.0))


def _stop(xn: np.ndarray, k_n_m: float, at: float, w: float) -> np.ndarray:
    """A rebound stop from ``at`` of the stroke, ``k`` [N/m], smooth onset ``w`` of it."""
    z = (-xn - at) / w
    return np.asarray(-k_n_m * w * FOREIGN_STROKE_M * np.logaddexp(0.0, z))


def series_spring(k_n_m: float) -> DamperMotion:
    """The damper behind a series stiffness: ``x_d = x_a - F / k``, ``v_d = v_a - dF/dt / k``."""
    def motion(t: np.ndarray, x: np.ndarray, v: np.ndarray,
               F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dt = float(np.median(np.diff(t)))
        w = max(5, round(0.008 / dt) | 1)
        Fdot = savgol_filter(F, w, 3, deriv=1, delta=dt, mode="interp")
        return x - F / k_n_m, v - Fdot / k_n_m
    return motion


def freeplay(gap_m: float) -> DamperMotion:
    """The damper behind a freeplay: a play operator of half the gap (no motion in the gap)."""
    def motion(t: np.ndarray, x: np.ndarray, v: np.ndarray,
               F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = 0.5 * gap_m
        xd = np.empty_like(x)
        p = x[0]
        for _ in range(2):  # periodic: the second pass starts from the first's end
            for i, xi in enumerate(x):
                p = min(max(p, xi - h), xi + h)
                xd[i] = p
        return xd, np.gradient(xd, t)
    return motion


# session 18: named physics written as forces onto another plant's campaigns (its own effect
# hidden beside), at magnitudes and in forms the foreign set does not use; the answer is the
# campaign's effect and this one (or a candidate containing both)
NAMED_FORCES: dict[str, Outside] = {
    "friction": Outside("seal friction 30 N, 2 mm/s", (("friction",),),
                        force=lambda t, xn, v, cur: 30.0 * _tanh(v, 0.002)),
    "accumulator": Outside("tared gas spring 30 bar, 20 cm^3, n 1.1", (("accumulator",),),
                           force=lambda t, xn, v, cur: _gas_spring(xn, 30e5, 20e-6, 1.1)),
    "inertia": Outside("moving mass 9 kg", (("inertia",),),
                       force=lambda t, xn, v, cur: 9.0 * np.gradient(v, t)),
    # every foreign test is at one stroke, where a stop is not told apart from other forces at
    # the stroke reversals (EndStop.blocked): the open-world term, near the ends, is right too
    "end_stop": Outside("rebound stop 60 N/mm from 90 % of the stroke, onset 2 %",
                        (("end_stop",), ("unexplained",)),
                        force=lambda t, xn, v, cur: _stop(xn, 60e3, 0.9, 0.02)),
    "stroke_friction": Outside("seal friction (25 + 20 x/X) N, 1 mm/s", (("stroke_friction",),),
                               force=lambda t, xn, v, cur: (25.0 + 20.0 * xn) * _tanh(v, 0.001)),
}


#: the damper's motion from the drive's (x about mid-stroke and v, fitted sinusoid) and the
#: recorded force: (t, x, v, F) -> (x, v), for a force written into a plant whose effect moves
#: the damper apart from the drive
DamperMotion = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                        tuple[np.ndarray, np.ndarray]]


def inject(src: Path, dst: Path, force: ForceLaw | None = None,
           position: Callable[[np.ndarray], np.ndarray] | None = None,
           damper: DamperMotion | None = None, force_delay_s: float = 0.0) -> Path:
    """Copy the recording CSVs of ``src`` into ``dst`` with ``force`` / ``position`` applied.

    x / X is the recorded position about the stroke's middle over the test amplitude; v the
    drive's velocity (the sinusoid at the test frequency fitted to the recorded x, so no
    sensor noise is differentiated), in m/s. The campaign index is copied as it is.
    ``damper``: the force acts at the damper's motion instead (a series spring or a freeplay
    between it and the drive); ``force_delay_s``: the force channel is that late (the force is
    written as the delayed channel would record it).
    """
    dst.mkdir()
    for f in sorted(src.glob("*.csv")):
        lines = f.read_text().splitlines()
        head = [ln for ln in lines if ln.startswith("#")]
        cols = lines[len(head)].split(",")
        if "F_N" not in cols or "t_s" not in cols:
            (dst / f.name).write_text(f.read_text())
            continue
        data = np.array([[float(v) for v in ln.split(",")] for ln in lines[len(head) + 1:]])
        meta = {ln[1:].split("=")[0].strip(): ln.split("=", 1)[1].strip() for ln in head}
        t = data[:, cols.index("t_s")]
        x = data[:, cols.index("x_mm")] * 1e-3
        X = float(meta["amplitude_mm"]) * 1e-3
        xmid = 0.5 * (x.max() + x.min())
        w = 2.0 * np.pi * float(meta["frequency_Hz"])
        basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
        a, b, _c = np.linalg.lstsq(basis, x, rcond=None)[0]
        v = w * (a * np.cos(w * t) - b * np.sin(w * t))
        xn = (x - xmid) / X
        if damper is not None:
            xd, v = damper(t, a * np.sin(w * t) + b * np.cos(w * t), v,
                           data[:, cols.index("F_N")])
            xn = xd / X
        if force is not None:
            added = force(t, xn, v, float(meta["current_A"]))
            if force_delay_s:
                added = np.interp(t - force_delay_s, t, added)
            data[:, cols.index("F_N")] += added
        if position is not None:
            data[:, cols.index("x_mm")] = (xmid + X * position(xn)) * 1e3
        body = "\n".join(",".join(f"{q:.9g}" for q in row) for row in data)
        (dst / f.name).write_text("\n".join([*head, lines[len(head)]]) + "\n" + body + "\n")
    return dst
