"""The engine's logic on in-memory devices (drivers/fakes.py): milliseconds per run.

The devices keep the driver Protocols on a virtual clock that advances only when the engine
waits for data or sleeps, the fitter runs in the engine's thread (``InlineFitter``): every run
is deterministic, and faults are scripted by event (the n-th block, the n-th call of a device
method, the n-th cycle a sink sees). The same behaviours run end to end on the device emulators
in the ``slow`` tests beside this file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pytest
from engine_helpers import Recorder, campaign

from drivers.fakes import FakeActuator, FakeBench, FakeCoilSupply, FakeDaq, damper_force, spike
from drivers.protocols import Actuator, CoilSupply, Daq
from rig.core.config import default_rig_config
from rig.core.errors import DeviceFault, DeviceTimeout, LinkError
from rig.core.events import STOP_KINDS, EventKind
from rig.core.records import CycleRecord, EventRecord, SampleBlock
from rig.engine import Engine, EngineOptions, InlineFitter, Pacer, RunSummary
from rig.live import CampaignStatus, LiveView
from rig.sinks import BaseSink, Fanout, Sink
from sequences.campaign import Campaign
from sequences.sequencer import PlanOptions, plan

ONE_TEST = dict(currents_A=[1.0], frequencies_Hz=[3.0], settle_cycles=2, record_cycles=4)
TEST_ID = campaign(**ONE_TEST).tests()[0].test_id


@dataclass
class Bench:
    """The fake rig, the engine's sink and what the run left behind."""

    bench: FakeBench = field(default_factory=FakeBench)
    act: FakeActuator = field(init=False)
    daq: FakeDaq = field(init=False)
    sup: FakeCoilSupply = field(init=False)
    pacer: Pacer = field(default_factory=Pacer)
    rec: Recorder = field(default_factory=Recorder)
    fitter: InlineFitter = field(init=False)
    engine: Engine | None = None
    tripped_at: int = 0
    extra: list[Sink] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.act = FakeActuator(bench=self.bench)
        self.daq = FakeDaq(bench=self.bench)
        self.sup = FakeCoilSupply(bench=self.bench, sleep=self.pacer.sleep)
        self.fitter = InlineFitter((), self.bench.clock, warm=False)

    @property
    def safe(self) -> bool:
        """Drive stopped and disabled, coil at 0 A and off, DAQ not streaming."""
        return (not self.bench.moving and not self.act.enabled and self.bench.current_a == 0.0
                and not self.sup.output and not self.daq.streaming)

    def run(self, camp: Campaign, *, extra: tuple[Sink, ...] = (),
            skip: tuple[str, ...] = (), plan_options: PlanOptions | None = None,
            **options: Any) -> RunSummary:
        opts: dict[str, Any] = dict(handle_sigint=False, heartbeat_timeout_s=1.0,
                                    fit_models=())
        opts.update(options)
        operator = opts.pop("operator", None)
        self.engine = Engine(self.act, self.daq, self.sup, default_rig_config().limits,
                             Fanout([self.rec, *extra]), EngineOptions(**opts),
                             pacer=self.pacer, operator=operator, clock=self.bench.clock,
                             wall_clock=self.bench.clock, perf_clock=self.bench.clock,
                             sleep=self.bench.sleep, fitter=self.fitter)
        return self.engine.run(plan(camp, skip=skip, options=plan_options))


class OnCycle(BaseSink):
    """Runs ``action`` when the sink sees its ``at``-th cycle (from 1)."""

    def __init__(self, at: int, action: Callable[[], None]) -> None:
        self.at, self.action, self.seen = at, action, 0

    def on_cycle(self, cycle: CycleRecord) -> None:
        self.seen += 1
        if self.seen == self.at:
            self.action()


def at_cycle(b: Bench, n: int, edit: Any) -> OnCycle:
    """A sink that, at the n-th recorded cycle, has the next block read edited by ``edit``."""
    def arm() -> None:
        b.tripped_at = b.daq.blocks_read + 1
        b.daq.at_block(b.tripped_at, edit)
    return OnCycle(n, arm)


