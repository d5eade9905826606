"""Subscribers: where the engine's records go (log writer, live view, plain log, ...).

The sink interface (:class:`Sink`, :class:`BaseSink`, :class:`SpecLike`) and the order the engine
publishes records in are in :mod:`rig.core.sink`; they are re-exported here.

A sink never writes back to the engine and must not block acquisition for long.
:class:`Fanout` delivers every record to several sinks and keeps going when one of them fails, so
a broken live view cannot stop the log; the first failure is raised once everybody has the record.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock
from rig.core.sink import BaseSink, RelaySink, Sink, SpecLike
from rig.log import CampaignLog, ResumeInfo, TestSetpoint

__all__ = ["BaseSink", "Fanout", "LogSink", "Sink", "SpecLike", "TestSetpoint"]


class LogSink(BaseSink):
    """Writes every record into a :class:`rig.log.CampaignLog` (see that module for the design).

    Blocks that arrive while no test is in progress (ramps between tests) are not logged; they
    are counted in :attr:`blocks_outside_tests`. Every other problem raises LogError.
    """

    def __init__(self, log: CampaignLog) -> None:
        self.log = log
        self.blocks_outside_tests = 0

    @classmethod
    def create(cls, path: str | os.PathLike[str], **kwargs: Any) -> LogSink:
        """A sink on a new log (keyword arguments as :meth:`CampaignLog.create`)."""
        return cls(CampaignLog.create(path, **kwargs))

    @classmethod
    def resume(cls, path: str | os.PathLike[str], **kwargs: Any) -> LogSink:
        """A sink on a resumed log (keyword arguments as :meth:`CampaignLog.resume`)."""
        return cls(CampaignLog.resume(path, **kwargs))

    @property
    def resume_info(self) -> ResumeInfo | None:
        """What resuming found (None for a new log)."""
        return self.log.resume_info

    @property
    def completed(self) -> tuple[str, ...]:
        """Ids of the tests complete in the log; the engine skips these."""
        return self.log.completed

    def on_test_start(self, spec: SpecLike) -> None:
        """Start the test's group."""
        self.log.start_test(spec)

    def on_block(self, block: SampleBlock) -> None:
        """Append raw samples to the test in progress."""
        if self.log.current_test is None:
            self.blocks_outside_tests += 1
            return
        self.log.append_block(block)

    def on_cycle(self, cycle: CycleRecord) -> None:
        """Record the cycle and commit (the per-cycle flush)."""
        self.log.add_cycle(cycle)

    def on_fit(self, fit: FitRecord) -> None:
        """Record the fit and commit."""
        self.log.add_fit(fit)

    def on_event(self, event: EventRecord) -> None:
        """Record the event and commit."""
        self.log.add_event(event)

    def on_test_end(self, test_id: str, completed: bool) -> None:
        """End the test; complete only if the engine says it is whole."""
        self.log.end_test(test_id, completed)

    def close(self) -> None:
        """Close the log cleanly."""
        self.log.close()


class Fanout(RelaySink):
    """Deliver each record to every sink in order; one failing sink does not starve the others.

    After all sinks had the record, the first exception is re-raised; ``on_error`` (if given)
    sees every failure as ``(sink, method name, exception)``.
    """

    def __init__(
        self,
        sinks: Sequence[Sink],
        on_error: Callable[[Sink, str, BaseException], None] | None = None,
    ) -> None:
        self.sinks = tuple(sinks)
        self.on_error = on_error

    def relay(self, method: str, *args: Any) -> None:
        """Call ``method`` on every sink, each one even if another fails; raise the first error."""
        first: Exception | None = None
        for s in self.sinks:
            try:
                getattr(s, method)(*args)
            except Exception as err:  # isolate sinks from each other
                if self.on_error is not None:
                    self.on_error(s, method, err)
                first = first or err
        if first is not None:
            raise first

    def close(self) -> None:
        """Close every sink (each one even if another fails)."""
        self.relay("close")

