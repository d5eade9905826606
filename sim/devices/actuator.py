"""The servo drive emulator: a real pymodbus server (TCP on 127.0.0.1, or RTU on a pty).

:class:`DriveModel` is the drive's behaviour at register level (no I/O): it holds exactly the
registers of the rig config's register map (every other address answers "illegal data address";
status, fault code and position are read-only), turns writes into plant commands, and computes
the status word, fault code and measured position from the plant on every read.

Behaviour: the drive runs the sine while enabled, in sine mode, started and fault-free. Start is
refused (exception 3) unless it is ready; an amplitude beyond ``travel_limit_m`` is refused
(exception 3). A fault (injected, or the watchdog expiring: no heartbeat write for the
commanded watchdog timeout while enabled) stops the motion and latches the fault code until a
fault reset. ``at_limit`` is set within 2 % of the travel limit.

:class:`ActuatorEmulator` serves the model with pymodbus in a background thread with its own
asyncio loop. Communication faults are injected in pymodbus's trace hooks: an exception response
at chosen requests, silence (requests have no effect and get no answer), corrupted or
truncated responses (RTU), and link outages (TCP: the server closes and stops listening; RTU:
the pseudo-terminal is hung up), after which it comes back on the same address.
"""

from __future__ import annotations

import asyncio
import logging
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymodbus import ModbusDeviceIdentification
from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from rig.core.config import ActuatorConfig, RegisterField
from sim.devices.cia402 import ERROR_CODES, Cia402Machine
from sim.devices.config import ActuatorFaults, ActuatorSimConfig
from sim.devices.pty import PtyPort
from sim.devices.world import SimWorld

__all__ = ["FAULT_WATCHDOG", "ActuatorEmulator", "DriveModel", "RequestRecord"]

# pymodbus logs every retry and timeout; the driver reports them as rig errors instead. A
# NullHandler keeps Python's last-resort handler from printing them; an application that
# configures logging still receives them.
logging.getLogger("pymodbus").addHandler(logging.NullHandler())

FAULT_WATCHDOG = 3
_TICK_S = 0.01


def _to_words(field: RegisterField, counts: int) -> list[int]:
    counts = max(field.min_count, min(field.max_count, counts))
    u = counts & ((1 << (16 * field.words)) - 1)
    words = [(u >> (16 * (field.words - 1 - i))) & 0xFFFF for i in range(field.words)]
    return words[::-1] if field.word_order == "low_first" else words


def _from_words(field: RegisterField, words: list[int]) -> int:
    u = 0
    for w in (words[::-1] if field.word_order == "low_first" else words):
        u = (u << 16) | (w & 0xFFFF)
    bits = 16 * field.words
    if field.signed and u >= 1 << (bits - 1):
        u -= 1 << bits
    return u