def fault_at_cycle(b: Bench, n: int) -> OnCycle:
    """A sink that, at the n-th recorded cycle, has the drive's next ``check`` report a fault."""
    fault = DeviceFault("actuator", "fault 3", 3)
    return OnCycle(n, lambda: b.act.fail("check", fault, at_call=b.act.count("check") + 1))


def test_fakes_keep_the_driver_protocols() -> None:
    b = Bench()
    assert isinstance(b.act, Actuator)
    assert isinstance(b.daq, Daq)
    assert isinstance(b.sup, CoilSupply)


# ----------------------------------------------------------------------------- a campaign


def ceq_of(law: Callable[..., np.ndarray], amplitude_m: float, freq_hz: float,
           current_a: float) -> float:
    """Ceq = E / (pi w X^2) of the bench's damper over one sine cycle, by fine quadrature."""
    w = 2 * math.pi * freq_hz
    t = np.linspace(0.0, 1.0 / freq_hz, 20_001)
    x, v = amplitude_m * np.sin(w * t), amplitude_m * w * np.cos(w * t)
    p = law(x, v, t, current_a) * v
    energy = float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)))
    return energy / (math.pi * w * amplitude_m ** 2)


def test_a_campaign_completes_every_test_with_its_cycles_fits_and_ceq() -> None:
    b = Bench()
    camp = campaign()
    s = b.run(camp)
    assert s.outcome == "completed", s.reason
    ids = [sp.test_id for sp in camp.tests()]
    assert s.completed == ids and s.incomplete == [] and s.planned == 4
    assert s.cycles == s.fits == 4 * 3 and s.fit_failures == 0 and s.late_fits == 0
    assert s.frequency_fallbacks == 0
    # the records in order: per test start, cycles, each cycle's fit after it, end
    kinds = [k for k, _ in b.rec.items if k != "block"]
    assert kinds.count("start") == kinds.count("end") == 4
    for fit in b.rec.kinds("fit"):
        sp = next(t for t in camp.tests() if t.test_id == fit.test_id)
        want = ceq_of(damper_force, sp.amplitude_m, sp.frequency_hz, sp.current_a)
        assert fit.Ceq_Ns_m == pytest.approx(want, rel=5e-3)
    ends = [r for k, r in b.rec.items if k == "end"]
    assert ends == [(i, True) for i in ids]
    assert b.safe and b.rec.closed == 1 and b.fitter.closed
    # the coil current was ramped at the supply's slew rate while the DAQ was read
    assert max(float(np.max(blk.I_A)) for blk in b.rec.kinds("block")) == pytest.approx(1.0)
    # every frame the DAQ sent was published once, in order
    t = np.concatenate([blk.t for blk in b.rec.kinds("block")])
    assert len(t) == b.daq.stop() and np.allclose(np.diff(t), 1.0 / b.daq.rate_hz)


def test_the_recorded_cycles_are_whole_periods_at_the_measured_frequency() -> None:
    b = Bench()
    s = b.run(campaign(**ONE_TEST))
    assert s.outcome == "completed"
    cycles = b.rec.kinds("cycle")
    assert [c.index for c in cycles] == [0, 1, 2, 3]
    for c in cycles:
        assert c.frequency_hz == pytest.approx(3.0, rel=1e-4)
        assert len(c.t) == pytest.approx(b.daq.rate_hz / 3.0, abs=1.5)
        assert float(np.max(c.v_m_s)) == pytest.approx(2 * math.pi * 3.0 * 0.0254, rel=2e-3)


def test_a_drive_off_frequency_is_fitted_at_the_nominal_one_with_an_event() -> None:
    b = Bench()
    b.act.speed_error = 0.04  # inside the splitter's 10 %, beyond the estimate's 2 %
    status = CampaignStatus(total_tests=1, clock=b.bench.clock)
    s = b.run(campaign(**ONE_TEST), extra=(_StatusSink(status),))
    assert s.outcome == "completed"
    evs = b.rec.events(EventKind.FREQUENCY_FALLBACK)
    assert s.frequency_fallbacks == len(evs) == 4
    assert [e.data["cycle_index"] for e in evs] == [0, 1, 2, 3]
    assert all(e.data["nominal_hz"] == 3.0 and "3.12 Hz" in e.message for e in evs)
    assert [c.frequency_hz for c in b.rec.kinds("cycle")] == [3.0] * 4
    assert status.nominal_f_cycles == 4
    text = _render(status)
    assert "4 cycle(s) at the nominal frequency" in text


