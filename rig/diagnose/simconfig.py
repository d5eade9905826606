"""Between the diagnosis and the simulated rig's config (``sim.config.SimConfig``).

* :func:`effects_from_sim` and :func:`sim_coordinates` read a sim config: its enabled effects
  in the diagnosis model's terms, and the NVEP a test's current and frequency give (the
  ``--against`` baseline);
* :func:`nvep_laws` fits the simulated rig's parameter laws ``P(I, f) = (P_0A + (P_1A - P_0A)
  s(I)) (f / f_ref)^e`` to the per-test NVEP fits;
* :func:`write_sim_config` writes a sim config TOML with those laws and the accepted effects,
  so ``rig sim record`` reproduces the recordings (``--write-sim``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from rig.analysis import reversal
from rig.core.errors import ConfigError, InputError
from rig.core.files import replace_atomically
from rig.diagnose.cases import Case

Array = np.ndarray

NVEP_SI = ("Kve", "Cve", "Cvi", "Fc", "vy", "eps_y", "eps_c")
P_ATM = 1.01325e5


def _areas(cfg: Any) -> tuple[float, float]:
    d = cfg.plant.damper
    rod = math.pi * (d.rod_diameter_mm * 1e-3) ** 2 / 4.0
    piston = math.pi * (d.bore_mm * 1e-3) ** 2 / 4.0
    return rod, piston


def saturation(current_a: float, i_sat: float) -> float:
    """``s(I) = tanh(|I| / I_sat) / tanh(1 A / I_sat)`` (the simulated rig's law)."""
    return math.tanh(abs(current_a) / i_sat) / math.tanh(1.0 / i_sat)


def sim_coordinates(cfg: Any, case: Case) -> Array:
    """The NVEP coordinates the sim config's laws give at a test's current, frequency, temperature.

    Raises :class:`ConfigError` when the config's damper model is not NVEP.
    """
    d = cfg.plant.damper
    if d.model != "nvep":
        raise ConfigError(f"--against: the damper model is '{d.model}'; the diagnosis compares "
                          "against an NVEP damper only")
    cur = case.current_a or 0.0
    s = saturation(cur, d.current_saturation_A)
    ff = case.frequency_hz / d.frequency_ref_Hz
    vals = {}
    for name in NVEP_SI:
        law = getattr(d.nvep, name)
        vals[name] = (law.at_0A + (law.at_1A - law.at_0A) * s) * ff**law.freq_exp
    th = cfg.plant.thermal_drift
    T = case.metadata.get("temperature_C")
    if th.enabled and isinstance(T, int | float) and math.isfinite(T):
        dT = float(T) - th.reference_C
        for name in ("Cve", "Cvi"):
            vals[name] *= math.exp(-th.viscosity_per_K * dT)
        for name in ("Kve", "Fc"):
            vals[name] *= 1.0 - th.yield_per_K * dT
    return np.array([vals["Kve"], vals["Cve"], vals["Cvi"], vals["Fc"], math.log(vals["vy"]),
                     math.log(vals["eps_y"]), math.log(vals["eps_c"]), 0.0])


def effects_from_sim(cfg: Any) -> dict[str, dict[str, float]]:
    """The sim config's enabled effects that act within a steady test, in model terms (SI)."""
    p = cfg.plant
    rod, piston = _areas(cfg)
    out: dict[str, dict[str, float]] = {}
    acc = p.accumulator
    pabs = (acc.pressure_bar + acc.atmosphere_bar) * 1e5
    V = acc.gas_volume_cm3 * 1e-6
    n = acc.polytropic_index
    if acc.enabled:
        out["accumulator"] = {"k": n * pabs * rod**2 / V,
                              "k2": n * (n + 1) / 2 * pabs * rod**3 / V**2}
    if p.inertia.enabled:
        out["inertia"] = {"m": p.inertia.mass_kg}
    if p.friction.enabled:
        out["friction"] = {"Fs": p.friction.force_N, "vs": p.friction.smoothing_mm_s * 1e-3}
    if p.compliance.enabled:
        out["compliance"] = {"c": 1.0 / (p.compliance.stiffness_N_mm * 1e3)}
    if p.asymmetry.enabled:
        out["asymmetry"] = {"ay": p.asymmetry.yield_asymmetry,
                            "ac": p.asymmetry.damping_asymmetry, "a": 0.0}
    es = p.end_stop
    if es.enabled:
        k = es.stiffness_N_mm * 1e3
        out["end_stop"] = {"kc": k if es.ends != "rebound" else 0.0,
                           "kr": k if es.ends != "compression" else 0.0,
                           "xc": es.compression_mm * 1e-3, "xr": es.rebound_mm * 1e-3,
                           "w": es.onset_mm * 1e-3}
    sf = p.stroke_friction
    if sf.enabled:
        out["stroke_friction"] = {"F0": sf.force_N, "F1": sf.slope_N_mm * 1e3,
                                  "F2": sf.curvature_N_mm2 * 1e6, "vs": sf.smoothing_mm_s * 1e-3}
    sd = p.sensor_delay
    if sd.enabled:
        if sd.mode == "delay":
            out["sensor_delay"] = {"d": sd.delay_ms * 1e-3, "tau": 0.0}
        else:
            out["sensor_delay"] = {"d": 0.0, "tau": 1.0 / (2 * math.pi * sd.cutoff_Hz)}
    if p.backlash.enabled:
        out["backlash"] = {"b": p.backlash.gap_mm * 1e-3}
    cav = p.cavitation
    if cav.enabled:
        pv = cav.vapour_pressure_bar * 1e5
        side = 1.0 if cav.stroke == "compression" else -1.0
        area = piston - rod if side > 0 else piston
        out["cavitation"] = {"cap": (pabs - pv) * area, "kappa": rod / V, "side": side}
    rt = p.reversal_travel
    if rt.enabled:
        # the simulator's profile read at the diagnosis' knots (exact when they coincide)
        kn = np.array(reversal.KNOTS_M[:-1])
        sim_knots = [v * 1e-3 for v in rt.travel_mm]
        f0 = reversal.profile_at(sim_knots, rt.force_N, rt.force_per_A_N, kn, 0.0)
        f1 = reversal.profile_at(sim_knots, rt.force_N, rt.force_per_A_N, kn, 1.0) - f0
        out["reversal_travel"] = {
            **{k: float(v) for k, v in zip(reversal.keys(False), f0, strict=True)},
            **{k + " I": float(v) for k, v in zip(reversal.keys(False), f1, strict=True)}}
    ow = getattr(p, "unexplained", None)
    if ow is not None and ow.enabled and ow.terms_N:
        out["unexplained"] = {**{k: float(v) for k, v in ow.terms_N.items()},
                              "x_ref": ow.x_ref_mm * 1e-3, "v_ref": ow.v_ref_mm_s * 1e-3}
    return out


# ----------------------------------------------------------------------------- laws


def nvep_laws(
    cases: Sequence[Case], q: Sequence[Array], i_sat: float = 0.8, f_ref: float = 2.0
) -> dict[str, dict[str, float]]:
    """Fit ``(at_0A, at_1A, freq_exp)`` of every NVEP parameter to the per-test fits.

    Relative least squares; parameters that must stay positive (vy, eps_y, eps_c) are floored.
    Tests without a known current are left out.
    """
    rows = [(c.current_a, c.frequency_hz, qq) for c, qq in zip(cases, q, strict=True)
            if c.current_a is not None]
    if len(rows) < 3:
        raise InputError("--write-sim: at least three tests with a known current are needed to "
                         "fit the parameter laws")
    s = np.array([saturation(float(r[0] or 0.0), i_sat) for r in rows])
    lf = np.log(np.array([r[1] for r in rows]) / f_ref)
    vals = np.array([np.concatenate([r[2][:4], np.exp(r[2][4:7])]) for r in rows])
    out: dict[str, dict[str, float]] = {}
    for k, name in enumerate(NVEP_SI):
        y = vals[:, k]
        scale = max(float(np.median(np.abs(y))), 1e-12)

        def resid(p: Array, y: Array = y, scale: float = scale) -> Array:
            return ((p[0] + (p[1] - p[0]) * s) * np.exp(p[2] * lf) - y) / scale

        lo_i, hi_i = int(np.argmin(s)), int(np.argmax(s))
        p0 = np.array([y[lo_i], y[hi_i], 0.0])
        res = least_squares(resid, p0, method="lm") if len(y) > 3 else None
        p = res.x if res is not None and res.success else p0
        a0, a1, fe = float(p[0]), float(p[1]), float(p[2])
        if name in ("vy", "eps_y", "eps_c"):
            a0, a1 = max(a0, 1e-4), max(a1, 1e-4)
        out[name] = {"at_0A": a0, "at_1A": a1, "freq_exp": fe}
    return out


# ----------------------------------------------------------------------------- writing


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"non-finite value {v} in the sim config")
        return repr(float(f"{v:.8g}"))
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(float(e)) for e in v) + "]"
    return '"' + str(v).replace('"', '\\"') + '"'


