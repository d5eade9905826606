"""What the sequencer may ask of each device, and what a driver needs of its transport.

The engine depends on these small Protocols only; :mod:`drivers.actuator`,
:mod:`drivers.daq` and :mod:`drivers.supply` implement them over real links, whichever device is
at the other end (the dyno or its emulator). Every device has :meth:`safe_state`, which puts the
hardware in its safe condition (actuator stopped and disabled, coil current zero and output off,
DAQ not streaming) and is meant to be called on every exit path, including after a fault.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from rig.core.config import ProgramConfig
from rig.core.records import SampleBlock

__all__ = [
    "Actuator",
    "ActuatorStatus",
    "CoilSupply",
    "Daq",
    "Device",
    "ProgramPlayer",
    "RegisterClient",
    "SerialTransport",
    "reopen",
]


# --------------------------------------------------------------------------- transports


class SerialTransport(Protocol):
    """The part of ``serial.Serial`` the serial drivers use (``serial_for_url`` returns one).

    ``read`` returns fewer bytes than asked when ``timeout`` expires; I/O problems raise
    ``OSError`` (``serial.SerialException`` is one).
    """

    timeout: float | None

    @property
    def in_waiting(self) -> int:
        """Bytes received and not yet read."""
        ...

    @property
    def is_open(self) -> bool:
        """Whether the port is open."""
        ...

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most ``timeout``."""
        ...

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        """Read until ``expected`` is seen, ``size`` bytes are read or ``timeout`` expires."""
        ...

    def write(self, data: bytes) -> int | None:
        """Write all of ``data``."""
        ...

    def reset_input_buffer(self) -> None:
        """Discard received bytes not yet read."""
        ...

    def open(self) -> None:
        """(Re)open the port with its current settings."""
        ...

    def close(self) -> None:
        """Close the port."""
        ...


class RegisterClient(Protocol):
    """The part of a synchronous pymodbus client the actuator driver uses.

    ``ModbusTcpClient`` and ``ModbusSerialClient`` are ones. Results are pymodbus PDUs
    (``isError()``, ``registers``).
    """

    def connect(self) -> bool:
        """(Re)connect; ``False`` if the link cannot be opened."""
        ...

    def close(self) -> None:
        """Close the link."""
        ...

    def read_holding_registers(self, address: int, *, count: int = ..., device_id: int = ...,
                               no_response_expected: bool = ...) -> Any:
        """Function 3."""
        ...

    def read_input_registers(self, address: int, *, count: int = ..., device_id: int = ...,
                             no_response_expected: bool = ...) -> Any:
        """Function 4."""
        ...

    def read_device_information(self, *, read_code: int | None = ..., object_id: int = ...,
                                device_id: int = ..., no_response_expected: bool = ...) -> Any:
        """Function 43/14 (read device identification)."""
        ...

    def write_register(self, address: int, value: int, *, device_id: int = ...,
                       no_response_expected: bool = ...) -> Any:
        """Function 6."""
        ...

    def write_registers(self, address: int, values: Sequence[int], *, device_id: int = ...,
                        no_response_expected: bool = ...) -> Any:
        """Function 16."""
        ...


# --------------------------------------------------------------------------- devices


@runtime_checkable
class Device(Protocol):
    """Anything on the rig."""

    name: str

    def safe_state(self) -> None:
        """Put the hardware in its safe condition; works after a fault.

        Raises :class:`rig.core.errors.DeviceError` only if the safe state could not be confirmed.
        """
        ...

    def close(self) -> None:
        """Release the transport (does not change the hardware state)."""
        ...


@dataclass(frozen=True)
class ActuatorStatus:
    """One reading of the drive's status registers."""

    ready: bool
    running: bool
    fault: bool
    at_limit: bool
    fault_code: int
    fault_text: str
    position_m: float
    status_word: int