class _StatusSink(BaseSink):
    def __init__(self, status: CampaignStatus) -> None:
        self.status = status

    def on_event(self, event: EventRecord) -> None:
        self.status.event(event)


def _render(status: CampaignStatus) -> str:
    from io import StringIO

    from rich.console import Console

    view = LiveView(status.total_tests, clock=status.clock)
    view.status = status
    out = StringIO()
    Console(file=out, width=120, color_system=None).print(view.render())
    return out.getvalue()


def test_a_fit_back_after_its_test_ended_is_a_late_fit_event_not_a_record() -> None:
    b = Bench()
    b.fitter = InlineFitter((), b.bench.clock, warm=False, lag_polls=30)  # a busy worker
    camp = campaign(currents_A=[0.0, 1.0], frequencies_Hz=[3.0], record_cycles=2)
    first, second = (t.test_id for t in camp.tests())
    # the drive faults right after the first test's 2nd cycle; its 2 fits are still out
    fault = DeviceFault("actuator", "following error", 7)
    late = OnCycle(2, lambda: b.act.fail("check", fault, at_call=b.act.count("check") + 1))
    status = CampaignStatus(total_tests=2, clock=b.bench.clock)
    s = b.run(camp, extra=(late, _StatusSink(status)), on_trip="pause",
              operator=lambda ev: "skip", abort_fit_wait_s=0.05)
    assert s.outcome == "completed" and s.incomplete == [first] and s.completed == [second]
    evs = b.rec.events(EventKind.LATE_FIT)
    assert s.late_fits == len(evs) == 2
    assert [(e.test_id, e.data) for e in evs] == [
        (None, {"test": first, "cycle_index": 0}), (None, {"test": first, "cycle_index": 1})]
    assert {f.test_id for f in b.rec.kinds("fit")} == {second} and s.fits == 2
    # a late fit is never published after its test's end, and the operator sees the count
    end_first = b.rec.items.index(("end", (first, False)))
    assert all(r.test_id != first for k, r in b.rec.items[end_first:] if k == "fit")
    assert status.late_fits == 2 and "2 late fit(s) not shown" in _render(status)


# ----------------------------------------------------------------------------- interlocks


def _temperature(b: SampleBlock) -> SampleBlock:
    assert b.T_C is not None
    return replace(b, T_C=b.T_C + 100.0)


@pytest.mark.parametrize(("edit", "limit", "words"), [
    (spike("F_N", 40.0), "force", "exceeds limits.max_force_N = 6000 N"),
    (lambda b: replace(b, x_m=b.x_m + 0.06), "stroke", "exceeds limits.max_stroke_mm = 50 mm"),
    (spike("I_A", 5.0), "current", "exceeds limits.max_current_A = 2 A"),
    (_temperature, "temperature", "exceeds limits.max_temperature_C = 80 °C"),
    (lambda b: replace(b, lost_frames=11), "lost_frames", "more than max_lost_frames = 10"),
])
def test_a_block_beyond_a_limit_trips_and_leaves_the_rig_safe(edit: Any, limit: str,
                                                              words: str) -> None:
    b = Bench()
    s = b.run(campaign(**ONE_TEST), extra=(at_cycle(b, 2, edit),))
    assert s.outcome == "stopped" and b.safe
    (trip,) = s.trips
    assert trip.kind == EventKind.TRIP and trip.data["limit"] == limit
    assert words in trip.message and trip.message.startswith(limit.replace("_", " "))
    (safe,) = b.rec.events(EventKind.SAFE_STATE)
    assert safe.data["confirmed"] is True
    assert s.incomplete == [TEST_ID] and s.completed == []
    # the trip is published before the test ends, and nothing of it after
    kinds = [k for k, r in b.rec.items if k in ("event", "end")]
    assert kinds[-3:] == ["event", "event", "end"]
    assert b.daq.blocks_read == b.tripped_at  # no block read after the one that tripped


