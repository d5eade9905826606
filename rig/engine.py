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
    (:func:`cycle_frequency`); the cycle, decimated to about ``fit_points_per_cycle`` samples,
    is queued to a fitter in a worker process (:class:`ProcessFitter`, its own interpreter and
    core) or thread (:class:`ThreadFitter`), which runs :func:`rig.analysis.online.fit_cycle`;
    then the cycle is published as a :class:`rig.records.CycleRecord` (kinematics from the
    Fourier series at the measured frequency). Results come back on a queue and are published
    by the engine thread, after their cycle. ``FitRecord.latency_s`` is the time from the
    moment the engine had the cycle to the moment its fit was ready (queueing and transfer
    included). A test ends complete only after all its fits (after ``fit_timeout_s`` it ends
    incomplete, to be re-run); a test cut short keeps the fits of the cycles it recorded
    (waiting up to ``abort_fit_wait_s`` once the rig is safe).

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
DAQ stopped), then an :class:`rig.records.EventRecord` with the reason (kind ``trip``, ``fault``
or ``interrupt``) and a ``safe_state`` event saying whether the safe state was confirmed, then
the test ends incomplete. With ``on_trip="pause"`` the engine then asks its operator whether to
retry the test, skip it or stop; otherwise (and always on Ctrl-C) the campaign ends. Every
exit path, an unexpected exception included, runs the safe state in a ``finally``.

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
"""

from __future__ import annotations

import contextlib
import math
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from drivers.protocols import Actuator, CoilSupply, Daq
from rig.analysis.online import ONLINE_MODELS, CycleSplitter, fit_cycle
from rig.analysis.signal import fourier_kinematics
from rig.analysis.warmup import Progress as WarmupProgress
from rig.analysis.warmup import warm_up
from rig.config import Limits
from rig.errors import (
    DeviceError,
    DeviceFault,
    DeviceTimeout,
    FitterError,
    LinkError,
    RigError,
)
from rig.program_step import play_program
from rig.records import CycleRecord, EventRecord, FitRecord, SampleBlock
from rig.sinks import BaseSink, Sink, SpecLike
from sequences.campaign import Campaign, TestSpec
from sequences.sequencer import (
    BeginTest,
    EndTest,
    Finish,
    ForceEstimate,
    Initialize,
    Pause,
    PlanOptions,
    PlayProgram,
    Record,
    SetCurrent,
    Settle,
    StartMotion,
    Step,
    StopMotion,
    check_envelope,
    plan,
)

__all__ = [
    "BackgroundSink",
    "Decision",
    "Engine",
    "EngineOptions",
    "Operator",
    "Pacer",
    "ProcessFitter",
    "RunSummary",
    "ThreadFitter",
    "cycle_frequency",
    "cycle_stats",
    "run_campaign",
]

Array = np.ndarray
Decision = Literal["retry", "skip", "stop"]

#: Every catchable signal whose default action ends the process: while :meth:`Engine.run`
#: runs, each one (if nobody else handles it) asks for a stop through the safe state.
#: SIGKILL cannot be caught, and SIGPIPE/SIGXFSZ are ignored by Python itself; the drive's
#: watchdog covers a process that dies without a chance to act (docs/protocols.md).
TERMINATING_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in (
        "SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGALRM", "SIGUSR1", "SIGUSR2", "SIGXCPU",
        "SIGVTALRM", "SIGPROF", "SIGPWR", "SIGIO", "SIGSTKFLT")
    if hasattr(signal, name))


def signal_reason(signum: int | None) -> str:
    """``interrupted (Ctrl-C)`` for SIGINT, else ``interrupted (SIGTERM)`` and so on."""
    if signum is None or signum == signal.SIGINT:
        return "interrupted (Ctrl-C)"
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    return f"interrupted ({name})"
Operator = Callable[[EventRecord], Decision]
Outcome = Literal["completed", "stopped", "interrupted", "failed"]


# ----------------------------------------------------------------------------- options


@dataclass(frozen=True)
class EngineOptions:
    """How the engine runs a plan (the campaign and the rig config say *what* it runs).

    ``heartbeat_timeout_s`` is the drive's watchdog timeout: a heartbeat written later than that
    is a trip (the drive will have stopped itself). ``None`` leaves that check to the drive.
    ``min_block_s``: when the DAQ had less than this much data ready, the engine waits for
    the rest before reading again (fewer, larger blocks: less CPU for the same data; the
    interlocks react within this time). ``max_lost_frames`` is per test. ``monitor_rate_hz``
    is the DAQ rate during pauses. ``stop_timeout_cycles`` and ``record_timeout_cycles`` bound
    (in periods, plus 0.5 s) the wait for the rod to come to rest after a stop and for the
    next whole cycle while settling or recording.
    """

    on_trip: Literal["stop", "pause"] = "stop"
    fit_models: tuple[str, ...] = ONLINE_MODELS
    fit_points_per_cycle: int = 300
    fit_timeout_s: float = 60.0
    fitter: Literal["thread", "process"] = "thread"
    max_lost_frames: int = 10
    heartbeat_timeout_s: float | None = None
    supply_check_period_s: float = 0.25
    monitor_rate_hz: int = 200
    stop_timeout_cycles: float = 4.0
    record_timeout_cycles: float = 3.0
    daq_timeout_s: float | None = None
    min_block_s: float = 0.02
    abort_fit_wait_s: float = 5.0
    handle_sigint: bool = True

    def __post_init__(self) -> None:
        if self.fit_points_per_cycle < 16:
            raise ValueError("fit_points_per_cycle must be at least 16")
        if self.max_lost_frames < 0:
            raise ValueError("max_lost_frames must be >= 0")


# ----------------------------------------------------------------------------- BLAS threads


@contextlib.contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Limit every loaded BLAS to ``n`` threads for the duration (threadpoolctl).

    Multi-threaded BLAS spins its threads on every small least-squares solve; on a busy
    machine that starves the acquisition thread for hundreds of milliseconds (long enough
    for the drive's watchdog). The engine's solves are small, so one thread is also faster.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=n, user_api="blas"):
        yield


# ----------------------------------------------------------------------------- pacer


class Pacer:
    """The supply driver's ``sleep``, routed through the engine.

    Hand :meth:`sleep` to the supply driver (``rig.wiring.open_supply(config, sleep=...)``);
    while the engine streams the DAQ it spends that time reading sample blocks (so interlocks
    and heartbeats go on during a ramp, and a simulated rig at ``max`` speed ramps at the slew
    rate in its own time); otherwise it really sleeps.
    """

    def __init__(self, sleep: Callable[[float], None] = time.sleep) -> None:
        self._sleep = sleep
        self.pump: Callable[[float], None] | None = None

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of rig time."""
        pump = self.pump
        if pump is None:
            self._sleep(seconds)
        else:
            pump(seconds)


