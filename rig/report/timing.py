"""Table 3: the time per fit of every model, measured on this machine."""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.analysis.fitting import FitData, FitResult, fit_model
from rig.analysis.pipeline import (
    TestAnalysis,
    middle_cycle,
)
from rig.report.data import test_name
from rig.report.select import condition_current


@dataclass(frozen=True)
class Timing:
    """Time per fit of one model on one test: best of the repeats, wall and CPU."""

    model: str
    test: str
    current_a: float | None
    wall_s: float
    cpu_s: float
    nfev: int
    n_samples: int
    repeats: int
    same_result: bool  # the re-fit reproduced the report's parameters


def _fit_data(t: TestAnalysis, model: str) -> FitData:
    """The data :func:`rig.analysis.pipeline.fit_test` fits ``model`` to."""
    X0 = t.linear.amplitude_m
    if model == "bouc_wen" and len(t.cycles) > 1:
        m1, F1 = middle_cycle(t)
        return FitData.build(m1, F1, t.frequency_hz, X0)
    return FitData.build(t.motion, t.F, t.frequency_hz, X0)


def time_fits(
    tests: Sequence[TestAnalysis], models: Sequence[str], offset: bool, repeats: int
) -> list[Timing]:
    """Re-run every model's fit on each test ``repeats`` times and keep the fastest run.

    NVEP and Bouc-Wen start from the test's hysteretic biviscous fit, as in the pipeline; the
    time of that seed fit is not included.
    """
    out = []
    for t in tests:
        hbv = t.fits.get("hysteretic_biviscous")
        for m in models:
            data = _fit_data(t, m)
            wall = cpu = math.inf
            res: FitResult | None = None
            for _ in range(max(1, repeats)):
                w0, c0 = time.perf_counter(), time.process_time()
                res = fit_model(m, data, offset, hbv)
                wall = min(wall, time.perf_counter() - w0)
                cpu = min(cpu, time.process_time() - c0)
            assert res is not None
            same = all(math.isclose(res.params[k], v, rel_tol=1e-9, abs_tol=1e-12)
                       for k, v in t.fits[m].params.items())
            out.append(Timing(m, test_name(t), condition_current(t), wall, cpu, res.nfev,
                              data.F.size, max(1, repeats), same))
    return out


def machine() -> str:
    """One line naming this machine's CPU, cores and software."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}, numpy {np.__version__}")


