"""The sink interface: what a subscriber of the engine's records promises, and what a test is.

The engine publishes, per test, in this order::

    on_test_start(spec)            spec: anything with test_id, current_a, frequency_hz, amplitude_m
    on_block(SampleBlock)  *       raw samples as the DAQ delivers them
    on_cycle(CycleRecord)  *       after the blocks that hold its samples
    on_fit(FitRecord)      *       after its cycle; all fits of a test before on_test_end
    on_event(EventRecord)  *       any time, also between tests (test_id None)
    on_test_end(test_id, completed)
    ...
    close()                        once, on every exit path

A sink never writes back to the engine and must not block acquisition for long. The sinks
themselves (log writer, fan-out) are in :mod:`rig.sinks`, the live view in :mod:`rig.live`.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from rig.core.records import CycleRecord, EventRecord, FitRecord, SampleBlock

__all__ = ["BaseSink", "RelaySink", "Sink", "SpecLike"]


@runtime_checkable
class SpecLike(Protocol):
    """What the log needs to know about a test: anything with these four attributes.

    The campaign's own test spec (``sequences``) satisfies it; so does
    :class:`rig.log.TestSetpoint`.
    """

    @property
    def test_id(self) -> str:
        """Unique id of the test within the campaign."""
        ...

    @property
    def current_a(self) -> float:
        """Coil current setpoint, A."""
        ...

    @property
    def frequency_hz(self) -> float:
        """Drive frequency, Hz."""
        ...

    @property
    def amplitude_m(self) -> float:
        """Displacement amplitude, m."""
        ...


@runtime_checkable
class Sink(Protocol):
    """What a subscriber promises: one method per record kind, plus test bounds and close."""

    def on_test_start(self, spec: SpecLike) -> None:
        """A test begins with these setpoints."""
        ...

    def on_block(self, block: SampleBlock) -> None:
        """A block of raw samples of the test in progress (or between tests)."""
        ...

    def on_cycle(self, cycle: CycleRecord) -> None:
        """A whole cycle of the test in progress."""
        ...

    def on_fit(self, fit: FitRecord) -> None:
        """The fits of one cycle."""
        ...

    def on_event(self, event: EventRecord) -> None:
        """Something happened (trip, fault, pause, ...)."""
        ...

    def on_test_end(self, test_id: str, completed: bool) -> None:
        """The test ended; ``completed`` says it is whole."""
        ...

    def close(self) -> None:
        """The campaign is over (normally or not); release everything."""
        ...


class BaseSink:
    """A sink that ignores everything; subclass it and override what you need."""

    def on_test_start(self, spec: SpecLike) -> None:
        """Ignore."""

    def on_block(self, block: SampleBlock) -> None:
        """Ignore."""

    def on_cycle(self, cycle: CycleRecord) -> None:
        """Ignore."""

    def on_fit(self, fit: FitRecord) -> None:
        """Ignore."""

    def on_event(self, event: EventRecord) -> None:
        """Ignore."""

    def on_test_end(self, test_id: str, completed: bool) -> None:
        """Ignore."""

    def close(self) -> None:
        """Nothing to release."""


class RelaySink(BaseSink):
    """A sink that hands every record to one method, :meth:`relay` (fan-outs, queues).

    Subclasses define ``relay(method, *args)`` (the :class:`Sink` method's name and its
    arguments) and their own :meth:`close`.
    """

    def relay(self, method: str, *args: Any) -> None:  # pragma: no cover - abstract
        """Deliver one call of ``method`` with ``args``."""
        raise NotImplementedError

    def on_test_start(self, spec: SpecLike) -> None:
        """Relay."""
        self.relay("on_test_start", spec)

    def on_block(self, block: SampleBlock) -> None:
        """Relay."""
        self.relay("on_block", block)

    def on_cycle(self, cycle: CycleRecord) -> None:
        """Relay."""
        self.relay("on_cycle", cycle)

    def on_fit(self, fit: FitRecord) -> None:
        """Relay."""
        self.relay("on_fit", fit)

    def on_event(self, event: EventRecord) -> None:
        """Relay."""
        self.relay("on_event", event)

    def on_test_end(self, test_id: str, completed: bool) -> None:
        """Relay."""
        self.relay("on_test_end", test_id, completed)
