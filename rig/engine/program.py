"""The engine's program step: play a displacement program on the drive and record it.

:class:`sequences.sequencer.PlayProgram` is carried out here, on the engine's own
acquisition loop (the engine calls :func:`play_program` from its step dispatch). The program
is rendered at the drive's rate (``[actuator.program] rate_hz`` of the rig config) and checked
against the envelope again (stroke, velocity, ``limits.max_accel_m_s2``; the table against the
drive's buffer in the driver) before anything is sent. Then, as the register map declares:

* ``kind = "table"``: the driver uploads the waveform table (FC16 blocks), writes its length
  and period and starts it; the drive plays it from its buffer while the engine reads the DAQ;
* ``kind = "stream"``: the driver selects streaming mode, then the engine writes the setpoint
  of the program at the DAQ's time, one per ``1 / rate_hz`` of DAQ time at most.

Either way the engine keeps reading blocks (interlocks, heartbeat, the sinks get every
sample), then stops the drive and waits for the rod to be still. A program is not periodic:
no cycles are cut and nothing is fitted on line; the log keeps the test's samples and
``rig fit LOG`` identifies it in the time domain (``docs/records.md``).

Nothing here opens a device or writes a file.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from drivers.protocols import ProgramPlayer
from rig.core.config import ProgramConfig
from rig.core.errors import LimitError, ProtocolError
from rig.core.events import EventKind
from sequences.programs import check_program, render
from sequences.sequencer import PlayProgram

if TYPE_CHECKING:
    from rig.engine.runner import Engine

__all__ = ["PROGRAM_TAIL_S", "play_program", "table_problem"]

#: DAQ time recorded after the last point of a table, for the servo to catch up [s]
PROGRAM_TAIL_S = 0.2
#: after the stop, how long the rod must be still, and how long it may take [s]
_STILL_WINDOW_S = 0.1
_STILL_TIMEOUT_S = 5.0


def table_problem(n_points: int, program: ProgramConfig) -> str | None:
    """Why a history of ``n_points`` does not fit the drive's waveform table (``None``: it does)."""
    if program.kind != "table" or program.table is None:
        return None
    if n_points > program.table.capacity:
        return (f"waveform table of {n_points} points exceeds the drive's buffer of "
                f"{program.table.capacity} points (at [actuator.program] rate_hz = "
                f"{program.rate_hz:g}); shorten the program or lower the rate")
    return None


def _player(engine: Engine) -> ProgramPlayer:
    act = engine.actuator
    if not isinstance(act, ProgramPlayer):
        raise ProtocolError(getattr(act, "name", "actuator"),
                            "this actuator driver cannot play displacement programs")
    return act


def play_program(engine: Engine, step: PlayProgram) -> None:
    """Carry out one :class:`PlayProgram` step on ``engine`` (see the module docstring)."""
    player = _player(engine)
    cfg = player.program
    t, x = render(step.program, cfg.rate_hz)
    check_program(t, x, engine.limits, max_accel_m_s2=engine.limits.max_accel_m_s2)
    if (problem := table_problem(len(x), cfg)) is not None:
        raise LimitError(problem)
    duration = float(t[-1])
    peak = float(np.max(np.abs(x)))
    engine._amp = max(peak, 1e-4)
    engine._freq = 1.0 / max(duration, 1.0)
    engine._stream.period_s = max(duration, 1.0)  # the stream keeps two periods of samples
    engine._emit_event(EventKind.PROGRAM, f"{step.program.kind} program: {len(x)} points at "
                       f"{cfg.rate_hz:g} Hz, {duration:.2f} s, peak {peak * 1e3:.3g} mm "
                       f"({cfg.kind})", {"points": len(x), "rate_hz": cfg.rate_hz,
                                         "duration_s": duration, "mode": cfg.kind})
    engine._phase = "record"
    engine._devices.check()   # feed the watchdog now: rendering a long program takes a while
    try:
        if cfg.kind == "table":
            # the engine's periodic checks between blocks: heartbeat, drive and supply status
            player.load_program(x.tolist(), between=engine._devices.check)
            engine.actuator.start()
            _pump_until(engine, engine._stream.t_daq + duration + PROGRAM_TAIL_S)
        else:
            _stream(engine, player, x.tolist(), cfg.rate_hz)
    finally:
        engine._phase = "idle"
    engine.actuator.stop()
    _wait_still(engine)


def _pump_until(engine: Engine, t_end: float) -> None:
    while engine._stream.t_daq < t_end:
        engine._pump(engine._stream.frames_for(t_end - engine._stream.t_daq))


def _stream(engine: Engine, player: ProgramPlayer, x: Sequence[float], rate_hz: float) -> None:
    """Write the setpoint due at the DAQ's time, at most one per ``1 / rate_hz``."""
    n = len(x)
    player.start_stream(float(x[0]))
    t0 = engine._stream.t_daq
    last = 0
    while True:
        # the next point the drive should head to
        k = int((engine._stream.t_daq - t0) * rate_hz) + 1
        if k >= n:
            break
        if k > last:
            player.write_setpoint(float(x[k]))
            last = k
        engine._pump(engine._stream.frames_for(1.0 / rate_hz))
    player.write_setpoint(float(x[-1]))
    _pump_until(engine, engine._stream.t_daq + PROGRAM_TAIL_S)


def _wait_still(engine: Engine) -> None:
    t_stop = engine._stream.t_daq
    while True:
        engine._pump()
        waited = engine._stream.t_daq - t_stop
        if waited >= _STILL_WINDOW_S and engine._stream.still(_STILL_WINDOW_S, engine._amp):
            return
        if engine._stream.t_daq - t_stop > _STILL_TIMEOUT_S:
            raise ProtocolError(engine.actuator.name, f"the rod has not come to rest "
                                f"{engine._stream.t_daq - t_stop:.2f} s after the program ended")