def test_a_fault_scripted_at_a_frame_trips_on_the_block_that_holds_it() -> None:
    b = Bench()
    b.daq.at_frame(2500, lambda blk: replace(blk, lost_frames=11))
    s = b.run(campaign(**ONE_TEST))
    (trip,) = s.trips
    assert trip.data["limit"] == "lost_frames" and trip.data["value"] == 11
    last = b.rec.kinds("block")[-1]
    assert last.seq0 <= 2500 < last.seq0 + len(last) and last.lost_frames == 11


def test_the_trip_values_are_the_measured_ones() -> None:
    b = Bench()
    seen: list[float] = []
    b.rec.on_block = lambda blk: seen.append(float(np.max(np.abs(blk.F_N))))  # type: ignore
    s = b.run(campaign(**ONE_TEST), extra=(at_cycle(b, 2, spike("F_N", 40.0)),))
    (trip,) = s.trips
    assert trip.data["value"] == seen[-1] and trip.data["threshold"] == 6000.0
    assert seen[-1] > 6000.0 > max(seen[:-1])


def test_a_late_heartbeat_trips_at_the_watchdog_timeout() -> None:
    b = Bench()
    stall = OnCycle(3, lambda: b.bench.sleep(1.5))  # the engine's thread stalls 1.5 s
    s = b.run(campaign(**ONE_TEST), extra=(stall,), heartbeat_timeout_s=1.0)
    (trip,) = s.trips
    assert trip.data["limit"] == "heartbeat" and trip.data["threshold"] == 1.0
    assert trip.data["value"] == pytest.approx(1.5, abs=0.2)
    assert "longer than the drive's watchdog timeout 1 s" in trip.message and b.safe


def test_the_drive_at_its_travel_limit_is_a_stroke_trip() -> None:
    b = Bench()
    b.act.on("check", 20, lambda: setattr(b.act, "at_limit", True))
    s = b.run(campaign(**ONE_TEST))
    (trip,) = s.trips
    assert trip.data == {"limit": "stroke", "device": "actuator"}
    assert trip.message == "stroke: the drive reports its travel limit" and b.safe


def test_a_rod_that_stops_moving_is_a_motion_trip() -> None:
    b = Bench()
    s = b.run(campaign(**ONE_TEST), extra=(OnCycle(2, lambda: setattr(b.bench, "moving", False)),))
    (trip,) = s.trips
    assert trip.data == {"limit": "motion"} and "no whole 3 Hz cycle" in trip.message
    assert b.safe


def test_a_drive_that_faulted_is_the_cause_of_the_missing_motion() -> None:
    # the drive stops on a fault at the 2nd cycle; its status is read with the heartbeat, which
    # here (a data stream running ahead of the wall clock, as on a loaded machine: the cold CI
    # saw it) is not due before the motion limit: the trip must still name the drive's fault
    b = Bench()
    b.act.period_s = 1e9
    fault = DeviceFault("actuator", "overload", 2)

    def stop_on_fault() -> None:
        b.bench.moving = False
        b.act.fail("check", fault, at_call=b.act.count("check") + 1)

    s = b.run(campaign(**ONE_TEST), extra=(OnCycle(2, stop_on_fault),))
    (trip,) = s.trips
    assert trip.kind == EventKind.FAULT, (trip.kind, trip.message)
    assert trip.data == {"device": "actuator", "code": 2} and b.safe


def test_a_rod_that_does_not_come_to_rest_is_a_motion_trip() -> None:
    b = Bench()
    b.act.ignore_stop = True
    s = b.run(campaign(**ONE_TEST))
    (trip,) = s.trips
    assert "has not come to rest" in trip.message and trip.data == {"limit": "motion"}
    assert s.cycles == 4 and s.incomplete == [TEST_ID]


