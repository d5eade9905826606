"""One exception tree for the whole project.

Every error a user can cause or a device can raise is a :class:`RigError`; the command line turns
those into a one-line message and a non-zero exit status, never a traceback::

    RigError                      anything rig reports to the user
    ├── InputError                a user-supplied file or value is wrong
    │   ├── RecordingError        a recording CSV cannot be read or analysed (names the file)
    │   ├── ConfigError           a rig, sim or campaign file is invalid (names the file and field)
    │   └── LimitError            a setpoint or test exceeds the rig's safety envelope
    ├── AnalysisError             a record is readable but cannot be analysed as asked
    ├── DeviceError               a device misbehaved (names the device)
    │   ├── DeviceTimeout         no answer within the configured time
    │   ├── LinkError             the transport dropped or could not be opened
    │   ├── ProtocolError         a well-formed reply that violates the protocol
    │   └── DeviceFault           the device reports a fault of its own (fault code)
    ├── InterlockTrip             a safety limit tripped during a test
    ├── FitterError               the on-line fitter could not start or stopped working
    └── LogError                  the campaign log cannot be created, read or resumed

Vendor exceptions (pyserial, pymodbus, h5py) are translated at the edge with ``raise ... from err``.
A DAQ frame that fails its framing or CRC is not an error: the driver counts it
(``SampleBlock.crc_errors``, ``lost_frames``) and resynchronises; too many lost frames in a
test are an interlock trip.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


class RigError(Exception):
    """Base of every error rig reports to a user."""


class InputError(RigError):
    """A user-supplied file or value is wrong."""


class RecordingError(InputError):
    """A recording file cannot be read or analysed; the message names the file."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        self.problem = problem
        super().__init__(f"{source}: {problem}")


class ConfigError(InputError):
    """A configuration or campaign file is invalid; the message names the file and field."""


class LimitError(InputError):
    """A setpoint or test would exceed the rig's configured safety envelope."""


class FitterError(RigError):
    """The on-line fitter (its worker process) could not start or stopped working."""


class AnalysisError(RigError):
    """A record is readable but cannot be analysed as asked."""


class DeviceError(RigError):
    """A device misbehaved; ``device`` names it."""

    def __init__(self, device: str, problem: str) -> None:
        self.device = device
        self.problem = problem
        super().__init__(f"{device}: {problem}")


class DeviceTimeout(DeviceError):
    """The device did not answer within the configured time."""


class LinkError(DeviceError):
    """The transport to the device dropped or could not be opened."""


class ProtocolError(DeviceError):
    """A well-formed reply that violates the protocol (unexpected echo, exception code)."""


class DeviceFault(DeviceError):
    """The device itself reports a fault (for example a drive fault code)."""

    def __init__(self, device: str, problem: str, code: int | None = None) -> None:
        self.code = code
        super().__init__(device, problem)


class InterlockTrip(RigError):
    """A safety interlock tripped; ``reason`` says which limit and the value seen.

    ``data`` holds them for the log (``limit``, and ``value``/``threshold`` where there are).
    """

    def __init__(self, reason: str, data: Mapping[str, Any] | None = None) -> None:
        self.reason = reason
        self.data: dict[str, Any] = dict(data or {})
        super().__init__(reason)


class LogError(RigError):
    """The campaign log cannot be created, read or resumed."""
