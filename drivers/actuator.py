"""Driver of the dyno's servo drive over Modbus (RTU or TCP), through a pymodbus client.

The driver is handed a synchronous pymodbus client (``ModbusTcpClient`` or
``ModbusSerialClient``, built by :func:`rig.wiring.open_actuator`) and the actuator section of the
rig config. Every register it touches comes from the configured register map: it writes only
the map's writable fields (enable, mode, amplitude, frequency, run, fault reset, heartbeat,
watchdog timeout) and reads status, fault code and position, grouped into as few requests as
the map allows. Sine setpoints are checked against ``[limits]`` and against what the registers
can hold before anything is written.

Faults become :mod:`rig.core.errors`, with the device named: no reply -> :class:`DeviceTimeout`
(pymodbus has already retried ``retries`` times); a Modbus exception response ->
:class:`ProtocolError` naming the exception code; the link failing -> :class:`LinkError`; a fault
reported by the drive -> :class:`DeviceFault` carrying the drive's fault code. Reads are
retried once after a link failure (pymodbus reconnects on the next request, and reading is
safe); writes are not, except in :meth:`safe_state`, where stopping is always safe to repeat.

The drive's watchdog stops it when the heartbeat register has not been written for the
configured timeout; call :meth:`heartbeat` at least every ``heartbeat_period_s``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException

from drivers import cia402
from drivers.protocols import ActuatorStatus, RegisterClient
from drivers.registers import (
    ReadSpan,
    decode,
    encode,
    read_spans,
    status_flags,
    table_blocks,
    words_to_counts,
)
from rig.core.config import ActuatorConfig, Limits, ProgramConfig, RegisterField
from rig.core.errors import (
    DeviceError,
    DeviceFault,
    DeviceTimeout,
    LimitError,
    LinkError,
    ProtocolError,
)

__all__ = ["EXCEPTION_NAMES", "ModbusActuator"]

# pymodbus logs every retry and timeout; the driver reports them as rig errors instead. A
# NullHandler keeps Python's last-resort handler from printing them; an application that
# configures logging still receives them.
logging.getLogger("pymodbus").addHandler(logging.NullHandler())

EXCEPTION_NAMES = {
    1: "illegal function",
    2: "illegal data address",
    3: "illegal data value",
    4: "server device failure",
    5: "acknowledge",
    6: "server device busy",
    8: "memory parity error",
    10: "gateway path unavailable",
    11: "gateway target device failed to respond",
}


class ModbusActuator:
    """The servo drive; implements :class:`drivers.protocols.Actuator`."""

    def __init__(self, client: RegisterClient, config: ActuatorConfig, limits: Limits, *,
                 name: str = "actuator", clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.name = name
        self._clock = clock
        self._sleep = sleep
        self._c = client
        self._cfg = config
        self._map = config.registers
        self._limits = limits
        self._unit = config.unit_id
        self._beat = 0
        self._status_spans = read_spans({n: getattr(self._map, n)
                                         for n in ("status", "fault_code", "position")})

    @property
    def heartbeat_period_s(self) -> float:
        """Call :meth:`heartbeat` at least this often while the drive is enabled."""
        return self._cfg.watchdog.period_s

    # ------------------------------------------------------------------ commands

    def initialize(self) -> ActuatorStatus:
        """Arm the drive's watchdog (if it has the register), send a heartbeat, read status."""
        if self._map.watchdog_timeout is not None:
            self._write("watchdog_timeout", self._cfg.watchdog.timeout_s)
        self.heartbeat()
        return self.status()

    def enable(self) -> None:
        """Servo on (no motion until :meth:`start`).

        A ``cia402`` drive is stepped through its state machine (see :mod:`drivers.cia402`):
        :class:`DeviceTimeout` names the state it is stuck in, :class:`DeviceFault` a drive in
        fault.
        """
        if self._cfg.profile == "cia402":
            cia402.enable_operation(self._write_control, self._read_status_word,
                                    **self._cia402_timing())
            return
        self._write_raw("enable", self._cfg.values.enable_on)

    def disable(self) -> None:
        """Servo off."""
        self._write_raw("enable", self._cfg.values.enable_off)

    def set_sine(self, amplitude_m: float, frequency_hz: float) -> None:
        """Sine mode with this amplitude [m] and frequency [Hz]; refused beyond the limits."""
        self._limits.check_sine(amplitude_m, frequency_hz)
        amp = encode(self._map.amplitude, amplitude_m, name=f"{self.name} amplitude")
        freq = encode(self._map.frequency, frequency_hz, name=f"{self.name} frequency")
        self._write_raw("mode", self._cfg.values.mode_sine)
        self._write_words("amplitude", amp)
        self._write_words("frequency", freq)

    def start(self) -> None:
        """Start the motion.

        :class:`DeviceFault` if the drive reports a fault, :class:`ProtocolError` if it is not
        ready (not enabled) or refuses.
        """
        st = self.check()
        if not st.ready:
            raise ProtocolError(self.name, "drive not ready to start (enable it first)")
        self._write_raw("run", self._cfg.values.run_start)

    def stop(self) -> None:
        """Stop the motion (the drive ramps the amplitude down)."""
        self._write_raw("run", self._cfg.values.run_stop)

    # ------------------------------------------------------------------ programs

    @property
    def program(self) -> ProgramConfig:
        """How this drive plays a displacement program; :class:`ProtocolError` if it cannot."""
        prog = self._cfg.program
        if prog is None:
            raise ProtocolError(self.name, "the rig config has no [actuator.program]: this "
                                           "drive cannot play displacement programs")
        return prog

    def load_program(self, x_m: Sequence[float], *,
                     between: Callable[[], None] | None = None) -> int:
        """Upload a displacement history (points ``1 / program.rate_hz`` apart) to the table.

        Everything is checked before the first request (the stroke against ``[limits]``, the
        length against the table's capacity, every point against its int16 register):
        :class:`LimitError` and nothing sent. Then: ``mode = mode_table``, the table in FC16
        blocks, ``length``, ``period``. ``between`` is called after every block: an upload
        of many blocks to an enabled drive takes longer than its watchdog allows, so the
        caller feeds it there (the engine's periodic checks, or :meth:`heartbeat`). Returns
        the number of write requests sent (the table's and the program registers').
        """
        prog = self.program
        if prog.kind != "table" or prog.table is None:
            raise ProtocolError(self.name, "program.kind is \"stream\": stream setpoints "
                                           "with start_stream() and write_setpoint()")
        assert prog.length is not None and prog.period is not None
        self._check_stroke(x_m)
        blocks = table_blocks(prog.table, x_m, name=f"{self.name} waveform table")
        length = encode(prog.length, float(len(x_m)) * prog.length.scale,
                        name=f"{self.name} program length")
        period = encode(prog.period, 1.0 / prog.rate_hz, name=f"{self.name} program period")
        self._write_raw("mode", prog.mode_table)
        for address, words in blocks:
            self._write_block(address, words)
            if between is not None:
                between()
        self._write_program_field("length", prog.length, length)
        self._write_program_field("period", prog.period, period)
        return 3 + len(blocks)

    def start_stream(self, x0_m: float) -> None:
        """Select streaming mode with the first setpoint ``x0_m``, then start (stream kind)."""
        prog = self.program
        if prog.kind != "stream" or prog.setpoint is None:
            raise ProtocolError(self.name, "program.kind is \"table\": upload it with "
                                           "load_program() and start()")
        self._check_stroke([x0_m])
        self._write_raw("mode", prog.mode_stream)
        self.write_setpoint(x0_m)
        self.start()

    def write_setpoint(self, x_m: float) -> None:
        """The position setpoint [m] of a streamed program (checked against the stroke)."""
        prog = self.program
        if prog.setpoint is None:
            raise ProtocolError(self.name, "the register map has no program.setpoint")
        self._check_stroke([x_m])
        words = encode(prog.setpoint, x_m, name=f"{self.name} setpoint")
        self._write_program_field("setpoint", prog.setpoint, words)

    def _write_block(self, address: int, words: list[int]) -> None:
        self._call(f"writing the waveform table (registers {address}.."
                   f"{address + len(words) - 1})",
                   lambda: self._c.write_registers(address, words, device_id=self._unit))

    def _check_stroke(self, x_m: Sequence[float]) -> None:
        peak = max((abs(float(x)) for x in x_m), default=0.0)
        if not peak * 1e3 <= self._limits.max_stroke_mm:
            raise LimitError(f"{self.name}: program displacement {peak * 1e3:.4g} mm exceeds "
                             f"limits.max_stroke_mm = {self._limits.max_stroke_mm:g}")

    def _write_program_field(self, name: str, fld: RegisterField, words: list[int]) -> None:
        self._write_field(f"program {name}", fld, words)

    def heartbeat(self) -> None:
        """Write a new value to the heartbeat register."""
        self._beat = (self._beat + 1) & 0xFFFF
        self._write_raw("heartbeat", self._beat)

    def reset_fault(self) -> None:
        """Ask the drive to clear its latched fault.

        A ``cia402`` drive gets a rising edge of control word bit 7, confirmed in the status
        word (nothing is written if it reports no fault).
        """
        if self._cfg.profile == "cia402":
            cia402.reset_fault(self._write_control, self._read_status_word,
                               **self._cia402_timing())
            return
        if self._map.fault_reset is None:
            raise ProtocolError(self.name, "the register map has no fault_reset register")
        self._write_raw("fault_reset", self._cfg.values.fault_reset)

    def status(self) -> ActuatorStatus:
        """Read status word, fault code and position."""
        values: dict[str, list[int]] = {}
        for span in self._status_spans:
            regs = self._read_span(span)
            for name in span.fields:
                values[name] = span.slice(getattr(self._map, name), regs)
        word = words_to_counts(self._map.status, values["status"])
        flags = status_flags(word, self._cfg.status_bits)
        code = words_to_counts(self._map.fault_code, values["fault_code"])
        text = self._cfg.fault_codes.get(code, "no fault" if code == 0 else f"fault {code}")
        return ActuatorStatus(
            ready=flags["ready"], running=flags["running"], fault=flags["fault"],
            at_limit=flags["at_limit"], fault_code=code, fault_text=text,
            position_m=decode(self._map.position, values["position"]), status_word=word,
        )

    def check(self) -> ActuatorStatus:
        """Read the status; :class:`DeviceFault` with the drive's code if it reports a fault."""
        st = self.status()
        if st.fault:
            raise DeviceFault(self.name, f"drive fault {st.fault_code}: {st.fault_text}",
                              code=st.fault_code)
        return st

    def safe_state(self) -> None:
        """Stop and disable the drive, then confirm it is not running; works after a fault."""
        errors: list[DeviceError] = []
        for name, value in (("run", self._cfg.values.run_stop),
                            ("enable", self._cfg.values.enable_off)):
            try:
                self._write_raw(name, value)
            except LinkError:
                try:  # the client reconnects on the next request; stopping is safe to repeat
                    self._write_raw(name, value)
                except DeviceError as err:
                    errors.append(err)
            except DeviceError as err:
                errors.append(err)
        try:
            st = self.status()
            if st.running:
                errors.append(ProtocolError(self.name, "drive still reports running"))
        except DeviceError as err:
            errors.append(err)
        if errors:
            first = errors[0]
            raise type(first)(self.name, f"safe state not confirmed: {first.problem}") from first

    def identify(self) -> dict[str, str]:
        """The drive's basic device identification (Modbus function 43/14, read code 1).

        ``VendorName``, ``ProductCode``, ``MajorMinorRevision`` (objects 0-2), as the drive
        reports them; :class:`ProtocolError` if it does not support the function.
        """
        rr = self._call("reading the device identification (function 43/14)",
                        lambda: self._c.read_device_information(read_code=1, object_id=0,
                                                                device_id=self._unit))
        names = {0: "VendorName", 1: "ProductCode", 2: "MajorMinorRevision"}
        out: dict[str, str] = {}
        for oid, value in sorted(dict(getattr(rr, "information", {}) or {}).items()):
            raw = value[0] if isinstance(value, list) and value else value
            text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
            out[names.get(int(oid), f"object {int(oid)}")] = text
        missing = [n for n in names.values() if n not in out]
        if missing:
            raise ProtocolError(self.name, f"device identification lacks {', '.join(missing)}")
        return out

    def close(self) -> None:
        """Close the client's link (the drive's watchdog stops it if it was running)."""
        self._c.close()

    # ------------------------------------------------------------------ cia402

    def _cia402_timing(self) -> dict[str, Any]:
        c = self._cfg.cia402
        return {"timeout_s": c.transition_timeout_s, "poll_s": c.poll_s, "clock": self._clock,
                "sleep": self._sleep, "name": self.name}

    def _write_control(self, word: int) -> None:
        self._write_raw("enable", word)

    def _read_status_word(self) -> int:
        fld = self._map.status
        span = ReadSpan(fld.table, fld.address, fld.words, ("status",))
        return words_to_counts(fld, self._read_span(span))

    # ------------------------------------------------------------------ plumbing

    def _field(self, name: str) -> RegisterField:
        fld = self._map.writable().get(name)
        if fld is None:
            raise ProtocolError(self.name, f"{name!r} is not a writable register of the map")
        return fld

    def _write(self, name: str, value: float) -> None:
        fld = self._field(name)
        self._write_words(name, encode(fld, value, name=f"{self.name} {name}"))

    def _write_raw(self, name: str, counts: int) -> None:
        fld = self._field(name)
        if fld.words != 1 or fld.signed:
            raise ProtocolError(self.name, f"{name!r} must be one unsigned register")
        self._write_words(name, [counts])

    def _write_words(self, name: str, words: list[int]) -> None:
        fld = self._field(name)
        if len(words) != fld.words:
            raise ProtocolError(self.name, f"{name!r} takes {fld.words} word(s)")
        self._write_field(name, fld, words)

    def _write_field(self, name: str, fld: RegisterField, words: list[int]) -> None:
        """One register (function 6) or several (function 16), as the field's width says."""
        what = f"writing {name} (register {fld.address})"
        if fld.words == 1:
            self._call(what, lambda: self._c.write_register(fld.address, words[0],
                                                            device_id=self._unit))
        else:
            self._call(what, lambda: self._c.write_registers(fld.address, words,
                                                             device_id=self._unit))

    def _read_span(self, span: ReadSpan) -> list[int]:
        what = f"reading {', '.join(span.fields)} (registers {span.address}.." \
               f"{span.address + span.count - 1})"
        if span.table == "holding":
            def fn() -> Any:
                return self._c.read_holding_registers(span.address, count=span.count,
                                                      device_id=self._unit)
        else:
            def fn() -> Any:
                return self._c.read_input_registers(span.address, count=span.count,
                                                    device_id=self._unit)
        try:
            rr = self._call(what, fn)
        except LinkError:
            rr = self._call(what, fn)  # reading is safe to retry on a fresh connection
        regs = list(getattr(rr, "registers", []) or [])
        if len(regs) < span.count:
            raise ProtocolError(self.name, f"{what}: {len(regs)} registers in the reply, "
                                           f"expected {span.count}")
        return regs[:span.count]

    def _call(self, what: str, fn: Callable[[], Any]) -> Any:
        try:
            rr = fn()
        except ConnectionException as err:
            raise LinkError(self.name, f"{what}: link lost ({_short(err)})") from err
        except ModbusIOException as err:
            if "No response" in str(err):
                raise DeviceTimeout(self.name, f"{what}: no valid reply within "
                                               f"{self._cfg.timeout_s:g} s") from err
            raise ProtocolError(self.name, f"{what}: {_short(err)}") from err
        except ModbusException as err:
            raise ProtocolError(self.name, f"{what}: {_short(err)}") from err
        except OSError as err:
            raise LinkError(self.name, f"{what}: link lost ({err})") from err
        if rr is None:
            raise DeviceTimeout(self.name, f"{what}: no reply")
        if rr.isError():
            code = getattr(rr, "exception_code", None)
            label = EXCEPTION_NAMES.get(code, "unknown") if isinstance(code, int) else "unknown"
            raise ProtocolError(self.name, f"{what}: Modbus exception {code} ({label})")
        return rr


def _short(err: BaseException) -> str:
    text = str(err).strip()
    for prefix in ("Modbus Error: ", "[Connection] ", "[Input/Output] "):
        text = text.replace(prefix, "")
    return text.splitlines()[0] if text else type(err).__name__
