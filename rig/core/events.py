"""The kinds of :class:`rig.core.records.EventRecord`: one enum for whoever emits or reads them.

An event's ``kind`` is stored in the log as the member's string value (``"trip"``, ...), the
same strings as before the enum, so old logs still read. ``EventKind`` is a ``StrEnum``: a
member equals its string (``EventKind.TRIP == "trip"``), so a kind read back from a log is
compared with the members directly.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["FAULT_KINDS", "STOP_KINDS", "TRIP_KINDS", "EventKind"]


class EventKind(StrEnum):
    """Every kind of event the engine writes to the log."""

    #: an interlock tripped (data: ``limit``, ``value``, ``threshold``)
    TRIP = "trip"
    #: a device fault, a lost link, a failed log or a dead fitter (data: ``device``)
    FAULT = "fault"
    #: Ctrl-C or another terminating signal
    INTERRUPT = "interrupt"
    #: an unexpected error (a bug): the run ends after the safe state
    ERROR = "error"
    #: the fits of a test were not all back within ``fit_timeout_s``
    FIT_TIMEOUT = "fit_timeout"
    #: whether the safe state was confirmed after a stop (data: ``confirmed``, ``errors``)
    SAFE_STATE = "safe_state"
    #: the operator's decision after a stop (data: ``decision``)
    OPERATOR = "operator"
    #: a cooling or operator pause began
    PAUSE = "pause"
    #: the response was steady after this many cycles
    STEADY = "steady"
    #: not steady within the settling budget; recorded anyway
    SETTLE_TIMEOUT = "settle_timeout"
    #: a cycle whose length is not that of the one before it was not recorded
    CYCLE_REJECTED = "cycle_rejected"
    #: the frequency of a recorded cycle could not be measured; the nominal one was used
    FREQUENCY_FALLBACK = "frequency_fallback"
    #: a cycle's on-line fit raised
    FIT_FAILED = "fit_failed"
    #: a fit came back after its test had ended; it is not published
    LATE_FIT = "late_fit"
    #: a dead fitter worker was replaced
    FITTER_RESTART = "fitter_restart"
    #: a latched drive fault was cleared before starting
    FAULT_RESET = "fault_reset"
    #: the DAQ's status byte reported FIFO overruns or ADC saturation
    DAQ_STATUS = "daq_status"
    #: a displacement program began (data: ``points``, ``rate_hz``, ``duration_s``, ``mode``)
    PROGRAM = "program"


#: The kinds that stop a test (:attr:`rig.engine.RunSummary.trips`).
STOP_KINDS: frozenset[EventKind] = frozenset(
    {EventKind.TRIP, EventKind.FAULT, EventKind.INTERRUPT, EventKind.ERROR})
#: The kinds the live view and the report mark as an interlock trip.
TRIP_KINDS: tuple[EventKind, ...] = (EventKind.TRIP,)
#: The kinds the live view and the report mark as a fault.
FAULT_KINDS: tuple[EventKind, ...] = (EventKind.FAULT,)
