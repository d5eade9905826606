"""The candidate library: one model per effect, with physically bounded shared parameters.

Every candidate is fitted on top of the current model (the NVEP refitted per test, plus the
effects accepted so far); :mod:`rig.diagnose.profile` holds the profile numerics they share.

* :mod:`~rig.diagnose.candidates.base`: the :class:`Candidate` base and its :class:`Param`;
* :mod:`~rig.diagnose.candidates.fitting`: closed-form quadratic forms and grids of refits;
* :mod:`~rig.diagnose.candidates.linear`: inertia, gas spring, seal friction, heating;
* :mod:`~rig.diagnose.candidates.grid`: force-channel lag, compliance, freeplay, cavitation;
* :mod:`~rig.diagnose.candidates.stroke`: asymmetry, end stops, friction along the stroke;
* :mod:`~rig.diagnose.candidates.reversal`: a force localised in the travel since a reversal;
* :mod:`~rig.diagnose.candidates.between`: field lag, remanence, thermal drift between tests.
"""

from __future__ import annotations

from rig.diagnose.candidates.base import Candidate, Param
from rig.diagnose.candidates.between import (
    BETWEEN_CANDIDATES,
    BetweenCandidate,
    BetweenInput,
    BetweenResult,
    FieldLag,
    Remanence,
    ThermalDriftBetween,
)
from rig.diagnose.candidates.grid import Backlash, Cavitation, Compliance, SensorDelay
from rig.diagnose.candidates.linear import (
    Accumulator,
    Friction,
    Inertia,
    ThermalDrift,
    gas_from_spring,
)
from rig.diagnose.candidates.reversal import ReversalTravel
from rig.diagnose.candidates.stroke import Asymmetry, EndStop, StrokeFriction

#: the per-test candidates, in the order they are tried
CANDIDATES: tuple[type[Candidate], ...] = (
    Accumulator, Inertia, Friction, StrokeFriction, ThermalDrift, Asymmetry, EndStop, Compliance,
    SensorDelay, Backlash, Cavitation, ReversalTravel,
)

__all__ = [
    "BETWEEN_CANDIDATES",
    "CANDIDATES",
    "Accumulator",
    "Asymmetry",
    "Backlash",
    "BetweenCandidate",
    "BetweenInput",
    "BetweenResult",
    "Candidate",
    "Cavitation",
    "Compliance",
    "EndStop",
    "FieldLag",
    "Friction",
    "Inertia",
    "Param",
    "Remanence",
    "ReversalTravel",
    "SensorDelay",
    "StrokeFriction",
    "ThermalDrift",
    "ThermalDriftBetween",
    "gas_from_spring",
]
