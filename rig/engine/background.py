"""A sink in its own thread (:class:`BackgroundSink`), so a slow disk never stalls acquisition."""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock
from rig.core.sink import BaseSink, Sink, SpecLike

__all__ = ["BackgroundSink"]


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
            raise RuntimeError("BackgroundSink is closed")  # a programming error, not a fault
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
