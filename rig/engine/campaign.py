"""A campaign in one call: the envelope checked, the plan made, the engine run."""

from __future__ import annotations

from collections.abc import Iterable

from drivers.protocols import Actuator, CoilSupply, Daq
from rig.core.config import Limits
from rig.core.sink import Sink
from rig.engine.acquisition import Pacer
from rig.engine.options import EngineOptions, Operator
from rig.engine.runner import Engine
from rig.engine.summary import RunSummary
from sequences.campaign import Campaign
from sequences.sequencer import ForceEstimate, PlanOptions, check_envelope, plan

__all__ = ["run_campaign"]


def run_campaign(
    campaign: Campaign,
    actuator: Actuator,
    daq: Daq,
    supply: CoilSupply,
    limits: Limits,
    sink: Sink,
    *,
    completed: Iterable[str] = (),
    options: EngineOptions | None = None,
    plan_options: PlanOptions | None = None,
    force_estimate: ForceEstimate | None = None,
    pacer: Pacer | None = None,
    operator: Operator | None = None,
) -> RunSummary:
    """Check the campaign against the envelope, then run it, leaving out ``completed`` tests.

    A campaign outside the envelope raises :class:`rig.core.errors.LimitError` before any device is
    touched (the sink is closed first).
    """
    try:
        check_envelope(campaign, limits, force_estimate, plan_options)
    except BaseException:
        sink.close()
        raise
    engine = Engine(actuator, daq, supply, limits, sink, options, pacer=pacer,
                    operator=operator)
    return engine.run(plan(campaign, skip=completed, options=plan_options))
