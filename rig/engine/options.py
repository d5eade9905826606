"""How the engine runs a plan: :class:`EngineOptions`, the operator's decision, BLAS limits."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Literal

from rig.analysis.online import ONLINE_MODELS
from rig.core.errors import ConfigError
from rig.core.records import EventRecord

__all__ = ["Decision", "EngineOptions", "Operator", "Outcome", "blas_threads"]

Decision = Literal["retry", "skip", "stop"]
Operator = Callable[[EventRecord], Decision]
Outcome = Literal["completed", "stopped", "interrupted", "failed"]


@dataclass(frozen=True)
class EngineOptions:
    """How the engine runs a plan (the campaign and the rig config say *what* it runs).

    ``heartbeat_timeout_s`` is the drive's watchdog timeout: a heartbeat written later than that
    is a trip (the drive will have stopped itself). ``None`` leaves that check to the drive.
    ``min_block_s``: when the DAQ had less than this much data ready, the engine waits for
    the rest before reading again (fewer, larger blocks: less CPU for the same data; the
    interlocks react within this time). ``max_lost_frames`` is per test. ``monitor_rate_hz``
    is the DAQ rate during pauses. ``stop_timeout_cycles`` and ``record_timeout_cycles`` bound
    (in periods, plus 0.5 s) the wait for the rod to come to rest after a stop and for the
    next whole cycle while settling or recording.
    """

    on_trip: Literal["stop", "pause"] = "stop"
    fit_models: tuple[str, ...] = ONLINE_MODELS
    fit_points_per_cycle: int = 300
    fit_timeout_s: float = 60.0
    fitter: Literal["thread", "process"] = "thread"
    max_lost_frames: int = 10
    heartbeat_timeout_s: float | None = None
    supply_check_period_s: float = 0.25
    monitor_rate_hz: int = 200
    stop_timeout_cycles: float = 4.0
    record_timeout_cycles: float = 3.0
    daq_timeout_s: float | None = None
    min_block_s: float = 0.02
    abort_fit_wait_s: float = 5.0
    handle_sigint: bool = True

    def __post_init__(self) -> None:
        if self.fit_points_per_cycle < 16:
            raise ConfigError("engine options: fit_points_per_cycle must be at least 16, "
                              f"got {self.fit_points_per_cycle}")
        if self.max_lost_frames < 0:
            raise ConfigError(f"engine options: max_lost_frames must be >= 0, "
                              f"got {self.max_lost_frames}")


@contextlib.contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Limit every loaded BLAS to ``n`` threads for the duration (threadpoolctl).

    Multi-threaded BLAS spins its threads on every small least-squares solve; on a busy
    machine that starves the acquisition thread for hundreds of milliseconds (long enough
    for the drive's watchdog). The engine's solves are small, so one thread is also faster.
    The loaded libraries are found once per process (scanning its shared objects takes
    0.1-0.2 s, each run of the engine would pay it).
    """
    with _blas_controller().limit(limits=n, user_api="blas"):
        yield


@functools.cache
def _blas_controller() -> Any:
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()