@pytest.mark.parametrize(("script", "message", "data"), [
    (lambda b: b.act.fail("check", DeviceFault("actuator", "fault 3", 3), at_call=10),
     "actuator fault: fault 3", {"device": "actuator", "code": 3}),
    (lambda b: b.act.on("heartbeat", 10, lambda: b.sup.queue_error(-222, "out of range")),
     "supply fault: error -222: out of range", {"device": "supply", "code": -222}),
    (lambda b: b.extra.append(at_cycle(b, 2, DeviceTimeout("daq", "no frame within 1 s"))),
     "DAQ: no frame within 1 s", {"device": "daq", "error": "DeviceTimeout"}),
    (lambda b: b.extra.append(at_cycle(b, 2, LinkError("daq", "port vanished"))),
     "DAQ link lost: port vanished", {"device": "daq", "error": "LinkError"}),
    (lambda b: b.act.fail("heartbeat", DeviceTimeout("actuator", "no reply"), at_call=10),
     "heartbeat: actuator: no reply", {"limit": "heartbeat", "device": "actuator"}),
    (lambda b: b.act.fail("set_sine", LinkError("actuator", "link down"), at_call=1),
     "actuator: link down", {"device": "actuator", "error": "LinkError"}),
])
def test_a_device_fault_stops_the_test_safely_naming_the_device(
        script: Callable[[Bench], None], message: str, data: dict[str, Any]) -> None:
    b = Bench()
    script(b)
    s = b.run(campaign(**ONE_TEST), extra=tuple(b.extra))
    assert s.outcome == "stopped" and b.safe
    (fault,) = s.trips
    assert fault.kind == EventKind.FAULT and fault.message == message and fault.data == data


def test_daq_overruns_and_the_onset_of_saturation_are_events() -> None:
    b = Bench()

    def saturate() -> None:  # a saturation over ten blocks is one event
        for n in range(b.daq.blocks_read + 1, b.daq.blocks_read + 11):
            b.daq.at_block(n, lambda blk: replace(blk, saturated_frames=3))

    s = b.run(campaign(**ONE_TEST), extra=(
        at_cycle(b, 1, lambda blk: replace(blk, overruns=2)), OnCycle(3, saturate)))
    assert s.outcome == "completed"
    evs = b.rec.events(EventKind.DAQ_STATUS)
    assert [(e.data["overruns"], e.data["saturated_frames"]) for e in evs] == [(2, 0), (0, 3)]


# ----------------------------------------------------------------------------- stop, abort


def test_a_stop_request_mid_test_ends_interrupted_safe_keeping_the_fits() -> None:
    b = Bench()
    ask = OnCycle(2, lambda: b.engine.request_stop())  # type: ignore[union-attr]
    s = b.run(campaign(**ONE_TEST), extra=(ask,))
    assert s.outcome == "interrupted" and s.reason == "interrupted (Ctrl-C)" and b.safe
    (ev,) = s.trips
    assert ev.kind == EventKind.INTERRUPT
    assert s.cycles == s.fits == 2 and s.incomplete == [TEST_ID]


def test_a_keyboard_interrupt_from_a_sink_is_handled_like_ctrl_c() -> None:
    b = Bench()

    def interrupt() -> None:
        raise KeyboardInterrupt

    s = b.run(campaign(**ONE_TEST), extra=(OnCycle(2, interrupt),))
    assert s.outcome == "interrupted" and b.safe
    assert [e.kind for e in s.trips] == [EventKind.INTERRUPT]


def test_a_failing_sink_stops_the_campaign_as_a_fatal_fault() -> None:
    b = Bench()

    def fail() -> None:
        raise OSError("disk full")

    s = b.run(campaign(), extra=(OnCycle(5, fail),), on_trip="pause",
              operator=lambda ev: "retry")
    assert s.outcome == "failed" and b.safe
    (ev,) = s.trips
    assert ev.message == "log/sink failure: OSError: disk full"
    assert not b.rec.events(EventKind.OPERATOR)  # fatal: the operator is not asked


def test_a_bug_is_raised_after_the_safe_state() -> None:
    b = Bench()
    b.act.fail("set_sine", TypeError("a driver bug"), at_call=1)
    with pytest.raises(TypeError, match="a driver bug"):
        b.run(campaign(**ONE_TEST))
    assert b.safe and b.rec.closed == 1
    assert [e.kind for e in b.rec.events()][:2] == [EventKind.ERROR, EventKind.SAFE_STATE]


