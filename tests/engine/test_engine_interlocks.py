"""Every interlock trips on the simulated rig and leaves it safe: the emulators' own state is
checked afterwards (coil setpoint 0 A and output off, drive stopped and disabled, DAQ stopped),
and the trip is in the log with its reason."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from engine_helpers import campaign, recalibrated, rig_config, run_on_sim

from rig.core.records import CycleRecord
from rig.core.sink import BaseSink
from rig.log import open_log
from sim.config import SimConfig

pytestmark = [pytest.mark.timeout(90), pytest.mark.slow]  # on the device emulators


def sim_with(**sections: Any) -> SimConfig:
    return SimConfig.model_validate(sections)


class SlowSink(BaseSink):
    """Stalls the engine's thread on one cycle (a hung display, a swapped-out process...)."""

    def __init__(self, on_cycle: int, seconds: float) -> None:
        self.at = on_cycle
        self.seconds = seconds
        self.seen = 0

    def on_cycle(self, cycle: CycleRecord) -> None:
        self.seen += 1
        if self.seen == self.at:
            time.sleep(self.seconds)


@dataclass
class Case:
    kind: str                     # event kind expected: trip or fault
    limit: str | None             # data["limit"] of a trip
    words: tuple[str, ...]        # in the message
    camp: dict[str, Any] = field(default_factory=dict)
    sim: dict[str, Any] = field(default_factory=dict)
    limits: dict[str, float] = field(default_factory=dict)
    watchdog_s: float = 3.0
    driver: Any = None
    slow: tuple[int, float] | None = None
    fault_code: int = 0


ONE_TEST = dict(currents_A=[1.0], frequencies_Hz=[3.0], settle_cycles=2, record_cycles=8)

CASES = {
    "force": Case("trip", "force", ("force", "max_force_N = 1500"),
                  camp=ONE_TEST, limits=dict(max_force_N=1500.0)),
    "stroke": Case("trip", "stroke", ("stroke", "max_stroke_mm = 27"),
                   camp=ONE_TEST, limits=dict(max_stroke_mm=27.0),
                   driver=lambda c: recalibrated(c, "x_m", offset=3e-3)),  # LVDT off by 3 mm
    "current": Case("trip", "current", ("current", "max_current_A = 1.2"),
                    camp=ONE_TEST, limits=dict(max_current_A=1.2),
                    driver=lambda c: recalibrated(c, "I_A", gain_factor=1.5)),  # reads 50 % high
    "temperature": Case("trip", "temperature", ("temperature", "max_temperature_C = 80"),
                        camp=dict(ONE_TEST, record_cycles=30),
                        sim=dict(plant=dict(thermal_drift=dict(enabled=True, initial_C=78.0))),
                        limits=dict(max_temperature_C=80.0)),
    "lost_frames": Case("trip", "lost_frames", ("lost frames", "max_lost_frames = 10"),
                        camp=ONE_TEST,
                        sim=dict(devices=dict(daq=dict(faults=dict(
                            drop_frames=list(range(6000, 6020))))))),
    "drive_fault": Case("fault", None, ("actuator fault", "drive fault 2", "overload"),
                        camp=ONE_TEST, fault_code=2,
                        sim=dict(devices=dict(actuator=dict(faults=dict(
                            fault_at_start=1, fault_after_start_s=2.0, fault_code=2))))),
    # the supply trips at its first error-queue poll after the ramp (command 26)
    "supply_fault": Case("fault", None, ("supply fault", "301", "Coil open circuit"),
                         camp=dict(ONE_TEST, record_cycles=40),
                         sim=dict(devices=dict(supply=dict(faults=dict(
                             fault_after_commands=25))))),
    "daq_stall": Case("fault", None, ("DAQ", "no complete frame"), camp=ONE_TEST,
                      sim=dict(devices=dict(daq=dict(faults=dict(stall_at_frame=6000,
                                                                 stall_s=0.8))))),
    "heartbeat": Case("trip", "heartbeat", ("heartbeat", "watchdog timeout 0.5 s"),
                      camp=ONE_TEST, watchdog_s=0.5, slow=(2, 1.0), fault_code=3),
}


@pytest.mark.parametrize("name", list(CASES))
def test_interlock_trips_and_leaves_the_rig_safe(name: str, tmp_path: Path) -> None:
    case = CASES[name]
    camp = campaign(**case.camp)
    extra = [SlowSink(*case.slow)] if case.slow else []
    run = run_on_sim(tmp_path, camp, sim=sim_with(**case.sim),
                     config=rig_config(watchdog_timeout_s=case.watchdog_s, **case.limits),
                     driver_config=case.driver, extra_sinks=extra)
    assert run.error is None, run.error
    s = run.summary
    assert s.outcome == "stopped", (s.outcome, s.reason)
    stops = s.trips
    assert len(stops) == 1
    ev = stops[0]
    assert ev.kind == case.kind, ev
    if case.limit is not None:
        assert ev.data["limit"] == case.limit
    for w in case.words:
        assert w in ev.message, ev.message
    tid = camp.tests()[0].test_id
    assert ev.test_id == tid  # it happened during the test
    assert s.completed == [] and s.incomplete == [tid]
    # the devices themselves are safe
    st = run.state
    assert st.safe, st
    assert st.drive_fault_code == case.fault_code
    assert st.errors == []
    if name == "supply_fault":
        assert st.supply_tripped
    # the log: no complete test, the attempt kept with the trip and the confirmed safe state
    with open_log(run.log_path) as r:
        assert r.completed_ids() == ()
        (att,) = r.attempts()
        assert att.test_id == tid and not att.complete
        kinds = [e.kind for e in att.events()]
        assert case.kind in kinds and "safe_state" in kinds
        safe = next(e for e in att.events() if e.kind == "safe_state")
        assert safe.data["confirmed"] is True
        logged = next(e for e in att.events() if e.kind == case.kind)
        assert logged.message == ev.message
    if case.limit in ("force", "current", "temperature", "lost_frames", "stroke") and \
            "value" in ev.data:
        assert ev.data["value"] > ev.data["threshold"]


def test_trip_values_are_the_measured_ones(tmp_path: Path) -> None:
    """The force trip reports the block's peak force, which the log holds in its raw data."""
    camp = campaign(**ONE_TEST)
    run = run_on_sim(tmp_path, camp, config=rig_config(max_force_N=1500.0))
    ev = run.summary.trips[0]
    with open_log(run.log_path) as r:
        raw = r.attempts()[0].raw()
    assert float(abs(raw.F_N).max()) == pytest.approx(ev.data["value"], rel=1e-9)
    assert run.recorder.kinds("end") == [(camp.tests()[0].test_id, False)]


# The order trip, safe_state, end seen by a sink: test_engine_logic.py on the fakes
# (test_a_block_beyond_a_limit_trips_and_leaves_the_rig_safe).
