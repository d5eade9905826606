"""The rig config (``rig.toml``): where the devices are, how to reach them, the safety envelope.

A rig config is plain data (pydantic models, ``extra="forbid"``, frozen); it does no I/O. One
function, :func:`load_rig_config`, reads a TOML file and raises :class:`rig.core.errors.ConfigError`
naming the file and the offending field. :func:`rig.wiring.open_rig` turns a config into opened
transports and drivers. The device sections' models are defined in :mod:`rig.core.devices` and
re-exported here, so ``from rig.core.config import ...`` reaches every part of a rig config.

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
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationError, model_validator

from rig.core.devices import (
    ActuatorConfig,
    ActuatorValues,
    Cia402Config,
    DaqChannel,
    DaqConfig,
    ProgramConfig,
    RegisterField,
    RegisterMap,
    RtuLink,
    SerialPortConfig,
    StatusBits,
    SupplyCommands,
    SupplyConfig,
    TcpLink,
    WatchdogConfig,
    WaveformTable,
    _Model,
    actuator_preset,
)
from rig.core.errors import ConfigError, LimitError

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