# ----------------------------------------------------------------------------- background sink


class BackgroundSink(BaseSink):
    """Runs another sink in its own thread, so a slow disk never stalls acquisition.

    Records are queued in order and delivered in order. If the inner sink fails, every later
    call (and :meth:`close`) raises that error in the caller's thread, and nothing more is
    delivered to it.
    """

    def __init__(self, inner: Sink, *, name: str = "sink-writer", maxsize: int = 20_000) -> None:
        self.inner = inner
        self._q: queue.Queue[tuple[str, tuple[Any, ...]] | None] = queue.Queue(maxsize)
        self.error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)
        self._thread.start()

    def _main(self) -> None:
        while True:
            item = self._q.get()
            try:
                if item is None:
                    return
                if self.error is None:
                    method, args = item
                    try:
                        getattr(self.inner, method)(*args)
                    except BaseException as err:  # handed to the engine's thread
                        self.error = err
            finally:
                self._q.task_done()

    def _put(self, method: str, *args: Any) -> None:
        if self.error is not None:
            raise self.error
        if self._closed:
            raise RuntimeError("BackgroundSink is closed")
        self._q.put((method, args))

    def flush(self, timeout_s: float | None = None) -> None:
        """Wait until everything queued so far has been delivered; raise its error if any."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while self._q.unfinished_tasks:
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError("sink did not catch up")
            time.sleep(0.002)
        if self.error is not None:
            raise self.error

    def check(self) -> None:
        """Raise the inner sink's error, if it failed."""
        if self.error is not None:
            raise self.error

    def on_test_start(self, spec: SpecLike) -> None:
        """Queue."""
        self._put("on_test_start", spec)

    def on_block(self, block: SampleBlock) -> None:
        """Queue."""
        self._put("on_block", block)

    def on_cycle(self, cycle: CycleRecord) -> None:
        """Queue."""
        self._put("on_cycle", cycle)

    def on_fit(self, fit: FitRecord) -> None:
        """Queue."""
        self._put("on_fit", fit)

    def on_event(self, event: EventRecord) -> None:
        """Queue."""
        self._put("on_event", event)

    def on_test_end(self, test_id: str, completed: bool) -> None:
        """Queue."""
        self._put("on_test_end", test_id, completed)

    def close(self) -> None:
        """Deliver everything queued, close the inner sink, stop the thread."""
        if self._closed:
            self.check()
            return
        if self.error is None:
            self._q.put(("close", ()))
        self._closed = True
        self._q.put(None)
        self._thread.join()
        self.check()


# ----------------------------------------------------------------------------- fitters


@dataclass(frozen=True)
class FitJob:
    """One cycle waiting for its fit."""

    test_id: str
    index: int
    t: Array
    x: Array
    F: Array
    frequency_hz: float
    t_ready: float


@dataclass(frozen=True)
class FitOutcome:
    """A fitter's answer: the record, or the error that prevented it."""

    job: FitJob
    record: FitRecord | None
    error: str | None
    compute_s: float


def _fit_job(t: Array, x: Array, F: Array, frequency_hz: float,
             models: tuple[str, ...]) -> tuple[dict[str, Any], float]:
    """Run one fit (also in a worker process); returns the FitRecord fields and compute time.

    ``frequency_hz`` is the cycle's measured frequency (:func:`cycle_frequency`), so the fit
    does not search for it again.
    """
    fit = fit_cycle(t, x, F, frequency_hz, models, refine=False)
    rec = fit.record("", 0)
    return ({"energy_J": rec.energy_J, "Ceq_Ns_m": rec.Ceq_Ns_m,
             "Kstorage_N_m": rec.Kstorage_N_m, "Kloss_N_m": rec.Kloss_N_m,
             "models": rec.models}, fit.latency_s)


def _outcome(job: FitJob, fields: dict[str, Any] | None, compute_s: float,
             error: str | None, done: float) -> FitOutcome:
    if fields is None:
        return FitOutcome(job, None, error, compute_s)
    rec = FitRecord(test_id=job.test_id, cycle_index=job.index, latency_s=done - job.t_ready,
                    **fields)
    return FitOutcome(job, rec, None, compute_s)


class _FitResults:
    """What both fitters share: the queue of finished fits and the count still outstanding."""

    _done: queue.Queue[FitOutcome]
    _outstanding: dict[str, int]
    _lock: threading.Lock

    def poll(self) -> list[FitOutcome]:
        """Every result ready now."""
        out: list[FitOutcome] = []
        while True:
            try:
                r = self._done.get_nowait()
            except queue.Empty:
                break
            with self._lock:
                self._outstanding[r.job.test_id] -= 1
            out.append(r)
        return out

    def outstanding(self, test_id: str) -> int:
        """Fits of ``test_id`` submitted and not yet handed back by :meth:`poll`."""
        with self._lock:
            return self._outstanding.get(test_id, 0)

    def dead(self) -> str | None:
        """Why the worker can fit no more (it died), or ``None`` while it is alive."""
        raise NotImplementedError


