"""The rig config (``rig.toml``): where the devices are, how to reach them, the safety envelope.

A rig config is plain data (pydantic models, ``extra="forbid"``, frozen); it does no I/O. One
function, :func:`load_rig_config`, reads a TOML file and raises :class:`rig.errors.ConfigError`
naming the file and the offending field. :func:`rig.wiring.open_rig` turns a config into opened
transports and drivers.

Sections::

    name = "..."
    [actuator]            servo drive over Modbus: link, unit id, timeouts, register map as data
      [actuator.link]     kind = "tcp" (host, port) or kind = "rtu" (url, baudrate, ...)
      [actuator.registers.<field>]  address, words, signed, scale (SI units per count), table
      [actuator.values]   the values written for enable/mode/run/fault reset
      [actuator.status_bits]  bit numbers of ready/running/fault/at_limit in the status word
      [actuator.watchdog] heartbeat period and the drive's watchdog timeout
      [actuator.fault_codes]  drive fault code -> text
    [daq]                 streaming DAQ: serial port, sample rate, channels with calibration
      [[daq.channels]]    signal (x_m, F_N, I_A, T_C), gain (SI per count), offset (SI)
    [supply]              coil current supply: serial port, slew rate, SCPI command templates
      [supply.commands]
    [limits]              the safety envelope, unit-suffixed keys (max_force_N, max_stroke_mm...)

Units: SI inside; every key that carries a unit says so in its name (``timeout_s``,
``sample_rate_hz``, ``slew_rate_A_s``, ``max_stroke_mm``). Register ``scale`` is the SI value of
one count (metres, hertz or seconds per count).
"""

from __future__ import annotations

import math
import string
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from rig.errors import ConfigError, LimitError

__all__ = [
    "ActuatorConfig",
    "ActuatorValues",
    "Cia402Config",
    "DaqChannel",
    "DaqConfig",
    "Limits",
    "ProgramConfig",
    "RegisterField",
    "RegisterMap",
    "RigConfig",
    "RtuLink",
    "SerialPortConfig",
    "StatusBits",
    "SupplyCommands",
    "SupplyConfig",
    "TcpLink",
    "WatchdogConfig",
    "WaveformTable",
    "actuator_preset",
    "default_rig_config",
    "dump_rig_config",
    "format_validation_error",
    "load_rig_config",
    "parse_rig_config",
    "rig_config_from_dict",
]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


# --------------------------------------------------------------------------- links


class TcpLink(_Model):
    """Modbus TCP: the drive's IP address and port."""

    kind: Literal["tcp"] = "tcp"
    host: str = "127.0.0.1"
    port: int = Field(default=502, ge=1, le=65535)


class RtuLink(_Model):
    """Modbus RTU over a serial line; ``url`` is anything ``serial.serial_for_url`` accepts."""

    kind: Literal["rtu"] = "rtu"
    url: str = Field(min_length=1)
    baudrate: int = Field(default=115200, gt=0)
    bytesize: Literal[7, 8] = 8
    parity: Literal["N", "E", "O"] = "N"
    stopbits: Literal[1, 2] = 1


class SerialPortConfig(_Model):
    """A serial port: ``url`` is a device path or any ``serial.serial_for_url`` URL.

    ``usb_cdc = true`` says the port is a USB CDC-ACM device (``/dev/ttyACM*``, a
    microcontroller's native USB): its baud rate is nominal and does not limit the throughput.
    A UART (``usb_cdc = false``, the default, including USB-serial bridges) carries at most
    ``baudrate / (1 + bytesize + parity bit + stopbits)`` bytes per second.
    """

    url: str = Field(min_length=1)
    baudrate: int = Field(default=115200, gt=0)
    bytesize: Literal[7, 8] = 8
    parity: Literal["N", "E", "O"] = "N"
    stopbits: Literal[1, 2] = 1
    usb_cdc: bool = False

    @property
    def bits_per_byte(self) -> int:
        """Bits on the line per byte: start bit, data bits, parity bit if any, stop bits."""
        return 1 + self.bytesize + (self.parity != "N") + self.stopbits

    @property
    def line_bytes_s(self) -> float:
        """Bytes per second a UART at this baud rate carries (``inf`` for USB CDC)."""
        return math.inf if self.usb_cdc else self.baudrate / self.bits_per_byte


