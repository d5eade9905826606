"""Driver of the coil current supply: SCPI-style text over a serial transport.

Every command comes from a template in the rig config (:class:`rig.core.config.SupplyCommands`), so
the driver sends nothing outside its configured command set. Set commands have no reply; the
driver confirms them with queries (``CURR?``, ``OUTP?``) and drains the error queue
(``SYST:ERR?``) after each change.

Current changes are ramped (the MR coil is inductive): a change of ΔI is sent as
``n = ceil(|ΔI| / (slew_rate_A_s * ramp_step_s))`` equal steps, ``ramp_step_s`` apart, so the
setpoint never moves faster than the slew rate. Setpoints beyond ``limits.max_current_A`` are
refused with :class:`LimitError` before anything is written.

Faults: no reply -> :class:`DeviceTimeout`; a garbled reply -> :class:`ProtocolError`; an entry in
the error queue -> :class:`DeviceFault` with its code; the port failing -> :class:`LinkError`,
after which the next command reopens the port and re-reads the setpoint (safe: reopening a port
does not change the supply's output). :meth:`safe_state` ramps to zero, switches the output off
and confirms both, after any of these.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from drivers.protocols import SerialTransport, reopen
from drivers.scpi import (
    encode_command,
    parse_bool,
    parse_error,
    parse_float,
    parse_identity,
    render,
)
from rig.core.config import Limits, SupplyConfig
from rig.core.errors import DeviceError, DeviceFault, DeviceTimeout, LinkError, ProtocolError

__all__ = ["ScpiSupply", "ramp_steps"]

_MAX_QUEUE = 20


def ramp_steps(start_a: float, target_a: float, slew_a_s: float, step_s: float) -> list[float]:
    """The setpoints of a ramp from ``start_a`` to ``target_a`` (the last one is the target)."""
    delta = target_a - start_a
    max_step = slew_a_s * step_s
    n = max(1, math.ceil(abs(delta) / max_step - 1e-9))
    return [start_a + delta * k / n for k in range(1, n)] + [target_a]


class ScpiSupply:
    """The coil supply; implements :class:`drivers.protocols.CoilSupply`."""

    def __init__(self, transport: SerialTransport, config: SupplyConfig, limits: Limits, *,
                 name: str = "supply", sleep: Callable[[float], None] = time.sleep) -> None:
        self.name = name
        self._t = transport
        self._cfg = config
        self._cmd = config.commands
        self._limits = limits
        self._sleep = sleep
        self._setpoint: float | None = None
        self._output: bool | None = None
        self._link_ok = True

    @property
    def setpoint_a(self) -> float:
        """The last setpoint the supply confirmed (NaN if unknown)."""
        return math.nan if self._setpoint is None else self._setpoint

    @property
    def output_on(self) -> bool | None:
        """The last confirmed output state (``None`` if unknown)."""
        return self._output

    # ------------------------------------------------------------------ commands

    def initialize(self) -> str:
        """Identify the supply, read its setpoint and output state, drain its error queue.

        With the optional templates: ``remote`` is sent first, ``set_slew`` after identifying.
        """
        if self._cmd.remote:
            self._write(self._cmd.remote)
        idn = parse_identity(self._query(self._cmd.identify), self.name, self._cmd.identify)
        if self._cmd.set_slew:
            self._write(render(self._cmd.set_slew, self._cfg.slew_rate_A_s))
        self._setpoint = self._read_setpoint()
        self._output = self._read_output()
        self.check_errors()
        return str(idn)

    def identify(self) -> str:
        """The ``*IDN?`` reply."""
        return str(parse_identity(self._query(self._cmd.identify), self.name,
                                  self._cmd.identify))

    def set_output(self, on: bool) -> None:
        """Switch the output; off ramps the current to zero first, on starts from zero."""
        if on:
            if self._output is not True:
                if self._setpoint is None or self._setpoint != 0.0:
                    self._write(render(self._cmd.set_current, 0.0))
                    self._setpoint = 0.0
            self._write(self._cmd.output_on)
        else:
            if self._setpoint is None or self._setpoint != 0.0:
                self._ramp_to(0.0)
            self._write(self._cmd.output_off)
        got = self._read_output()
        if got is not None and got != on:
            self._output = got
            self.check_errors()  # the supply's own reason, if it queued one
            raise ProtocolError(self.name, f"output {'on' if on else 'off'} commanded but the "
                                           f"supply reports {'on' if got else 'off'}")
        self._output = on
        self.check_errors()

    def set_current(self, current_a: float) -> None:
        """Ramp the output current to ``current_a`` at the configured slew rate."""
        self._limits.check_current(current_a)
        render(self._cmd.set_current, current_a)  # a template problem fails before any I/O
        self._ramp_to(current_a)
        self.check_errors()
        if self._cmd.query_mode and self._output:
            mode = self.mode()
            if mode in ("CV", "UR"):
                what = "CV (at its voltage limit)" if mode == "CV" else "UR (unregulated)"
                raise DeviceFault(self.name, f"supply in {what} at {current_a:g} A: the coil "
                                             f"gets less than the setpoint")

    def mode(self) -> str:
        """``CC``, ``CV``, ``UR`` or ``OFF`` from ``query_mode``; else :class:`ProtocolError`."""
        q = self._cmd.query_mode
        if not q:
            raise ProtocolError(self.name, "no query_mode command configured")
        reply = self._query(q).upper()
        if reply not in ("CC", "CV", "UR", "OFF"):
            raise ProtocolError(self.name, f"reply to {q!r} is not CC, CV, UR or OFF: "
                                           f"{reply!r}")
        return reply

    def measure_current(self) -> float:
        """The measured output current [A]."""
        return parse_float(self._query(self._cmd.measure_current), self.name,
                           self._cmd.measure_current)

    def check_errors(self) -> None:
        """Drain the error queue; :class:`DeviceFault` (first code) if it held anything."""
        entries: list[tuple[int, str]] = []
        for _ in range(_MAX_QUEUE):
            code, msg = parse_error(self._query(self._cmd.query_error), self.name,
                                    self._cmd.query_error)
            if code == 0:
                break
            entries.append((code, msg))
        else:
            raise ProtocolError(self.name, f"error queue did not empty after {_MAX_QUEUE} reads")
        if entries:
            text = "; ".join(f'{c},"{m}"' for c, m in entries)
            raise DeviceFault(self.name, f"supply reports {text}", code=entries[0][0])

    def safe_state(self) -> None:
        """Current to zero (ramped if the supply answers), output off, both confirmed."""
        errors: list[DeviceError] = []
        try:
            self._ensure_link()
        except LinkError as err:
            raise LinkError(self.name, f"safe state not reached: {err.problem}") from err
        try:
            self._ramp_to(0.0)
        except DeviceError as err:
            errors.append(err)
            try:
                self._write(render(self._cmd.set_current, 0.0))
            except DeviceError as err2:
                errors.append(err2)
        try:
            self._write(self._cmd.output_off)
        except DeviceError as err:
            errors.append(err)
        try:
            sp = self._read_setpoint()
            out = self._read_output()
            if abs(sp) > self._cfg.setpoint_tolerance_A:
                errors.append(ProtocolError(self.name, f"setpoint still {sp:g} A"))
            if out:
                errors.append(ProtocolError(self.name, "output still on"))
            if not errors:
                self._setpoint = sp
                self._output = False
        except DeviceError as err:
            errors.append(err)
        if errors:
            first = errors[0]
            raise type(first)(self.name, f"safe state not confirmed: {first.problem}") from first

    def reconnect(self) -> None:
        """Close and reopen the transport; the setpoint is re-read on next use."""
        self._link_ok = False
        reopen(self._t, self.name)
        self._link_ok = True
        self._setpoint = None
        self._output = None

    def close(self) -> None:
        """Close the transport (the supply keeps its output as it is)."""
        try:
            self._t.close()
        except OSError:
            pass

    # ------------------------------------------------------------------ plumbing

    def _ramp_to(self, target: float) -> None:
        start = self._setpoint if self._setpoint is not None else self._read_setpoint()
        if self._cmd.set_slew:
            steps = [target]   # the supply slews by itself
        else:
            steps = ramp_steps(start, target, self._cfg.slew_rate_A_s, self._cfg.ramp_step_s)
        self._setpoint = None  # unknown until confirmed
        for i, value in enumerate(steps):
            if i:
                self._sleep(self._cfg.ramp_step_s)
            self._write(render(self._cmd.set_current, value))
        if self._cmd.operation_complete:
            self._wait_complete(abs(target - start) / self._cfg.slew_rate_A_s)
        elif self._cmd.set_slew:
            self._sleep(abs(target - start) / self._cfg.slew_rate_A_s)
        got = self._read_setpoint()
        if abs(got - target) > self._cfg.setpoint_tolerance_A:
            raise ProtocolError(self.name, f"setpoint {target:g} A sent but the supply reports "
                                           f"{got:g} A")
        self._setpoint = got

    def _wait_complete(self, slew_s: float) -> None:
        """``*OPC?``: wait as long as the slew takes plus the timeout for its ``1``."""
        q = self._cmd.operation_complete
        assert q is not None
        saved = self._t.timeout
        try:
            self._t.timeout = slew_s + self._cfg.timeout_s
            reply = self._query(q)
        finally:
            if self._link_ok:
                self._t.timeout = saved
        if reply.lstrip("+") != "1":
            raise ProtocolError(self.name, f"reply to {q!r} is {reply!r}, expected 1")

    def _read_setpoint(self) -> float:
        return parse_float(self._query(self._cmd.query_current), self.name,
                           self._cmd.query_current)

    def _read_output(self) -> bool | None:
        q = self._cmd.query_output
        if not q:
            return None
        return parse_bool(self._query(q), self.name, q)

    def _ensure_link(self) -> None:
        if not self._link_ok:
            self.reconnect()

    def _write(self, text: str) -> None:
        self._ensure_link()
        data = encode_command(text, self._cmd.write_termination)
        try:
            self._t.write(data)
        except OSError as err:
            self._link_ok = False
            raise LinkError(self.name, f"link lost sending {text!r}: {err}") from err

    def _query(self, text: str) -> str:
        self._ensure_link()
        term = self._cmd.read_termination.encode("ascii")
        try:
            self._t.reset_input_buffer()
            self._t.write(encode_command(text, self._cmd.write_termination))
            line = self._t.read_until(term)
        except OSError as err:
            self._link_ok = False
            raise LinkError(self.name, f"link lost during {text!r}: {err}") from err
        if not line.endswith(term):
            got = f" (got {line!r})" if line else ""
            raise DeviceTimeout(self.name, f"no reply to {text!r} within "
                                           f"{self._cfg.timeout_s:g} s{got}")
        try:
            return line[:-len(term)].decode("ascii").strip()
        except UnicodeDecodeError:
            raise ProtocolError(self.name, f"reply to {text!r} is not ASCII: {line!r}") from None
