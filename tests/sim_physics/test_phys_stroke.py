"""The stroke effects of the simulated plant: asymmetry, end stops, friction along the stroke.

Exact plants (no sensor noise, ideal actuator) driven by a sine; each effect's force is the
difference to the same run with the effect off, checked against its equation (docs/physics.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from phys_helpers import AMP, config, sine, steady

from sim.physics.config import PlantConfig, parse_effects


def _softplus(z: np.ndarray) -> np.ndarray:
    return np.maximum(z, 0.0) + np.log1p(np.exp(-np.abs(z)))


def test_the_new_effects_are_names_of_sim_record() -> None:
    assert parse_effects("asymmetry,end_stop,stroke_friction") == (
        "asymmetry", "end_stop", "stroke_friction")
    cfg = PlantConfig().with_effects(["end_stop"])
    assert cfg.enabled_effects() == ("end_stop",)


def test_asymmetry_scales_the_yield_and_viscous_parts_by_stroke() -> None:
    freq = 2.0
    off = sine(config(), current=0.8, freq=freq)
    on = sine(config(("asymmetry",), asymmetry={"yield_asymmetry": 0.2,
                                                "damping_asymmetry": 0.1}),
              current=0.8, freq=freq)
    late = steady(on, freq, 1.0)
    v = on.trace.v_d
    # the ideal actuator follows the same motion: the fluid forces differ only by the effect
    F0, F1 = off.trace.F_fluid, on.trace.F_fluid
    fast = late & (np.abs(v) > 0.05)  # post-yield: the yield part is +-Fc, the viscous part C v
    ratio = F1[fast] / F0[fast]
    comp, reb = ratio[v[fast] > 0], ratio[v[fast] < 0]
    # each part scaled by its own factor: the ratio lies between the two factors
    assert np.all((comp > 1.1 - 1e-9) & (comp < 1.2 + 1e-9))
    assert np.all((reb > 0.8 - 1e-9) & (reb < 0.9 + 1e-9))
    # compression stronger, by the yield factor at high force
    assert float(np.max(F1[late])) > 1.1 * float(np.max(F0[late]))
    assert float(np.min(F1[late])) > 0.85 * float(np.min(F0[late]))


def test_end_stops_engage_only_beyond_their_contact_points() -> None:
    freq = 1.0
    es = {"compression_mm": 22.0, "rebound_mm": 20.0, "stiffness_N_mm": 150.0, "onset_mm": 1.0}
    off = sine(config(), current=0.3, freq=freq)
    on = sine(config(("end_stop",), end_stop=es), current=0.3, freq=freq)
    x = on.trace.x_d
    dF = on.trace.F - off.trace.F
    w = 1e-3
    expect = 150e3 * w * (_softplus((x - 22e-3) / w) - _softplus((-x - 20e-3) / w))
    assert np.max(np.abs(dF - expect)) < 1e-6 * 150e3 * AMP
    assert np.allclose(on.trace.F_gas, expect, rtol=0, atol=1e-9)
    # about the spring k (x - x_c) well past contact: 510 N at +25.4 mm, 810 N at -25.4 mm
    assert float(np.max(dF)) == pytest.approx(150.0 * 3.4 + 150.0 * math.log1p(math.exp(-3.4)),
                                              rel=2e-3)
    assert float(np.min(dF)) == pytest.approx(-150.0 * 5.4, rel=2e-3)
    mid = np.abs(x) < 12e-3  # 8 onset widths short of the nearer stop: e^-8 of k w
    assert np.max(np.abs(dF[mid])) < 0.1
    one = sine(config(("end_stop",), end_stop={**es, "ends": "compression"}), current=0.3,
               freq=freq)
    assert float(np.min(one.trace.F - off.trace.F)) > -1e-6


def test_stroke_friction_varies_along_the_stroke() -> None:
    sf = {"force_N": 20.0, "slope_N_mm": 0.8, "curvature_N_mm2": 0.03, "smoothing_mm_s": 1.0}
    off = sine(config(), current=0.0, freq=2.0)
    on = sine(config(("stroke_friction",), stroke_friction=sf), current=0.0, freq=2.0)
    x, v = on.trace.x_d, on.trace.v_d
    dF = on.trace.F - off.trace.F
    amp = 20.0 + 0.8e3 * x + 0.03e6 * x * x
    assert np.max(np.abs(dF - amp * np.tanh(v / 1e-3))) < 1e-9
    assert np.allclose(dF, on.trace.F_friction, rtol=0, atol=1e-9)
    moving = np.abs(v) > 0.01
    ends = moving & (np.abs(x) > 0.95 * AMP)
    # about 59 N at the compression end, 19 N at the extension end
    assert np.all(np.abs(dF[ends & (x > 0)]) > 55.0)
    assert np.all(np.abs(dF[ends & (x < 0)]) < 22.0)