def test_a_safe_state_not_confirmed_is_said_and_every_device_is_tried() -> None:
    b = Bench()
    calls = b.act.count("safe_state")
    assert calls == 0
    # the actuator's safe state fails twice in a row (both tries of the abort)
    b.act.on("set_sine", 1, lambda: [
        b.act.fail("safe_state", DeviceTimeout("actuator", "no reply"), at_call=k)
        for k in (b.act.count("safe_state") + 1, b.act.count("safe_state") + 2)])
    s = b.run(campaign(**ONE_TEST), extra=(at_cycle(b, 2, spike("F_N", 40.0)),))
    assert not s.safe_state_confirmed
    assert s.safe_state_errors == ["actuator: no reply"]
    (safe,) = b.rec.events(EventKind.SAFE_STATE)
    assert safe.data == {"confirmed": False, "errors": ["actuator: no reply"]}
    assert b.sup.count("safe_state") >= 2 and b.daq.count("safe_state") >= 2


# ----------------------------------------------------------------------------- retry, resume


def test_pause_policy_retry_runs_the_test_again_and_completes() -> None:
    b = Bench()
    decisions: list[str] = []

    def operator(ev: EventRecord) -> Any:
        decisions.append(ev.kind)
        return "retry"

    camp = campaign()
    s = b.run(camp, extra=(fault_at_cycle(b, 2),), on_trip="pause", operator=operator)
    ids = [t.test_id for t in camp.tests()]
    assert s.outcome == "completed" and decisions == [EventKind.FAULT]
    assert s.completed == ids and s.incomplete == [ids[0]]
    (op,) = b.rec.events(EventKind.OPERATOR)
    assert op.data == {"decision": "retry"} and op.test_id is None
    starts = [sp.test_id for sp in b.rec.kinds("start")]
    assert starts == [ids[0], *ids]
    assert b.act.count("initialize") == 2  # re-initialised before the retry


def test_pause_policy_skip_goes_on_with_the_next_test_and_stop_ends() -> None:
    camp = campaign()
    ids = [t.test_id for t in camp.tests()]
    b = Bench()
    s = b.run(camp, extra=(fault_at_cycle(b, 2),), on_trip="pause", operator=lambda ev: "skip")
    assert s.outcome == "completed"
    assert s.completed == ids[1:] and s.incomplete == ids[:1]
    b = Bench()
    s = b.run(camp, extra=(fault_at_cycle(b, 2),), on_trip="pause", operator=lambda ev: "stop")
    assert s.outcome == "stopped" and s.completed == [] and b.safe


def test_resume_runs_only_what_is_left_after_an_interruption() -> None:
    camp = campaign()
    b = Bench()
    ask = OnCycle(8, lambda: b.engine.request_stop())  # type: ignore[union-attr]
    first = b.run(camp, extra=(ask,))
    assert first.outcome == "interrupted" and len(first.completed) == 2
    again = Bench()
    second = again.run(camp, skip=tuple(first.completed))
    assert second.outcome == "completed"
    assert [sp.test_id for sp in again.rec.kinds("start")] == second.completed
    assert sorted(first.completed + second.completed) == sorted(t.test_id
                                                                for t in camp.tests())


def test_a_dead_fitter_stops_the_test_and_a_retry_gets_a_new_one() -> None:
    b = Bench()
    kill = OnCycle(2, lambda: b.fitter.kill("the worker was killed"))
    s = b.run(campaign(**ONE_TEST), extra=(kill,), on_trip="pause",
              operator=lambda ev: "retry")
    faults = [e for e in s.events if e.kind == EventKind.FAULT]
    assert len(faults) == 1 and faults[0].data == {"device": "fitter"}
    assert "the worker was killed; the test stops" in faults[0].message
    (restart,) = b.rec.events(EventKind.FITTER_RESTART)
    assert restart.data == {"reason": "the worker was killed"}
    assert s.outcome == "completed" and s.completed == [TEST_ID]
    assert b.fitter.closed  # the dead one was closed


# ----------------------------------------------------------------------------- settling, pause


def _transient(tau_cycles: float) -> Callable[..., np.ndarray]:
    """The damper's force scaled by 1 + exp(-n / tau), n the whole cycles since the start."""
    def law(x: np.ndarray, v: np.ndarray, t: np.ndarray, i: float) -> np.ndarray:
        if not _START:
            return damper_force(x, v, t, i)
        return damper_force(x, v, t, i) * (1.0 + np.exp(-_cycle_no(t) / tau_cycles))
    return law


