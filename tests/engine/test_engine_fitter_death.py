"""Issue 13 item 2: a fitter worker that dies is noticed at once; no unfitted test is complete.

The worker process is really killed (SIGKILL, as the out-of-memory killer does) at a chosen
cycle of a chosen test, on the simulated rig through the real drivers.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from pathlib import Path

import pytest
from engine_helpers import campaign, run_on_sim

from rig.core.records import CycleRecord
from rig.core.sink import BaseSink
from rig.engine import EngineOptions, ProcessFitter
from rig.log import open_log

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]  # on the device emulators


class KillFitter(BaseSink):
    """SIGKILLs the fitter worker process at the n-th recorded cycle of the campaign (once)."""

    def __init__(self, at_cycle: int) -> None:
        self.at = at_cycle
        self.seen = 0
        self.killed: int | None = None

    def on_cycle(self, cycle: CycleRecord) -> None:
        self.seen += 1
        if self.seen == self.at and self.killed is None:
            (worker,) = [p for p in multiprocessing.active_children()
                         if p.name == "online-fitter"]
            assert worker.pid is not None
            os.kill(worker.pid, signal.SIGKILL)
            worker.join(10)
            self.killed = worker.pid


def test_a_dead_worker_process_reports_how_it_died() -> None:
    fitter = ProcessFitter(("bingham",))
    try:
        assert fitter.dead() is None
        assert fitter.pid is not None
        os.kill(fitter.pid, signal.SIGKILL)
        fitter._proc.join(10)
        why = fitter.dead()
        assert why is not None and f"pid {fitter.pid}" in why and "SIGKILL" in why
    finally:
        fitter.close()


def _options(on_trip: str = "stop") -> EngineOptions:
    return EngineOptions(fitter="process", heartbeat_timeout_s=3.0, handle_sigint=False,
                         on_trip=on_trip)  # type: ignore[arg-type]


def test_a_killed_worker_stops_the_test_safely_and_it_is_not_complete(tmp_path: Path) -> None:
    camp = campaign()
    ids = [t.test_id for t in camp.tests()]
    killer = KillFitter(at_cycle=4)  # test 2, its first recorded cycle
    run = run_on_sim(tmp_path, camp, options=_options(), extra_sinks=[killer])
    assert run.error is None and killer.killed is not None
    s = run.summary
    assert s.outcome == "stopped", s.reason
    assert f"pid {killer.killed}) died: killed by SIGKILL" in s.reason
    assert s.completed == ids[:1] and s.incomplete == ids[1:2]
    assert run.state.safe, run.state
    with open_log(run.log_path) as r:
        assert r.completed_ids() == (ids[0],)
        assert len(r.test(ids[0]).fits()) == 3
        (att,) = r.attempts()
        assert att.test_id == ids[1]
        assert [e.kind for e in att.events()][-2:] == ["fault", "safe_state"]


# The restart of a dead fitter and the retry that completes: tests/engine/test_engine_logic.py
# (test_a_dead_fitter_stops_the_test_and_a_retry_gets_a_new_one), on the fakes.
