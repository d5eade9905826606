"""The runner: :class:`Engine` carries out a plan step by step, and stops it safely.

Each step type of :mod:`sequences.sequencer` has one handler in
:data:`rig.engine.steps.STEP_HANDLERS`. Around the steps the runner keeps the abort/retry
policy: a trip, a device fault, a failed log or Ctrl-C (each one a
:class:`~rig.engine.stops.Stop`) puts every device in its safe state, logs the event and ends
the test incomplete; then the operator (``on_trip="pause"``) may retry or skip it. Between
steps and inside them the engine reads the DAQ block by block (:meth:`Engine._pump`): every
block is published, checked by the interlocks (:mod:`rig.engine.interlocks`), cut into cycles;
recorded cycles go to the fitter (:mod:`rig.engine.fitters`), whose results are published after
their cycle. The engine's state is its own: the stream (:mod:`rig.engine.acquisition`), the
checks, the settling (:mod:`rig.engine.settling`), the test and motion in progress.
"""

from __future__ import annotations

import contextlib
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Literal

import numpy as np

from drivers.protocols import Actuator, CoilSupply, Daq
from rig.analysis.online import CycleSplitter, estimate_cycle_frequency
from rig.analysis.signal import fourier_kinematics
from rig.core.config import Limits
from rig.core.errors import DeviceError, RigError
from rig.core.events import EventKind
from rig.core.records import CycleRecord, EventRecord, SampleBlock
from rig.core.sink import Sink
from rig.engine.acquisition import Pacer, Stream
from rig.engine.fitters import FitJob, Fitter, ProcessFitter, ThreadFitter
from rig.engine.interlocks import BlockChecks, DeviceChecks
from rig.engine.options import Decision, EngineOptions, Operator, blas_threads
from rig.engine.settling import Settler
from rig.engine.signals import SignalGuard
from rig.engine.steps import STEP_HANDLERS
from rig.engine.stops import Stop, as_stop, reach_safe_state
from rig.engine.summary import RunSummary
from sequences.campaign import TestSpec
from sequences.sequencer import (
    BeginTest,
    EndTest,
    Initialize,
    Step,
)

__all__ = ["Engine"]

Array = np.ndarray
_Phase = Literal["idle", "settle", "record"]


