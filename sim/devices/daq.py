"""The DAQ emulator: the real DAQ protocol on a pseudo-terminal, sampling the plant.

It speaks exactly what :mod:`drivers.daq` documents (ASCII commands, binary frames from
:mod:`drivers.daqframe`) and converts the plant's SI readings to ADC counts with the inverse of
the rig config's calibration, saturating at the ADC's full scale. Sample ``k`` of a run is taken
at virtual time ``t0 + (k + 1) / rate``, where ``t0`` is the virtual time of ``START``.

Pacing: with a paced clock the frames due by now are produced every 2 ms; if the reader falls
behind by more than ``fifo_frames`` the oldest unsent frames are discarded (a FIFO overrun the
driver sees as a sequence gap). With ``speed="max"`` a new chunk is produced only when the
previous one has been written, so the stream runs as fast as it is read.

Faults (:class:`sim.devices.config.DaqFaults`) act on the bytes of chosen frames, on the flow
(stall) and on the link (hang-up of the pseudo-terminal, replugged after ``disconnect_s``).
"""

from __future__ import annotations

import os
import select
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from drivers.daqframe import encode_frames, frame_size
from rig.core.config import DaqChannel
from sim.devices.config import DaqFaults, DaqSimConfig
from sim.devices.pty import EmulatorLoop, PtyPort
from sim.devices.world import SimWorld

__all__ = ["DaqEmulator"]

_TICK_S = 0.002
_IDLE_S = 0.02


@dataclass
class _Truth:
    """Recorded true sensor values, for tests (``record_truth=True``)."""

    seq: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.seq:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 0))
        return np.concatenate(self.seq), np.concatenate(self.values)