class ThreadFitter(_FitResults):
    """Fits cycles in one worker thread; :meth:`poll` hands back what is done."""

    def __init__(self, models: Sequence[str] = ONLINE_MODELS,
                 clock: Callable[[], float] = time.perf_counter,
                 progress: WarmupProgress | None = None) -> None:
        self.models = tuple(models)
        self._clock = clock
        # compile (or load) every kernel now, before any device is opened
        warm_up(self.models, progress)
        self._jobs: queue.Queue[FitJob | None] = queue.Queue()
        self._done: queue.Queue[FitOutcome] = queue.Queue()
        self._outstanding: dict[str, int] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._main, name="online-fitter", daemon=True)
        self._thread.start()

    def _main(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            try:
                fields, compute = _fit_job(job.t, job.x, job.F, job.frequency_hz, self.models)
                out = _outcome(job, fields, compute, None, self._clock())
            except Exception as err:  # reported as an event, never fatal to acquisition
                out = _outcome(job, None, 0.0, f"{type(err).__name__}: {err}", self._clock())
            self._done.put(out)

    def submit(self, job: FitJob) -> None:
        """Queue a cycle for fitting."""
        with self._lock:
            self._outstanding[job.test_id] = self._outstanding.get(job.test_id, 0) + 1
        self._jobs.put(job)

    def dead(self) -> str | None:
        """Why the worker thread can fit no more, or ``None`` while it runs."""
        return None if self._thread.is_alive() else "the fitter thread has ended"

    def close(self) -> None:
        """Stop the worker (a fit in progress is finished first, at most a few seconds)."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        self._jobs.put(None)
        self._thread.join(30.0)


#: The fitter worker's niceness above the controller's. Acquisition, interlocks, the drive's
#: heartbeat and (on the simulated rig) the device emulators run in the controller's process and
#: have deadlines (a supply reply within 0.5 s, a heartbeat within the watchdog timeout); a fit
#: has none that matters on that scale: a late fit waits in its queue (``fit_timeout_s``) and is
#: published late, with its latency. So when the two compete for a core, the controller must
#: win, and the worker yields to it. Only the worker is lowered (an unprivileged process can
#: lower its own priority, never raise it), so ``rig run`` needs no special rights.
FITTER_NICENESS = 5


def _fit_worker(conn: Any, models: tuple[str, ...]) -> None:
    """The fitter process: warm up, then jobs in, results out, until ``None`` or EOF.

    The warm-up reports ``("warmup", done, total, what)`` messages and then ``("ready",)``.
    """
    import os

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the engine's to handle
    with contextlib.suppress(OSError, AttributeError):
        os.nice(FITTER_NICENESS)
    try:
        warm_up(models, lambda k, n, what: conn.send(("warmup", k, n, what)))
    except Exception as err:
        conn.send(("failed", f"{type(err).__name__}: {err}"))
        return
    conn.send(("ready",))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        key, t, x, F, f = job
        try:
            fields, compute = _fit_job(t, x, F, f, models)
            conn.send((key, fields, compute, None))
        except Exception as err:  # reported as an event
            conn.send((key, None, 0.0, f"{type(err).__name__}: {err}"))


class ProcessFitter(_FitResults):
    """Fits cycles in one worker process (its own interpreter: no GIL shared with acquisition).

    Jobs go over a pipe from a sender thread (so a busy worker never blocks the engine) and
    results come back to a receiver thread, which time-stamps them.
    """

    def __init__(self, models: Sequence[str] = ONLINE_MODELS,
                 clock: Callable[[], float] = time.perf_counter,
                 start_timeout_s: float = 300.0,
                 progress: WarmupProgress | None = None) -> None:
        import multiprocessing
        import os

        self.models = tuple(models)
        self._clock = clock
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_fit_worker, args=(child, self.models),
                                 name="online-fitter", daemon=True)
        # the worker's BLAS single-threaded too (read when the child loads numpy)
        saved = os.environ.get("OPENBLAS_NUM_THREADS")
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
        try:
            self._proc.start()
        finally:
            if saved is None:
                del os.environ["OPENBLAS_NUM_THREADS"]
            else:
                os.environ["OPENBLAS_NUM_THREADS"] = saved
        child.close()
        self._jobs: dict[int, FitJob] = {}
        self._next = 0
        self._done: queue.Queue[FitOutcome] = queue.Queue()
        self._send: queue.Queue[tuple[Any, ...] | None] = queue.Queue()
        self._outstanding: dict[str, int] = {}
        self._lock = threading.Lock()
        try:
            # the worker compiles (or loads) every kernel before the first real cycle;
            # ``start_timeout_s`` bounds each step of that warm-up, not the whole
            while True:
                if not self._conn.poll(start_timeout_s):
                    raise FitterError("the fitter process did not start within "
                                      f"{start_timeout_s:g} s")
                try:
                    msg = self._conn.recv()
                except (EOFError, OSError) as err:
                    raise FitterError("the fitter process ended while starting") from err
                if msg[0] == "ready":
                    break
                if msg[0] == "failed":
                    raise FitterError(f"the fitter process could not start: {msg[1]}")
                if progress is not None:
                    progress(msg[1], msg[2], msg[3])
        except BaseException:
            self._proc.kill()
            self._proc.join()
            self._conn.close()
            raise
        self._sender = threading.Thread(target=self._send_main, name="fitter-send",
                                        daemon=True)
        self._receiver = threading.Thread(target=self._recv_main, name="fitter-recv",
                                          daemon=True)
        self._sender.start()
        self._receiver.start()

    def _send_main(self) -> None:
        while True:
            item = self._send.get()
            try:
                self._conn.send(item)
            except (OSError, ValueError):
                return
            if item is None:
                return

    def _recv_main(self) -> None:
        while True:
            try:
                key, fields, compute, error = self._conn.recv()
            except (EOFError, OSError, ValueError, TypeError):
                return
            now = self._clock()
            with self._lock:
                job = self._jobs.pop(key, None)
            if job is not None:
                self._done.put(_outcome(job, fields, compute, error, now))

    @property
    def pid(self) -> int | None:
        """The worker process's id."""
        return self._proc.pid

    def dead(self) -> str | None:
        """Why the worker process can fit no more (killed, out of memory), or ``None``."""
        if self._proc.is_alive() and self._receiver.is_alive():
            return None
        code = self._proc.exitcode
        if code is not None and code < 0:
            import signal as _signal

            try:
                how = f"killed by {_signal.Signals(-code).name}"
            except ValueError:
                how = f"killed by signal {-code}"
        elif code is not None:
            how = f"exited with status {code}"
        else:
            how = "its result pipe closed"
        return f"the on-line fitter process (pid {self._proc.pid}) died: {how}"

    def submit(self, job: FitJob) -> None:
        """Queue a cycle for fitting."""
        with self._lock:
            self._outstanding[job.test_id] = self._outstanding.get(job.test_id, 0) + 1
            key = self._next
            self._next += 1
            self._jobs[key] = job
        self._send.put((key, job.t, job.x, job.F, job.frequency_hz))

    def close(self) -> None:
        """Stop the worker process (a fit in progress is finished first) and both threads."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        self._send.put(None)
        self._sender.join(10.0)
        self._proc.join(10.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._conn.close()
        self._receiver.join(10.0)
        self._proc.close()


# ----------------------------------------------------------------------------- cycle statistics


@dataclass(frozen=True)
class CycleStats:
    """What settling compares from cycle to cycle."""

    amplitude_m: float
    force_pp_n: float
    ceq_ns_m: float


def cycle_stats(x: Array, F: Array, frequency_hz: float) -> CycleStats:
    """Amplitude (half peak-to-peak), peak-to-peak force and Ceq = E / (pi w X^2) of a cycle."""
    amp = 0.5 * float(np.max(x) - np.min(x))
    fpp = float(np.max(F) - np.min(F))
    # energy dissipated: the area of the force-displacement loop (closed over the cycle)
    xc = np.append(x, x[0])
    fc = np.append(F, F[0])
    energy = abs(float(np.sum(0.5 * (fc[1:] + fc[:-1]) * np.diff(xc))))
    w = 2.0 * math.pi * frequency_hz
    ceq = energy / (math.pi * w * amp * amp) if amp > 0 else 0.0
    return CycleStats(amp, fpp, ceq)


def cycle_frequency(t: Array, x: Array, nominal_hz: float, points: int = 6) -> float:
    """The frequency of one whole cycle from its two mid-level crossings.

    The cycle runs from an upward crossing of its mean level to just before the next one;
    each crossing is placed by a straight line through the ``points`` samples at that end.
    Falls back to ``nominal_hz`` if the estimate is more than 2 % off it (a malformed cycle).
    """
    k = min(points, len(t) // 4)
    if k < 2:
        return nominal_hz
    m = float(np.mean(x))

    def crossing(ts: Array, xs: Array) -> float:
        slope, icpt = np.polyfit(ts - ts[0], xs, 1)
        return float(ts[0] + (m - icpt) / slope) if slope > 0 else math.nan

    f = 1.0 / (crossing(t[-k:], x[-k:]) - crossing(t[:k], x[:k]))
    return f if math.isfinite(f) and abs(f / nominal_hz - 1.0) < 0.02 else nominal_hz


def _rel(a: float, b: float) -> float:
    scale = max(abs(a), abs(b))
    return abs(a - b) / scale if scale > 0 else 0.0


# ----------------------------------------------------------------------------- summary


@dataclass
class RunSummary:
    """What a run did (the engine's return value; the log has the details)."""

    outcome: Outcome = "completed"
    reason: str = ""
    planned: int = 0
    completed: list[str] = field(default_factory=list)
    incomplete: list[str] = field(default_factory=list)
    cycles: int = 0
    fits: int = 0
    fit_failures: int = 0
    fit_latencies_s: list[float] = field(default_factory=list)
    fit_compute_s: list[float] = field(default_factory=list)
    fit_periods_s: list[float] = field(default_factory=list)
    samples: int = 0
    lost_frames: int = 0
    crc_errors: int = 0
    events: list[EventRecord] = field(default_factory=list)
    safe_state_confirmed: bool = True
    safe_state_errors: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    stop_signal: int | None = None

    def latency_percentile(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of the fit latency [s] (nan with no fits)."""
        if not self.fit_latencies_s:
            return math.nan
        return float(np.percentile(self.fit_latencies_s, q))

    @property
    def trips(self) -> list[EventRecord]:
        """The events that stopped a test (trip, fault, interrupt, error)."""
        return [e for e in self.events if e.kind in _STOP_KINDS]


_STOP_KINDS = ("trip", "fault", "interrupt", "error")


class _Stop(Exception):
    """Internal: stop the test now (a trip, a fault, Ctrl-C, a failed log)."""

    def __init__(self, kind: str, message: str, data: dict[str, Any] | None = None,
                 fatal: bool = False) -> None:
        self.kind = kind
        self.message = message
        self.data = data or {}
        self.fatal = fatal
        super().__init__(message)


# ----------------------------------------------------------------------------- the engine


_Phase = Literal["idle", "settle", "record"]


class Engine:
    """Runs a plan on an actuator, a DAQ and a coil supply (see the module docstring).

    The engine does not open or close transports; it leaves the hardware safe and closes the
    ``sink`` when :meth:`run` returns or raises.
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
        fitter: ThreadFitter | ProcessFitter | None = None,
    ) -> None:
        self.actuator = actuator
        self.daq = daq
        self.supply = supply
        self.limits = limits
        self.sink = sink
        self.options = options or EngineOptions()
        self.pacer = pacer
        self.operator = operator
        self._clock = clock
        self._wall = wall_clock
        self._perf = perf_clock
        self._sleep = sleep
        self._short_since: float | None = None
        self.summary = RunSummary()
        self._fitter: ThreadFitter | ProcessFitter | None = None
        # a fitter started (and warmed up) by the caller before the devices were opened; the
        # engine owns it from here on and closes it on every exit path
        self._prepared_fitter = fitter
        # acquisition state
        self._streaming = False
        self._rate = 0
        self._normal_rate = 0
        self._t_daq = 0.0
        self._enabled = False
        self._spec: TestSpec | None = None
        self._current_a = 0.0
        self._phase: _Phase = "idle"
        self._splitter: CycleSplitter | None = None
        self._freq = 1.0
        self._amp = 0.0
        self._motion_on = False
        self._settle_min = 0
        self._settle_seen = 0
        self._settle_tol = 0.02
        self._prev_stats: CycleStats | None = None
        self._steady = False
        self._recorded = 0
        self._cycle_n = 0
        self._t_last_cycle = 0.0
        self._test_lost = 0
        self._recent: deque[tuple[Array, Array]] = deque()
        self._last_beat = 0.0
        self._last_supply_check = 0.0
        self._in_supply = False
        self._stop_requested = False
        self._in_safe_state = False
        self._sigint_pending = False
        self._aborting = False
        self._error: BaseException | None = None
        self._late_fits = 0

    # ------------------------------------------------------------------ running

    def run(self, steps: Iterable[Step]) -> RunSummary:
        """Carry out the steps; returns what happened (also in :attr:`summary`).

        Device faults, trips and Ctrl-C end in the summary's ``outcome``; an unexpected error
        (a bug) is re-raised after the safe state.
        """
        t0 = self._clock()
        it = iter(steps)
        pending: deque[Step] = deque()
        test_steps: list[Step] = []
        s = self.summary
        begun: set[str] = set()
        with self._sigint_guard():
            self._run_guarded(it, pending, test_steps, begun)
        s.wall_s = self._clock() - t0
        if self._error is not None:
            raise self._error
        return s

    def _run_guarded(self, it: Iterator[Step], pending: deque[Step], test_steps: list[Step],
                     begun: set[str]) -> None:
        """:meth:`run` inside the signal guard (which stays on through the final safe state)."""
        s = self.summary
        error: BaseException | None = None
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
                    except (_Stop, KeyboardInterrupt, DeviceError, RigError) as exc:
                        stop = self._as_stop(exc)
                        in_test = self._spec is not None
                        event = self._abort(stop)
                        if (stop.kind == "interrupt" or stop.fatal
                                or self.options.on_trip == "stop" or self.operator is None):
                            s.outcome = "interrupted" if stop.kind == "interrupt" else (
                                "failed" if stop.fatal else "stopped")
                            s.reason = stop.message
                            break
                        decision = self.operator(event)
                        self._emit_event("operator", f"operator chose to {decision} after: "
                                         f"{stop.message}", {"decision": decision},
                                         test_id=None)
                        if decision == "stop":
                            s.outcome = "stopped"
                            s.reason = stop.message
                            break
                        rest: list[Step] = []
                        if in_test:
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
            error = exc
            with contextlib.suppress(Exception):
                self._abort(_Stop("error", f"unexpected error: {type(exc).__name__}: {exc}",
                                  fatal=True))
            s.outcome = "failed"
            s.reason = f"{type(exc).__name__}: {exc}"
        finally:
            self._finally()
        self._error = error

    def _finally(self) -> None:
        """Every exit path: safe state, fitter stopped, sink closed (signals only noted now)."""
        self._aborting = True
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

    def _make_fitter(self) -> ThreadFitter | ProcessFitter:
        if self._prepared_fitter is not None:
            fitter, self._prepared_fitter = self._prepared_fitter, None
            return fitter
        if self.options.fitter == "process":
            return ProcessFitter(self.options.fit_models, self._perf)
        return ThreadFitter(self.options.fit_models, self._perf)

    @contextlib.contextmanager
    def _sigint_guard(self) -> Iterator[None]:
        if not self.options.handle_sigint or threading.current_thread() is not \
                threading.main_thread():
            yield
            return

        def handler(signum: int, frame: Any) -> None:
            if self.summary.stop_signal is None:
                self.summary.stop_signal = signum
            if self._in_safe_state or self._aborting:
                # already on the way to the safe state: a burst of signals changes nothing
                self._sigint_pending = True
                return
            if self._stop_requested:
                raise KeyboardInterrupt
            self._stop_requested = True

        old: dict[signal.Signals, Any] = {}
        for sig in TERMINATING_SIGNALS:
            current = signal.getsignal(sig)
            if current in (signal.SIG_DFL, signal.default_int_handler):
                old[sig] = signal.signal(sig, handler)
        try:
            yield
        finally:
            for sig, previous in old.items():
                signal.signal(sig, previous)

    def _check_stop(self) -> None:
        if self._stop_requested:
            raise _Stop("interrupt", signal_reason(self.summary.stop_signal))

    def _as_stop(self, exc: BaseException) -> _Stop:
        if isinstance(exc, _Stop):
            return exc
        if isinstance(exc, KeyboardInterrupt):
            return _Stop("interrupt", signal_reason(self.summary.stop_signal))
        if isinstance(exc, DeviceFault):
            return _Stop("fault", f"{exc.device} fault: {exc.problem}",
                         {"device": exc.device, "code": exc.code})
        if isinstance(exc, DeviceError):
            return _Stop("fault", f"{exc.device}: {exc.problem}",
                         {"device": exc.device, "error": type(exc).__name__})
        return _Stop("fault", str(exc), {"error": type(exc).__name__}, fatal=True)

    # ------------------------------------------------------------------ stopping

    def _abort(self, stop: _Stop) -> EventRecord:
        """Safe state first, then the event, then the test ends incomplete."""
        aborting, self._aborting = self._aborting, True
        try:
            return self._abort_safely(stop)
        finally:
            self._aborting = aborting

    def _abort_safely(self, stop: _Stop) -> EventRecord:
        self._phase = "idle"
        self._splitter = None
        self._motion_on = False
        ok, errors = self._safe_state_all()
        test_id = self._spec.test_id if self._spec is not None else None
        data = dict(stop.data)
        event = EventRecord(self._wall(), stop.kind, stop.message, test_id, data)
        self.summary.events.append(event)
        self._publish_quietly("on_event", event)
        msg = "safe state confirmed: actuator stopped and disabled, coil at 0 A and off, " \
              "DAQ stopped" if ok else "safe state NOT confirmed: " + "; ".join(errors)
        ev2 = EventRecord(self._wall(), "safe_state", msg, test_id,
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
                    self._publish_fits(final=True)
            with contextlib.suppress(Exception):
                self._publish_fits(final=True)
            self._publish_quietly("on_test_end", self._spec.test_id, False)
            self.summary.incomplete.append(self._spec.test_id)
            self._spec = None
        return event

    def _safe_state_all(self) -> tuple[bool, list[str]]:
        """Every device's safe state (each one tried, whatever the others do); SIGINT held."""
        if self.pacer is not None:
            self.pacer.pump = None
        self._streaming = False
        self._enabled = False
        self._in_safe_state = True
        errors: list[str] = []
        try:
            failed: list[Actuator | CoilSupply | Daq] = []
            for dev in (self.actuator, self.supply, self.daq):
                if not self._try_safe(dev, None):
                    failed.append(dev)
            for dev in failed:  # once more: a link that dropped may be back
                self._try_safe(dev, errors)
        finally:
            self._in_safe_state = False
        if self._sigint_pending:
            self._sigint_pending = False
            self._stop_requested = True
        return not errors, errors

    @staticmethod
    def _try_safe(dev: Actuator | CoilSupply | Daq, errors: list[str] | None) -> bool:
        try:
            dev.safe_state()
            return True
        except DeviceError as err:
            if errors is not None:
                errors.append(str(err))
        except Exception as err:  # a driver bug must not skip the other devices
            if errors is not None:
                errors.append(f"{getattr(dev, 'name', dev)}: {type(err).__name__}: {err}")
        return False

    # ------------------------------------------------------------------ publishing

    def _publish(self, method: str, *args: Any) -> None:
        try:
            getattr(self.sink, method)(*args)
        except KeyboardInterrupt:
            raise
        except Exception as err:
            raise _Stop("fault", f"log/sink failure: {type(err).__name__}: {err}",
                        {"error": type(err).__name__}, fatal=True) from err

    def _publish_quietly(self, method: str, *args: Any) -> None:
        with contextlib.suppress(Exception):
            getattr(self.sink, method)(*args)

    def _emit_event(self, kind: str, message: str, data: dict[str, Any] | None = None,
                    test_id: str | None = "") -> None:
        tid = (self._spec.test_id if self._spec is not None else None) if test_id == "" \
            else test_id
        ev = EventRecord(self._wall(), kind, message, tid, dict(data or {}))
        self.summary.events.append(ev)
        self._publish("on_event", ev)

    # ------------------------------------------------------------------ steps

    def _do(self, step: Step) -> None:
        if isinstance(step, Initialize):
            self._initialize()
        elif isinstance(step, BeginTest):
            self._begin(step.spec)
        elif isinstance(step, SetCurrent):
            self._set_current(step.current_a)
        elif isinstance(step, StartMotion):
            self._start_motion(step.amplitude_m, step.frequency_hz)
        elif isinstance(step, Settle):
            self._settle(step)
        elif isinstance(step, Record):
            self._record(step)
        elif isinstance(step, StopMotion):
            self._stop_motion()
        elif isinstance(step, EndTest):
            self._end(step.test_id)
        elif isinstance(step, Pause):
            self._pause(step)
        elif isinstance(step, Finish):
            self._finish()
        elif isinstance(step, PlayProgram):
            play_program(self, step)
        else:
            raise TypeError(f"unknown step {step!r}")

    def _initialize(self) -> None:
        ok, errors = self._safe_state_all()
        if not ok:
            raise _Stop("fault", "cannot reach a safe state before starting: "
                        + "; ".join(errors), {"errors": errors}, fatal=True)
        if self._fitter is not None and (why := self._fitter.dead()) is not None:
            # the rig is safe: replace the dead worker before anything moves again
            with contextlib.suppress(Exception):
                self._fitter.close()
            self._fitter = self._make_fitter()
            self._emit_event("fitter_restart", f"{why}; a new fitter was started",
                             {"reason": why}, test_id=None)
        st = self.actuator.initialize()
        if st.fault:
            self._emit_event("fault_reset", f"clearing a latched drive fault {st.fault_code} "
                             f"({st.fault_text}) before starting; the drive is disabled",
                             {"code": st.fault_code}, test_id=None)
            self.actuator.reset_fault()
            self.actuator.heartbeat()
            self.actuator.check()
        self.supply.initialize()
        self.supply.set_output(True)
        self._current_a = 0.0
        self.daq.initialize()
        self._normal_rate = self._rate = int(self.daq.sample_rate_hz)
        self.actuator.enable()
        self._enabled = True
        self._last_beat = self._last_supply_check = self._clock()
        self._start_stream()

    def _start_stream(self) -> None:
        self._short_since = None
        self.daq.start()
        self._streaming = True
        self._t_daq = 0.0
        self._recent.clear()
        if self.pacer is not None:
            self.pacer.pump = self._pump_for

    def _stop_stream(self) -> None:
        if self.pacer is not None:
            self.pacer.pump = None
        self._streaming = False
        self.daq.stop()

    def _begin(self, spec: TestSpec) -> None:
        self._spec = spec
        self._test_lost = 0
        self._recorded = 0
        self._cycle_n = 0
        self._publish("on_test_start", spec)

    def _set_current(self, current_a: float) -> None:
        self.limits.check_current(current_a)
        self._in_supply = True
        try:
            self.supply.set_current(current_a)
        finally:
            self._in_supply = False
        self._current_a = current_a

    def _start_motion(self, amplitude_m: float, frequency_hz: float) -> None:
        self.limits.check_sine(amplitude_m, frequency_hz)
        mid = float(np.mean(self._recent[-1][1])) if self._recent else 0.0
        self.actuator.set_sine(amplitude_m, frequency_hz)
        self.actuator.start()
        self._freq, self._amp = frequency_hz, amplitude_m
        self._motion_on = True
        self._splitter = CycleSplitter(frequency_hz, float(self._rate), midline_m=mid,
                                       min_amplitude_m=0.5 * amplitude_m)
        self._t_last_cycle = self._t_daq

    def _settle(self, step: Settle) -> None:
        self._settle_min = step.min_cycles
        self._settle_seen = 0
        self._prev_stats = None
        self._steady = step.min_cycles == 0
        self._settle_tol = step.tolerance
        self._phase = "settle"
        try:
            while not self._steady:
                if self._settle_seen >= step.max_cycles:
                    self._emit_event(
                        "settle_timeout",
                        f"not steady within {100 * step.tolerance:g} % after "
                        f"{self._settle_seen} cycles; recording anyway",
                        {"cycles": self._settle_seen})
                    break
                self._pump()
                self._check_motion_alive()
        finally:
            self._phase = "idle"
        if self._steady and step.min_cycles:
            self._emit_event("steady", f"steady after {self._settle_seen} cycles",
                             {"cycles": self._settle_seen})

    def _record(self, step: Record) -> None:
        self._recorded = 0
        self._phase = "record"
        t_start = self._t_daq
        self._t_last_cycle = t_start
        try:
            if step.step_to_a is not None:
                self._set_current(step.step_to_a)
            if step.cycles is not None:
                while self._recorded < step.cycles:
                    self._pump()
                    self._check_motion_alive()
            else:
                assert step.duration_s is not None
                while self._t_daq - t_start < step.duration_s:
                    self._pump(self._frames_for(t_start + step.duration_s - self._t_daq))
                    self._check_motion_alive()
        finally:
            self._phase = "idle"

    def _check_motion_alive(self) -> None:
        limit = self.options.record_timeout_cycles / self._freq + 0.5
        if self._t_daq - self._t_last_cycle > limit:
            raise _Stop("trip", f"motion: no whole {self._freq:g} Hz cycle of at least half "
                        f"the amplitude for {self._t_daq - self._t_last_cycle:.2f} s",
                        {"limit": "motion"})

    def _stop_motion(self) -> None:
        self.actuator.stop()
        self._motion_on = False
        self._splitter = None
        period = 1.0 / self._freq
        deadline = self._t_daq + self.options.stop_timeout_cycles * period + 0.5
        t_stop = self._t_daq
        while True:
            self._pump()
            if self._t_daq - t_stop >= period and self._still(period):
                return
            if self._t_daq > deadline:
                raise _Stop("trip", f"motion: the rod has not come to rest "
                            f"{self._t_daq - t_stop:.2f} s after the stop command",
                            {"limit": "motion"})

    def _still(self, window_s: float) -> bool:
        """Whether displacement over the last ``window_s`` moved less than 2 % of 2X."""
        if not self._recent:
            return False
        t_end = float(self._recent[-1][0][-1])
        xs = [x[t >= t_end - window_s] for t, x in self._recent if t[-1] >= t_end - window_s]
        x = np.concatenate(xs) if xs else np.zeros(0)
        if len(x) < 2:
            return False
        return float(np.max(x) - np.min(x)) < 0.02 * 2.0 * max(self._amp, 1e-4)

    def _end(self, test_id: str) -> None:
        assert self._fitter is not None
        deadline = self._clock() + self.options.fit_timeout_s
        while self._fitter.outstanding(test_id) > 0:
            self._check_fitter()
            if self._clock() > deadline:
                missing = self._fitter.outstanding(test_id)
                # a test is complete only with every cycle fitted: this one is re-run
                raise _Stop("fit_timeout", f"{missing} fits of {test_id} not ready after "
                            f"{self.options.fit_timeout_s:g} s; the test ends incomplete",
                            {"missing": missing})
            self._pump(self._frames_for(0.01))
        self._publish_fits(final=True)
        self._publish("on_test_end", test_id, True)
        self.summary.completed.append(test_id)
        self._spec = None

    def _pause(self, step: Pause) -> None:
        self._emit_event("pause", f"{step.reason} pause {step.seconds:g} s",
                         {"seconds": step.seconds, "reason": step.reason})
        restart = self.options.monitor_rate_hz != self._rate
        if restart:
            self._stop_stream()
            self.daq.configure(self.options.monitor_rate_hz)
            self._rate = self.options.monitor_rate_hz
            self._start_stream()
        t0 = self._t_daq
        while self._t_daq - t0 < step.seconds:
            self._pump(self._frames_for(t0 + step.seconds - self._t_daq))
        if restart:
            self._stop_stream()
            self.daq.configure(self._normal_rate)
            self._rate = self._normal_rate
            self._start_stream()

    def _finish(self) -> None:
        self._set_current(0.0)
        self.supply.set_output(False)
        self.actuator.stop()
        self.actuator.disable()
        self._enabled = False
        self._stop_stream()

    # ------------------------------------------------------------------ acquisition

    def _frames_for(self, seconds: float) -> int:
        return max(1, math.ceil(seconds * self._rate - 1e-9))

    def _pump_for(self, seconds: float) -> None:
        """Read the DAQ for ``seconds`` of its own time (the pacer's sleep)."""
        t_end = self._t_daq + seconds
        while self._t_daq < t_end - 0.5 / self._rate:
            self._pump(self._frames_for(t_end - self._t_daq))

    def _pump(self, max_frames: int | None = None) -> SampleBlock:
        """Read one block: publish it, check the interlocks, cut cycles, run periodic checks."""
        self._check_stop()
        if not self._streaming:
            raise _Stop("fault", "DAQ is not streaming", fatal=True)
        if self._short_since is not None:  # the last read found little: let data gather
            wait = self.options.min_block_s - (self._clock() - self._short_since)
            if wait > 0:
                self._sleep(wait)
        try:
            t_read = self._clock()
            block = self.daq.read_block(max_frames=max_frames,
                                        timeout_s=self.options.daq_timeout_s)
        except DeviceTimeout as err:
            raise _Stop("fault", f"DAQ: {err.problem}",
                        {"device": err.device, "error": "DeviceTimeout"}) from err
        except LinkError as err:
            raise _Stop("fault", f"DAQ link lost: {err.problem}",
                        {"device": err.device, "error": "LinkError"}) from err
        n = len(block)
        short = n < self.options.min_block_s * self._rate and (max_frames is None
                                                                or n < max_frames)
        self._short_since = t_read if short else None
        self._t_daq = float(block.t[-1]) + 1.0 / self._rate
        s = self.summary
        s.samples += n
        s.lost_frames += block.lost_frames
        s.crc_errors += block.crc_errors
        self._recent.append((block.t, block.x_m))
        while len(self._recent) > 1 and self._recent[1][0][-1] < block.t[-1] - 2.0 / self._freq:
            self._recent.popleft()
        self._publish("on_block", block)
        self._interlocks(block)
        if self._splitter is not None:
            for cyc in self._splitter.push(block.t, block.x_m, block.F_N, block.I_A, block.T_C):
                self._on_cycle(cyc)
        self._periodic()
        return block

    def _interlocks(self, b: SampleBlock) -> None:
        lim = self.limits
        f = float(np.max(np.abs(b.F_N)))
        if not f <= lim.max_force_N:
            raise _Stop("trip", f"force: |F| = {f:.0f} N exceeds limits.max_force_N = "
                        f"{lim.max_force_N:g} N", {"limit": "force", "value": f,
                                                   "threshold": lim.max_force_N})
        x = float(np.max(np.abs(b.x_m)))
        if not x <= lim.max_stroke_mm * 1e-3:
            raise _Stop("trip", f"stroke: |x| = {x * 1e3:.2f} mm exceeds limits.max_stroke_mm = "
                        f"{lim.max_stroke_mm:g} mm", {"limit": "stroke", "value": x,
                                                      "threshold": lim.max_stroke_mm * 1e-3})
        if b.I_A is not None:
            i = float(np.max(np.abs(b.I_A)))
            if not i <= lim.max_current_A:
                raise _Stop("trip", f"current: |I| = {i:.3f} A exceeds limits.max_current_A = "
                            f"{lim.max_current_A:g} A", {"limit": "current", "value": i,
                                                         "threshold": lim.max_current_A})
        if b.T_C is not None:
            temp = float(np.max(b.T_C))
            if not temp <= lim.max_temperature_C:
                raise _Stop("trip", f"temperature: T = {temp:.1f} °C exceeds "
                            f"limits.max_temperature_C = {lim.max_temperature_C:g} °C",
                            {"limit": "temperature", "value": temp,
                             "threshold": lim.max_temperature_C})
        if b.lost_frames:
            self._test_lost += b.lost_frames
            if self._test_lost > self.options.max_lost_frames:
                raise _Stop("trip", f"lost frames: {self._test_lost} DAQ frames lost, more "
                            f"than max_lost_frames = {self.options.max_lost_frames}",
                            {"limit": "lost_frames", "value": self._test_lost,
                             "threshold": self.options.max_lost_frames})
        self._daq_status_event(b)

    def _daq_status_event(self, b: SampleBlock) -> None:
        """Turn the DAQ's status byte into ``daq_status`` events in the log.

        A block with overruns, or the onset of ADC saturation, is an event; a saturation that
        persists is not repeated.
        """
        over, sat = int(getattr(b, "overruns", 0)), int(getattr(b, "saturated_frames", 0))
        was = bool(getattr(self, "_daq_saturated", False))
        if over or (sat and not was):
            self._emit_event("daq_status", f"DAQ reports {over} FIFO overrun(s) and {sat} "
                             f"frame(s) with an ADC at full scale in {len(b)} frames from "
                             f"frame {b.seq0}", {"overruns": over, "saturated_frames": sat,
                                                 "seq0": int(b.seq0)})
        self._daq_saturated = sat > 0

    def _periodic(self) -> None:
        now = self._clock()
        if self._enabled and now - self._last_beat >= self.actuator.heartbeat_period_s:
            gap = now - self._last_beat
            try:
                self.actuator.heartbeat()
            except DeviceError as err:
                raise _Stop("fault", f"heartbeat: {err}", {"limit": "heartbeat",
                                                           "device": err.device}) from err
            self._last_beat = now
            wd = self.options.heartbeat_timeout_s
            if wd is not None and gap > wd:
                raise _Stop("trip", f"heartbeat: {gap:.2f} s since the last heartbeat, longer "
                            f"than the drive's watchdog timeout {wd:g} s",
                            {"limit": "heartbeat", "value": gap, "threshold": wd})
            try:
                st = self.actuator.check()
            except DeviceFault as err:
                raise _Stop("fault", f"{err.device} fault: {err.problem}",
                            {"device": err.device, "code": err.code}) from err
            if st.at_limit:
                raise _Stop("trip", "stroke: the drive reports its travel limit",
                            {"limit": "stroke", "device": self.actuator.name})
        if (not self._in_supply
                and now - self._last_supply_check >= self.options.supply_check_period_s):
            self._last_supply_check = now
            try:
                self.supply.check_errors()
            except DeviceFault as err:
                raise _Stop("fault", f"{err.device} fault: {err.problem}",
                            {"device": err.device, "code": err.code}) from err
        self._publish_fits()
        self._check_fitter()

    def _check_fitter(self) -> None:
        """A dead fitter worker stops the test at once (its cycles could never be fitted)."""
        fitter = self._fitter
        if fitter is None:
            return
        why = fitter.dead()
        if why is not None:
            raise _Stop("fault", f"{why}; the test stops (its cycles cannot be fitted) and "
                        "the fitter is restarted before the next test", {"device": "fitter"})

    def _publish_fits(self, final: bool = False) -> None:
        if self._fitter is None:
            return
        for out in self._fitter.poll():
            if self._spec is None or out.job.test_id != self._spec.test_id:
                self._late_fits += 1  # its test has ended; never published after on_test_end
                continue
            if out.record is None:
                self.summary.fit_failures += 1
                self._emit_event("fit_failed", f"fit of cycle {out.job.index} failed: "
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
            self._emit_event("cycle_rejected", f"a cycle of {n} samples after one of {prev_n}: "
                             "not a steady cycle, not recorded", {"samples": n,
                                                                  "previous": prev_n})
            return
        if self._phase == "settle":
            stats = cycle_stats(x, F, self._freq)
            self._settle_seen += 1
            prev = self._prev_stats
            self._prev_stats = stats
            if prev is not None and self._settle_seen >= self._settle_min:
                tol = self._settle_tol
                if (_rel(stats.amplitude_m, prev.amplitude_m) < tol
                        and _rel(stats.force_pp_n, prev.force_pp_n) < tol
                        and _rel(stats.ceq_ns_m, prev.ceq_ns_m) < tol):
                    self._steady = True
            return
        if self._phase != "record" or self._spec is None:
            return
        spec = self._spec
        ready = self._perf()
        freq = cycle_frequency(t, x, self._freq)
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


# ----------------------------------------------------------------------------- convenience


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

    A campaign outside the envelope raises :class:`rig.errors.LimitError` before any device is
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