def sim_tables(
    effects: Mapping[str, Mapping[str, float]], laws: Mapping[str, Mapping[str, float]],
    offsets_n: Sequence[float], heat_unit: str, seed: int, sample_rate_hz: float | None,
    lag_ms: float | None = None, remanence: float | None = None,
) -> dict[str, dict[str, Any]]:
    """The sim config's tables (name -> keys) for the fitted laws and the accepted effects."""
    rod = math.pi * 0.010**2 / 4.0
    piston = math.pi * 0.038**2 / 4.0
    t: dict[str, dict[str, Any]] = {"": {"seed": seed}}
    if sample_rate_hz:
        t["record"] = {"sample_rate_Hz": float(sample_rate_hz)}
    for name, law in laws.items():
        t[f"plant.damper.nvep.{name}"] = dict(law)
    gas: dict[str, Any] = {}
    if "accumulator" in effects:
        from rig.diagnose.candidates.linear import gas_from_spring

        a = effects["accumulator"]
        g = gas_from_spring(a["k"], a.get("k2", 0.0), rod, kappa=a.get("kappa", 0.0),
                            n=a.get("n", 1.4))
        preload = g["pressure_bar"] * 1e5 * rod
        off = float(np.median(offsets_n)) if len(offsets_n) else 0.0
        gas = {"enabled": True, "pressure_bar": max(g["pressure_bar"], 0.1),
               "gas_volume_cm3": g["gas_volume_cm3"], "polytropic_index": g["polytropic_index"],
               # the recordings' offsets show whether the load cell saw the gas preload
               "tared": not (0.5 * preload <= off <= 1.5 * preload)}
    if "cavitation" in effects:
        c = effects["cavitation"]
        side = c.get("side", 1.0)
        area = piston - rod if side > 0 else piston
        pabs = c["cap"] / area
        kappa = c.get("kappa", 0.0)
        t["plant.cavitation"] = {"enabled": True,
                                 "stroke": "compression" if side > 0 else "rebound"}
        if not gas:
            gas = {"enabled": False}
            gas["pressure_bar"] = max(pabs / 1e5 - P_ATM / 1e5, 0.1)
            if kappa > rod / 1e-3:
                gas["gas_volume_cm3"] = rod / kappa * 1e6
    if gas:
        t["plant.accumulator"] = gas
    if "inertia" in effects:
        t["plant.inertia"] = {"enabled": True, "mass_kg": effects["inertia"]["m"]}
    if "friction" in effects:
        f = effects["friction"]
        t["plant.friction"] = {"enabled": True, "force_N": f["Fs"],
                               "smoothing_mm_s": f["vs"] * 1e3}
    if "thermal_drift" in effects:
        th = effects["thermal_drift"]
        scale = 1.0 if heat_unit == "K" else 600.0  # per joule x the default heat capacity
        t["plant.thermal_drift"] = {"enabled": True, "viscosity_per_K": th["beta"] * scale,
                                    "yield_per_K": th.get("alpha", 0.0) * scale}
    if "compliance" in effects:
        t["plant.compliance"] = {"enabled": True,
                                 "stiffness_N_mm": 1.0 / effects["compliance"]["c"] * 1e-3}
    if "sensor_delay" in effects:
        sd = effects["sensor_delay"]
        if sd.get("d", 0.0) > 0:
            t["plant.sensor_delay"] = {"enabled": True, "mode": "delay",
                                       "delay_ms": sd["d"] * 1e3}
        else:
            t["plant.sensor_delay"] = {"enabled": True, "mode": "lowpass",
                                       "cutoff_Hz": 1.0 / (2 * math.pi * sd["tau"])}
    if "backlash" in effects:
        t["plant.backlash"] = {"enabled": True, "gap_mm": effects["backlash"]["b"] * 1e3}
    if "unexplained" in effects:
        import json

        from rig.analysis.terms import known_term

        u = effects["unexplained"]
        t["plant.unexplained"] = {"enabled": True, "x_ref_mm": u["x_ref"] * 1e3,
                                  "v_ref_mm_s": u["v_ref"] * 1e3}
        # TOML keys of the terms quoted (they hold spaces, ^, |, @)
        t["plant.unexplained.terms_N"] = {json.dumps(k): float(v) for k, v in u.items()
                                          if known_term(k)}
    t.update(_stroke_tables(effects))
    if lag_ms is not None:
        t["plant.field_lag"] = {"enabled": True, "time_constant_ms": lag_ms}
    if remanence is not None:
        t["plant.remanence"] = {"enabled": True, "fraction": remanence}
    return t


