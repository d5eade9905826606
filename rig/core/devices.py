"""The device schema of the rig config: links, the servo drive and its register map, DAQ, supply.

Plain data (pydantic models, ``extra="forbid"``, frozen, strict); no I/O except reading the packaged
actuator presets (``rig/actuator_<name>.toml``). :mod:`rig.core.config` assembles these sections,
with the safety envelope, into :class:`rig.core.config.RigConfig` and loads and writes it.
Units: SI inside; unit-suffixed keys (``timeout_s``, ``sample_rate_hz``, ``slew_rate_A_s``);
a register's ``scale`` is the SI value of one count.
"""

from __future__ import annotations

import math
import string
import tomllib
from collections.abc import Mapping
from importlib import resources
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = [
    "ACTUATOR_PRESETS",
    "ActuatorConfig",
    "ActuatorValues",
    "Cia402Config",
    "DaqChannel",
    "DaqConfig",
    "ProgramConfig",
    "RegisterField",
    "RegisterMap",
    "RtuLink",
    "SerialPortConfig",
    "StatusBits",
    "SupplyCommands",
    "SupplyConfig",
    "TcpLink",
    "WatchdogConfig",
    "WaveformTable",
    "actuator_preset",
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