# --------------------------------------------------------------------------- actuator


class RegisterField(_Model):
    """One value in the drive's register map.

    ``words`` 16-bit registers starting at ``address``, read as unsigned or two's-complement
    ``signed``; the SI value is ``counts * scale`` (for an encoder position, the lead per
    revolution over the counts per revolution). ``word_order`` of a 2-word value: ``high_first``
    (high word at the lower address) or ``low_first`` (common on drives). ``table`` is the
    Modbus table: ``holding`` (read with function 3, written with 6/16) or ``input``
    (function 4, read-only).
    """

    address: int = Field(ge=0, le=65535)
    words: Literal[1, 2] = 1
    signed: bool = False
    scale: float = Field(default=1.0, gt=0.0)
    table: Literal["holding", "input"] = "holding"
    word_order: Literal["high_first", "low_first"] = "high_first"

    @property
    def addresses(self) -> range:
        """The register addresses this field occupies."""
        return range(self.address, self.address + self.words)

    @property
    def min_count(self) -> int:
        """Smallest encodable raw value."""
        return -(1 << (16 * self.words - 1)) if self.signed else 0

    @property
    def max_count(self) -> int:
        """Largest encodable raw value."""
        bits = 16 * self.words
        return (1 << (bits - 1)) - 1 if self.signed else (1 << bits) - 1


# The fields the driver writes, and the ones it only reads.
WRITABLE_FIELDS = (
    "enable", "mode", "amplitude", "frequency", "run", "fault_reset", "heartbeat",
    "watchdog_timeout",
)
READ_FIELDS = ("status", "fault_code", "position")


class RegisterMap(_Model):
    """The drive's register map; optional fields may be left out if the drive lacks them."""

    enable: RegisterField
    mode: RegisterField
    amplitude: RegisterField
    frequency: RegisterField
    run: RegisterField
    fault_reset: RegisterField | None = None
    heartbeat: RegisterField
    watchdog_timeout: RegisterField | None = None
    status: RegisterField
    fault_code: RegisterField
    position: RegisterField

    @model_validator(mode="after")
    def _check(self) -> RegisterMap:
        seen: dict[tuple[str, int], str] = {}
        for name, fld in self.fields().items():
            if name in WRITABLE_FIELDS and fld.table != "holding":
                raise ValueError(f"{name}: a written register must be in the holding table")
            for addr in fld.addresses:
                key = (fld.table, addr)
                if key in seen:
                    raise ValueError(
                        f"{name}: register {addr} overlaps {seen[key]} in the {fld.table} table"
                    )
                seen[key] = name
        return self

    def fields(self) -> dict[str, RegisterField]:
        """Every configured field by name (absent optional fields left out)."""
        out: dict[str, RegisterField] = {}
        for name in (*WRITABLE_FIELDS, *READ_FIELDS):
            fld = getattr(self, name)
            if fld is not None:
                out[name] = fld
        return out

    def writable(self) -> dict[str, RegisterField]:
        """The fields the driver may write."""
        return {k: v for k, v in self.fields().items() if k in WRITABLE_FIELDS}

    def writable_addresses(self) -> frozenset[int]:
        """Every holding-register address the driver may write."""
        return frozenset(a for f in self.writable().values() for a in f.addresses)


class WaveformTable(_Model):
    """A drive's waveform table: ``capacity`` int16 points from ``address`` (holding).

    The table is written in blocks of at most ``block`` registers with function 16; point k
    lives at register ``address + k`` and holds ``round(x / scale)``.
    """

    address: int = Field(ge=0, le=65535)
    capacity: int = Field(ge=2, le=65535)
    scale: float = Field(default=1e-5, gt=0.0)
    block: int = Field(default=123, ge=1, le=123)

    @model_validator(mode="after")
    def _fits(self) -> WaveformTable:
        if self.address + self.capacity > 65536:
            raise ValueError(f"table of {self.capacity} registers from {self.address} runs past "
                             "register 65535")
        return self