def _stroke_tables(effects: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, Any]]:
    """The sim config's tables of asymmetry, end stops and friction along the stroke."""
    t: dict[str, dict[str, Any]] = {}
    if "asymmetry" in effects:
        a = effects["asymmetry"]
        t["plant.asymmetry"] = {"enabled": True,
                                "yield_asymmetry": a.get("ay", 0.0) + a.get("a", 0.0),
                                "damping_asymmetry": a.get("ac", 0.0) + a.get("a", 0.0)}
    if "end_stop" in effects:
        e = effects["end_stop"]
        kc, kr = e.get("kc", 0.0), e.get("kr", 0.0)
        # the sim config has one stiffness: the stiffer stop's, the other end off unless both
        both = kc > 0 and kr > 0
        t["plant.end_stop"] = {
            "enabled": True, "stiffness_N_mm": 0.5 * (kc + kr) * 1e-3 if both else
            max(kc, kr) * 1e-3,
            "compression_mm": e.get("xc", 1.0) * 1e3, "rebound_mm": e.get("xr", 1.0) * 1e3,
            "onset_mm": e.get("w", 1e-3) * 1e3,
            "ends": "both" if both else ("compression" if kc > 0 else "rebound")}
    if "stroke_friction" in effects:
        f = effects["stroke_friction"]
        t["plant.stroke_friction"] = {"enabled": True, "force_N": max(f.get("F0", 0.0), 0.0),
                                      "slope_N_mm": f.get("F1", 0.0) * 1e-3,
                                      "curvature_N_mm2": f.get("F2", 0.0) * 1e-6,
                                      "smoothing_mm_s": f.get("vs", 1e-3) * 1e3}
    if "reversal_travel" in effects:
        at_0a, per_a = reversal.knot_forces(effects["reversal_travel"])
        t["plant.reversal_travel"] = {
            "enabled": True, "travel_mm": [k * 1e3 for k in reversal.KNOTS_M],
            "force_N": at_0a, "force_per_A_N": per_a}
    return t


def format_toml(tables: Mapping[str, Mapping[str, Any]], header: str = "") -> str:
    """TOML text of flat tables (``""`` is the root)."""
    lines = [f"# {ln}" for ln in header.splitlines()] if header else []
    root = tables.get("", {})
    for k, v in root.items():
        lines.append(f"{k} = {_fmt(v)}")
    for name, keys in tables.items():
        if name == "":
            continue
        lines.append("")
        lines.append(f"[{name}]")
        for k, v in keys.items():
            lines.append(f"{k} = {_fmt(v)}")
    return "\n".join(lines) + "\n"


def write_sim_config(path: str | Path, text: str, force: bool = False) -> None:
    """Write the config (refusing to overwrite unless ``force``), then validate it by loading."""
    from sim.config import load_sim_config

    p = Path(path)
    if p.exists() and not force:
        raise InputError(f"{path}: already exists (use --force to overwrite)")

    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")
        load_sim_config(tmp)

    replace_atomically(p, write)
