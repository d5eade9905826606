"""The shared virtual clock and the plant behind all three emulators.

One :class:`SimWorld` holds the plant and a :class:`VirtualClock`; the emulators reach the plant
only through it, under one lock. The DAQ emulator is the time master while it streams: it asks
for sensor readings at its own sample times, which advances the plant.

* ``speed="max"``: virtual time is the time of the last sample the DAQ produced, so the
  simulation runs exactly as fast as the consumer reads the stream. While the DAQ is not
  streaming, virtual time stands still (commands still take effect, at that instant).
* ``speed="realtime"`` or a factor: virtual time is wall time since start times the factor; the
  DAQ paces its frames to it, and while it is not streaming the plant is advanced on a 1 ms
  grid whenever an emulator touches it.

Either way the physics is a deterministic function of the commands and the virtual times at
which they arrive; the plant's own randomness is seeded by whoever builds the plant.
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
import time
from collections.abc import Callable
from typing import Literal

import numpy as np

from sim.plant import Plant, PlantState, SensorBlock

__all__ = ["SimWorld", "Speed", "VirtualClock"]

Speed = float | Literal["max", "realtime"]

_GRID_S = 1e-3
_MAX_CATCH_UP = 20_000


class VirtualClock:
    """Virtual seconds since start: paced to the wall clock, or driven by the DAQ (``max``)."""

    def __init__(self, speed: Speed = "max",
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        if speed == "realtime":
            speed = 1.0
        if speed != "max" and not (isinstance(speed, int | float) and speed > 0.0):
            raise ValueError(f"speed must be 'max', 'realtime' or a positive factor, "
                             f"not {speed!r}")
        self.speed: float | None = None if speed == "max" else float(speed)
        self._monotonic = monotonic
        self._wall0 = monotonic()
        self._t = 0.0

    @property
    def paced(self) -> bool:
        """Whether virtual time follows the wall clock."""
        return self.speed is not None

    def now(self) -> float:
        """Virtual time [s]."""
        if self.speed is None:
            return self._t
        return (self._monotonic() - self._wall0) * self.speed

    def advance_to(self, t: float) -> None:
        """In ``max`` mode, move virtual time forward to ``t`` (no-op when paced)."""
        if self.speed is None and t > self._t:
            self._t = t

    def wall_until(self, t: float) -> float:
        """Wall seconds until virtual time ``t`` (0 in ``max`` mode or if past)."""
        if self.speed is None:
            return 0.0
        return max(0.0, (t - self.now()) / self.speed)


class SimWorld:
    """The plant on the virtual clock, shared by the emulators under one lock."""

    def __init__(self, plant: Plant, clock: VirtualClock) -> None:
        self.plant = plant
        self.clock = clock
        self.lock = threading.RLock()
        self._streaming = False
        self._alarms: list[tuple[float, int, Callable[[], None]]] = []
        self._alarm_seq = itertools.count()

    def at(self, t: float, action: Callable[[], None]) -> None:
        """Run ``action`` when the plant reaches virtual time ``t`` (at once if it has).

        The plant is advanced exactly to ``t`` and ``action`` runs there, under the world's
        lock, before any later sample is computed: a fault injected this way lands at the same
        point of the physics on every run, however fast or slow the consumer reads.
        """
        with self.lock:
            if t <= float(self.plant.t):
                action()
                return
            heapq.heappush(self._alarms, (float(t), next(self._alarm_seq), action))

    @property
    def t(self) -> float:
        """Virtual time of the plant's last computed sample."""
        with self.lock:
            return float(self.plant.t)

    def set_drive(self, amplitude_m: float, frequency_hz: float, running: bool) -> None:
        """Command the actuator, at the present virtual time."""
        with self.lock:
            self._catch_up()
            self.plant.set_drive(amplitude_m, frequency_hz, running)

    def set_program(self, x_m: np.ndarray, rate_hz: float) -> None:
        """Play a displacement history (points ``1 / rate_hz`` apart) from the present time."""
        with self.lock:
            self._catch_up()
            self.plant.set_program(x_m, rate_hz)

    def set_setpoint(self, x_m: float) -> None:
        """Hold the actuator at ``x_m`` from now on (a streamed setpoint)."""
        self.set_program(np.array([x_m, x_m]), 1.0)

    def stop_program(self) -> None:
        """Freeze a program's reference where it is now."""
        with self.lock:
            self._catch_up()
            self.plant.stop_program()

    def set_current(self, current_a: float) -> None:
        """Command the coil current, at the present virtual time."""
        with self.lock:
            self._catch_up()
            self.plant.set_current(current_a)

    def state(self) -> PlantState:
        """The plant state at the present virtual time."""
        with self.lock:
            self._catch_up()
            return self.plant.state()

    def start_stream(self) -> float:
        """The DAQ takes over the clock; returns the virtual time its sample 0 follows."""
        with self.lock:
            self._catch_up()
            self._streaming = True
            return float(self.plant.t)

    def stop_stream(self) -> None:
        """The DAQ gives the clock back."""
        with self.lock:
            self._streaming = False

    def sample(self, t: np.ndarray) -> SensorBlock:
        """Advance the plant through the sample times ``t`` and return the readings."""
        with self.lock:
            block = self._run(t)
            if len(t):
                self.clock.advance_to(float(t[-1]))
            return block

    def _run(self, t: np.ndarray) -> SensorBlock:
        """``plant.run(t)``, split at the alarms that fall inside ``t``."""
        if not self._alarms or not len(t) or self._alarms[0][0] > t[-1]:
            return self.plant.run(t)
        parts: list[SensorBlock] = []
        while self._alarms and len(t) and self._alarms[0][0] <= t[-1]:
            ta, _, action = heapq.heappop(self._alarms)
            k = int(np.searchsorted(t, ta, side="left"))
            if k:
                parts.append(self.plant.run(t[:k]))
                t = t[k:]
            action()
        parts.append(self.plant.run(t))
        return SensorBlock(*(np.concatenate([getattr(b, f) for b in parts])
                             for f in ("t", "x_m", "F_N", "I_A", "T_C")))

    def _catch_up(self) -> None:
        if not self.clock.paced or self._streaming:
            return
        t_plant = float(self.plant.t)
        target = self.clock.now()
        gap = target - t_plant
        if gap < _GRID_S:
            return
        n = min(math.floor(gap / _GRID_S), _MAX_CATCH_UP)
        times = t_plant + np.arange(1, n + 1) * (gap / n)
        self._run(times)
