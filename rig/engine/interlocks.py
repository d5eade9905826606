"""Interlocks: every sample block checked against the limits, the devices checked periodically.

Every block: ``force``  ``|F| > limits.max_force_N``;  ``stroke``  ``|x| > limits.max_stroke_mm``;
``current``  measured ``|I| > limits.max_current_A``;  ``temperature``
``T > limits.max_temperature_C``;  ``lost_frames``  more than ``max_lost_frames`` DAQ frames lost
in a test (:class:`BlockChecks`). Every heartbeat period (:class:`DeviceChecks`): the drive's
heartbeat (written later than its watchdog timeout is a trip), its fault flag and travel limit;
every ``supply_check_period_s`` the supply's error queue. A trip raises
:class:`rig.core.errors.InterlockTrip` (its ``data``: ``limit``, ``value``, ``threshold``); a device
fault raises :class:`rig.core.errors.DeviceFault` or the engine's :class:`~rig.engine.stops.Stop`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.protocols import Actuator, CoilSupply
from rig.core.config import Limits
from rig.core.errors import DeviceError, InterlockTrip
from rig.core.events import EventKind
from rig.core.records import SampleBlock
from rig.engine.stops import Stop

__all__ = ["BlockChecks", "DeviceChecks", "check_limits"]


def _trip(limit: str, message: str, value: float, threshold: float) -> InterlockTrip:
    return InterlockTrip(f"{limit}: {message}", {"limit": limit, "value": value,
                                                  "threshold": threshold})


def check_limits(b: SampleBlock, lim: Limits) -> None:
    """Raise :class:`~rig.core.errors.InterlockTrip` if any sample of ``b`` is beyond the limits."""
    f = float(np.max(np.abs(b.F_N)))
    if not f <= lim.max_force_N:
        raise _trip("force", f"|F| = {f:.0f} N exceeds limits.max_force_N = "
                    f"{lim.max_force_N:g} N", f, lim.max_force_N)
    x = float(np.max(np.abs(b.x_m)))
    if not x <= lim.max_stroke_mm * 1e-3:
        raise _trip("stroke", f"|x| = {x * 1e3:.2f} mm exceeds limits.max_stroke_mm = "
                    f"{lim.max_stroke_mm:g} mm", x, lim.max_stroke_mm * 1e-3)
    if b.I_A is not None:
        i = float(np.max(np.abs(b.I_A)))
        if not i <= lim.max_current_A:
            raise _trip("current", f"|I| = {i:.3f} A exceeds limits.max_current_A = "
                        f"{lim.max_current_A:g} A", i, lim.max_current_A)
    if b.T_C is not None:
        temp = float(np.max(b.T_C))
        if not temp <= lim.max_temperature_C:
            raise _trip("temperature", f"T = {temp:.1f} °C exceeds limits.max_temperature_C = "
                        f"{lim.max_temperature_C:g} °C", temp, lim.max_temperature_C)


Emit = Callable[[EventKind, str, dict[str, Any]], None]


class BlockChecks:
    """The per-block interlocks, with the per-test frame-loss count and the DAQ status.

    ``emit`` receives the ``daq_status`` events: a block with overruns, or the onset of ADC
    saturation (a saturation that persists is not repeated).
    """

    def __init__(self, limits: Limits, max_lost_frames: int, emit: Emit) -> None:
        self.limits = limits
        self.max_lost_frames = max_lost_frames
        self._emit = emit
        self.test_lost = 0
        self._saturated = False

    def begin_test(self) -> None:
        """A new test: its lost frames count from zero."""
        self.test_lost = 0

    def check(self, b: SampleBlock) -> None:
        """Every interlock on one block (raises on a trip), then the DAQ's status byte."""
        check_limits(b, self.limits)
        if b.lost_frames:
            self.test_lost += b.lost_frames
            if self.test_lost > self.max_lost_frames:
                raise InterlockTrip(
                    f"lost frames: {self.test_lost} DAQ frames lost, more than "
                    f"max_lost_frames = {self.max_lost_frames}",
                    {"limit": "lost_frames", "value": self.test_lost,
                     "threshold": self.max_lost_frames})
        over, sat = int(b.overruns), int(b.saturated_frames)
        if over or (sat and not self._saturated):
            self._emit(EventKind.DAQ_STATUS, f"DAQ reports {over} FIFO overrun(s) and {sat} "
                       f"frame(s) with an ADC at full scale in {len(b)} frames from frame "
                       f"{b.seq0}", {"overruns": over, "saturated_frames": sat,
                                     "seq0": int(b.seq0)})
        self._saturated = sat > 0


class DeviceChecks:
    """The periodic checks: the drive's heartbeat, status and travel limit, the supply's errors.

    ``enabled`` (the drive is enabled: heartbeats are due) and ``in_supply`` (a supply
    transaction is in progress: its error queue is not read in the middle of it) are set by
    the engine.
    """

    def __init__(self, actuator: Actuator, supply: CoilSupply, clock: Callable[[], float],
                 heartbeat_timeout_s: float | None, supply_check_period_s: float) -> None:
        self.actuator = actuator
        self.supply = supply
        self._clock = clock
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.supply_check_period_s = supply_check_period_s
        self.enabled = False
        self.in_supply = False
        self.last_beat = 0.0
        self.last_supply_check = 0.0

    def restart(self) -> None:
        """The devices were just initialised: both periods count from now."""
        self.last_beat = self.last_supply_check = self._clock()

    def check(self) -> None:
        """Whatever is due now; raises on a trip or a fault."""
        now = self._clock()
        if self.enabled and now - self.last_beat >= self.actuator.heartbeat_period_s:
            gap = now - self.last_beat
            try:
                self.actuator.heartbeat()
            except DeviceError as err:
                raise Stop(EventKind.FAULT, f"heartbeat: {err}", {
                    "limit": "heartbeat", "device": err.device}) from err
            self.last_beat = now
            wd = self.heartbeat_timeout_s
            if wd is not None and gap > wd:
                raise _trip("heartbeat", f"{gap:.2f} s since the last heartbeat, longer than "
                            f"the drive's watchdog timeout {wd:g} s", gap, wd)
            st = self.actuator.check()  # a DeviceFault is a fault of the drive
            if st.at_limit:
                raise InterlockTrip("stroke: the drive reports its travel limit",
                                    {"limit": "stroke", "device": self.actuator.name})
        if not self.in_supply and now - self.last_supply_check >= self.supply_check_period_s:
            self.last_supply_check = now
            self.supply.check_errors()  # a DeviceFault is a fault of the supply
