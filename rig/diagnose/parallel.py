"""Where the diagnosis's per-test work runs: in this process, or on a pool of worker processes.

Almost all of a diagnosis is the same operation repeated: refit one test's NVEP under some
effects and score it (:func:`rig.diagnose.model.evaluate`) - for the baseline, for every point
of every candidate's profile, for every refit. The tests are independent of one another, so
that work is spread over the tests: :func:`map_cases` runs one function per test, here or on
the pool opened by :func:`case_pool` (``rig diagnose --workers N``).

A worker receives the tests once, when it starts (:class:`rig.executor.PoolExecutor`'s
``setup``), and from then on only small tasks: a test's index and the effects, coordinates and
points to try. A task's result is what the same call gives in this process (each worker runs
one BLAS thread, as the diagnosis does here), and results are put back in the tests' order, so
a diagnosis gives the same report whatever the number of workers.

Functions passed to :func:`map_cases` take the test first and must be defined at module level
(a worker finds them by name).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from rig.diagnose.cases import Case

__all__ = ["case_pool", "map_cases"]

R = TypeVar("R")

_WORKER_CASES: list[Case] = []  # in a worker process: the tests it was given
_pool: _CasePool | None = None  # in the diagnosing process: the pool open now, if any


def _receive(cases: list[Case]) -> None:
    _WORKER_CASES[:] = cases


def _run(task: tuple[int, Callable[..., Any], int, tuple[Any, ...]]) -> tuple[int, Any]:
    pos, fn, key, args = task
    return pos, fn(_WORKER_CASES[key], *args)


class _CasePool:
    def __init__(self, cases: Sequence[Case], workers: int) -> None:
        from rig.executor import PoolExecutor

        self.key = {id(c): k for k, c in enumerate(cases)}
        self.cases = list(cases)  # keeps them alive: their ids stay theirs
        self.ex: PoolExecutor[Any, Any] = PoolExecutor(workers, setup=_receive,
                                                       setup_args=(self.cases,))

    def map(self, fn: Callable[..., R], cases: Sequence[Case],
            args: Sequence[tuple[Any, ...]]) -> list[R] | None:
        keys = [self.key.get(id(c)) for c in cases]
        if len(cases) < 2 or any(k is None for k in keys):
            return None  # a test the workers were not given: here
        out: list[Any] = [None] * len(cases)
        tasks = ((i, fn, k, a) for i, (k, a) in enumerate(zip(keys, args, strict=True)))
        for _task, res, err in self.ex.run(_run, tasks):
            if err is not None or res is None:
                raise err or RuntimeError("a diagnosis task returned nothing")
            out[res[0]] = res[1]
        return out


def map_cases(fn: Callable[..., R], cases: Sequence[Case],
              args: Sequence[tuple[Any, ...]]) -> list[R]:
    """``[fn(case, *a) for case, a in zip(cases, args)]``, on the pool when one is open."""
    if _pool is not None:
        out = _pool.map(fn, cases, args)
        if out is not None:
            return out
    return [fn(c, *a) for c, a in zip(cases, args, strict=True)]


@contextmanager
def case_pool(cases: Sequence[Case], workers: int) -> Iterator[None]:
    """Run :func:`map_cases` on ``workers`` processes holding ``cases`` (1: in this process)."""
    global _pool
    if workers <= 1 or len(cases) < 2 or _pool is not None:
        yield
        return
    _pool = _CasePool(cases, workers)
    try:
        yield
    finally:
        pool, _pool = _pool, None
        pool.ex.close()
