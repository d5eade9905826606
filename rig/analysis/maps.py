"""Parameter maps over current x frequency and the validation study (paper section XI).

The identified parameters of a model are gathered per (current, frequency) and interpolated in 2-D
to offset conditions (linear on a Delaunay triangulation of the scaled plane, which is exact on a
full grid and also serves scattered tests). Predicted cycles are compared with measured ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import LinearNDInterpolator

from rig.analysis.fitting import equivalent_damping, force_error
from rig.analysis.models import MODELS
from rig.analysis.pipeline import TestAnalysis
from rig.core.errors import AnalysisError

Array = np.ndarray


@dataclass
class ParameterMap:
    """Identified parameters of one model as functions of current [A] and frequency [Hz]."""

    model: str
    currents: Array
    frequencies: Array
    values: dict[str, Array]

    @staticmethod
    def from_tests(tests: Sequence[TestAnalysis], model: str) -> ParameterMap:
        """Gather the converged fits of ``model`` from tests with a known current.

        The current axis is the commanded current (``TestAnalysis.current_setpoint_a``), so a
        0 A test measured at -1e-4 A still lies on the identified grid.
        """
        pts = [
            (t.current_setpoint_a, t.frequency_hz, t.fits[model].params)
            for t in tests
            if t.current_setpoint_a is not None and model in t.fits and t.fits[model].converged
        ]
        if len(pts) < 3:
            raise AnalysisError(
                f"a parameter map of '{model}' needs at least 3 identified tests with a known "
                f"current; have {len(pts)}"
            )
        names = MODELS[model].params
        return ParameterMap(
            model,
            np.array([p[0] for p in pts], dtype=float),
            np.array([p[1] for p in pts], dtype=float),
            {k: np.array([p[2][k] for p in pts], dtype=float) for k in names},
        )

    def _scaled(self, i: Array, f: Array) -> Array:
        si = float(np.ptp(self.currents)) or 1.0
        sf = float(np.ptp(self.frequencies)) or 1.0
        return np.column_stack([(i - self.currents.min()) / si, (f - self.frequencies.min()) / sf])

    def predict(self, current_a: float, frequency_hz: float) -> dict[str, float]:
        """Parameters interpolated to (current, frequency); raises outside the identified range.

        Linear on a Delaunay triangulation of the scaled plane; when every identified test has
        the same frequency (or current) the map is one-dimensional and interpolates along the
        other axis alone.
        """
        i_span = float(np.ptp(self.currents))
        f_span = float(np.ptp(self.frequencies))
        out: dict[str, float] = {}
        for k, vals in self.values.items():
            if f_span == 0.0 or i_span == 0.0:
                axis, at = (self.currents, current_a) if f_span == 0.0 else (
                    self.frequencies, frequency_hz)
                other, other_at = (self.frequencies, frequency_hz) if f_span == 0.0 else (
                    self.currents, current_a)
                if not math.isclose(other_at, float(other[0]), rel_tol=0.01, abs_tol=1e-3):
                    val = math.nan
                else:
                    order = np.argsort(axis)
                    xs, ys = axis[order], vals[order]
                    val = float(np.interp(at, xs, ys)) if xs[0] <= at <= xs[-1] else math.nan
            else:
                pts = self._scaled(self.currents, self.frequencies)
                q = self._scaled(np.array([current_a]), np.array([frequency_hz]))
                try:
                    val = float(LinearNDInterpolator(pts, vals)(q)[0])
                except (ValueError, RuntimeError) as err:  # Qhull: degenerate point sets
                    raise AnalysisError(
                        f"the identified conditions cannot be triangulated ({err})") from None
            if not math.isfinite(val):
                raise AnalysisError(
                    f"({current_a:g} A, {frequency_hz:g} Hz) lies outside the identified range "
                    f"({self.currents.min():g}-{self.currents.max():g} A, "
                    f"{self.frequencies.min():g}-{self.frequencies.max():g} Hz)"
                )
            out[k] = val
        return out


@dataclass(frozen=True)
class Prediction:
    """A validation test predicted from interpolated parameters."""

    source: str
    model: str
    current_a: float
    frequency_hz: float
    params: dict[str, float]
    force_error: float
    damping_error: float

    def to_json(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "source": self.source, "model": self.model, "current_A": self.current_a,
            "frequency_Hz": self.frequency_hz, "params": self.params,
            "force_error": self.force_error, "damping_error": self.damping_error,
        }


def predict_test(pmap: ParameterMap, test: TestAnalysis) -> Prediction:
    """Predict a measured test from the map and score it (eq 27 and the damping error).

    The force offset is not physics (a load-cell tare differs from test to test), so the
    prediction is re-tared: its mean over the whole cycles is set to the measured mean.
    """
    current = test.current_setpoint_a
    if current is None:
        raise AnalysisError(f"{test.source}: the current is unknown, so it cannot be predicted")
    p = pmap.predict(current, test.frequency_hz)
    Fhat = MODELS[pmap.model].force(test.motion, p)
    Fhat = Fhat + float(np.mean(test.F) - np.mean(Fhat))
    ceq_hat = equivalent_damping(test.motion, Fhat, test.frequency_hz, test.linear.amplitude_m)
    ceq = test.linear.Ceq_Ns_m
    return Prediction(
        test.source, pmap.model, current, test.frequency_hz, p,
        force_error(test.F, Fhat), abs(ceq_hat - ceq) / abs(ceq) if ceq else math.nan,
    )
