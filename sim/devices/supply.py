r"""The coil supply emulator: SCPI-style text on a pseudo-terminal, driving the plant's coil.

Command set (case-insensitive, short or long SCPI forms, ``\\n`` terminated; set commands are
silent, queries answer one line)::

    *IDN?                 RIGSIM,PSU-1,SN0002,1.0
    *RST                  setpoint 0, output off, error queue cleared
    *CLS                  error queue cleared, a protection trip reset
    CURR <A>              setpoint (0 .. max_current_A, else error -222)
    CURR?                 setpoint, 4 decimals
    MEAS:CURR?            measured output current (the plant's coil current), 4 decimals
    OUTP ON|OFF|1|0       output switch (refused with +302 while tripped)
    OUTP?                 1 or 0
    SYST:ERR?             oldest error as  <code>,"<message>"  or  0,"No error"

Anything else queues ``-113,"Undefined header"``. The plant sees the setpoint while the output
is on and 0 A while it is off. Faults (:class:`sim.devices.config.SupplyFaults`): stop
answering, trip with a device fault code, hang up the line, corrupt or truncate a reply.
"""

from __future__ import annotations

import os
import select
import time
from collections import deque

from sim.devices.config import SupplyFaults, SupplySimConfig
from sim.devices.pty import EmulatorLoop, PtyPort
from sim.devices.world import SimWorld

__all__ = ["SupplyEmulator"]

_IDLE_S = 0.02

_ALIASES = {
    "CURR": "CURR", "CURRENT": "CURR", "SOUR:CURR": "CURR", "SOURCE:CURRENT": "CURR",
    "CURR?": "CURR?", "CURRENT?": "CURR?", "SOUR:CURR?": "CURR?", "SOURCE:CURRENT?": "CURR?",
    "MEAS:CURR?": "MEAS:CURR?", "MEASURE:CURRENT?": "MEAS:CURR?",
    "OUTP": "OUTP", "OUTPUT": "OUTP", "OUTP?": "OUTP?", "OUTPUT?": "OUTP?",
    "SYST:ERR?": "SYST:ERR?", "SYSTEM:ERROR?": "SYST:ERR?", "SYST:ERR:NEXT?": "SYST:ERR?",
    "*IDN?": "*IDN?", "*RST": "*RST", "*CLS": "*CLS",
}


class SupplyEmulator(EmulatorLoop):
    """The simulated coil supply, on its own thread."""

    def __init__(self, port: PtyPort, world: SimWorld, config: SupplySimConfig) -> None:
        self.port = port
        self.world = world
        self.config = config
        self.faults: SupplyFaults = config.faults
        self.setpoint = 0.0
        self.output = False
        self.tripped = False
        self.errors: deque[tuple[int, str]] = deque(maxlen=32)
        self.commands: list[str] = []
        self.count = 0
        self._inbuf = b""
        self._silent_until = 0.0
        self._down_until = 0.0
        self._init_loop("sim-supply")

    def _step(self) -> None:
        if not self.port.up:
            wait = self._down_until - time.monotonic()
            if wait <= 0:
                self.port.restore()
                self._inbuf = b""
            else:
                time.sleep(min(wait, _IDLE_S))
            return
        fd = self.port.master_fd
        r, _, _ = select.select([fd], [], [], _IDLE_S)
        if not r:
            return
        try:
            data = os.read(fd, 4096)
        except OSError:
            return
        buf = self._inbuf + data
        *lines, self._inbuf = buf.split(b"\n")
        if len(self._inbuf) > 256:
            self._inbuf = b""
        for raw in lines:
            text = raw.decode("ascii", "replace").strip()
            if text and self.port.up:
                self._line(text)

    def _line(self, text: str) -> None:
        self.count += 1
        k = self.count
        f = self.faults
        now = time.monotonic()
        if f.disconnect_after_commands is not None and k == f.disconnect_after_commands + 1:
            self.port.hangup()
            self._down_until = now + f.disconnect_s
            return
        if f.silent_after_commands is not None and k == f.silent_after_commands + 1:
            self._silent_until = now + f.silent_s
        if now < self._silent_until:
            return
        if f.fault_after_commands is not None and k == f.fault_after_commands + 1:
            self._trip(f.fault_code, f.fault_message)
        self.commands.append(text)
        reply = self.command(text)
        if reply is None:
            return
        data = reply.encode("ascii") + b"\n"
        if k in f.corrupt_replies:
            data = bytes([data[0] ^ 0x40]) + data[1:]
        if k in f.drop_reply_bytes:
            data = data[:-1]
        try:
            os.write(self.port.master_fd, data)
        except OSError:
            pass

    def _trip(self, code: int, message: str) -> None:
        self.tripped = True
        self.output = False
        self.errors.append((code, message))
        self._apply()

    def _apply(self) -> None:
        self.world.set_current(self.setpoint if self.output else 0.0)

    def command(self, text: str) -> str | None:
        """Execute one command line; the reply line, or ``None`` for set commands."""
        parts = text.split(None, 1)
        head = _ALIASES.get(parts[0].upper())
        arg = parts[1].strip() if len(parts) > 1 else ""
        if head == "*IDN?":
            return self.config.identity
        if head == "*RST":
            self.setpoint, self.output, self.tripped = 0.0, False, False
            self.errors.clear()
            self._apply()
            return None
        if head == "*CLS":
            self.errors.clear()
            self.tripped = False
            return None
        if head == "CURR":
            try:
                value = float(arg)
            except ValueError:
                self.errors.append((-104, "Data type error"))
                return None
            if not 0.0 <= value <= self.config.max_current_A:
                self.errors.append((-222, "Data out of range"))
                return None
            self.setpoint = value
            self._apply()
            return None
        if head == "CURR?":
            return f"{self.setpoint:.4f}"
        if head == "MEAS:CURR?":
            current = self.world.state().I_A if self.output else 0.0
            return f"{current:.4f}"
        if head == "OUTP":
            on = arg.upper()
            if on in ("ON", "1"):
                if self.tripped:
                    self.errors.append((302, "Output protection tripped; send *CLS"))
                    return None
                self.output = True
            elif on in ("OFF", "0"):
                self.output = False
            else:
                self.errors.append((-224, "Illegal parameter value"))
                return None
            self._apply()
            return None
        if head == "OUTP?":
            return "1" if self.output else "0"
        if head == "SYST:ERR?":
            if self.errors:
                code, msg = self.errors.popleft()
                return f'{code},"{msg}"'
            return '0,"No error"'
        self.errors.append((-113, "Undefined header"))
        return None
