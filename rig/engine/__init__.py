"""The engine: runs a plan (:mod:`sequences.sequencer`) on the rig through the device Protocols.

The engine knows three devices only by their Protocols (:class:`drivers.protocols.Actuator`,
:class:`~drivers.protocols.Daq`, :class:`~drivers.protocols.CoilSupply`), so the same engine runs
the dyno and the simulated rig. It writes no file and no terminal output: every record goes to
one :class:`rig.sinks.Sink` (in practice a :class:`rig.sinks.Fanout` of a
:class:`BackgroundSink` around the :class:`rig.sinks.LogSink`, and the live view).

Acquisition
    While the campaign runs the DAQ streams continuously; every sample block is read in the
    engine's thread, published, checked by the interlocks, and cut into whole cycles
    (:class:`rig.analysis.online.CycleSplitter`). Whatever else the engine is waiting for (a
    current ramp, settling, the rod coming to rest, the last fits of a test, a cooling pause) it
    waits *by reading blocks*, so the interlocks and the drive's heartbeat never pause. The
    supply driver's ramp sleeps go through a :class:`Pacer`, which reads the DAQ for that long
    instead of sleeping. During a pause the DAQ streams at ``monitor_rate_hz``.

On-line identification
    Each recorded cycle's frequency is measured from its two mid-level crossings
    (:func:`rig.analysis.online.estimate_cycle_frequency`; a cycle whose frequency cannot be
    measured is fitted at the nominal one, with a ``frequency_fallback`` event); the cycle,
    decimated to about ``fit_points_per_cycle`` samples, is queued to a fitter in a worker
    process (:class:`ProcessFitter`, its own interpreter and core) or thread
    (:class:`ThreadFitter`), which runs :func:`rig.analysis.online.fit_cycle`;
    then the cycle is published as a :class:`rig.core.records.CycleRecord` (kinematics from the
    Fourier series at the measured frequency). Results come back on a queue and are published
    by the engine thread, after their cycle. ``FitRecord.latency_s`` is the time from the
    moment the engine had the cycle to the moment its fit was ready (queueing and transfer
    included). A test ends complete only after all its fits (after ``fit_timeout_s`` it ends
    incomplete, to be re-run); a test cut short keeps the fits of the cycles it recorded
    (waiting up to ``abort_fit_wait_s`` once the rig is safe). A fit that comes back after
    its test has ended is not published; it is a ``late_fit`` event.

Interlocks (every block, and the device checks every heartbeat period)
    ``force``  ``|F| > limits.max_force_N``;  ``stroke``  ``|x| > limits.max_stroke_mm`` or the
    drive reporting its travel limit;  ``current``  measured ``|I| > limits.max_current_A``;
    ``temperature``  ``T > limits.max_temperature_C``;  ``lost_frames``  more than
    ``max_lost_frames`` DAQ frames lost in a test;  ``heartbeat``  the drive's heartbeat written
    later than its watchdog timeout, or the drive's watchdog fault;  ``device faults``  the
    drive's fault flag, the supply's error queue, a DAQ that stops delivering, any device error;
    ``motion``  no whole cycle when one is due, or the rod not coming to rest after a stop.

A trip (or a device fault, or Ctrl-C) stops everything at once: every driver's
``safe_state()`` (actuator stopped and disabled, coil current ramped to zero and output off,
DAQ stopped), then an :class:`rig.core.records.EventRecord` with the reason (kind ``trip``,
``fault`` or ``interrupt``) and a ``safe_state`` event saying whether the safe state was
confirmed, then the test ends incomplete. With ``on_trip="pause"`` the engine then asks its
operator whether to retry the test, skip it or stop; otherwise (and always on Ctrl-C) the
campaign ends. Every exit path, an unexpected exception included, runs the safe state in a
``finally``.

Ctrl-C and other signals: while :meth:`Engine.run` runs in the main thread it installs a
handler for every signal that would end the process (:data:`TERMINATING_SIGNALS`: SIGINT,
SIGTERM, SIGHUP, SIGQUIT, ... each one still at its default) that asks the engine to stop at
the next block (a clean stop, not an exception in the middle of a driver transaction); a
second one raises ``KeyboardInterrupt`` at once; any that arrive while the safe state is being
reached, a test aborted or the run closed are only noted (a burst changes nothing). The handlers
stay on through the final safe state. The stop's reason names the signal
(``interrupted (SIGHUP)``; Ctrl-C for SIGINT) and :attr:`RunSummary.stop_signal` holds it. A
``KeyboardInterrupt`` from anywhere (a sink, say) is handled like the first Ctrl-C.

A fitter worker that dies (killed, out of memory) is noticed on the next block: the test stops
through the safe state (it can never be complete: its cycles would not be fitted), and a new
worker is started at the next ``Initialize`` (a retry with ``on_trip="pause"``). A test whose
fits are not all back within ``fit_timeout_s`` ends incomplete (kind ``fit_timeout``).

The package, one room per concern:

=====================  ========================================================================
``runner``             :class:`Engine`: the run loop, abort/retry, safe state, publishing
``steps``              one handler per step type, and the table from step type to handler
``acquisition``        :class:`Pacer` and the DAQ stream read block by block
``interlocks``         the per-block limits and the periodic device checks
``settling``           when the response is steady
``fitters``            thread, process and inline fitters behind one result protocol
``stops``              the internal stop and the errors turned into one
``signals``            Ctrl-C and the other terminating signals
``summary``            :class:`RunSummary`
``options``            :class:`EngineOptions`, the operator's decision, BLAS limits
``background``         :class:`BackgroundSink`
``campaign``           :func:`run_campaign`
=====================  ========================================================================
"""

from __future__ import annotations

from rig.analysis.online import CycleStats, cycle_frequency, cycle_stats
from rig.engine.acquisition import Pacer
from rig.engine.background import BackgroundSink
from rig.engine.campaign import run_campaign
from rig.engine.fitters import (
    FITTER_NICENESS,
    FitJob,
    FitOutcome,
    Fitter,
    InlineFitter,
    ProcessFitter,
    ThreadFitter,
    _fit_job,
)
from rig.engine.options import Decision, EngineOptions, Operator, Outcome, blas_threads
from rig.engine.runner import Engine
from rig.engine.signals import TERMINATING_SIGNALS, signal_reason
from rig.engine.steps import STEP_HANDLERS
from rig.engine.summary import RunSummary

__all__ = [
    "FITTER_NICENESS",
    "STEP_HANDLERS",
    "TERMINATING_SIGNALS",
    "BackgroundSink",
    "CycleStats",
    "Decision",
    "Engine",
    "EngineOptions",
    "FitJob",
    "FitOutcome",
    "Fitter",
    "InlineFitter",
    "Operator",
    "Outcome",
    "Pacer",
    "ProcessFitter",
    "RunSummary",
    "ThreadFitter",
    "_fit_job",
    "blas_threads",
    "cycle_frequency",
    "cycle_stats",
    "run_campaign",
    "signal_reason",
]
