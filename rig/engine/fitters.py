"""On-line fitters: the cycles of a test fitted beside acquisition, one result protocol.

The engine queues each recorded cycle as a :class:`FitJob` and polls :class:`FitOutcome` s
back (:class:`Fitter`). Three fitters keep that protocol:

* :class:`ThreadFitter`: one worker thread (the default);
* :class:`ProcessFitter`: one worker process, its own interpreter and core (no GIL shared
  with acquisition), niced below the controller;
* :class:`InlineFitter`: the fit runs in the caller's thread at :meth:`~InlineFitter.submit`
  (deterministic: what the engine's logic tests use, with a clock driven by the DAQ).

Every fitter runs :func:`rig.analysis.online.fit_cycle` at the cycle's measured frequency.
``FitRecord.latency_s`` is the time from the moment the engine had the cycle to the moment its
fit was ready (queueing and transfer included).
"""

from __future__ import annotations

import contextlib
import queue
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from rig.analysis.online import ONLINE_MODELS, fit_cycle
from rig.analysis.warmup import Progress as WarmupProgress
from rig.analysis.warmup import warm_up
from rig.core.errors import FitterError
from rig.core.records import FitRecord

__all__ = [
    "FITTER_NICENESS",
    "FitJob",
    "FitOutcome",
    "Fitter",
    "InlineFitter",
    "ProcessFitter",
    "ThreadFitter",
]

Array = np.ndarray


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

    ``frequency_hz`` is the cycle's measured frequency
    (:func:`rig.analysis.online.estimate_cycle_frequency`), so the fit does not search again.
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


class Fitter(Protocol):
    """What the engine asks of an on-line fitter."""

    def submit(self, job: FitJob) -> None:
        """Queue a cycle for fitting."""
        ...

    def poll(self) -> list[FitOutcome]:
        """Every result ready now."""
        ...

    def outstanding(self, test_id: str) -> int:
        """Fits of ``test_id`` submitted and not yet handed back by :meth:`poll`."""
        ...

    def dead(self) -> str | None:
        """Why the fitter can fit no more (its worker died), or ``None`` while it works."""
        ...

    def close(self) -> None:
        """Stop the worker (a fit in progress is finished first)."""
        ...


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
            try:
                how = f"killed by {signal.Signals(-code).name}"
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




class InlineFitter(_FitResults):
    """Fits each cycle at once, in the caller's thread (no worker).

    Deterministic, so the engine's logic can be tested on a virtual clock: a result is handed
    back by the first :meth:`poll` after its submission, or ``lag_polls`` polls later (the lag
    of a busy worker, counted in polls instead of seconds). :meth:`kill` makes it dead, as a
    worker that died would be.
    """

    def __init__(self, models: Sequence[str] = ONLINE_MODELS,
                 clock: Callable[[], float] = time.perf_counter, *, warm: bool = True,
                 lag_polls: int = 0) -> None:
        self.models = tuple(models)
        self._clock = clock
        if warm:
            warm_up(self.models, None)
        self._done: queue.Queue[FitOutcome] = queue.Queue()
        self._outstanding: dict[str, int] = {}
        self._lock = threading.Lock()
        self._dead: str | None = None
        self._lag = lag_polls
        self._held: list[tuple[int, FitOutcome]] = []
        self.closed = False

    def poll(self) -> list[FitOutcome]:
        """Every result whose lag has passed."""
        still: list[tuple[int, FitOutcome]] = []
        for polls_left, out in self._held:
            if polls_left <= 0:
                self._done.put(out)
            else:
                still.append((polls_left - 1, out))
        self._held = still
        return super().poll()

    def submit(self, job: FitJob) -> None:
        """Fit the cycle now; its outcome waits for :meth:`poll` (``lag_polls``)."""
        with self._lock:
            self._outstanding[job.test_id] = self._outstanding.get(job.test_id, 0) + 1
        try:
            fields, compute = _fit_job(job.t, job.x, job.F, job.frequency_hz, self.models)
            out = _outcome(job, fields, compute, None, self._clock())
        except Exception as err:  # reported as an event, as the other fitters do
            out = _outcome(job, None, 0.0, f"{type(err).__name__}: {err}", self._clock())
        self._held.append((self._lag, out))

    def kill(self, why: str = "the inline fitter was killed") -> None:
        """From now on :meth:`dead` says ``why``."""
        self._dead = why

    def dead(self) -> str | None:
        """Why this fitter can fit no more (only after :meth:`kill`)."""
        return self._dead

    def close(self) -> None:
        """Nothing to stop."""
        self.closed = True
