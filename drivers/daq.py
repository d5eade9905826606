r"""Driver of the streaming DAQ (LVDT, load cell, coil-current monitor, thermocouple).

The DAQ speaks ASCII commands, one line each way (``\\n`` terminated), and streams binary frames
(:mod:`drivers.daqframe`) between ``START`` and ``STOP``::

    *IDN?        -> MANUFACTURER,MODEL,SERIAL,FIRMWARE
    CHAN?        -> number of channels per frame
    RATE <hz>    -> OK           RATE?  -> <hz>
    ZERO <ch>    -> OK           (tare channel <ch>, 0-based, at its present reading)
    START        -> OK, then frames until STOP
    STOP         -> STOPPED <frames sent>   (after the last frame)
    errors       -> ERR <code> <text>

While streaming the DAQ ignores everything except ``STOP``. The driver is handed an open
pyserial-like transport (:class:`drivers.protocols.SerialTransport`); it never opens ports. Samples
leave as :class:`rig.core.records.SampleBlock` in SI units (calibration ``gain * counts + offset``
from the rig config). A block's ``lost_frames`` are the sequence gaps between the previous
block's last frame and this block's last frame, and its ``crc_errors`` the CRC failures in the
stream up to its last frame, so the counts do not depend on how reads were chunked. Time
``t`` is the DAQ's own sample clock: ``sequence / sample_rate_hz`` since ``START``.

Faults: no frames within the timeout -> :class:`DeviceTimeout` (the stream may resume; nothing
is lost unless the DAQ dropped frames); corrupted or dropped bytes -> counted, the parser
resynchronises; the link drops -> :class:`LinkError`, and the next :meth:`read_block` reopens the
port (safe: the DAQ only talks) and reports the frames missed as ``lost_frames``.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.daqframe import STATUS_OVERRUN, FrameParser, frame_size
from drivers.protocols import SerialTransport, reopen
from rig.core.config import DaqConfig
from rig.core.errors import DeviceTimeout, InputError, LinkError, ProtocolError
from rig.core.records import SampleBlock

__all__ = ["DaqStatusEvent", "SerialDaq", "parse_rates"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DaqStatusEvent:
    """A status-byte event: ``kind`` ``overrun`` or ``saturation`` (onset, with the signal)."""

    kind: str
    seq: int
    signal: str | None = None

    def __str__(self) -> str:
        if self.kind == "overrun":
            return f"FIFO overrun before frame {self.seq} (frames discarded by the DAQ)"
        return f"channel {self.signal} ADC saturated from frame {self.seq}"


def parse_rates(reply: str, device: str = "daq") -> tuple[int, ...] | None:
    """The reply to ``RATES?``: ``100,200,...`` -> the rates; ``100..100000`` -> ``None``."""
    text = reply.strip()
    if text.replace(" ", "") == f"{_MIN_RATE}..{_MAX_RATE}":
        return None
    try:
        rates = tuple(sorted({int(p) for p in text.split(",")}))
    except ValueError:
        raise ProtocolError(device, f"reply to 'RATES?' is not a list of rates: {text!r}") from None
    if not rates or rates[0] < 1:
        raise ProtocolError(device, f"reply to 'RATES?' is not a list of rates: {text!r}")
    return rates


_STOPPED = re.compile(rb"STOPPED (\d+)\r?\n")
_MIN_RATE = 100
_MAX_RATE = 100_000


class SerialDaq:
    """The DAQ over a serial (or pseudo-terminal) transport; a :class:`drivers.protocols.Daq`."""

    def __init__(self, transport: SerialTransport, config: DaqConfig, *, name: str = "daq",
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.name = name
        self._t = transport
        self._cfg = config
        self._clock = clock
        self._rate = config.sample_rate_hz
        self._n = len(config.channels)
        self._gain = np.array([c.gain for c in config.channels], dtype=float)
        self._offset = np.array([c.offset for c in config.channels], dtype=float)
        self._status = config.status_byte
        self._parser = FrameParser(self._n, self._status)
        self.supported_rates: tuple[int, ...] | None = None   # None: any in 100..100000
        self.events: list[DaqStatusEvent] = []
        self.overruns_total = 0
        self.saturated_frames_total = {c.signal: 0 for c in config.channels}
        self._sat_prev = 0
        self._pending_status = np.zeros(0, dtype=np.uint8)
        self._streaming = False
        self._maybe_streaming = False
        self._link_ok = True
        self._base_timeout = transport.timeout
        self._pending_seq = np.zeros(0, dtype=np.int64)
        self._pending_counts = np.zeros((0, self._n), dtype=np.int32)
        self._pending_crc = np.zeros(0, dtype=np.int64)
        self._last_emitted = -1
        self.device_frames_sent: int | None = None

    # ------------------------------------------------------------------ properties

    @property
    def sample_rate_hz(self) -> int:
        """Configured sample rate."""
        return self._rate

    @property
    def signals(self) -> tuple[str, ...]:
        """The signals carried, in frame order."""
        return tuple(c.signal for c in self._cfg.channels)

    @property
    def streaming(self) -> bool:
        """Whether the driver believes the DAQ is streaming."""
        return self._streaming

    @property
    def frames_received(self) -> int:
        """Valid frames decoded since :meth:`start`."""
        return self._parser.frames

    @property
    def lost_frames_total(self) -> int:
        """Frames lost since :meth:`start` (sequence gaps)."""
        return self._parser.lost_frames

    @property
    def crc_errors_total(self) -> int:
        """Candidate frames that failed their CRC since :meth:`start`."""
        return self._parser.crc_errors

    # ------------------------------------------------------------------ commands

    def initialize(self) -> str:
        """Identify the DAQ, check its channel count and set the configured rate."""
        idn = self._query("*IDN?")
        reply = self._query("CHAN?")
        try:
            n = int(reply)
        except ValueError:
            raise ProtocolError(self.name, f"reply to 'CHAN?' is not a count: {reply!r}") from None
        if n != self._n:
            raise ProtocolError(self.name, f"DAQ streams {n} channels, the rig config lists "
                                           f"{self._n}")
        try:
            self.supported_rates = parse_rates(self._query("RATES?"), self.name)
        except ProtocolError as err:
            if "ERR 1" not in str(err):
                raise
            self.supported_rates = None   # older firmware: any whole rate in the range
        self.configure(self._rate)
        return idn

    def configure(self, sample_rate_hz: int) -> None:
        """Set the sample rate [Hz] (100 .. 100000, only while not streaming)."""
        rate = int(sample_rate_hz)
        if rate != sample_rate_hz or not _MIN_RATE <= rate <= _MAX_RATE:
            raise InputError(f"{self.name}: sample rate {sample_rate_hz} Hz must be a whole "
                             f"number in {_MIN_RATE} .. {_MAX_RATE}")
        if self.supported_rates is not None and rate not in self.supported_rates:
            below = [r for r in self.supported_rates if r < rate]
            above = [r for r in self.supported_rates if r > rate]
            near = " or ".join(str(r) for r in (below[-1:] + above[:1]))
            raise InputError(f"{self.name}: sample rate {rate} Hz is not one the DAQ supports "
                             f"({', '.join(map(str, self.supported_rates))} Hz); nearest: "
                             f"{near} Hz")
        problem = self._cfg.bandwidth_problem(rate)
        if problem:
            raise InputError(f"{self.name}: {problem}")
        self._expect_ok(f"RATE {rate}")
        reply = self._query("RATE?")
        if reply != str(rate):
            raise ProtocolError(self.name, f"rate set to {rate} Hz but DAQ reports {reply!r}")
        self._rate = rate

    def zero(self, signal: str) -> None:
        """Tare the channel carrying ``signal`` at its present reading."""
        try:
            index = self._cfg.channel_index(signal)
        except KeyError:
            raise InputError(f"{self.name}: no channel carries {signal!r} "
                             f"(channels: {', '.join(self.signals)})") from None
        self._expect_ok(f"ZERO {index}")

    def start(self) -> None:
        """Start streaming; sample times and sequence numbers restart at 0."""
        self._expect_ok("START")
        self._parser = FrameParser(self._n, self._status)
        self._pending_status = np.zeros(0, dtype=np.uint8)
        self._sat_prev = 0
        self._parser.reset(expect_seq=0)
        self._pending_seq = np.zeros(0, dtype=np.int64)
        self._pending_counts = np.zeros((0, self._n), dtype=np.int32)
        self._pending_crc = np.zeros(0, dtype=np.int64)
        self._last_emitted = -1
        self._streaming = True
        self._maybe_streaming = True
        self.device_frames_sent = None

    def stop(self) -> int:
        """Stop streaming; returns the frame count the DAQ reports for the run."""
        self._ensure_link()
        self._streaming = False
        try:
            self._t.write(b"STOP\n")
            n = self._await_stopped()
        except OSError as err:
            raise self._link_lost(err, "STOP") from err
        self._maybe_streaming = False
        self.device_frames_sent = n
        return n

    def safe_state(self) -> None:
        """Make sure the DAQ is not streaming (sends ``STOP`` even if it believes it stopped)."""
        try:
            self.stop()
        except LinkError:
            self._link_ok = False
            self.reconnect()
            self.stop()

    def reconnect(self) -> None:
        """Close and reopen the transport (the port named in the rig config)."""
        self._link_ok = False
        reopen(self._t, self.name)
        self._link_ok = True
        self._parser.discard_buffer()
        if self._t.timeout != self._base_timeout:
            self._t.timeout = self._base_timeout

    def close(self) -> None:
        """Close the transport."""
        try:
            self._t.close()
        except OSError:
            pass

    # ------------------------------------------------------------------ streaming

    def read_block(self, max_frames: int | None = None,
                   timeout_s: float | None = None) -> SampleBlock:
        """The next samples: every complete frame received so far.

        At least one frame and at most ``max_frames``, waiting up to ``timeout_s`` (default:
        the configured timeout) for the first.
        """
        if not self._streaming:
            raise ProtocolError(self.name, "read_block() before start()")
        if max_frames is not None and max_frames < 1:
            raise ValueError("max_frames must be at least 1")
        self._ensure_link()
        timeout = self._cfg.timeout_s if timeout_s is None else timeout_s
        if len(self._pending_seq) == 0:
            saved = self._t.timeout
            shorter = saved is None or timeout < saved
            try:
                if shorter:
                    self._t.timeout = timeout
                self._fill(timeout)
            except OSError as err:
                raise self._link_lost(err, "reading frames") from err
            finally:
                if shorter and self._link_ok:
                    try:
                        self._t.timeout = saved
                    except OSError:
                        self._link_ok = False
        return self._emit(max_frames)

    def _fill(self, timeout: float) -> None:
        deadline = self._clock() + timeout
        size = frame_size(self._n, self._status)
        while len(self._pending_seq) == 0:
            try:
                waiting = self._t.in_waiting
                data = self._t.read(waiting) if waiting else self._t.read(size)
                if data and not waiting:
                    more = self._t.in_waiting
                    if more:
                        data += self._t.read(more)
            except OSError as err:
                raise self._link_lost(err, "reading frames") from err
            if data:
                self._take(data)
            if len(self._pending_seq) == 0 and self._clock() >= deadline:
                raise DeviceTimeout(self.name, f"no complete frame for {timeout:g} s "
                                               f"(after {self._parser.frames} frames)")

    def _take(self, data: bytes) -> None:
        batch = self._parser.feed(data)
        if len(batch):
            if batch.status is not None:
                self._pending_status = np.concatenate((self._pending_status, batch.status))
            if len(self._pending_seq):
                self._pending_seq = np.concatenate((self._pending_seq, batch.seq))
                self._pending_counts = np.concatenate((self._pending_counts, batch.counts))
                self._pending_crc = np.concatenate((self._pending_crc, batch.crc_before))
            else:
                self._pending_seq = batch.seq
                self._pending_counts = batch.counts
                self._pending_crc = batch.crc_before

    def _emit(self, max_frames: int | None) -> SampleBlock:
        k = len(self._pending_seq) if max_frames is None else min(max_frames,
                                                                  len(self._pending_seq))
        seq = self._pending_seq[:k]
        counts = self._pending_counts[:k]
        crc = int(self._pending_crc[:k].sum())
        self._pending_seq = self._pending_seq[k:]
        self._pending_counts = self._pending_counts[k:]
        self._pending_crc = self._pending_crc[k:]
        overruns = saturated = 0
        if self._status:
            status = self._pending_status[:k]
            self._pending_status = self._pending_status[k:]
            overruns, saturated = self._status_events(seq, status)
        lost = int(seq[-1]) - self._last_emitted - k
        self._last_emitted = int(seq[-1])
        si = counts * self._gain + self._offset
        columns = {c.signal: si[:, i] for i, c in enumerate(self._cfg.channels)}
        block = SampleBlock(
            t=seq / float(self._rate),
            x_m=columns["x_m"],
            F_N=columns["F_N"],
            I_A=columns.get("I_A"),
            T_C=columns.get("T_C"),
            seq0=int(seq[0]),
            lost_frames=lost,
            crc_errors=crc,
            overruns=overruns,
            saturated_frames=saturated,
        )
        return block

    def _status_events(self, seq: np.ndarray, status: np.ndarray) -> tuple[int, int]:
        """Count and log the status bytes of a block; returns (overruns, saturated frames)."""
        over = np.flatnonzero(status & STATUS_OVERRUN)
        new = [DaqStatusEvent("overrun", int(seq[i])) for i in over]
        self.overruns_total += len(over)
        sat = status & 0x7F
        for ch, c in enumerate(self._cfg.channels):
            bit = 1 << ch
            on = (sat & bit) != 0
            self.saturated_frames_total[c.signal] += int(on.sum())
            prev = np.concatenate(([bool(self._sat_prev & bit)], on[:-1]))
            new += [DaqStatusEvent("saturation", int(seq[i]), c.signal)
                    for i in np.flatnonzero(on & ~prev)]
        for ev in sorted(new, key=lambda e: e.seq):   # stream order, overruns first in a frame
            self.events.append(ev)
            log.warning("%s: %s", self.name, ev)
        if len(sat):
            self._sat_prev = int(sat[-1])
        return len(over), int((sat != 0).sum())

    # ------------------------------------------------------------------ plumbing

    def _ensure_link(self) -> None:
        if not self._link_ok:
            self.reconnect()

    def _link_lost(self, err: OSError, what: str) -> LinkError:
        self._link_ok = False
        return LinkError(self.name, f"link lost while {what}: {err}")

    def _query(self, command: str) -> str:
        if self._streaming:
            raise ProtocolError(self.name, f"{command!r} is not allowed while streaming")
        self._ensure_link()
        try:
            self._t.reset_input_buffer()
            self._t.write(command.encode("ascii") + b"\n")
            line = self._t.read_until(b"\n")
        except OSError as err:
            raise self._link_lost(err, f"sending {command!r}") from err
        if not line.endswith(b"\n"):
            got = f" (got {line!r})" if line else ""
            raise DeviceTimeout(self.name, f"no reply to {command!r} within "
                                           f"{self._cfg.timeout_s:g} s{got}")
        try:
            text = line.decode("ascii").strip()
        except UnicodeDecodeError:
            raise ProtocolError(self.name, f"reply to {command!r} is not ASCII: {line!r}") from None
        if text.startswith("ERR"):
            raise ProtocolError(self.name, f"{command!r} refused: {text}")
        return text

    def _expect_ok(self, command: str) -> None:
        reply = self._query(command)
        if reply != "OK":
            raise ProtocolError(self.name, f"reply to {command!r} is {reply!r}, expected 'OK'")

    def _await_stopped(self) -> int:
        deadline = self._clock() + self._cfg.timeout_s
        tail = b""
        while True:
            waiting = self._t.in_waiting
            data = self._t.read(waiting) if waiting else self._t.read(1)
            if data:
                tail = (tail + data)[-64:]
                m = _STOPPED.search(tail)
                if m:
                    return int(m.group(1))
            elif self._clock() >= deadline:
                raise DeviceTimeout(self.name, f"no 'STOPPED' reply to 'STOP' within "
                                               f"{self._cfg.timeout_s:g} s")
