"""A sink in its own thread (:class:`BackgroundSink`), so a slow disk never stalls acquisition."""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

from rig.core.sink import RelaySink, Sink

__all__ = ["BackgroundSink"]


class BackgroundSink(RelaySink):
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

    def relay(self, method: str, *args: Any) -> None:
        """Queue the call for the writer thread (raises the inner sink's error, if it failed)."""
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