class DriveModel:
    """The simulated drive at register level."""

    def __init__(self, config: ActuatorConfig, world: SimWorld, sim: ActuatorSimConfig, *,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.cfg = config
        self.map = config.registers
        self.fields = self.map.fields()
        self.world = world
        self.sim = sim
        self._monotonic = monotonic
        self.raw: dict[int, int] = {a: 0 for f in self.fields.values() for a in f.addresses}
        v = config.values
        self._set_raw("enable", v.enable_off)
        self._set_raw("mode", v.mode_idle)
        self._set_raw("run", v.run_stop)
        self.enabled = False
        self.sine_mode = False
        self.started = False
        self.amplitude_m = 0.0
        self.frequency_hz = 1.0
        self.fault_code = 0
        self.watchdog_timeout_s = 0.0
        self.last_beat = monotonic()
        self.injected_fault_done = False
        self.starts = 0
        if sim.faults.fault_at_s is not None:
            world.at(sim.faults.fault_at_s, self._inject_fault)
        # displacement programs: the waveform table and the program registers
        self.program = config.program
        self.table: list[int] = []
        self.program_raw: dict[int, int] = {}
        if self.program is not None:
            if self.program.table is not None:
                self.table = [0] * self.program.table.capacity
            self.program_raw = {a: 0 for f in self.program.registers().values()
                                for a in f.addresses}
        self.program_mode: str | None = None   # "table" or "stream" while selected
        self.program_end_t = 0.0
        self.cia402: Cia402Machine | None = None
        if config.profile == "cia402":
            self.cia402 = Cia402Machine(delay_reads=sim.faults.cia402_delay_reads,
                                        stuck_in=sim.faults.cia402_stuck_in)

    # ------------------------------------------------------------------ registers

    def _set_raw(self, name: str, counts: int) -> None:
        fld = self.fields[name]
        for a, w in zip(fld.addresses, _to_words(fld, counts), strict=True):
            self.raw[a] = w

    def _get_raw(self, name: str, raw: dict[int, int] | None = None) -> int:
        fld = self.fields[name]
        src = self.raw if raw is None else raw
        return _from_words(fld, [src[a] for a in fld.addresses])

    @property
    def running(self) -> bool:
        """Whether the sine or a program is being executed."""
        on = self.enabled and self.started and self.fault_code == 0
        if self.program_mode == "table":
            return on and self.world.t < self.program_end_t
        return on and (self.sine_mode or self.program_mode == "stream")

    # ------------------------------------------------------------------ programs

    def _program_write(self, address: int, values: list[int]) -> ExcCodes | None:
        """A write into the waveform table or a program register."""
        prog = self.program
        assert prog is not None
        tab = prog.table
        if tab is not None and tab.address <= address < tab.address + tab.capacity:
            if address + len(values) > tab.address + tab.capacity:
                return ExcCodes.ILLEGAL_ADDRESS
            if self.started and self.program_mode == "table":
                return ExcCodes.ILLEGAL_VALUE   # the table is being played
            i = address - tab.address
            self.table[i:i + len(values)] = [int(w) & 0xFFFF for w in values]
            return None
        addrs = range(address, address + len(values))
        if any(a not in self.program_raw for a in addrs):
            return ExcCodes.ILLEGAL_ADDRESS
        new = dict(self.program_raw)
        for a, w in zip(addrs, values, strict=True):
            new[a] = int(w) & 0xFFFF
        if prog.length is not None and prog.table is not None:
            n = _from_words(prog.length, [new[a] for a in prog.length.addresses])
            if n > prog.table.capacity:
                return ExcCodes.ILLEGAL_VALUE
        self.program_raw = new
        if prog.setpoint is not None and any(a in prog.setpoint.addresses for a in addrs):
            x = _from_words(prog.setpoint, [new[a] for a in prog.setpoint.addresses]) * \
                prog.setpoint.scale
            if abs(x) > self.sim.travel_limit_m:
                return ExcCodes.ILLEGAL_VALUE
            if self.program_mode == "stream":
                self.world.set_setpoint(x)
        return None

    def _program_field(self, name: str) -> float:
        prog = self.program
        assert prog is not None
        fld = prog.registers()[name]
        return _from_words(fld, [self.program_raw[a] for a in fld.addresses]) * fld.scale

    def _start_table(self) -> None:
        """Play the table from the present virtual time."""
        prog = self.program
        assert prog is not None and prog.table is not None and prog.length is not None
        n = round(self._program_field("length") / prog.length.scale)
        period = self._program_field("period")
        words = self.table[:n]
        x = np.array([w - 0x10000 if w >= 0x8000 else w for w in words], dtype=float)
        x *= prog.table.scale
        rate = 1.0 / period
        self.world.set_program(x, rate)
        self.program_end_t = self.world.t + (n - 1) / rate

    def write(self, address: int, values: list[int]) -> ExcCodes | None:
        """A write of ``values`` from ``address``; an exception code to refuse it."""
        if self.program is not None and address not in self.raw:
            return self._program_write(address, values)
        new = dict(self.raw)
        for i, w in enumerate(values):
            a = address + i
            if a not in new:
                return ExcCodes.ILLEGAL_ADDRESS
            new[a] = int(w) & 0xFFFF
        touched = {n for n, f in self.fields.items()
                   if any(address <= a < address + len(values) for a in f.addresses)}
        v = self.cfg.values
        writable = set(self.map.writable())
        if touched - writable:
            return ExcCodes.ILLEGAL_ADDRESS
        # validate everything before changing anything
        amp = self._get_raw("amplitude", new) * self.map.amplitude.scale
        if "amplitude" in touched and amp > self.sim.travel_limit_m:
            return ExcCodes.ILLEGAL_VALUE
        enable = self._get_raw("enable", new)
        mode = self._get_raw("mode", new)
        run = self._get_raw("run", new)
        if ("enable" in touched and self.cia402 is None
                and enable not in (v.enable_on, v.enable_off)):
            return ExcCodes.ILLEGAL_VALUE
        modes = (v.mode_idle, v.mode_sine) if self.program is None else (
            v.mode_idle, v.mode_sine, self.program.mode_table, self.program.mode_stream)
        if "mode" in touched and mode not in modes:
            return ExcCodes.ILLEGAL_VALUE
        if ("run" in touched and run == v.run_start and self.program is not None
                and mode == self.program.mode_table
                and not (round(self._program_field("length")
                               / self.program.registers()["length"].scale) >= 2
                         and self._program_field("period") > 0)):
            return ExcCodes.ILLEGAL_VALUE   # no table loaded
        if "fault_reset" in touched and self._get_raw("fault_reset", new) != v.fault_reset:
            return ExcCodes.ILLEGAL_VALUE
        if "run" in touched:
            if run not in (v.run_start, v.run_stop):
                return ExcCodes.ILLEGAL_VALUE
            if run == v.run_start and not (self.enabled or enable == v.enable_on):
                return ExcCodes.ILLEGAL_VALUE
            if run == v.run_start and self.fault_code:
                return ExcCodes.ILLEGAL_VALUE
        old = self.raw
        self.raw = new
        if "heartbeat" in touched and self._get_raw("heartbeat") != self._get_raw(
                "heartbeat", old):
            self.last_beat = self._monotonic()  # only a new value feeds the watchdog
        if "watchdog_timeout" in touched and self.map.watchdog_timeout is not None:
            self.watchdog_timeout_s = self._get_raw("watchdog_timeout") * \
                self.map.watchdog_timeout.scale
        if "fault_reset" in touched and self._get_raw("fault_reset") == v.fault_reset:
            self.fault_code = 0
            self.last_beat = self._monotonic()
            self._set_raw("fault_reset", 0)
        if "enable" in touched and self.cia402 is not None:
            if self.cia402.control(enable):   # a rising edge of bit 7 reset the fault
                self.fault_code = 0
                self.last_beat = self._monotonic()
            self._sync_cia402()
        elif "enable" in touched:
            was = self.enabled
            self.enabled = enable == v.enable_on
            if self.enabled and not was:
                self.last_beat = self._monotonic()
            if not self.enabled:
                self.started = False
                self._set_raw("run", v.run_stop)
        if "mode" in touched:
            self.sine_mode = mode == v.mode_sine
            self.program_mode = None
            if self.program is not None and mode == self.program.mode_table:
                self.program_mode = "table"
            elif self.program is not None and mode == self.program.mode_stream:
                self.program_mode = "stream"
        if "run" in touched:
            was_started = self.started
            self.started = run == v.run_start
            if self.started and not was_started:
                self._on_start()
        self.amplitude_m = self._get_raw("amplitude") * self.map.amplitude.scale
        self.frequency_hz = self._get_raw("frequency") * self.map.frequency.scale
        self._apply()
        return None

    def _apply(self) -> None:
        freq = self.frequency_hz if self.frequency_hz > 0 else 1.0
        if self.program_mode is not None:
            if not (self.enabled and self.started and self.fault_code == 0):
                # stopped: a program's reference holds where it is, a sine ramps out
                self.world.set_drive(self.amplitude_m, freq, False)
            return
        self.world.set_drive(self.amplitude_m, freq, self.running)

    def _on_start(self) -> None:
        self.starts += 1
        if self.program_mode == "table":
            self._start_table()
        elif self.program_mode == "stream" and self.program is not None:
            self.world.set_setpoint(self._program_field("setpoint"))
        f = self.sim.faults
        if f.fault_at_start is not None and self.starts == f.fault_at_start:
            self.world.at(self.world.t + f.fault_after_start_s, self._inject_fault)

    def _inject_fault(self) -> None:
        if not self.injected_fault_done:
            self.injected_fault_done = True
            self.trip(self.sim.faults.fault_code)

    def trip(self, code: int) -> None:
        """Latch a fault: motion stops."""
        if self.fault_code == 0:
            self.fault_code = code
            self.started = False
            self._set_raw("run", self.cfg.values.run_stop)
            if self.cia402 is not None:
                self.cia402.fault()
                self._sync_cia402()
            self._apply()

    def _sync_cia402(self) -> None:
        """Follow the CiA 402 state: enabled only in "operation enabled"."""
        assert self.cia402 is not None
        was = self.enabled
        self.enabled = self.cia402.operation_enabled
        if self.enabled and not was:
            self.last_beat = self._monotonic()
        if not self.enabled:
            self.started = False
            self._set_raw("run", self.cfg.values.run_stop)
        self._apply()

    def tick(self) -> None:
        """Periodic checks: the watchdog and a fault scheduled in virtual time."""
        if (self.enabled and self.watchdog_timeout_s > 0.0
                and self._monotonic() - self.last_beat > self.watchdog_timeout_s):
            self.trip(FAULT_WATCHDOG)
        f = self.sim.faults
        if (f.fault_at_s is not None and not self.injected_fault_done
                and self.world.t >= f.fault_at_s):  # virtual time stands still, no stream
            self._inject_fault()

    def readable(self, table: str, address: int, count: int) -> bool:
        """Whether every register of a read lies in a field of that table."""
        mapped = {a for f in self.fields.values() if f.table == table for a in f.addresses}
        return count > 0 and all(a in mapped for a in range(address, address + count))

    def refresh(self) -> dict[int, int]:
        """Every mapped register as the drive reports it now."""
        self.tick()
        st = self.world.state()
        bits = self.cfg.status_bits
        at_limit = abs(st.x_m) >= 0.98 * self.sim.travel_limit_m
        code = self.fault_code
        if self.cia402 is not None:
            self.cia402.read()
            self._sync_cia402()
            word = (self.cia402.status_word() | self.running << bits.running
                    | at_limit << bits.at_limit)
            code = ERROR_CODES.get(code, code)
        else:
            word = ((self.enabled and self.fault_code == 0) << bits.ready
                    | self.running << bits.running
                    | (self.fault_code != 0) << bits.fault
                    | at_limit << bits.at_limit)
        self._set_raw("status", int(word))
        self._set_raw("fault_code", code)
        self._set_raw("position", round(st.x_m / self.map.position.scale))
        return self.raw

    def simdevice_blocks(self) -> list[SimData]:
        """The pymodbus register blocks: one per mapped field, read fields read-only."""
        blocks = []
        writable = self.map.writable()
        for name, fld in sorted(self.fields.items(), key=lambda kv: kv[1].address):
            blocks.append(SimData(fld.address, count=fld.words, values=0,
                                  datatype=DataType.REGISTERS, readonly=name not in writable))
        if self.program is not None:
            for fld in self.program.registers().values():
                blocks.append(SimData(fld.address, count=fld.words, values=0,
                                      datatype=DataType.REGISTERS))
            if self.program.table is not None:
                tab = self.program.table
                blocks.append(SimData(tab.address, count=tab.capacity, values=0,
                                      datatype=DataType.REGISTERS))
        return sorted(blocks, key=lambda b: b.address)


@dataclass(frozen=True)
class RequestRecord:
    """One request the drive received."""

    index: int
    function_code: int
    address: int
    count: int
    values: tuple[int, ...]


class ActuatorEmulator:
    """The drive model behind a real pymodbus server, in its own thread and asyncio loop."""

    def __init__(self, config: ActuatorConfig, world: SimWorld, sim: ActuatorSimConfig, *,
                 directory: Path) -> None:
        self.config = config
        self.sim = sim
        self.faults: ActuatorFaults = sim.faults
        self.model = DriveModel(config, world, sim)
        self.link = sim.link
        self.host = "127.0.0.1"
        self.port = 0
        self.requests: list[RequestRecord] = []
        self.count = 0
        self.url = ""
        self._directory = directory
        self._silent_until = 0.0
        self._down = False
        self._suppress = False
        self._excepted: set[int] = set()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="sim-actuator",
                                        daemon=True)
        self._server: ModbusTcpServer | ModbusSerialServer | None = None
        self._tick_task: asyncio.Task[None] | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._server_pty: PtyPort | None = None
        self._client_pty: PtyPort | None = None
        self.error: BaseException | None = None
        self._device = SimDevice(id=config.unit_id, simdata=self.model.simdevice_blocks(),
                                 action=self._action)

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Start the loop thread and the server; returns once it is listening."""
        self._thread.start()
        self._run(self._start()).result(10.0)

    def close(self) -> None:
        """Shut the server down, stop the loop and close everything it opened."""
        if self._thread.is_alive():
            try:
                self._run(self._shutdown()).result(10.0)
            finally:
                self._loop.call_soon_threadsafe(self._loop.stop)
                self._thread.join(10.0)
        if not self._loop.is_closed() and not self._loop.is_running():
            self._loop.close()
        for pty in (self._server_pty, self._client_pty):
            if pty is not None:
                pty.close()

    def _run(self, coro: Any) -> Future[Any]:
        return asyncio.run_coroutine_threadsafe(coro, self._loop)

    async def _start(self) -> None:
        if self.link == "rtu":
            self._server_pty = PtyPort(self._directory / "actuator-drive")
            self._client_pty = PtyPort(self._directory / "actuator")
            self.url = str(self._client_pty.path)
            self._bridge_on()
        await self._listen()
        self._tick_task = asyncio.get_running_loop().create_task(self._ticker())

    async def _listen(self) -> None:
        if self.link == "tcp":
            server: ModbusTcpServer | ModbusSerialServer = ModbusTcpServer(
                self._device, address=(self.host, self.port), identity=self._identity(),
                trace_packet=self._trace_packet, trace_pdu=self._trace_pdu)
            await server.serve_forever(background=True)
            if self.port == 0:
                sockets = server.transport.sockets  # type: ignore[attr-defined]
                self.port = int(sockets[0].getsockname()[1])
            self.url = f"{self.host}:{self.port}"
        else:
            assert self._server_pty is not None
            server = ModbusSerialServer(
                self._device, framer=FramerType.RTU, port=self._server_pty.tty_name,
                baudrate=115200, identity=self._identity(), trace_packet=self._trace_packet,
                trace_pdu=self._trace_pdu)
            await server.serve_forever(background=True)
        self._server = server

    def _identity(self) -> ModbusDeviceIdentification:
        """Basic device identification objects 0-2 (function 43/14) from ``sim.identity``."""
        vendor, product, revision = ([*self.sim.identity.split(",", 2), "", ""])[:3]
        return ModbusDeviceIdentification(info_name={
            "VendorName": vendor, "ProductCode": product, "MajorMinorRevision": revision})

    async def _shutdown(self) -> None:
        if self._tick_task is not None:
            self._tick_task.cancel()
            try:
                await self._tick_task
            except asyncio.CancelledError:
                pass
        if self._server is not None:
            await self._server.shutdown()
            self._server = None
        self._bridge_off()
        current = asyncio.current_task()
        pending = [t for t in asyncio.all_tasks() if t is not current]
        for t in pending:
            t.cancel()
        await asyncio.gather(*pending, return_exceptions=True)

    async def _ticker(self) -> None:
        while True:
            try:
                self.model.tick()
            except Exception as err:  # keep serving; the test or serve reports it
                self.error = err
            await asyncio.sleep(_TICK_S)

    # ------------------------------------------------------------------ RTU bridge

    def _bridge_on(self) -> None:
        assert self._server_pty is not None and self._client_pty is not None
        a, b = self._server_pty, self._client_pty
        self._loop.add_reader(a.master_fd, self._pipe, a, b)
        self._loop.add_reader(b.master_fd, self._pipe, b, a)

    def _bridge_off(self) -> None:
        for pty in (self._server_pty, self._client_pty):
            if pty is not None and pty.up:
                self._loop.remove_reader(pty.master_fd)

    def _pipe(self, src: PtyPort, dst: PtyPort) -> None:
        try:
            data = os.read(src.master_fd, 4096)
        except OSError:
            return
        if data and dst.up:
            try:
                os.write(dst.master_fd, data)
            except OSError:
                pass

    # ------------------------------------------------------------------ faults

    def _trace_pdu(self, sending: bool, pdu: Any) -> Any:
        if sending:
            return pdu
        self.count += 1
        k = self.count
        regs = tuple(int(r) for r in (getattr(pdu, "registers", None) or ()))
        self.requests.append(RequestRecord(k, int(pdu.function_code), int(pdu.address),
                                           int(getattr(pdu, "count", 0) or 0), regs))
        f = self.faults
        now = time.monotonic()
        self._suppress = False
        if f.disconnect_after_requests is not None and k == f.disconnect_after_requests + 1:
            self._suppress = True
            self._loop.call_soon(self._start_outage, f.disconnect_s)
        if f.silent_after_requests is not None and k == f.silent_after_requests + 1:
            self._silent_until = now + f.silent_s
        if now < self._silent_until or self._down:
            self._suppress = True
        if f.fault_after_requests is not None and k == f.fault_after_requests + 1:
            self.model.trip(f.fault_code)
        return pdu

    def _trace_packet(self, sending: bool, data: bytes) -> bytes:
        if not sending:
            return data
        if self._suppress:
            return b""
        k = self.count
        if k in self.faults.corrupt_responses and data:
            i = len(data) // 2
            data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]
        if k in self.faults.drop_response_bytes and data:
            data = data[:-1]
        return data

    async def _action(self, function_code: int, start_address: int, address: int, count: int,
                      registers: list[int], set_values: list[int] | list[bool] | None,
                      ) -> ExcCodes | None:
        if self._suppress:
            return ExcCodes.DEVICE_BUSY  # no effect; the reply is not sent either
        k = self.count
        if k in self.faults.exception_at_requests and k not in self._excepted:
            self._excepted.add(k)
            return ExcCodes(self.faults.exception_code)
        if set_values is not None:
            return self.model.write(address, [int(v) for v in set_values])
        table = {3: "holding", 4: "input"}.get(function_code)
        if table is None:
            return None  # pymodbus reading back a write for its echo: not a read of the drive
        if not self.model.readable(table, address, count):
            return ExcCodes.ILLEGAL_ADDRESS  # FC4 reads input fields only, FC3 holding ones
        raw = self.model.refresh()
        for a, w in raw.items():
            i = a - start_address
            if 0 <= i < len(registers):
                registers[i] = w
        return None

    def _start_outage(self, seconds: float) -> None:
        task = self._loop.create_task(self._outage(seconds))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _outage(self, seconds: float) -> None:
        self._down = True
        if self.link == "tcp":
            if self._server is not None:
                await self._server.shutdown()
                self._server = None
            await asyncio.sleep(seconds)
            await self._listen()
        else:
            assert self._client_pty is not None
            pty = self._client_pty
            self._loop.remove_reader(pty.master_fd)
            pty.hangup()
            await asyncio.sleep(seconds)
            pty.restore()
            assert self._server_pty is not None
            self._loop.add_reader(pty.master_fd, self._pipe, pty, self._server_pty)
        self._down = False
