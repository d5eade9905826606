"""The step handlers: one function per step type of :mod:`sequences.sequencer`, and the table.

Each handler takes the :class:`~rig.engine.runner.Engine` and the step, and carries the step
out by driving the devices and reading blocks (``engine._pump``), so the interlocks never pause.
A new step type is one function here and one entry in :data:`STEP_HANDLERS`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rig.analysis.online import CycleSplitter
from rig.core.errors import InterlockTrip
from rig.core.events import EventKind
from rig.engine.program import play_program
from rig.engine.settling import Settler
from rig.engine.stops import Stop
from sequences.sequencer import (
    BeginTest,
    EndTest,
    Finish,
    Initialize,
    Pause,
    PlayProgram,
    Record,
    SetCurrent,
    Settle,
    StartMotion,
    Step,
    StopMotion,
)

if TYPE_CHECKING:
    from rig.engine.runner import Engine

__all__ = ["STEP_HANDLERS"]


def initialize(engine: Engine, step: Initialize) -> None:
    """Safe state, a dead fitter replaced, every device initialised, the DAQ streaming."""
    ok, errors = engine._safe_state_all()
    if not ok:
        raise Stop(EventKind.FAULT, "cannot reach a safe state before starting: "
                   + "; ".join(errors), {"errors": errors}, fatal=True)
    if engine._fitter is not None and (why := engine._fitter.dead()) is not None:
        # the rig is safe: replace the dead worker before anything moves again
        with contextlib.suppress(Exception):
            engine._fitter.close()
        engine._fitter = engine._make_fitter()
        engine._emit_event(EventKind.FITTER_RESTART, f"{why}; a new fitter was started",
                           {"reason": why}, test_id=None)
    st = engine.actuator.initialize()
    if st.fault:
        engine._emit_event(EventKind.FAULT_RESET, f"clearing a latched drive fault "
                           f"{st.fault_code} ({st.fault_text}) before starting; the drive is "
                           "disabled", {"code": st.fault_code}, test_id=None)
        engine.actuator.reset_fault()
        engine.actuator.heartbeat()
        engine.actuator.check()
    engine.supply.initialize()
    engine.supply.set_output(True)
    engine._current_a = 0.0
    engine.daq.initialize()
    engine._stream.normal_rate = engine._stream.rate = int(engine.daq.sample_rate_hz)
    engine.actuator.enable()
    engine._devices.enabled = True
    engine._devices.restart()
    engine._start_stream()


def begin_test(engine: Engine, step: BeginTest) -> None:
    """A test begins: its counters reset, ``on_test_start`` published."""
    engine._spec = step.spec
    engine._blocks.begin_test()
    engine._recorded = 0
    engine._cycle_n = 0
    engine._publish("on_test_start", step.spec)


def set_current(engine: Engine, step: SetCurrent) -> None:
    """Ramp the coil current (the DAQ is read meanwhile, through the Pacer)."""
    engine._set_current(step.current_a)


def start_motion(engine: Engine, step: StartMotion) -> None:
    """Start the sine and the cycle splitter (midline: where the rod is now)."""
    amplitude_m, frequency_hz = step.amplitude_m, step.frequency_hz
    engine.limits.check_sine(amplitude_m, frequency_hz)
    mid = engine._stream.midline()
    engine.actuator.set_sine(amplitude_m, frequency_hz)
    engine.actuator.start()
    engine._freq, engine._amp = frequency_hz, amplitude_m
    engine._stream.period_s = 1.0 / frequency_hz
    engine._splitter = CycleSplitter(frequency_hz, float(engine._stream.rate), midline_m=mid,
                                     min_amplitude_m=0.5 * amplitude_m)
    engine._t_last_cycle = engine._stream.t_daq


def settle(engine: Engine, step: Settle) -> None:
    """Read cycles until the response is steady, or record anyway after ``max_cycles``."""
    engine._settler = settler = Settler(step.min_cycles, step.tolerance)
    engine._phase = "settle"
    try:
        while not settler.steady:
            if settler.seen >= step.max_cycles:
                engine._emit_event(
                    EventKind.SETTLE_TIMEOUT,
                    f"not steady within {100 * step.tolerance:g} % after "
                    f"{settler.seen} cycles; recording anyway", {"cycles": settler.seen})
                break
            engine._pump()
            check_motion_alive(engine)
    finally:
        engine._phase = "idle"
    if settler.steady and step.min_cycles:
        engine._emit_event(EventKind.STEADY, f"steady after {settler.seen} cycles",
                           {"cycles": settler.seen})


def record(engine: Engine, step: Record) -> None:
    """Record ``cycles`` whole cycles (or ``duration_s`` of data), each one fitted."""
    engine._recorded = 0
    engine._phase = "record"
    t_start = engine._stream.t_daq
    engine._t_last_cycle = t_start
    try:
        if step.step_to_a is not None:
            engine._set_current(step.step_to_a)
        if step.cycles is not None:
            while engine._recorded < step.cycles:
                engine._pump()
                check_motion_alive(engine)
        else:
            assert step.duration_s is not None
            while engine._stream.t_daq - t_start < step.duration_s:
                engine._pump(engine._stream.frames_for(t_start + step.duration_s
                                                       - engine._stream.t_daq))
                check_motion_alive(engine)
    finally:
        engine._phase = "idle"


def _motion_cause(engine: Engine) -> None:
    """Before a motion trip: ask the drive whether it has faulted (raises its DeviceFault).

    The drive's status is otherwise read with the heartbeat, on the wall clock, while the data
    may run faster than real time (a simulated rig at full speed, a loaded machine): a drive
    that stopped on a fault is the cause of the missing motion, and is reported as such.
    """
    engine.actuator.check()


def check_motion_alive(engine: Engine) -> None:
    """A motion trip when no whole cycle has come for too long."""
    limit = engine.options.record_timeout_cycles / engine._freq + 0.5
    gap = engine._stream.t_daq - engine._t_last_cycle
    if gap > limit:
        _motion_cause(engine)
        raise InterlockTrip(f"motion: no whole {engine._freq:g} Hz cycle of at least half "
                            f"the amplitude for {gap:.2f} s", {"limit": "motion"})


def stop_motion(engine: Engine, step: StopMotion) -> None:
    """Stop the sine and wait, reading blocks, for the rod to come to rest."""
    engine.actuator.stop()
    engine._splitter = None
    period = 1.0 / engine._freq
    t_stop = engine._stream.t_daq
    deadline = t_stop + engine.options.stop_timeout_cycles * period + 0.5
    while True:
        engine._pump()
        if engine._stream.t_daq - t_stop >= period and engine._stream.still(period, engine._amp):
            return
        if engine._stream.t_daq > deadline:
            _motion_cause(engine)
            raise InterlockTrip(f"motion: the rod has not come to rest "
                                f"{engine._stream.t_daq - t_stop:.2f} s after the stop "
                                "command", {"limit": "motion"})


def end_test(engine: Engine, step: EndTest) -> None:
    """Wait (reading blocks) for the test's last fits; then it ends complete."""
    test_id = step.test_id
    assert engine._fitter is not None
    deadline = engine._clock() + engine.options.fit_timeout_s
    while engine._fitter.outstanding(test_id) > 0:
        engine._check_fitter()
        if engine._clock() > deadline:
            missing = engine._fitter.outstanding(test_id)
            # a test is complete only with every cycle fitted: this one is re-run
            raise Stop(EventKind.FIT_TIMEOUT, f"{missing} fits of {test_id} not ready "
                       f"after {engine.options.fit_timeout_s:g} s; the test ends incomplete",
                       {"missing": missing})
        engine._pump(engine._stream.frames_for(0.01))
    engine._publish_fits()
    engine._publish("on_test_end", test_id, True)
    engine.summary.completed.append(test_id)
    engine._spec = None