_START: dict[str, float] = {}


def _cycle_no(t: np.ndarray) -> np.ndarray:
    return np.floor((t - _START["t"]) * _START["f"] + 1e-6)


def test_settling_waits_until_consecutive_cycles_agree_within_the_tolerance() -> None:
    b = Bench()
    _START.clear()
    b.bench.force = _transient(2.0)
    b.act.on("start", 1, lambda: _START.update(t=b.bench.now, f=3.0))
    s = b.run(campaign(**ONE_TEST))
    assert s.outcome == "completed"
    (ev,) = b.rec.events(EventKind.STEADY)
    # the first cycle seen is the first after the start (n = 1): seen k is cycle n = k; the
    # response is steady at the first k >= 2 where 1 - f(k) / f(k - 1) < 2 %
    f = [1.0 + math.exp(-n / 2.0) for n in range(40)]
    rel = [1.0 - f[n] / f[n - 1] for n in range(1, 40)]
    want = next(n for n in range(2, 40) if rel[n - 1] < 0.02)
    assert rel[want - 1] < 0.019 and rel[want - 2] > 0.021  # not a borderline case
    assert ev.data == {"cycles": want} and want == 7


def test_settling_that_never_ends_records_anyway_after_the_budget() -> None:
    b = Bench()
    _START.clear()
    b.act.on("start", 1, lambda: _START.update(t=b.bench.now, f=3.0))
    # the force alternates between 1 and 1.1 times the damper's, cycle by cycle
    b.bench.force = lambda x, v, t, i: damper_force(x, v, t, i) * (
        1.0 + 0.1 * (_cycle_no(t) % 2) if _START else 1.0)
    s = b.run(campaign(**ONE_TEST), plan_options=PlanOptions(settle_timeout_cycles=5))
    assert s.outcome == "completed" and s.cycles == 4
    (ev,) = b.rec.events(EventKind.SETTLE_TIMEOUT)
    assert ev.data == {"cycles": 2 + 5} and not b.rec.events(EventKind.STEADY)


def test_a_cooling_pause_streams_at_the_monitor_rate_then_back() -> None:
    b = Bench()
    s = b.run(campaign(currents_A=[0.0, 1.0], frequencies_Hz=[3.0], cooling_pause_s=2.0),
              monitor_rate_hz=200)
    assert s.outcome == "completed"
    (ev,) = b.rec.events(EventKind.PAUSE)
    assert ev.data == {"seconds": 2.0, "reason": "cooling"}
    rates = [round(1.0 / float(np.median(np.diff(blk.t)))) for blk in b.rec.kinds("block")
             if len(blk) > 2]
    assert 200 in rates and rates[-1] == rates[0] == b.daq.rate_hz == 1000
    paused = sum(len(blk) for blk in b.rec.kinds("block")
                 if len(blk) > 2 and round(1.0 / float(np.median(np.diff(blk.t)))) == 200)
    assert paused == pytest.approx(2.0 * 200, abs=2)


def test_every_stop_kind_is_an_event_kind_and_the_strings_are_unchanged() -> None:
    assert {str(k) for k in STOP_KINDS} == {"trip", "fault", "interrupt", "error"}
    assert EventKind("safe_state") is EventKind.SAFE_STATE
    ev = EventRecord(0.0, str(EventKind.TRIP), "m", None, {})
    assert type(ev.kind) is str and ev.kind == "trip"


def test_the_run_summary_counts_late_fits_and_nominal_frequency_cycles(capsys: Any) -> None:
    from pathlib import Path

    from rig.cli.run import _print_summary

    b = Bench()
    b.act.speed_error = 0.04
    s = b.run(campaign(**ONE_TEST))
    _print_summary(s, campaign(**ONE_TEST), 1, 0, Path("run.h5"))
    out = capsys.readouterr().out
    assert ("on-line fits: 0 came back after their test had ended (not kept), 4 cycle(s) "
            "fitted at the nominal frequency") in out
    assert "frequency_fallback" not in out  # counted, not listed one by one
