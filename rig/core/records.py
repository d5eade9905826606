"""Immutable records that flow from the drivers to the subscribers.

Data flows one way: the DAQ driver yields :class:`SampleBlock` records, the cycle splitter turns
them into :class:`CycleRecord` records, the fitter adds :class:`FitRecord` records, and the engine
emits :class:`EventRecord` records (interlock trips, faults, test start/stop). The log writer, the
live view and the exporter subscribe to them; none of them writes back.

All arrays are SI: metres, newtons, amperes, degrees Celsius, seconds.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Array = np.ndarray


def _frozen(a: Array | None) -> Array | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class SampleBlock:
    """A block of consecutive DAQ samples in SI units.

    ``seq0`` is the sequence number of the first frame of the block; ``lost_frames`` counts frames
    detected missing (sequence gaps) or discarded (bad CRC) since the previous block. With a
    DAQ whose frames carry a status byte, ``overruns`` counts the frames flagged "FIFO overran
    before this frame" and ``saturated_frames`` the frames with any channel's ADC saturated.
    """

    t: Array
    x_m: Array
    F_N: Array
    I_A: Array | None = None
    T_C: Array | None = None
    seq0: int = 0
    lost_frames: int = 0
    crc_errors: int = 0
    overruns: int = 0
    saturated_frames: int = 0

    def __post_init__(self) -> None:
        for name in ("t", "x_m", "F_N", "I_A", "T_C"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class CycleRecord:
    """One whole displacement cycle of a test, with its kinematics from the Fourier fit."""

    test_id: str
    index: int
    t: Array
    x_m: Array
    v_m_s: Array
    a_m_s2: Array
    F_N: Array
    frequency_hz: float
    current_a: float
    I_A: Array | None = None
    T_C: Array | None = None

    def __post_init__(self) -> None:
        for name in ("t", "x_m", "v_m_s", "a_m_s2", "F_N", "I_A", "T_C"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))


@dataclass(frozen=True)
class FitRecord:
    """The fits of one cycle: model name -> result summary, plus the linear characterisation."""

    test_id: str
    cycle_index: int
    energy_J: float
    Ceq_Ns_m: float
    Kstorage_N_m: float
    Kloss_N_m: float
    models: Mapping[str, Mapping[str, Any]]
    latency_s: float = 0.0


@dataclass(frozen=True)
class EventRecord:
    """Something that happened: ``kind`` is a short tag (``trip``, ``fault``, ``test_start``...)."""

    t_wall: float
    kind: str
    message: str
    test_id: str | None = None
    data: Mapping[str, Any] = field(default_factory=dict)
