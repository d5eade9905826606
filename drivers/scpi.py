"""SCPI-style text commands: formatting from templates and parsing replies.

Pure functions; no I/O. Commands come from the templates of
:class:`rig.core.config.SupplyCommands` (``"CURR {value:.4f}"``), so a user can adapt the driver to
their supply's dialect without code. Replies are parsed strictly: anything that is not what the
command promises raises :class:`rig.core.errors.ProtocolError` naming the device and the command.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from rig.core.errors import ProtocolError

__all__ = [
    "Identity",
    "command_header",
    "encode_command",
    "parse_bool",
    "parse_error",
    "parse_float",
    "parse_identity",
    "render",
]


def render(template: str, value: float | None = None) -> str:
    """The command text of ``template``, with ``{value}`` filled in if it has one."""
    if "{" not in template:
        return template
    if value is None:
        raise ValueError(f"template {template!r} needs a value")
    return template.format(value=value)


def encode_command(text: str, termination: str) -> bytes:
    """The bytes sent for ``text``: ASCII plus the write termination."""
    try:
        return (text + termination).encode("ascii")
    except UnicodeEncodeError as err:
        raise ValueError(f"command {text!r} is not ASCII") from err


def command_header(text: str) -> str:
    """The header of a command (``"CURR 0.5"`` -> ``"CURR"``), upper case."""
    return text.strip().split(None, 1)[0].upper() if text.strip() else ""


def _text(reply: bytes | str, device: str, command: str) -> str:
    if isinstance(reply, bytes):
        try:
            reply = reply.decode("ascii")
        except UnicodeDecodeError:
            raise ProtocolError(device, f"reply to {command!r} is not ASCII: {reply!r}") from None
    return reply.strip()


_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")


def parse_float(reply: bytes | str, device: str, command: str) -> float:
    """A numeric reply (``"0.5000"``, ``"+5.000E-01"``)."""
    text = _text(reply, device, command)
    if not _NUMBER.match(text):
        raise ProtocolError(device, f"reply to {command!r} is not a number: {text!r}")
    value = float(text)
    if not math.isfinite(value):
        raise ProtocolError(device, f"reply to {command!r} is not finite: {text!r}")
    return value


def parse_bool(reply: bytes | str, device: str, command: str) -> bool:
    """``1``/``0``/``ON``/``OFF``."""
    text = _text(reply, device, command).upper()
    if text in ("1", "ON"):
        return True
    if text in ("0", "OFF"):
        return False
    raise ProtocolError(device, f"reply to {command!r} is not a boolean: {text!r}")


_ERROR = re.compile(r'^([+-]?\d+)\s*,\s*"(.*)"$')


def parse_error(reply: bytes | str, device: str, command: str) -> tuple[int, str]:
    """An error-queue entry ``-222,"Data out of range"`` as ``(code, message)``; 0 = no error."""
    text = _text(reply, device, command)
    m = _ERROR.match(text)
    if not m:
        raise ProtocolError(device, f"reply to {command!r} is not an error entry: {text!r}")
    return int(m.group(1)), m.group(2)


@dataclass(frozen=True)
class Identity:
    """The four fields of an ``*IDN?`` reply."""

    manufacturer: str
    model: str
    serial: str
    firmware: str

    def __str__(self) -> str:
        return f"{self.manufacturer},{self.model},{self.serial},{self.firmware}"


def parse_identity(reply: bytes | str, device: str, command: str = "*IDN?") -> Identity:
    """``MANUFACTURER,MODEL,SERIAL,FIRMWARE``."""
    text = _text(reply, device, command)
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 4 or not parts[0] or not parts[1]:
        raise ProtocolError(device, f"reply to {command!r} is not an identity: {text!r}")
    return Identity(*parts)
