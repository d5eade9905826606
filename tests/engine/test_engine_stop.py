"""Ending a campaign early: Ctrl-C, a device fault mid-test, the pause policy, the envelope
refusing a campaign before anything moves, and resuming what was left."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from engine_helpers import campaign, rig_config, run_on_sim

from rig import wiring
from rig.core.errors import LimitError, LogError
from rig.core.records import CycleRecord, EventRecord
from rig.core.sink import BaseSink
from rig.engine import BackgroundSink, EngineOptions, Pacer, run_campaign
from rig.log import open_log
from rig.sinks import LogSink
from sequences.sequencer import model_peak_force
from sim.config import SimConfig
from sim.devices.rig import start_simulated_rig
from sim.physics.plant import PhysicsPlant

pytestmark = [pytest.mark.timeout(90), pytest.mark.slow]  # on the device emulators


class CtrlC(BaseSink):
    """Raises KeyboardInterrupt (what Ctrl-C does) on the n-th cycle of the campaign."""

    def __init__(self, at_cycle: int) -> None:
        self.at = at_cycle
        self.seen = 0

    def on_cycle(self, cycle: CycleRecord) -> None:
        self.seen += 1
        if self.seen == self.at:
            raise KeyboardInterrupt


def test_ctrl_c_mid_test_ends_safe_with_the_log_intact(tmp_path: Path) -> None:
    camp = campaign()
    run = run_on_sim(tmp_path, camp, extra_sinks=[CtrlC(at_cycle=5)])  # test 2, cycle #1
    assert run.error is None
    s = run.summary
    assert s.outcome == "interrupted" and "Ctrl-C" in s.reason
    ids = [t.test_id for t in camp.tests()]
    assert s.completed == ids[:1] and s.incomplete == ids[1:2]
    assert run.state.safe, run.state
    with open_log(run.log_path) as r:
        assert r.completed_ids() == (ids[0],)
        (att,) = r.attempts()
        assert att.test_id == ids[1]
        assert [e.kind for e in att.events()][-2:] == ["interrupt", "safe_state"]
        # what was recorded before the interrupt is all there
        assert len(r.test(ids[0]).cycles()) == 3 and len(r.test(ids[0]).fits()) == 3
        assert len(att.cycles()) == 2
    # the log was closed cleanly (the journal ends with its close record): resumable
    log = LogSink.resume(run.log_path)
    try:
        assert log.resume_info is not None and log.resume_info.clean_shutdown
        assert log.completed == (ids[0],)
    finally:
        log.close()


def test_resume_runs_only_what_is_left_and_never_duplicates(tmp_path: Path) -> None:
    camp = campaign()
    ids = [t.test_id for t in camp.tests()]
    first = run_on_sim(tmp_path, camp, extra_sinks=[CtrlC(at_cycle=8)])  # in test 3
    assert first.summary.completed == ids[:2]
    second = run_on_sim(tmp_path, camp, resume=True)
    assert second.summary.outcome == "completed"
    assert second.summary.completed == ids[2:]
    assert [k[1].test_id for k in second.recorder.items if k[0] == "start"] == ids[2:]
    with open_log(first.log_path) as r:
        assert list(r.completed_ids()) == ids
        assert [v.test_id for v in r.tests()] == ids  # one group per test
        assert [a.test_id for a in r.attempts()] == [ids[2]]
        for tv in r.tests():
            assert len(tv.cycles()) == 3 and len(tv.fits()) == 3
    assert second.state.safe


def test_device_fault_mid_test_keeps_what_was_recorded(tmp_path: Path) -> None:
    # the drive trips (overload) 2 s of virtual time after test 2's motion starts: during its
    # recording at 3 Hz (an event of the campaign, the same on every run and machine)
    sim = SimConfig.model_validate({"devices": {"actuator": {"faults": {
        "fault_at_start": 2, "fault_after_start_s": 2.0, "fault_code": 2}}}})
    camp = campaign(currents_A=[1.0], record_cycles=6)
    run = run_on_sim(tmp_path, camp, sim=sim)
    s = run.summary
    assert s.outcome == "stopped"
    (ev,) = s.trips
    assert ev.kind == "fault" and ev.data["code"] == 2, (ev.kind, ev.message, ev.data)
    assert ev.test_id == camp.tests()[1].test_id
    assert run.state.safe and run.state.drive_fault_code == 2
    with open_log(run.log_path) as r:
        assert r.completed_ids() == (camp.tests()[0].test_id,)
        (att,) = r.attempts()
        assert 1 <= len(att.cycles()) < 6
        for c in att.cycles():  # the cycles before the fault are whole and fitted
            assert abs((c.end - c.start) - 5000 / 3.0) <= 3
        assert len(att.fits()) == len(att.cycles())


def test_pause_policy_retries_after_a_fault_and_completes(tmp_path: Path) -> None:
    sim = SimConfig.model_validate({"devices": {"actuator": {"faults": {  # in test 2, once
        "fault_at_start": 2, "fault_after_start_s": 2.0, "fault_code": 4}}}})
    camp = campaign(currents_A=[1.0], record_cycles=6)
    asked: list[EventRecord] = []

    def operator(ev: EventRecord) -> str:
        asked.append(ev)
        return "retry"

    opts = EngineOptions(on_trip="pause", heartbeat_timeout_s=3.0, handle_sigint=False)
    run = run_on_sim(tmp_path, camp, sim=sim, options=opts, operator=operator)
    s = run.summary
    assert s.outcome == "completed", s.reason
    assert [e.data.get("code") for e in asked] == [4]
    ids = [t.test_id for t in camp.tests()]
    assert s.completed == ids and s.incomplete == [ids[1]]
    kinds = [e.kind for e in s.events]
    assert "fault_reset" in kinds  # the latched drive fault was cleared before the retry
    assert "operator" in kinds
    with open_log(run.log_path) as r:
        assert list(r.completed_ids()) == ids
        assert r.test(ids[1]).attempt == 2
        assert [(a.test_id, a.attempt) for a in r.attempts()] == [(ids[1], 1)]
    assert run.state.safe and run.state.drive_fault_code == 0


# Skip and stop after a fault with the pause policy: test_engine_logic.py on the fakes
# (test_pause_policy_skip_goes_on_with_the_next_test_and_stop_ends).


def test_campaign_outside_the_envelope_is_refused_before_anything_moves(tmp_path: Path) -> None:
    sim = SimConfig()
    plant = PhysicsPlant(sim.plant)
    estimate = model_peak_force(plant.model, plant.damper_params)
    cases = [
        (campaign(frequencies_Hz=[2.0, 7.0]), 6000.0, "max_velocity_m_s", "I0.00A_f7.00Hz (#2"),
        (campaign(amplitude_mm=60.0), 6000.0, "max_stroke_mm", "I0.00A_f2.00Hz (#1"),
        (campaign(currents_A=[0.5, 2.5]), 6000.0, "max_current_A", "I2.50A_f2.00Hz (#3"),
        # 1 A at 3 Hz: the simulated damper's model peak (x 1.25) is about 3.4 kN
        (campaign(), 3000.0, "max_force_N", "I1.00A_f3.00Hz (#4"),
    ]
    for k, (camp, max_force, limit, test) in enumerate(cases):
        config = rig_config(max_force_N=max_force)
        with start_simulated_rig(sim, plant=plant, rig_config=config) as rig:
            pacer = Pacer()
            act = wiring.open_actuator(rig.config)
            daq = wiring.open_daq(rig.config)
            sup = wiring.open_supply(rig.config, sleep=pacer.sleep)
            log = LogSink.create(tmp_path / f"refused{k}.h5")
            try:
                with pytest.raises(LimitError) as exc:
                    run_campaign(camp, act, daq, sup, rig.config.limits, log,
                                 force_estimate=estimate, pacer=pacer)
            finally:
                act.close()
                daq.close()
                sup.close()
            assert limit in str(exc.value) and test in str(exc.value), str(exc.value)
            assert "nothing was energised" in str(exc.value)
            # not one request reached any device
            assert rig.actuator.requests == []
            assert rig.supply.commands == []
            assert rig.daq.commands == []
            assert log.log.closed


class BrokenLog(BaseSink):
    """A log writer whose disk fails on the n-th cycle."""

    def __init__(self, at_cycle: int) -> None:
        self.at = at_cycle
        self.seen = 0

    def on_cycle(self, cycle: CycleRecord) -> None:
        self.seen += 1
        if self.seen == self.at:
            raise LogError("run.h5: cannot write the journal (No space left on device)")


def test_a_failing_background_log_stops_the_campaign_safely(tmp_path: Path) -> None:
    camp = campaign()
    run = run_on_sim(tmp_path, camp, extra_sinks=[BackgroundSink(BrokenLog(at_cycle=2))])
    s = run.summary
    assert s.outcome == "failed"
    assert "No space left on device" in s.reason and "LogError" in s.reason
    assert s.completed == [] and s.incomplete == [camp.tests()[0].test_id]
    assert run.state.safe
    with open_log(run.log_path) as r:  # the real log has the attempt and the reason
        (att,) = r.attempts()
        assert [e.kind for e in att.events()][-2:] == ["fault", "safe_state"]


def test_sigterm_is_handled_like_ctrl_c(tmp_path: Path) -> None:
    class Term(BaseSink):
        def __init__(self) -> None:
            self.n = 0

        def on_cycle(self, cycle: CycleRecord) -> None:
            self.n += 1
            if self.n == 2:
                os.kill(os.getpid(), signal.SIGTERM)

    opts = EngineOptions(heartbeat_timeout_s=3.0, handle_sigint=True)
    before = signal.getsignal(signal.SIGTERM)
    run = run_on_sim(tmp_path, campaign(), options=opts, extra_sinks=[Term()])
    assert run.summary.outcome == "interrupted"
    assert run.summary.cycles == 2  # stopped at the next block, before another cycle
    assert run.state.safe
    assert signal.getsignal(signal.SIGTERM) is before  # handlers restored