class ProgramConfig(_Model):
    """How the drive plays a displacement program (``[actuator.program]``).

    ``kind = "table"``: the driver uploads the history into ``table`` (FC16 blocks), writes
    its ``length`` (points) and ``period`` (s per point), selects ``mode_table`` and starts it
    with ``run``; the drive plays it from its buffer. ``kind = "stream"``: the driver selects
    ``mode_stream`` and writes one position ``setpoint`` per ``1 / rate_hz`` of DAQ time; the
    drive follows the last setpoint. ``rate_hz`` is the table's playback rate or the streaming
    rate.
    """

    kind: Literal["table", "stream"] = "table"
    rate_hz: float = Field(default=1000.0, gt=0.0, le=100_000.0, allow_inf_nan=False)
    table: WaveformTable | None = None
    length: RegisterField | None = None
    period: RegisterField | None = None
    setpoint: RegisterField | None = None
    mode_table: int = Field(default=2, ge=0, le=65535)
    mode_stream: int = Field(default=3, ge=0, le=65535)

    @model_validator(mode="after")
    def _check(self) -> ProgramConfig:
        if self.kind == "table":
            for key in ("table", "length", "period"):
                if getattr(self, key) is None:
                    raise ValueError(f"program.{key}: required when program.kind = \"table\"")
        elif self.setpoint is None:
            raise ValueError("program.setpoint: required when program.kind = \"stream\"")
        return self

    def registers(self) -> dict[str, RegisterField]:
        """The program's single registers by name (absent ones left out)."""
        return {n: f for n in ("length", "period", "setpoint")
                if (f := getattr(self, n)) is not None}


class ActuatorValues(_Model):
    """The raw values written to the control registers."""

    enable_on: int = Field(default=1, ge=0, le=65535)
    enable_off: int = Field(default=0, ge=0, le=65535)
    mode_idle: int = Field(default=0, ge=0, le=65535)
    mode_sine: int = Field(default=1, ge=0, le=65535)
    run_start: int = Field(default=1, ge=0, le=65535)
    run_stop: int = Field(default=0, ge=0, le=65535)
    fault_reset: int = Field(default=1, ge=0, le=65535)

    @model_validator(mode="after")
    def _check(self) -> ActuatorValues:
        for a, b in (("enable_on", "enable_off"), ("mode_idle", "mode_sine"),
                     ("run_start", "run_stop")):
            if getattr(self, a) == getattr(self, b):
                raise ValueError(f"{a} and {b} must differ")
        return self


class StatusBits(_Model):
    """Bit numbers (0 = least significant) of the flags in the status word."""

    ready: int = Field(default=0, ge=0, le=15)
    running: int = Field(default=1, ge=0, le=15)
    fault: int = Field(default=2, ge=0, le=15)
    at_limit: int = Field(default=3, ge=0, le=15)

    @model_validator(mode="after")
    def _check(self) -> StatusBits:
        bits = [self.ready, self.running, self.fault, self.at_limit]
        if len(set(bits)) != len(bits):
            raise ValueError("status bits must be distinct")
        return self


class WatchdogConfig(_Model):
    """The heartbeat and the drive's watchdog.

    The controller writes the heartbeat register every ``period_s``; the drive stops itself and
    reports a fault after ``timeout_s`` without one.
    """

    period_s: float = Field(default=0.1, gt=0.0)
    timeout_s: float = Field(default=0.5, gt=0.0)

    @model_validator(mode="after")
    def _check(self) -> WatchdogConfig:
        if self.timeout_s <= self.period_s:
            raise ValueError("timeout_s must be longer than period_s")
        return self