def pause(engine: Engine, step: Pause) -> None:
    """A pause, streaming at ``monitor_rate_hz`` (interlocks and heartbeat go on)."""
    engine._emit_event(EventKind.PAUSE, f"{step.reason} pause {step.seconds:g} s",
                       {"seconds": step.seconds, "reason": step.reason})
    stream = engine._stream
    restart = engine.options.monitor_rate_hz != stream.rate
    if restart:
        engine._stop_stream()
        engine.daq.configure(engine.options.monitor_rate_hz)
        stream.rate = engine.options.monitor_rate_hz
        engine._start_stream()
    t0 = stream.t_daq
    while stream.t_daq - t0 < step.seconds:
        engine._pump(stream.frames_for(t0 + step.seconds - stream.t_daq))
    if restart:
        engine._stop_stream()
        engine.daq.configure(stream.normal_rate)
        stream.rate = stream.normal_rate
        engine._start_stream()


def finish(engine: Engine, step: Finish) -> None:
    """Coil at 0 A and off, drive stopped and disabled, the DAQ stopped."""
    engine._set_current(0.0)
    engine.supply.set_output(False)
    engine.actuator.stop()
    engine.actuator.disable()
    engine._devices.enabled = False
    engine._stop_stream()


#: The handler of each step type. A new step type is one function and one entry here.
STEP_HANDLERS: dict[type[Step], Callable[[Engine, Any], None]] = {
    Initialize: initialize,
    BeginTest: begin_test,
    SetCurrent: set_current,
    StartMotion: start_motion,
    Settle: settle,
    Record: record,
    StopMotion: stop_motion,
    EndTest: end_test,
    Pause: pause,
    Finish: finish,
    PlayProgram: play_program,
}
