"""The report's fixed choices: its sections, the paper's figure numbers, thresholds."""

from __future__ import annotations

import numpy as np

Array = np.ndarray

#: Sections of every report, in order (each is a level-2 heading of report.md).
SECTIONS = (
    "Summary",
    "Measured hysteresis cycles (Fig. 2)",
    "Equivalent viscous damping (Fig. 3)",
    "Complex stiffness (Fig. 4)",
    "Identified parameters (Figs. 8, 9)",
    "Model reconstructions (Figs. 10-13)",
    "Identification errors (Figs. 14, 15)",
    "Fitting cost (Table 3)",
    "Validation (Figs. 16-19)",
    "Campaign record",
    "Not drawn",
)

MODEL_FIGURE = {"bingham": "10", "biviscous": "11", "hysteretic_biviscous": "12", "nvep": "13",
                "bouc_wen": "13b"}
# A damping error below this (a fraction: 0.01 %) for every test and model is numerical noise
# of the energy balance, not a result: its bar chart (Figs. 14, 18) is not drawn.
NOISE_DAMPING_ERROR = 1e-4
PAPER_FREQUENCY_HZ = 2.0  # the paper's Figs. 2, 10-13 and Table 3 are at 2.00 Hz
ZERO_FIELD_A = 0.01  # |I| below this is the zero-field (Newtonian) case
CURRENT_TOL_A = 0.025  # a requested current matches a test within this

# display scale and unit of each SI parameter unit in the figures
_DISPLAY: dict[str, tuple[float, str]] = {
    "N s/m": (1e-3, "kN s/m"), "N/m": (1e-3, "kN/m"), "m/s": (1e3, "mm/s"), "N": (1.0, "N"),
    "1/m^2": (1e-6, "1/mm²"), "m": (1e3, "mm"), "1": (1.0, "-"),
}


