"""In-memory fakes of the device Protocols, for testing the logic *above* the drivers.

The drivers themselves are tested against the device emulators over real transports and with
byte transcripts (:mod:`drivers.testing`); what sits above them (the engine's interlocks,
retries, pauses, aborts, resumes and settling) only needs devices that keep the
:mod:`drivers.protocols` promises. These do, in memory and on a virtual clock, so such a test
runs in milliseconds:

* :class:`FakeBench` is the shared state: a virtual clock (:meth:`~FakeBench.clock`,
  :meth:`~FakeBench.sleep`; hand both to the engine), the rod's motion as the drive commands it,
  the coil current, and the damper law the DAQ "measures" (``force``, default viscous plus
  friction growing with the current).
* :class:`FakeActuator`, :class:`FakeDaq`, :class:`FakeCoilSupply` implement
  :class:`~drivers.protocols.Actuator`, :class:`~drivers.protocols.Daq` and
  :class:`~drivers.protocols.CoilSupply` on the bench. Every call is listed in ``calls``.

A test scripts faults by event, never by time: :meth:`Scripted.fail` raises an error at the
n-th call of a method (a drive fault at the 5th ``check``, a supply that times out on its 2nd
``set_current``, a safe state that cannot be confirmed); :meth:`FakeDaq.at_block` changes the
n-th block read (a force spike, lost frames, an overrun) or raises instead of returning it,
:meth:`FakeDaq.at_frame` the block that holds a given frame.
The clock advances only when the engine sleeps or waits for data, so heartbeats and periodic
checks fall at the same blocks on every run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from drivers.protocols import ActuatorStatus
from rig.core.errors import DeviceFault, LimitError
from rig.core.records import SampleBlock

__all__ = [
    "FakeActuator", "FakeBench", "FakeCoilSupply", "FakeDaq", "Scripted", "damper_force", "spike",
]

Array = np.ndarray
ForceLaw = Callable[[Array, Array, Array, float], Array]


def damper_force(x: Array, v: Array, t: Array, current_a: float) -> Array:
    """The bench's default damper: ``(800 + 1200 I) v + (100 + 400 I) tanh(v / 0.02)`` [N]."""
    return (800.0 + 1200.0 * current_a) * v + (100.0 + 400.0 * current_a) * np.tanh(v / 0.02)


@dataclass
class FakeBench:
    """What the fakes share: a virtual clock, the commanded motion, the coil current, the damper.

    The rod follows ``x = X sin(2 pi f (t - t_start))`` from :meth:`FakeActuator.start` until
    :meth:`FakeActuator.stop` (then it is at rest at 0). ``force(x, v, t, I)`` is the damper.
    ``temperature_c`` is what the DAQ's temperature channel reads.
    """

    force: ForceLaw = damper_force
    temperature_c: float = 25.0
    now: float = 0.0
    amplitude_m: float = 0.0
    frequency_hz: float = 1.0
    moving: bool = False
    t_start: float = 0.0
    current_a: float = 0.0

    def clock(self) -> float:
        """The virtual monotonic clock [s]."""
        return self.now

    def sleep(self, seconds: float) -> None:
        """Advance the virtual clock."""
        self.now += max(0.0, seconds)

    def motion(self, t: Array) -> tuple[Array, Array]:
        """Displacement and velocity of the rod at clock times ``t``."""
        if not self.moving:
            return np.zeros_like(t), np.zeros_like(t)
        w = 2.0 * math.pi * self.frequency_hz
        ph = w * (t - self.t_start)
        return self.amplitude_m * np.sin(ph), self.amplitude_m * w * np.cos(ph)


@dataclass
class Scripted:
    """Every call listed in ``calls``; errors raised, or actions run, at the n-th call."""

    name: str
    calls: list[str] = field(default_factory=list)
    _faults: dict[tuple[str, int], BaseException | Callable[[], None]] = field(
        default_factory=dict)

    def fail(self, method: str, error: BaseException, at_call: int = 1) -> None:
        """Raise ``error`` at the ``at_call``-th call of ``method`` (counted from 1)."""
        self._faults[(method, at_call)] = error

    def on(self, method: str, at_call: int, action: Callable[[], None]) -> None:
        """Run ``action`` at the start of the ``at_call``-th call of ``method``."""
        self._faults[(method, at_call)] = action

    def count(self, method: str) -> int:
        """How many times ``method`` has been called."""
        return self.calls.count(method)

    def _call(self, method: str) -> None:
        self.calls.append(method)
        what = self._faults.pop((method, self.count(method)), None)
        if isinstance(what, BaseException):
            raise what
        if what is not None:
            what()

    def close(self) -> None:
        """Nothing to release."""
        self.calls.append("close")


