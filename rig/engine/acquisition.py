"""Acquisition: the DAQ stream read block by block in the engine's thread, and the Pacer.

While the campaign runs the DAQ streams continuously; whatever else the engine is waiting for
(a current ramp, settling, the rod coming to rest, the last fits of a test, a cooling pause) it
waits *by reading blocks*, so the interlocks and the drive's heartbeat never pause. The supply
driver's ramp sleeps go through a :class:`Pacer`, which reads the DAQ for that long instead of
sleeping. :class:`Stream` holds what the reading needs: the rate, the DAQ's own time, the
last couple of periods of displacement (to tell whether the rod is at rest).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from drivers.protocols import Daq
from rig.core.errors import DeviceTimeout, LinkError
from rig.core.events import EventKind
from rig.core.records import SampleBlock
from rig.engine.stops import Stop

__all__ = ["Pacer", "Stream"]

Array = np.ndarray


class Pacer:
    """The supply driver's ``sleep``, routed through the engine.

    Hand :meth:`sleep` to the supply driver (``rig.wiring.open_supply(config, sleep=...)``);
    while the engine streams the DAQ it spends that time reading sample blocks (so interlocks
    and heartbeats go on during a ramp, and a simulated rig at ``max`` speed ramps at the slew
    rate in its own time); otherwise it really sleeps.
    """

    def __init__(self, sleep: Callable[[float], None] = time.sleep) -> None:
        self._sleep = sleep
        self.pump: Callable[[float], None] | None = None

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of rig time."""
        pump = self.pump
        if pump is None:
            self._sleep(seconds)
        else:
            pump(seconds)


class Stream:
    """The DAQ's stream as the engine reads it.

    ``min_block_s``: when the last read found less than this much data, the next one waits for
    the rest first (fewer, larger blocks). ``t_daq`` is the DAQ's time just after the last
    sample read; ``recent`` keeps the (t, x) of about the last two periods of ``period_s``.
    """

    def __init__(self, daq: Daq, *, min_block_s: float, timeout_s: float | None,
                 clock: Callable[[], float], sleep: Callable[[float], None]) -> None:
        self.daq = daq
        self.min_block_s = min_block_s
        self.timeout_s = timeout_s
        self._clock = clock
        self._sleep = sleep
        self.streaming = False
        self.rate = 0
        self.normal_rate = 0
        self.t_daq = 0.0
        self.period_s = 1.0
        self.recent: deque[tuple[Array, Array]] = deque()
        self._short_since: float | None = None

    def start(self) -> None:
        """Start streaming (the DAQ's time restarts at 0)."""
        self._short_since = None
        self.daq.start()
        self.streaming = True
        self.t_daq = 0.0
        self.recent.clear()

    def stop(self) -> None:
        """Stop streaming."""
        self.streaming = False
        self.daq.stop()

    def frames_for(self, seconds: float) -> int:
        """The frames ``seconds`` of data take at the present rate (at least one)."""
        return max(1, math.ceil(seconds * self.rate - 1e-9))

    def read(self, max_frames: int | None = None) -> SampleBlock:
        """The next block; a DAQ that is not streaming, times out or drops its link stops."""
        if not self.streaming:
            raise Stop(EventKind.FAULT, "DAQ is not streaming", fatal=True)
        if self._short_since is not None:  # the last read found little: let data gather
            wait = self.min_block_s - (self._clock() - self._short_since)
            if wait > 0:
                self._sleep(wait)
        try:
            t_read = self._clock()
            block = self.daq.read_block(max_frames=max_frames, timeout_s=self.timeout_s)
        except DeviceTimeout as err:
            raise Stop(EventKind.FAULT, f"DAQ: {err.problem}",
                       {"device": err.device, "error": "DeviceTimeout"}) from err
        except LinkError as err:
            raise Stop(EventKind.FAULT, f"DAQ link lost: {err.problem}",
                       {"device": err.device, "error": "LinkError"}) from err
        n = len(block)
        short = n < self.min_block_s * self.rate and (max_frames is None or n < max_frames)
        self._short_since = t_read if short else None
        self.t_daq = float(block.t[-1]) + 1.0 / self.rate
        self.recent.append((block.t, block.x_m))
        while (len(self.recent) > 1
               and self.recent[1][0][-1] < block.t[-1] - 2.0 * self.period_s):
            self.recent.popleft()
        return block

    def midline(self) -> float:
        """The mean displacement of the last block (0 before any)."""
        return float(np.mean(self.recent[-1][1])) if self.recent else 0.0

    def still(self, window_s: float, amplitude_m: float) -> bool:
        """Whether displacement over the last ``window_s`` moved less than 2 % of 2X."""
        if not self.recent:
            return False
        t_end = float(self.recent[-1][0][-1])
        xs = [x[t >= t_end - window_s] for t, x in self.recent if t[-1] >= t_end - window_s]
        x = np.concatenate(xs) if xs else np.zeros(0)
        if len(x) < 2:
            return False
        return float(np.max(x) - np.min(x)) < 0.02 * 2.0 * max(amplitude_m, 1e-4)