class Engine:
    """Runs a plan on an actuator, a DAQ and a coil supply (see :mod:`rig.engine`).

    The engine does not open or close transports; it leaves the hardware safe and closes the
    ``sink`` when :meth:`run` returns or raises. ``clock`` times the heartbeat, the periodic
    checks and the fit timeout; ``perf_clock`` the fit latency; ``sleep`` the wait for data.
    """

    def __init__(
        self,
        actuator: Actuator,
        daq: Daq,
        supply: CoilSupply,
        limits: Limits,
        sink: Sink,
        options: EngineOptions | None = None,
        *,
        pacer: Pacer | None = None,
        operator: Operator | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        perf_clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        fitter: Fitter | None = None,
    ) -> None:
        self.actuator = actuator
        self.daq = daq
        self.supply = supply
        self.limits = limits
        self.sink = sink
        self.options = opts = options or EngineOptions()
        self.pacer = pacer
        self.operator = operator
        self._clock = clock
        self._wall = wall_clock
        self._perf = perf_clock
        self._sleep = sleep
        self.summary = RunSummary()
        self._fitter: Fitter | None = None
        # a fitter started (and warmed up) by the caller before the devices were opened; the
        # engine owns it from here on and closes it on every exit path
        self._prepared_fitter = fitter
        self._signals = SignalGuard()
        self._stream = Stream(daq, min_block_s=opts.min_block_s, timeout_s=opts.daq_timeout_s,
                              clock=clock, sleep=sleep)
        self._blocks = BlockChecks(limits, opts.max_lost_frames, self._emit_event)
        self._devices = DeviceChecks(actuator, supply, clock, opts.heartbeat_timeout_s,
                                     opts.supply_check_period_s)
        # the test and the motion in progress
        self._spec: TestSpec | None = None
        self._current_a = 0.0
        self._phase: _Phase = "idle"
        self._splitter: CycleSplitter | None = None
        self._freq = 1.0
        self._amp = 0.0
        self._settler = Settler()
        self._recorded = 0
        self._cycle_n = 0
        self._t_last_cycle = 0.0
        self._error: BaseException | None = None

    # ------------------------------------------------------------------ running

    def run(self, steps: Iterable[Step]) -> RunSummary:
        """Carry out the steps; returns what happened (also in :attr:`summary`).

        Device faults, trips and Ctrl-C end in the summary's ``outcome``; an unexpected error
        (a bug) is re-raised after the safe state.
        """
        t0 = self._clock()
        with self._signals.installed(self.options.handle_sigint):
            self._run_guarded(iter(steps))
        self.summary.stop_signal = self._signals.signum
        self.summary.wall_s = self._clock() - t0
        if self._error is not None:
            raise self._error
        return self.summary

    def _run_guarded(self, it: Iterator[Step]) -> None:
        """:meth:`run` inside the signal guard (which stays on through the final safe state)."""
        s = self.summary
        pending: deque[Step] = deque()
        test_steps: list[Step] = []
        begun: set[str] = set()
        try:
            with blas_threads(1):
                self._fitter = self._make_fitter()
                while True:
                    step = pending.popleft() if pending else next(it, None)
                    if step is None:
                        break
                    if isinstance(step, BeginTest):
                        test_steps = [step]
                        begun.add(step.spec.test_id)
                        s.planned = len(begun)
                    elif test_steps and not isinstance(test_steps[-1], EndTest):
                        test_steps.append(step)
                    try:
                        self._check_stop()
                        self._do(step)
                    except (Stop, KeyboardInterrupt, DeviceError, RigError) as exc:
                        in_test = self._spec is not None
                        decision = self._after_stop(self._as_stop(exc))
                        if decision == "stop":
                            break
                        rest: list[Step] = []
                        if in_test:  # the rest of the test: run again, or passed over
                            rest = list(test_steps)
                            while not isinstance(rest[-1], EndTest):
                                nxt = next(it, None)
                                if nxt is None:
                                    break
                                rest.append(nxt)
                        pending.clear()
                        pending.append(Initialize())
                        if decision == "retry":
                            pending.extend(rest)
        except KeyboardInterrupt as exc:  # raised outside a step (e.g. a second Ctrl-C)
            stop = self._as_stop(exc)
            self._abort(stop)
            s.outcome = "interrupted"
            s.reason = stop.message
        except BaseException as exc:
            self._error = exc
            with contextlib.suppress(Exception):
                self._abort(Stop(EventKind.ERROR, f"unexpected error: {type(exc).__name__}: "
                                 f"{exc}", fatal=True))
            s.outcome = "failed"
            s.reason = f"{type(exc).__name__}: {exc}"
        finally:
            self._finally()

    def _after_stop(self, stop: Stop) -> Decision:
        """Abort the test; then ``stop`` the campaign, or the operator's retry or skip."""
        s = self.summary
        event = self._abort(stop)
        if (stop.kind == EventKind.INTERRUPT or stop.fatal or self.options.on_trip == "stop"
                or self.operator is None):
            s.outcome = "interrupted" if stop.kind == EventKind.INTERRUPT else (
                "failed" if stop.fatal else "stopped")
            s.reason = stop.message
            return "stop"
        decision = self.operator(event)
        self._emit_event(EventKind.OPERATOR, f"operator chose to {decision} after: "
                         f"{stop.message}", {"decision": decision}, test_id=None)
        if decision == "stop":
            s.outcome = "stopped"
            s.reason = stop.message
        return decision

    def _finally(self) -> None:
        """Every exit path: safe state, fitter stopped, sink closed (signals only noted now)."""
        self._signals.aborting = True
        ok, errors = self._safe_state_all()
        if not ok:
            self.summary.safe_state_confirmed = False
            self.summary.safe_state_errors.extend(errors)
        if self._fitter is not None:
            with contextlib.suppress(Exception):
                self._fitter.close()
            self._fitter = None
        try:
            self.sink.close()
        except Exception as err:  # the log failed; the summary says so
            if self.summary.outcome == "completed":
                self.summary.outcome = "failed"
            self.summary.reason = (self.summary.reason + "; " if self.summary.reason else "") + \
                f"closing the log failed: {err}"

    def _make_fitter(self) -> Fitter:
        if self._prepared_fitter is not None:
            fitter, self._prepared_fitter = self._prepared_fitter, None
            return fitter
        if self.options.fitter == "process":
            return ProcessFitter(self.options.fit_models, self._perf)
        return ThreadFitter(self.options.fit_models, self._perf)

    def request_stop(self) -> None:
        """Ask for a stop at the next block, as the first Ctrl-C does (from any thread)."""
        self._signals.request_stop()

    def _check_stop(self) -> None:
        if self._signals.stop_requested:
            raise self._as_stop(KeyboardInterrupt())

    def _as_stop(self, exc: BaseException) -> Stop:
        return as_stop(exc, self._signals.signum)

    # ------------------------------------------------------------------ stopping

    def _abort(self, stop: Stop) -> EventRecord:
        """Safe state first, then the event, then the test ends incomplete."""
        aborting, self._signals.aborting = self._signals.aborting, True
        try:
            return self._abort_safely(stop)
        finally:
            self._signals.aborting = aborting

    def _abort_safely(self, stop: Stop) -> EventRecord:
        self._phase = "idle"
        self._splitter = None
        ok, errors = self._safe_state_all()
        test_id = self._spec.test_id if self._spec is not None else None
        event = EventRecord(self._wall(), str(stop.kind), stop.message, test_id, dict(stop.data))
        self.summary.events.append(event)
        self._publish_quietly("on_event", event)
        msg = "safe state confirmed: actuator stopped and disabled, coil at 0 A and off, " \
              "DAQ stopped" if ok else "safe state NOT confirmed: " + "; ".join(errors)
        ev2 = EventRecord(self._wall(), str(EventKind.SAFE_STATE), msg, test_id,
                          {"confirmed": ok, "errors": errors})
        self.summary.events.append(ev2)
        self._publish_quietly("on_event", ev2)
        if not ok:
            self.summary.safe_state_confirmed = False
            self.summary.safe_state_errors.extend(errors)
        if self._spec is not None:
            # the rig is safe now; keep the fits of cycles already recorded (they take ms)
            deadline = self._clock() + self.options.abort_fit_wait_s
            while (self._fitter is not None and self._fitter.outstanding(self._spec.test_id)
                   and self._fitter.dead() is None and self._clock() < deadline):
                self._sleep(0.005)
                with contextlib.suppress(Exception):
                    self._publish_fits()
            with contextlib.suppress(Exception):
                self._publish_fits()
            self._publish_quietly("on_test_end", self._spec.test_id, False)
            self.summary.incomplete.append(self._spec.test_id)
            self._spec = None
        return event

    def _safe_state_all(self) -> tuple[bool, list[str]]:
        """Every device's safe state (each one tried, whatever the others do); SIGINT held."""
        if self.pacer is not None:
            self.pacer.pump = None
        self._stream.streaming = False
        self._devices.enabled = False
        self._signals.in_safe_state = True
        try:
            errors = reach_safe_state((self.actuator, self.supply, self.daq))
        finally:
            self._signals.in_safe_state = False
        self._signals.take_pending()
        return not errors, errors

    # ------------------------------------------------------------------ publishing

    def _publish(self, method: str, *args: Any) -> None:
        try:
            getattr(self.sink, method)(*args)
        except KeyboardInterrupt:
            raise
        except Exception as err:
            raise Stop(EventKind.FAULT, f"log/sink failure: {type(err).__name__}: {err}",
                       {"error": type(err).__name__}, fatal=True) from err

    def _publish_quietly(self, method: str, *args: Any) -> None:
        with contextlib.suppress(Exception):
            getattr(self.sink, method)(*args)

    def _emit_event(self, kind: EventKind, message: str, data: dict[str, Any] | None = None,
                    test_id: str | None = "") -> None:
        tid = (self._spec.test_id if self._spec is not None else None) if test_id == "" \
            else test_id
        ev = EventRecord(self._wall(), str(kind), message, tid, dict(data or {}))
        self.summary.events.append(ev)
        self._publish("on_event", ev)

    # ------------------------------------------------------------------ steps

    def _do(self, step: Step) -> None:
        handler = STEP_HANDLERS.get(type(step))
        if handler is None:
            raise TypeError(f"unknown step {step!r}")  # a plan of this version never has one
        handler(self, step)


    def _start_stream(self) -> None:
        self._stream.start()
        if self.pacer is not None:
            self.pacer.pump = self._pump_for

    def _stop_stream(self) -> None:
        if self.pacer is not None:
            self.pacer.pump = None
        self._stream.stop()

    def _set_current(self, current_a: float) -> None:
        self.limits.check_current(current_a)
        self._devices.in_supply = True
        try:
            self.supply.set_current(current_a)
        finally:
            self._devices.in_supply = False
        self._current_a = current_a

    # ------------------------------------------------------------------ acquisition

    def _pump_for(self, seconds: float) -> None:
        """Read the DAQ for ``seconds`` of its own time (the pacer's sleep)."""
        stream = self._stream
        t_end = stream.t_daq + seconds
        while stream.t_daq < t_end - 0.5 / stream.rate:
            self._pump(stream.frames_for(t_end - stream.t_daq))

    def _pump(self, max_frames: int | None = None) -> SampleBlock:
        """Read one block: publish it, check the interlocks, cut cycles, run periodic checks."""
        self._check_stop()
        block = self._stream.read(max_frames)
        s = self.summary
        s.samples += len(block)
        s.lost_frames += block.lost_frames
        s.crc_errors += block.crc_errors
        self._publish("on_block", block)
        self._blocks.check(block)
        if self._splitter is not None:
            for cyc in self._splitter.push(block.t, block.x_m, block.F_N, block.I_A, block.T_C):
                self._on_cycle(cyc)
        self._devices.check()
        self._publish_fits()
        self._check_fitter()
        return block

    def _check_fitter(self) -> None:
        """A dead fitter worker stops the test at once (its cycles could never be fitted)."""
        fitter = self._fitter
        if fitter is None:
            return
        why = fitter.dead()
        if why is not None:
            raise Stop(EventKind.FAULT, f"{why}; the test stops (its cycles cannot be fitted) "
                       "and the fitter is restarted before the next test", {"device": "fitter"})

    def _publish_fits(self) -> None:
        if self._fitter is None:
            return
        for out in self._fitter.poll():
            if self._spec is None or out.job.test_id != self._spec.test_id:
                # its test has ended: never published after on_test_end, but said
                self.summary.late_fits += 1
                self._emit_event(EventKind.LATE_FIT, f"the fit of cycle {out.job.index} of "
                                 f"{out.job.test_id} came back after its test had ended; not "
                                 "published", {"test": out.job.test_id,
                                               "cycle_index": out.job.index}, test_id=None)
                continue
            if out.record is None:
                self.summary.fit_failures += 1
                self._emit_event(EventKind.FIT_FAILED, f"fit of cycle {out.job.index} failed: "
                                 f"{out.error}", {"cycle_index": out.job.index})
                continue
            self.summary.fits += 1
            self.summary.fit_latencies_s.append(out.record.latency_s)
            self.summary.fit_compute_s.append(out.compute_s)
            self.summary.fit_periods_s.append(1.0 / out.job.frequency_hz)
            self._publish("on_fit", out.record)

    def _on_cycle(self, cyc: dict[str, Array]) -> None:
        t, x, F = cyc["t"], cyc["x"], cyc["F"]
        self._t_last_cycle = float(t[-1])
        # a steady cycle is as long as the one before it; one cut short or stretched (the drive
        # stopping mid-cycle on a fault, before the engine has read the fault) is not recorded
        n, prev_n = len(t), self._cycle_n
        self._cycle_n = n
        if (self._phase == "record" and prev_n
                and abs(n - prev_n) > max(3, 0.002 * prev_n)):
            self._emit_event(EventKind.CYCLE_REJECTED, f"a cycle of {n} samples after one of "
                             f"{prev_n}: not a steady cycle, not recorded",
                             {"samples": n, "previous": prev_n})
            return
        if self._phase == "settle":
            self._settler.push(t, x, F, self._freq)
            return
        if self._phase != "record" or self._spec is None:
            return
        spec = self._spec
        ready = self._perf()
        est = estimate_cycle_frequency(t, x, self._freq)
        if not est.measured:
            self.summary.frequency_fallbacks += 1
            self._emit_event(EventKind.FREQUENCY_FALLBACK, f"cycle {self._recorded}: "
                             f"{est.why}; its fit and kinematics use the nominal frequency",
                             {"cycle_index": self._recorded, "nominal_hz": self._freq})
        freq = est.frequency_hz
        # the fit first (it runs in the worker while this thread goes on); its result is
        # published by this thread, after the cycle
        k = max(1, round(len(t) / self.options.fit_points_per_cycle))
        assert self._fitter is not None
        self._fitter.submit(FitJob(spec.test_id, self._recorded, t[::k].copy(), x[::k].copy(),
                                   F[::k].copy(), freq, ready))
        kin = fourier_kinematics(t, x, freq)
        i_arr = cyc["I"] if not np.all(np.isnan(cyc["I"])) else None
        t_arr = cyc["T"] if not np.all(np.isnan(cyc["T"])) else None
        rec = CycleRecord(spec.test_id, self._recorded, t, x, kin.v, kin.a, F, freq,
                          self._current_a, i_arr, t_arr)
        self._recorded += 1
        self._publish("on_cycle", rec)
        self.summary.cycles += 1
