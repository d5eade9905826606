"""The plain records of a campaign log: a test's setpoints and what a reader or a resume sees."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

from rig.core.sink import SpecLike
from rig.log.journal import Array, _dumps


@dataclass(frozen=True)
class TestSetpoint:
    """The setpoints of one test as the log stores them; ``extra`` keeps the rest of the spec."""

    test_id: str
    current_a: float
    frequency_hz: float
    amplitude_m: float
    extra: Mapping[str, Any] = field(default_factory=dict)

    __test__ = False  # not a pytest test class

    @classmethod
    def from_spec(cls, spec: SpecLike) -> TestSetpoint:
        """Take the setpoints from any spec-like object; its other fields go into ``extra``."""
        if isinstance(spec, TestSetpoint):
            return spec
        extra: dict[str, Any] = {}
        dump = getattr(spec, "model_dump", None)
        if callable(dump):  # pydantic model
            extra = dict(dump(mode="json"))
        elif is_dataclass(spec) and not isinstance(spec, type):
            extra = {f.name: getattr(spec, f.name) for f in fields(spec)}
        for k in ("test_id", "current_a", "frequency_hz", "amplitude_m"):
            extra.pop(k, None)
        return cls(
            test_id=str(spec.test_id), current_a=float(spec.current_a),
            frequency_hz=float(spec.frequency_hz), amplitude_m=float(spec.amplitude_m),
            extra=json.loads(_dumps(extra)),
        )




@dataclass(frozen=True)
class ConfigSnapshot:
    """The campaign and rig configuration as they were when the log was created."""

    campaign_config: str
    campaign_format: str
    rig_config: str
    rig_format: str
    meta: Mapping[str, Any]
    created_utc: str
    rig_version: str


@dataclass(frozen=True)
class RawData:
    """Raw channels of a test (or a slice of one), SI; ``I_A``/``T_C`` are None if never logged."""

    t: Array
    x_m: Array
    F_N: Array
    I_A: Array | None = None
    T_C: Array | None = None

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, start: int, end: int) -> RawData:
        """Samples ``start:end`` of every channel."""
        return RawData(
            self.t[start:end], self.x_m[start:end], self.F_N[start:end],
            None if self.I_A is None else self.I_A[start:end],
            None if self.T_C is None else self.T_C[start:end],
        )


@dataclass(frozen=True)
class CycleSpan:
    """Where one recorded cycle lies in its test's raw arrays (``start:end``, end exclusive)."""

    index: int
    start: int
    end: int
    t_start: float
    t_end: float
    frequency_hz: float
    current_a: float


@dataclass(frozen=True)
class BlockTable:
    """Per-block bookkeeping of a test: start index in raw/, sequence numbers, frame losses."""

    start: Array
    seq0: Array
    lost_frames: Array
    crc_errors: Array


@dataclass(frozen=True)
class DiscardedAttempt:
    """A test found in progress when a log was resumed, moved to ``/attempts`` to be re-run."""

    test_id: str
    attempt: int
    n_samples: int
    n_cycles: int
    n_fits: int


@dataclass(frozen=True)
class ResumeInfo:
    """What :meth:`CampaignLog.resume` found and did."""

    completed: tuple[str, ...]
    discarded: tuple[DiscardedAttempt, ...]
    rebuilt: bool
    torn_bytes: int
    torn_path: Path | None
    clean_shutdown: bool


