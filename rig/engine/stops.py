"""Why a test stops: the engine's internal :class:`Stop`, and every error turned into one.

Inside the engine a trip, a device fault, Ctrl-C or a failed log is a :class:`Stop` carrying
the event that goes to the log: its kind (:class:`rig.core.events.EventKind`), message and
data, and whether the campaign can go on (``fatal``). Interlocks raise
:class:`rig.core.errors.InterlockTrip` and drivers :class:`rig.core.errors.DeviceError` s;
:func:`as_stop` translates them (and ``KeyboardInterrupt``) at the one place the runner
catches them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from drivers.protocols import Device
from rig.core.errors import DeviceError, DeviceFault, InterlockTrip
from rig.core.events import EventKind
from rig.engine.signals import signal_reason

__all__ = ["Stop", "as_stop", "reach_safe_state"]


class Stop(Exception):
    """Stop the test now (a trip, a fault, Ctrl-C, a failed log): the event to log."""

    def __init__(self, kind: EventKind, message: str, data: dict[str, Any] | None = None,
                 fatal: bool = False) -> None:
        self.kind = kind
        self.message = message
        self.data = data or {}
        self.fatal = fatal
        super().__init__(message)


def as_stop(exc: BaseException, signum: int | None = None) -> Stop:
    """The stop an exception caught by the runner means (``signum``: the signal seen, if any).

    A :class:`~rig.core.errors.RigError` that is neither a trip nor a device error (a limit refused,
    say) is a fatal fault: the campaign cannot go on as planned.
    """
    if isinstance(exc, Stop):
        return exc
    if isinstance(exc, KeyboardInterrupt):
        return Stop(EventKind.INTERRUPT, signal_reason(signum))
    if isinstance(exc, InterlockTrip):
        return Stop(EventKind.TRIP, exc.reason, dict(exc.data))
    if isinstance(exc, DeviceFault):
        return Stop(EventKind.FAULT, f"{exc.device} fault: {exc.problem}",
                    {"device": exc.device, "code": exc.code})
    if isinstance(exc, DeviceError):
        return Stop(EventKind.FAULT, f"{exc.device}: {exc.problem}",
                    {"device": exc.device, "error": type(exc).__name__})
    return Stop(EventKind.FAULT, str(exc), {"error": type(exc).__name__}, fatal=True)


def reach_safe_state(devices: Sequence[Device]) -> list[str]:
    """Every device's ``safe_state()``, each one tried whatever the others do; the errors.

    A device that fails is tried once more after the others (a link that dropped may be
    back); only the second failure counts. An empty list: the safe state is confirmed.
    """
    errors: list[str] = []
    failed = [dev for dev in devices if not _try_safe(dev, None)]
    for dev in failed:
        _try_safe(dev, errors)
    return errors


def _try_safe(dev: Device, errors: list[str] | None) -> bool:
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
