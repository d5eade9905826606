"""The open-world term of ``rig diagnose`` as a plant effect (``[plant.unexplained]``).

``rig diagnose --write-sim`` writes the sparse force it reported as ``unexplained`` (terms of the
test's normalised kinematics and of the campaign's, coefficients in newtons; see
``rig.diagnose.openworld``) so that ``rig sim record`` reproduces it. The force is added on the
load cell's signal, as the diagnosis models it (an additive force the per-test NVEP does not
take up), from the actuator's position and velocity, the coil current and the commanded drive
amplitude and frequency.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from sim.physics.config import UnexplainedConfig

Array = np.ndarray


def force(cfg: UnexplainedConfig, x_m: Array, v_m_s: Array, current_a: Array,
          amplitude_m: float, frequency_hz: float) -> Array:
    """The term's force [N] on samples of one block (zero while the drive is at rest)."""
    if not cfg.enabled or not cfg.terms_N or amplitude_m <= 0 or frequency_hz <= 0:
        return np.zeros_like(x_m)
    from rig.analysis.terms import term_columns

    keys = list(cfg.terms_N)
    refs: Mapping[str, float] = {"x_ref": cfg.x_ref_mm * 1e-3, "v_ref": cfg.v_ref_mm_s * 1e-3}
    Z = term_columns(keys, x_m, v_m_s, current_a, amplitude_m, frequency_hz, refs)
    return Z @ np.array([cfg.terms_N[k] for k in keys])