@dataclass
class FakeActuator(Scripted):
    """A servo drive on the bench: enable, sine, start/stop, heartbeat, status.

    ``speed_error`` runs the sine that much off the commanded frequency (0.05: 5 % fast);
    ``ignore_stop`` makes :meth:`stop` leave the rod moving (a drive that does not obey).
    """

    bench: FakeBench = field(default_factory=FakeBench)
    name: str = "actuator"
    period_s: float = 0.1
    max_amplitude_m: float = 0.05
    speed_error: float = 0.0
    ignore_stop: bool = False
    enabled: bool = False
    fault_code: int = 0
    at_limit: bool = False

    @property
    def heartbeat_period_s(self) -> float:
        """Heartbeats are due this often while enabled."""
        return self.period_s

    def status(self) -> ActuatorStatus:
        """The drive's state now."""
        self._call("status")
        return self._status()

    def _status(self) -> ActuatorStatus:
        x, _ = self.bench.motion(np.array([self.bench.now]))
        return ActuatorStatus(ready=not self.fault_code, running=self.bench.moving,
                              fault=bool(self.fault_code), at_limit=self.at_limit,
                              fault_code=self.fault_code,
                              fault_text=f"fault {self.fault_code}" if self.fault_code else "",
                              position_m=float(x[0]), status_word=0)

    def initialize(self) -> ActuatorStatus:
        """Read the status (a latched fault stays until :meth:`reset_fault`)."""
        self._call("initialize")
        return self._status()

    def enable(self) -> None:
        """Servo on."""
        self._call("enable")
        self.enabled = True

    def disable(self) -> None:
        """Servo off (the motion stops)."""
        self._call("disable")
        self.enabled = False
        self.bench.moving = False

    def set_sine(self, amplitude_m: float, frequency_hz: float) -> None:
        """Select the sine; refused beyond ``max_amplitude_m``."""
        self._call("set_sine")
        if not 0.0 < amplitude_m <= self.max_amplitude_m or frequency_hz <= 0.0:
            raise LimitError(f"{self.name}: sine {amplitude_m} m at {frequency_hz} Hz refused")
        self.bench.amplitude_m = amplitude_m
        self.bench.frequency_hz = frequency_hz * (1.0 + self.speed_error)

    def start(self) -> None:
        """Start the sine (phase 0 now)."""
        self._call("start")
        if not self.enabled:
            raise DeviceFault(self.name, "start while disabled", 0)
        self.bench.moving, self.bench.t_start = True, self.bench.now

    def stop(self) -> None:
        """Stop the motion (at once: the rod is at rest, unless ``ignore_stop``)."""
        self._call("stop")
        if not self.ignore_stop:
            self.bench.moving = False

    def check(self) -> ActuatorStatus:
        """The status; a fault code raises :class:`~rig.core.errors.DeviceFault`."""
        self._call("check")
        st = self._status()
        if st.fault:
            raise DeviceFault(self.name, st.fault_text, st.fault_code)
        return st

    def heartbeat(self) -> None:
        """Feed the watchdog."""
        self._call("heartbeat")

    def reset_fault(self) -> None:
        """Clear a latched fault."""
        self._call("reset_fault")
        self.fault_code = 0

    def safe_state(self) -> None:
        """Stopped and disabled."""
        self._call("safe_state")
        self.bench.moving = False
        self.enabled = False