@runtime_checkable
class Actuator(Device, Protocol):
    """The dyno's servo drive: a sine of commanded amplitude and frequency."""

    @property
    def heartbeat_period_s(self) -> float:
        """Call :meth:`heartbeat` at least this often while the drive is enabled."""
        ...

    def initialize(self) -> ActuatorStatus:
        """Arm the watchdog, send a first heartbeat and read the status."""
        ...

    def enable(self) -> None:
        """Enable the drive (servo on, no motion)."""
        ...

    def disable(self) -> None:
        """Disable the drive."""
        ...

    def set_sine(self, amplitude_m: float, frequency_hz: float) -> None:
        """Select sine mode with this amplitude and frequency (refused beyond the limits)."""
        ...

    def start(self) -> None:
        """Start the sine motion."""
        ...

    def stop(self) -> None:
        """Stop the motion (the drive ramps down)."""
        ...

    def status(self) -> ActuatorStatus:
        """Read the status registers."""
        ...

    def check(self) -> ActuatorStatus:
        """Read the status; raise :class:`rig.core.errors.DeviceFault` if the drive reports one."""
        ...

    def heartbeat(self) -> None:
        """Feed the drive's watchdog."""
        ...

    def reset_fault(self) -> None:
        """Ask the drive to clear a latched fault."""
        ...


@runtime_checkable

@runtime_checkable
class ProgramPlayer(Protocol):
    """A drive that plays displacement programs (``[actuator.program]`` of the rig config).

    ``program.kind = "table"``: :meth:`load_program` uploads the history (points
    ``1 / program.rate_hz`` apart), then ``start()`` plays it. ``"stream"``:
    :meth:`start_stream`, then :meth:`write_setpoint` at the configured rate.
    """

    @property
    def program(self) -> ProgramConfig:
        """How the drive plays programs (rate, table or stream)."""
        ...

    def load_program(self, x_m: Sequence[float], *,
                     between: Callable[[], None] | None = None) -> int:
        """Upload a history to the drive's waveform table; returns the requests sent.

        ``between`` is called after every block (to feed the watchdog).
        """
        ...

    def start_stream(self, x0_m: float) -> None:
        """Select streaming mode at ``x0_m`` and start."""
        ...

    def write_setpoint(self, x_m: float) -> None:
        """The next position setpoint of a streamed program [m]."""
        ...

class Daq(Device, Protocol):
    """The streaming DAQ: SI sample blocks with frame-loss accounting."""

    @property
    def sample_rate_hz(self) -> int:
        """Configured sample rate."""
        ...

    @property
    def signals(self) -> tuple[str, ...]:
        """The signals carried, in frame order (``x_m``, ``F_N``, ``I_A``, ``T_C``)."""
        ...

    def initialize(self) -> str:
        """Identify the DAQ, check its channel count and set the configured rate."""
        ...

    def configure(self, sample_rate_hz: int) -> None:
        """Set the sample rate (only while not streaming)."""
        ...

    def zero(self, signal: str) -> None:
        """Tare a channel at its present reading (only while not streaming)."""
        ...

    def start(self) -> None:
        """Start streaming; sample times restart at 0."""
        ...

    def read_block(self, max_frames: int | None = None,
                   timeout_s: float | None = None) -> SampleBlock:
        """The next samples (at least one frame), in SI units."""
        ...

    def stop(self) -> int:
        """Stop streaming; returns the number of frames the DAQ says it sent."""
        ...


@runtime_checkable
class CoilSupply(Device, Protocol):
    """The MR coil's current supply; current changes are ramped at the configured slew rate."""

    @property
    def setpoint_a(self) -> float:
        """The last current setpoint the supply confirmed."""
        ...

    def initialize(self) -> str:
        """Identify the supply and read its present setpoint."""
        ...

    def set_output(self, on: bool) -> None:
        """Switch the output (switching off ramps the current to zero first)."""
        ...

    def set_current(self, current_a: float) -> None:
        """Ramp the current to ``current_a`` (refused beyond the limits)."""
        ...

    def measure_current(self) -> float:
        """The measured output current [A]."""
        ...

    def check_errors(self) -> None:
        """Drain the error queue; raise :class:`rig.core.errors.DeviceFault` if it held any."""
        ...


def reopen(transport: SerialTransport, device: str) -> None:
    """Close and reopen a serial transport (the port the rig config names).

    Raises :class:`rig.core.errors.LinkError` naming ``device`` when it cannot be reopened.
    """
    from rig.core.errors import LinkError

    try:
        transport.close()
    except OSError:
        pass
    try:
        transport.open()
    except OSError as err:
        raise LinkError(device, f"link down and cannot be reopened: {err}") from err
