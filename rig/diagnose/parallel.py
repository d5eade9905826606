"""Where the diagnosis's per-test work runs: in this process, or on a pool of worker processes.

Almost all of a diagnosis is the same operation repeated: refit one test's NVEP under some
effects and score it (:func:`rig.diagnose.model.evaluate`) - for the baseline, for every point
of every candidate's profile, for every refit. The tests are independent of one another, so that
work is spread over the tests: :func:`map_cases` runs one function per test, here or on the pool
opened by :func:`case_pool` (``rig diagnose --workers N``).

The workers start at once and import the diagnosis while this process reads the tests; then they
receive the tests once (a pickle file each worker reads on its first task) and from then on only
small tasks: a few tests' indices and the effects, coordinates and points to try. A task's
result is what the same call gives in this process (each worker runs one BLAS thread, as the
diagnosis does here), and results are put back in the tests' order, so a diagnosis gives the
same report whatever the number of workers.

Functions passed to :func:`map_cases` take the test first and must be defined at module level (a
worker finds them by name).
"""

from __future__ import annotations

import os
import pickle
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from rig.diagnose.cases import Case

__all__ = ["Tests", "case_pool", "map_cases"]

R = TypeVar("R")

#: tasks per worker process a call of :func:`map_cases` is cut into
CHUNKS_PER_WORKER = 1

_worker_cases: tuple[str, list[Case]] = ("", [])  # in a worker: (file, the tests it holds)
_pool: _CasePool | None = None  # in the diagnosing process: the pool open now, if any


def _warm() -> None:
    """Import the whole diagnosis in a new worker while the tests are still being read.

    Importing it registers the forces of every effect (``model.EXTRA_FORCES``: the open-world
    term's among them) as in the diagnosing process: a worker without them would score the
    same effects differently.
    """
    import rig.diagnose.run  # noqa: F401


def _cases(path: str) -> list[Case]:
    global _worker_cases
    if _worker_cases[0] != path:
        with open(path, "rb") as fh:
            _worker_cases = (path, pickle.load(fh))
    return _worker_cases[1]


def _run(task: tuple[str, Callable[..., Any], list[tuple[int, int, tuple[Any, ...]]]]
         ) -> list[tuple[int, Any]]:
    path, fn, items = task
    cases = _cases(path)
    return [(pos, fn(cases[key], *args)) for pos, key, args in items]


class _CasePool:
    """The worker processes, started at once; the tests are given to them later (a file)."""

    def __init__(self, workers: int) -> None:
        from rig.executor import PoolExecutor

        self.ex: PoolExecutor[Any, Any] = PoolExecutor(workers, setup=_warm)
        self.ex.start()
        self.key: dict[int, int] = {}
        self.cases: list[Case] = []  # keeps them alive: their ids stay theirs
        self.dir = tempfile.mkdtemp(prefix="rig-diagnose-")
        self.path = ""
        self.given = 0  # each set of tests its own file: a worker reloads when the path changes

    def give(self, cases: Sequence[Case]) -> None:
        self.cases = list(cases)
        self.key = {id(c): k for k, c in enumerate(self.cases)}
        self.given += 1
        self.path = os.path.join(self.dir, f"cases-{self.given}.pickle")
        with open(self.path, "wb") as fh:
            pickle.dump(self.cases, fh, protocol=pickle.HIGHEST_PROTOCOL)

    def map(self, fn: Callable[..., R], cases: Sequence[Case],
            args: Sequence[tuple[Any, ...]]) -> list[R] | None:
        keys = [self.key.get(id(c)) for c in cases]
        if len(cases) < 2 or any(k is None for k in keys):
            return None  # a test the workers were not given: here
        out: list[Any] = [None] * len(cases)
        items = [(i, k, a) for i, (k, a) in enumerate(zip(keys, args, strict=True))]
        # one task per worker (a task per test would spend the time on messages), the tests
        # dealt out in turn so that every task gets tests of every kind, and the same ones on
        # every call (measured on the 54-test campaign: 1.7x on two workers, against 1.2x with
        # three tasks per worker)
        chunks = min(len(items), CHUNKS_PER_WORKER * self.ex.workers)
        tasks = [(self.path, fn, items[j::chunks]) for j in range(chunks)]
        for _task, res, err in self.ex.run(_run, tasks):
            if err is not None or res is None:
                raise err or RuntimeError("a diagnosis task returned nothing")
            for pos, r in res:
                out[pos] = r
        return out

    def close(self, abort: bool = False) -> None:
        self.ex.close(abort)
        shutil.rmtree(self.dir, ignore_errors=True)


def map_cases(fn: Callable[..., R], cases: Sequence[Case],
              args: Sequence[tuple[Any, ...]]) -> list[R]:
    """``[fn(case, *a) for case, a in zip(cases, args)]``, on the pool when one is open."""
    if _pool is not None:
        out = _pool.map(fn, cases, args)
        if out is not None:
            return out
    return [fn(c, *a) for c, a in zip(cases, args, strict=True)]


class Tests:
    """What :func:`case_pool` yields: :meth:`give` hands the workers the tests to diagnose."""

    def __init__(self, pool: _CasePool | None) -> None:
        self._pool = pool

    def give(self, cases: Sequence[Case]) -> None:
        """The tests (identification and validation) the diagnosis will run on."""
        if self._pool is not None:
            self._pool.give(cases)


@contextmanager
def case_pool(workers: int) -> Iterator[Tests]:
    """Run :func:`map_cases` on ``workers`` processes (1: in this process).

    The processes start at once (they import the diagnosis while the tests are being read);
    call ``give`` on what this yields with the tests before diagnosing them.
    """
    global _pool
    if workers <= 1 or _pool is not None:
        yield Tests(None)
        return
    _pool = _CasePool(workers)
    failed = True
    try:
        yield Tests(_pool)
        failed = False
    finally:
        pool, _pool = _pool, None
        pool.close(abort=failed)  # on an error the workers' work is not wanted: stop them