@dataclass
class FakeDaq(Scripted):
    """A streaming DAQ that samples the bench: x, F from the damper law, I, T.

    :meth:`read_block` returns the frames sampled since the last read (waiting for ``block_s``
    of them if there are none yet); :meth:`at_block` scripts the n-th block.
    """

    bench: FakeBench = field(default_factory=FakeBench)
    name: str = "daq"
    rate_hz: int = 1000
    block_s: float = 0.1
    streaming: bool = False
    blocks_read: int = 0
    _frame: int = 0
    _t0: float = 0.0
    _edits: dict[int, Callable[[SampleBlock], SampleBlock] | BaseException] = field(
        default_factory=dict)
    _frame_edits: dict[int, Callable[[SampleBlock], SampleBlock]] = field(default_factory=dict)

    def at_block(self, n: int,
                 edit: Callable[[SampleBlock], SampleBlock] | BaseException) -> None:
        """Pass the ``n``-th block read (from 1) through ``edit``, or raise it at that read."""
        self._edits[n] = edit

    def at_frame(self, k: int, edit: Callable[[SampleBlock], SampleBlock]) -> None:
        """Pass the block that holds frame ``k`` of the present stream through ``edit``."""
        self._frame_edits[k] = edit

    @property
    def sample_rate_hz(self) -> int:
        """Configured rate."""
        return self.rate_hz

    @property
    def signals(self) -> tuple[str, ...]:
        """x, F, I, T."""
        return ("x_m", "F_N", "I_A", "T_C")

    def initialize(self) -> str:
        """Identify."""
        self._call("initialize")
        return "FAKE DAQ"

    def configure(self, sample_rate_hz: int) -> None:
        """Set the rate (not while streaming)."""
        self._call("configure")
        if self.streaming:
            raise DeviceFault(self.name, "configure while streaming")
        self.rate_hz = sample_rate_hz

    def zero(self, signal: str) -> None:
        """Nothing to tare on the bench."""
        self._call("zero")

    def start(self) -> None:
        """Start streaming; frame numbers (and the DAQ's time) restart at 0."""
        self._call("start")
        self.streaming, self._frame, self._t0 = True, 0, self.bench.now

    def stop(self) -> int:
        """Stop streaming; the frames sent."""
        self._call("stop")
        self.streaming = False
        return self._frame

    def read_block(self, max_frames: int | None = None,
                   timeout_s: float | None = None) -> SampleBlock:
        """The frames sampled since the last read (see :meth:`at_block`).

        Frame ``k`` is sampled at clock time ``t_start + k / rate``; when none is ready the read
        waits (the clock advances) until ``block_s`` of them are, as a DAQ that delivers in
        packets would.
        """
        self._call("read_block")
        if not self.streaming:
            raise DeviceFault(self.name, "read while not streaming")
        self.blocks_read += 1
        edit = self._edits.pop(self.blocks_read, None)
        if isinstance(edit, BaseException):
            raise edit
        ready = math.floor((self.bench.now - self._t0) * self.rate_hz + 1e-6) - self._frame
        if ready < 1:
            ready = max(1, round(self.block_s * self.rate_hz))
            self.bench.now = self._t0 + (self._frame + ready) / self.rate_hz
        n = ready if max_frames is None else min(ready, max_frames)
        k = np.arange(self._frame, self._frame + n)
        t_clock = self._t0 + k / self.rate_hz
        x, v = self.bench.motion(t_clock)
        i = self.bench.current_a
        F = self.bench.force(x, v, t_clock, i)
        block = SampleBlock(k / self.rate_hz, x, F, np.full(n, i),
                            np.full(n, self.bench.temperature_c), seq0=self._frame)
        for f in [f for f in self._frame_edits if self._frame <= f < self._frame + n]:
            block = self._frame_edits.pop(f)(block)
        self._frame += n
        return edit(block) if edit is not None else block

    def safe_state(self) -> None:
        """Not streaming."""
        self._call("safe_state")
        self.streaming = False


def spike(field_name: str, factor: float) -> Callable[[SampleBlock], SampleBlock]:
    """A block edit: one signal of the block multiplied by ``factor``."""
    def edit(b: SampleBlock) -> SampleBlock:
        return replace(b, **{field_name: getattr(b, field_name) * factor})
    return edit


@dataclass
class FakeCoilSupply(Scripted):
    """A current supply on the bench: the current ramps at ``slew_a_per_s`` through ``sleep``.

    Hand the engine's :meth:`rig.engine.Pacer.sleep` as ``sleep`` (as ``rig run`` does with the
    real driver), so the engine reads the DAQ while the current ramps. :meth:`queue_error` puts
    an entry in the error queue, which the next :meth:`check_errors` raises.
    """

    bench: FakeBench = field(default_factory=FakeBench)
    name: str = "supply"
    slew_a_per_s: float = 5.0
    step_s: float = 0.05
    max_current_a: float = 2.0
    sleep: Callable[[float], None] | None = None
    output: bool = False
    errors: list[tuple[int, str]] = field(default_factory=list)

    @property
    def setpoint_a(self) -> float:
        """The present setpoint."""
        return self.bench.current_a

    def queue_error(self, code: int, message: str) -> None:
        """An entry in the supply's error queue."""
        self.errors.append((code, message))

    def initialize(self) -> str:
        """Identify."""
        self._call("initialize")
        return "FAKE SUPPLY"

    def set_output(self, on: bool) -> None:
        """Output on or off (off ramps to zero first)."""
        self._call("set_output")
        if not on:
            self._ramp(0.0)
        self.output = on

    def set_current(self, current_a: float) -> None:
        """Ramp to ``current_a``; refused beyond ``max_current_a``."""
        self._call("set_current")
        if not 0.0 <= current_a <= self.max_current_a:
            raise LimitError(f"{self.name}: {current_a} A is outside 0..{self.max_current_a} A")
        self._ramp(current_a)
        self.check_errors()

    def _ramp(self, target: float) -> None:
        step = self.slew_a_per_s * self.step_s
        while abs(target - self.bench.current_a) > 1e-12:
            d = target - self.bench.current_a
            self.bench.current_a += math.copysign(min(step, abs(d)), d)
            (self.sleep or self.bench.sleep)(self.step_s)

    def measure_current(self) -> float:
        """The output current."""
        self._call("measure_current")
        return self.bench.current_a if self.output else 0.0

    def check_errors(self) -> None:
        """Drain the error queue; raise :class:`~rig.core.errors.DeviceFault` with the first."""
        self._call("check_errors")
        if self.errors:
            (code, msg), self.errors = self.errors[0], []
            raise DeviceFault(self.name, f"error {code}: {msg}", code)

    def safe_state(self) -> None:
        """0 A and the output off (at once)."""
        self._call("safe_state")
        self.bench.current_a = 0.0
        self.output = False