class DaqEmulator(EmulatorLoop):
    """The simulated DAQ, on its own thread."""

    def __init__(self, port: PtyPort, world: SimWorld, channels: Sequence[DaqChannel],
                 config: DaqSimConfig, *, seed: int = 0, record_truth: bool = False,
                 status_byte: bool = False) -> None:
        self.port = port
        self.world = world
        self.channels = list(channels)
        self.config = config
        self.faults: DaqFaults = config.faults
        self.n = len(self.channels)
        self.status_byte = status_byte
        self.size = frame_size(self.n, status_byte)
        self._overrun_pending = False
        self.rate = 5000
        self._gain = np.array([c.gain for c in self.channels])
        self._offset = np.array([c.offset for c in self.channels])
        self._full = (1 << (config.adc_bits - 1)) - 1
        self.zero_counts = np.zeros(self.n, dtype=np.int64)
        self.streaming = False
        self.next_seq = 0
        self.t0 = 0.0
        self.frames_discarded = 0
        self.commands: list[str] = []
        self.truth = _Truth() if record_truth else None
        self._rng = np.random.default_rng(seed)
        self._inbuf = b""
        self._out = bytearray()
        self._stalled_until = 0.0
        self._stalled_done = False
        self._down_until = 0.0
        self._disconnected_done = False
        self._init_loop("sim-daq")

    # ------------------------------------------------------------------ the loop

    def _step(self) -> None:
        now = time.monotonic()
        if not self.port.up:
            if now >= self._down_until:
                self.port.restore()
                self._inbuf = b""
            else:
                if self.streaming and self.world.clock.paced:
                    self._produce(discard=True)
                time.sleep(min(_TICK_S, self._down_until - now))
                return
        stalled = now < self._stalled_until
        want_write = bool(self._out) and not stalled
        if self.streaming and not self.world.clock.paced and not self._out and not stalled:
            wait = 0.0
        elif self.streaming:
            wait = _TICK_S
        else:
            wait = _IDLE_S
        fd = self.port.master_fd
        r, _w, _ = select.select([fd], [fd] if want_write else [], [], wait)
        if r:
            try:
                data = os.read(fd, 4096)
            except OSError:
                data = b""
            if data:
                self._on_input(data)
        if self.streaming and self.port.up:
            if self.world.clock.paced:
                self._produce(discard=False)
            elif not self._out and not stalled:
                self._produce_chunk(self.config.chunk_frames)
        if self._out and self.port.up and time.monotonic() >= self._stalled_until:
            self._flush()

    def _flush(self) -> None:
        try:
            n = os.write(self.port.master_fd, self._out)
        except BlockingIOError:
            return
        except OSError:
            self._out.clear()
            return
        del self._out[:n]

    # ------------------------------------------------------------------ commands

    def _on_input(self, data: bytes) -> None:
        buf = self._inbuf + data
        *lines, self._inbuf = buf.split(b"\n")
        if len(self._inbuf) > 256:
            self._inbuf = b""
        for raw in lines:
            text = raw.decode("ascii", "replace").strip()
            if not text:
                continue
            self.commands.append(text)
            reply = self._command(text)
            if reply is not None:
                self._out += reply.encode("ascii") + b"\n"

    def _command(self, text: str) -> str | None:
        parts = text.split()
        head = parts[0].upper()
        if self.streaming:
            if head == "STOP":
                return self._stop_stream()
            return None  # everything else is ignored while streaming
        if head == "*IDN?":
            return self.config.identity
        if head == "CHAN?":
            return str(self.n)
        if head == "RATE?":
            return str(self.rate)
        if head == "RATES?":
            rates = self.config.rates_hz
            return "100..100000" if rates is None else ",".join(map(str, sorted(rates)))
        if head == "RATE":
            try:
                rate = int(parts[1])  # "2500.5", "5e3", "" are not whole hertz
            except (IndexError, ValueError):
                rate = -1
            if not 100 <= rate <= 100_000:
                return "ERR 2 rate out of range 100..100000"
            if self.config.rates_hz is not None and rate not in self.config.rates_hz:
                return "ERR 2 rate not supported (RATES? lists them)"
            self.rate = rate
            return "OK"
        if head == "ZERO":
            try:
                ch = int(parts[1])
            except (IndexError, ValueError):
                return "ERR 2 ZERO needs a channel number"
            if not 0 <= ch < self.n:
                return f"ERR 2 channel out of range 0..{self.n - 1}"
            st = self.world.state()
            value = {"x_m": st.x_m, "F_N": st.F_N, "I_A": st.I_A, "T_C": st.T_C}
            raw = round((value[self.channels[ch].signal] - self._offset[ch]) / self._gain[ch])
            self.zero_counts[ch] = raw
            return "OK"
        if head == "START":
            self.t0 = self.world.start_stream()
            self.next_seq = 0
            self.streaming = True
            self._stalled_done = False
            self._disconnected_done = False
            return "OK"
        if head == "STOP":
            return "STOPPED 0"
        return "ERR 1 unknown command"

    def _stop_stream(self) -> str:
        self.streaming = False
        self.world.stop_stream()
        return f"STOPPED {self.next_seq}"

    # ------------------------------------------------------------------ frames

    def _produce(self, *, discard: bool) -> None:
        """Paced clock: produce every frame due by now."""
        t_now = self.world.clock.now()
        due = int(np.floor((t_now - self.t0) * self.rate)) - self.next_seq
        while due > 0 and self.streaming:
            n = min(due, 4096)
            data = self._frames(n)
            due -= n
            if discard or not self.port.up:
                self.frames_discarded += n
                self._overrun_pending = True
                continue
            self._out += data
            overflow = len(self._out) - self.config.fifo_frames * self.size
            if overflow > 0:
                drop = -(-overflow // self.size) * self.size
                del self._out[:drop]
                self.frames_discarded += drop // self.size
                self._overrun_pending = True

    def _produce_chunk(self, n: int) -> None:
        """``max`` clock: one chunk, written before the next is made."""
        data = self._frames(n)
        if self.port.up:
            self._out += data
        else:
            self.frames_discarded += n
            self._overrun_pending = True

    def _frames(self, n: int) -> bytes:
        seq0 = self.next_seq
        f = self.faults
        # faults that stop a chunk short happen at their frame number
        for at in (f.stall_at_frame, f.disconnect_at_frame):
            if at is not None and seq0 <= at < seq0 + n and at > seq0:
                n = at - seq0
        if f.stall_at_frame is not None and not self._stalled_done and seq0 >= f.stall_at_frame:
            self._stalled_done = True
            self._stalled_until = time.monotonic() + f.stall_s
        if (f.disconnect_at_frame is not None and not self._disconnected_done
                and seq0 >= f.disconnect_at_frame):
            self._disconnected_done = True
            self._out.clear()
            self.port.hangup()
            self._down_until = time.monotonic() + f.disconnect_s
        seq = seq0 + np.arange(n, dtype=np.int64)
        t = self.t0 + (seq + 1) / float(self.rate)
        blk = self.world.sample(t)
        columns = {"x_m": blk.x_m, "F_N": blk.F_N, "I_A": blk.I_A, "T_C": blk.T_C}
        values = np.column_stack([np.asarray(columns[c.signal], dtype=float)
                                  for c in self.channels])
        counts = np.rint((values - self._offset) / self._gain).astype(np.int64)
        counts = np.clip(counts - self.zero_counts, -self._full, self._full)
        if self.truth is not None:
            self.truth.seq.append(seq)
            self.truth.values.append(values)
        self.next_seq = seq0 + n
        status = None
        if self.status_byte:
            status = self._status(seq, counts)
        return self._mangle(seq0, n, encode_frames(seq0, counts, status))

    def _status(self, seq: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """Bit 7 overrun (frames discarded before this one), bits 0-6 channel at full scale."""
        sat = np.abs(counts) >= self._full
        status = (sat * (1 << np.arange(self.n))).sum(axis=1).astype(np.uint8)
        over = np.isin(seq, self.faults.overrun_frames)
        if self._overrun_pending and len(status):
            over[0] = True
            self._overrun_pending = False
        status[over] |= 0x80
        return status

    def _mangle(self, seq0: int, n: int, data: bytes) -> bytes:
        f = self.faults
        lo, hi = seq0, seq0 + n
        corrupt = {s - seq0 for s in f.corrupt_frames if lo <= s < hi}
        drop_byte = {s - seq0 for s in f.drop_byte_frames if lo <= s < hi}
        drop = {s - seq0 for s in f.drop_frames if lo <= s < hi}
        if f.corrupt_prob > 0.0:
            corrupt |= set(np.flatnonzero(self._rng.random(n) < f.corrupt_prob).tolist())
        if f.drop_byte_prob > 0.0:
            drop_byte |= set(np.flatnonzero(self._rng.random(n) < f.drop_byte_prob).tolist())
        if not (corrupt or drop_byte or drop):
            return data
        size = self.size
        out = bytearray()
        for i in range(n):
            frame = bytearray(data[i * size:(i + 1) * size])
            if i in drop:
                continue
            if i in corrupt:
                frame[6 + (seq0 + i) % (size - 8)] ^= 0x5A  # a payload byte: the CRC catches it
            if i in drop_byte:
                del frame[6]
            out += frame
        return bytes(out)