class Cia402Config(_Model):
    """Stepping a CiA 402 drive's state machine: how long each transition may take."""

    transition_timeout_s: float = Field(default=0.5, gt=0.0, le=60.0)
    poll_s: float = Field(default=0.005, gt=0.0, le=1.0)


ACTUATOR_PRESETS = ("cia402",)


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def actuator_preset(name: str) -> dict[str, Any]:
    """The ``[actuator]`` table of a preset (``rig/actuator_<name>.toml``), as data."""
    if name not in ACTUATOR_PRESETS:
        raise ValueError(f"unknown preset {name!r} (known: {', '.join(ACTUATOR_PRESETS)})")
    text = resources.files("rig").joinpath(f"actuator_{name}.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)["actuator"]
    assert isinstance(data, dict)
    return data


class ActuatorConfig(_Model):
    """The dyno's servo drive, spoken to over Modbus.

    ``preset = "cia402"`` fills every key the config leaves out from the preset
    (``rig/actuator_cia402.toml``: a CiA 402 control/status word state machine, low word first,
    encoder counts); keys given here override it, table by table. ``profile`` says how the
    drive is enabled: ``"simple"`` writes ``values.enable_on`` to the ``enable`` register;
    ``"cia402"`` steps the CiA 402 state machine through the control word (the ``enable``
    register): shutdown, switch on, enable operation, each confirmed in the status word within
    ``cia402.transition_timeout_s``; a fault is reset on the rising edge of control word bit 7.
    """

    preset: str | None = None
    profile: Literal["simple", "cia402"] = "simple"
    cia402: Cia402Config = Field(default_factory=Cia402Config)
    link: Annotated[TcpLink | RtuLink, Field(discriminator="kind")]
    unit_id: int = Field(default=1, ge=0, le=247)
    timeout_s: float = Field(default=0.5, gt=0.0)
    retries: int = Field(default=1, ge=0, le=5)
    registers: RegisterMap
    values: ActuatorValues = Field(default_factory=ActuatorValues)
    status_bits: StatusBits = Field(default_factory=StatusBits)
    watchdog: WatchdogConfig = Field(default_factory=WatchdogConfig)
    # TOML keys are strings ("1" = "overtravel"): the keys are parsed as integers
    fault_codes: dict[Annotated[int, Field(strict=False)], str] = Field(default_factory=dict)
    program: ProgramConfig | None = None

    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and isinstance(data.get("preset"), str):
            return _merge(actuator_preset(data["preset"]), data)
        return data

    @model_validator(mode="after")
    def _check_profile(self) -> ActuatorConfig:
        if self.profile == "cia402" and self.registers.fault_reset is not None:
            raise ValueError("registers.fault_reset: a cia402 drive resets faults with bit 7 "
                             "of the control word (registers.enable); leave fault_reset out")
        if self.program is not None:
            self._check_program(self.program)
        return self

    def _check_program(self, prog: ProgramConfig) -> None:
        seen = {(f.table, a): n for n, f in self.registers.fields().items() for a in f.addresses}
        v = self.values
        for value in (prog.mode_table, prog.mode_stream):
            if value in (v.mode_idle, v.mode_sine):
                raise ValueError(f"program: mode value {value} is already mode_idle or "
                                 "mode_sine")
        spans = [(n, f.table, list(f.addresses)) for n, f in prog.registers().items()]
        if prog.table is not None:
            spans.append(("table", "holding",
                          list(range(prog.table.address,
                                     prog.table.address + prog.table.capacity))))
        for name, table, addrs in spans:
            if table != "holding":
                raise ValueError(f"program.{name}: a written register must be in the holding "
                                 "table")
            for a in addrs:
                if (table, a) in seen:
                    raise ValueError(f"program.{name}: register {a} overlaps "
                                     f"{seen[(table, a)]}")
                seen[(table, a)] = f"program.{name}"


# --------------------------------------------------------------------------- DAQ

Signal = Literal["x_m", "F_N", "I_A", "T_C"]


class DaqChannel(_Model):
    """One DAQ channel: its signal and calibration ``SI = gain * counts + offset``."""

    signal: Signal
    gain: float
    offset: float = 0.0

    @model_validator(mode="after")
    def _check(self) -> DaqChannel:
        if self.gain == 0.0 or not math.isfinite(self.gain):
            raise ValueError("gain must be finite and non-zero")
        if not math.isfinite(self.offset):
            raise ValueError("offset must be finite")
        return self


class DaqConfig(_Model):
    """The streaming DAQ: channels in frame order, each with its calibration."""

    port: SerialPortConfig
    timeout_s: float = Field(default=0.5, gt=0.0)
    sample_rate_hz: int = Field(default=5000, ge=100, le=100_000)
    channels: list[DaqChannel] = Field(min_length=2, max_length=8)
    status_byte: bool = False   # frames carry a status byte (overrun, ADC saturation)

    @model_validator(mode="after")
    def _check(self) -> DaqConfig:
        names = [c.signal for c in self.channels]
        if len(set(names)) != len(names):
            raise ValueError("each signal may appear on one channel only")
        for required in ("x_m", "F_N"):
            if required not in names:
                raise ValueError(f"a channel carrying {required} is required")
        if self.status_byte and len(self.channels) > 7:
            raise ValueError("status_byte: a frame with a status byte carries at most 7 "
                             "channels")
        problem = self.bandwidth_problem(self.sample_rate_hz)
        if problem:
            raise ValueError(problem)
        return self

    @property
    def frame_bytes(self) -> int:
        """Bytes in one frame: sync 2, sequence 4, status 1 (if any), 4 per channel, CRC 2."""
        return 2 + 4 + int(self.status_byte) + 4 * len(self.channels) + 2

    def bandwidth_problem(self, sample_rate_hz: float) -> str | None:
        """Why the port cannot carry the frames at ``sample_rate_hz`` (``None`` if it can)."""
        p = self.port
        need = self.frame_bytes * sample_rate_hz
        if need <= p.line_bytes_s:
            return None
        parity = "" if p.parity == "N" else " + parity"
        return (f"{len(self.channels)} channels at {sample_rate_hz:g} Hz need "
                f"{self.frame_bytes} B x {sample_rate_hz:g} Hz = {need:.0f} B/s, but port "
                f"baudrate {p.baudrate} carries {p.line_bytes_s:.0f} B/s "
                f"({p.bits_per_byte} bits per byte: start + {p.bytesize}{parity} + "
                f"{p.stopbits} stop); raise baudrate to at least "
                f"{math.ceil(need * p.bits_per_byte)}, lower sample_rate_hz to at most "
                f"{math.floor(p.line_bytes_s / self.frame_bytes)}, or set port.usb_cdc = true "
                f"if the DAQ is a USB CDC device (nominal baud rate)")

    def channel_index(self, signal: str) -> int:
        """Position of ``signal`` in the frame; ``KeyError`` if no channel carries it."""
        for i, c in enumerate(self.channels):
            if c.signal == signal:
                return i
        raise KeyError(signal)


# --------------------------------------------------------------------------- supply


def _template_fields(template: str) -> list[str]:
    return [f for _, f, _, _ in string.Formatter().parse(template) if f is not None]


class SupplyCommands(_Model):
    """SCPI command templates.

    ``set_current`` must contain ``{value}`` (a format spec is allowed, e.g. ``{value:.4f}``),
    the others no fields. ``query_output`` may be left out if the supply cannot report its
    output state. Optional, for real SCPI supplies (left out: not sent):

    * ``remote`` (``SYST:REM``): sent first by ``initialize()``, for supplies whose RS-232 port
      ignores settings until put in remote;
    * ``set_slew`` (``CURR:SLEW {value}``): the supply's own slew rate, set to
      ``slew_rate_A_s`` at ``initialize()``; a current change is then one command, not a
      stepped ramp;
    * ``operation_complete`` (``*OPC?``): queried after a current change, answered ``1`` once
      the supply has finished it (waited for as long as the slew takes, plus ``timeout_s``);
    * ``query_mode`` (e.g. ``OUTP:CVCC?``, answered ``CC``/``CV``/``OFF``): checked after a
      current change with the output on; ``CV`` (at the voltage limit: the coil gets less than
      the setpoint) is a device fault.
    """

    identify: str = "*IDN?"
    set_current: str = "CURR {value:.4f}"
    query_current: str = "CURR?"
    measure_current: str = "MEAS:CURR?"
    output_on: str = "OUTP ON"
    output_off: str = "OUTP OFF"
    query_error: str = "SYST:ERR?"
    query_output: str | None = "OUTP?"
    remote: str | None = None
    set_slew: str | None = None
    operation_complete: str | None = None
    query_mode: str | None = None
    write_termination: str = "\n"
    read_termination: str = "\n"

    @model_validator(mode="after")
    def _check(self) -> SupplyCommands:
        for name in ("identify", "set_current", "query_current", "measure_current",
                     "output_on", "output_off", "query_error", "query_output", "remote",
                     "set_slew", "operation_complete", "query_mode"):
            tpl = getattr(self, name)
            if tpl is None and name in ("query_output", "remote", "set_slew",
                                        "operation_complete", "query_mode"):
                continue
            try:
                fields = _template_fields(tpl)
            except ValueError as err:
                raise ValueError(f"{name}: bad template {tpl!r}: {err}") from None
            want = ["value"] if name in ("set_current", "set_slew") else []
            if fields != want:
                raise ValueError(
                    f"{name}: template {tpl!r} must contain "
                    + ("exactly one {value} field" if want else "no {...} fields")
                )
            if not tpl.strip():
                raise ValueError(f"{name}: empty command")
        try:
            self.set_current.format(value=1.25)
        except (ValueError, KeyError) as err:
            raise ValueError(f"set_current: cannot format a number: {err}") from None
        for name in ("write_termination", "read_termination"):
            if not getattr(self, name):
                raise ValueError(f"{name} must not be empty")
        return self


class SupplyConfig(_Model):
    """The coil current supply: SCPI over a serial port, current changes ramped."""

    port: SerialPortConfig
    timeout_s: float = Field(default=0.5, gt=0.0)
    slew_rate_A_s: float = Field(default=5.0, gt=0.0)
    ramp_step_s: float = Field(default=0.01, gt=0.0, le=1.0)
    setpoint_tolerance_A: float = Field(default=1e-3, gt=0.0)
    commands: SupplyCommands = Field(default_factory=SupplyCommands)


# --------------------------------------------------------------------------- limits


class Limits(_Model):
    """The safety envelope; setpoints outside it are refused before anything is sent.

    ``max_stroke_mm`` is the largest displacement from mid-stroke (the sine amplitude), not the
    peak-to-peak travel. ``max_velocity_m_s`` bounds the sine's peak velocity 2πfA.
    Coil current setpoints must lie in the signed range ``[min_current_A, max_current_A]`` the
    supply can deliver (``min_current_A = 0``: a unipolar supply, the default). The frequency
    must be at least ``min_frequency_hz``; one test (settling at most, plus recording) may take
    at most ``max_test_s`` of rig time and a pause at most ``max_pause_s``, so a campaign value
    that would hold the rig for days is refused before anything moves.
    """

    max_force_N: float = Field(gt=0.0, allow_inf_nan=False)
    max_stroke_mm: float = Field(gt=0.0, allow_inf_nan=False)
    max_velocity_m_s: float = Field(gt=0.0, allow_inf_nan=False)
    max_frequency_hz: float = Field(default=20.0, gt=0.0, allow_inf_nan=False)
    min_frequency_hz: float = Field(default=0.05, gt=0.0, allow_inf_nan=False)
    max_current_A: float = Field(gt=0.0, allow_inf_nan=False)
    min_current_A: float = Field(default=0.0, le=0.0, allow_inf_nan=False)
    max_temperature_C: float = Field(gt=-273.15, allow_inf_nan=False)
    max_test_s: float = Field(default=3600.0, gt=0.0, allow_inf_nan=False)
    max_pause_s: float = Field(default=3600.0, ge=0.0, allow_inf_nan=False)
    max_accel_m_s2: float | None = Field(default=None, gt=0.0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _ranges(self) -> Limits:
        if self.min_frequency_hz > self.max_frequency_hz:
            raise ValueError(f"min_frequency_hz = {self.min_frequency_hz:g} is above "
                             f"max_frequency_hz = {self.max_frequency_hz:g}")
        return self

    def check_sine(self, amplitude_m: float, frequency_hz: float) -> None:
        """Raise :class:`LimitError` unless the sine lies inside the envelope."""
        if not (math.isfinite(amplitude_m) and math.isfinite(frequency_hz)):
            raise LimitError(f"sine setpoint must be finite (got {amplitude_m} m, "
                             f"{frequency_hz} Hz)")
        if amplitude_m < 0.0:
            raise LimitError(f"amplitude {amplitude_m * 1e3:g} mm is negative")
        if frequency_hz <= 0.0:
            raise LimitError(f"frequency {frequency_hz:g} Hz must be positive")
        if amplitude_m * 1e3 > self.max_stroke_mm:
            raise LimitError(f"amplitude {amplitude_m * 1e3:g} mm exceeds limits.max_stroke_mm"
                             f" = {self.max_stroke_mm:g}")
        if frequency_hz > self.max_frequency_hz:
            raise LimitError(f"frequency {frequency_hz:g} Hz exceeds limits.max_frequency_hz"
                             f" = {self.max_frequency_hz:g}")
        if frequency_hz < self.min_frequency_hz:
            raise LimitError(f"frequency {frequency_hz:g} Hz is below limits.min_frequency_hz"
                             f" = {self.min_frequency_hz:g}")
        v = 2.0 * math.pi * frequency_hz * amplitude_m
        if v > self.max_velocity_m_s:
            raise LimitError(f"peak velocity {v:.4g} m/s of {amplitude_m * 1e3:g} mm at "
                             f"{frequency_hz:g} Hz exceeds limits.max_velocity_m_s = "
                             f"{self.max_velocity_m_s:g}")

    def check_current(self, current_a: float) -> None:
        """Raise :class:`LimitError` unless ``min_current_A <= current_a <= max_current_A``."""
        if not math.isfinite(current_a):
            raise LimitError(f"coil current must be finite (got {current_a})")
        if current_a > self.max_current_A:
            raise LimitError(f"coil current {current_a:g} A exceeds limits.max_current_A = "
                             f"{self.max_current_A:g}")
        if current_a < self.min_current_A:
            what = ("the supply is unipolar" if self.min_current_A == 0.0
                    else "the most negative current the supply delivers")
            raise LimitError(f"coil current {current_a:g} A is below limits.min_current_A = "
                             f"{self.min_current_A:g} ({what})")

    def check_duration(self, seconds: float, what: str, limit: str) -> None:
        """Raise :class:`LimitError` unless ``0 <= seconds <= `` the ``limit`` field."""
        top = float(getattr(self, limit))
        if not (math.isfinite(seconds) and 0.0 <= seconds <= top):
            raise LimitError(f"{what} of {seconds:g} s exceeds limits.{limit} = {top:g} s")

    def check_force(self, force_n: float) -> None:
        """Raise :class:`LimitError` if ``|force_n| > max_force_N``."""
        if not abs(force_n) <= self.max_force_N:
            raise LimitError(f"force {force_n:g} N exceeds limits.max_force_N = "
                             f"{self.max_force_N:g}")

    def check_temperature(self, temperature_c: float) -> None:
        """Raise :class:`LimitError` if ``temperature_c > max_temperature_C``."""
        if not temperature_c <= self.max_temperature_C:
            raise LimitError(f"temperature {temperature_c:g} °C exceeds "
                             f"limits.max_temperature_C = {self.max_temperature_C:g}")


# --------------------------------------------------------------------------- whole rig


class RigConfig(_Model):
    """A whole rig: the three devices and the safety envelope."""

    name: str = "rig"
    actuator: ActuatorConfig
    daq: DaqConfig
    supply: SupplyConfig
    limits: Limits


# --------------------------------------------------------------------------- loading


def format_validation_error(source: str, err: ValidationError) -> str:
    """``source: field.path: message`` for every problem pydantic found, joined by ``; ``."""
    parts = []
    for e in err.errors():
        raw = [str(p) for p in e["loc"]]
        # drop pydantic's union tags ("link.tcp.port" -> "link.port")
        keep = [p for i, p in enumerate(raw)
                if not (i and raw[i - 1] == "link" and p in ("tcp", "rtu"))
                and not p.startswith("function-")]
        loc = ".".join(keep)
        msg = e["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"] == "missing":
            msg = "required key missing"
        parts.append(f"{loc}: {msg}" if loc else msg)
    return f"{source}: " + "; ".join(parts)


def parse_rig_config(text: str, source: str = "<rig config>") -> RigConfig:
    """Parse rig config TOML text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: invalid TOML: {err}") from err
    return rig_config_from_dict(data, source)


def rig_config_from_dict(data: Mapping[str, Any], source: str = "<rig config>") -> RigConfig:
    """Validate a parsed rig config mapping; errors name ``source`` and the field."""
    try:
        return RigConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(source, err)) from err


def load_rig_config(path: str | Path) -> RigConfig:
    """Read and validate a rig config file; :class:`ConfigError` names the file and field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{p}: cannot read rig config: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{p}: rig config is not UTF-8 text: {err}") from err
    return parse_rig_config(text, str(p))


def default_rig_config() -> RigConfig:
    """The embedded rig config of the simulated rig (``rig/default_rig.toml``)."""
    text = resources.files("rig").joinpath("default_rig.toml").read_text(encoding="utf-8")
    return parse_rig_config(text, "rig/default_rig.toml")


# --------------------------------------------------------------------------- writing


def _toml_key(k: str) -> str:
    if k and all(c.isalnum() or c in "_-" for c in k):
        return k
    return _toml_scalar(k)


def _toml_scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        out = ['"']
        for ch in v:
            if ch == '"':
                out.append('\\"')
            elif ch == "\\":
                out.append("\\\\")
            elif ch == "\n":
                out.append("\\n")
            elif ch == "\r":
                out.append("\\r")
            elif ch == "\t":
                out.append("\\t")
            elif ord(ch) < 0x20:
                out.append(f"\\u{ord(ch):04x}")
            else:
                out.append(ch)
        out.append('"')
        return "".join(out)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_scalar(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_table(prefix: str, data: Mapping[str, Any], lines: list[str]) -> None:
    simple = {k: v for k, v in data.items() if v is not None and not isinstance(v, dict)
              and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in data.items()
              if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}
    if prefix and (simple or not (tables or arrays)):
        lines.append(f"\n[{prefix}]")
    for k, v in simple.items():
        lines.append(f"{_toml_key(k)} = {_toml_scalar(v)}")
    for k, v in tables.items():
        _toml_table(f"{prefix}.{_toml_key(str(k))}" if prefix else _toml_key(str(k)),
                    {str(kk): vv for kk, vv in v.items()}, lines)
    for k, items in arrays.items():
        name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
        for item in items:
            lines.append(f"\n[[{name}]]")
            for kk, vv in item.items():
                if vv is not None:
                    lines.append(f"{_toml_key(kk)} = {_toml_scalar(vv)}")


def dump_rig_config(config: RigConfig) -> str:
    """The config as TOML text that :func:`parse_rig_config` reads back to an equal config."""
    lines: list[str] = []
    _toml_table("", config.model_dump(mode="python"), lines)
    return "\n".join(lines).lstrip("\n") + "\n"
