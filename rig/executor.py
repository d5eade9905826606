"""Where the per-test work of the analysis commands runs: this process, a local pool, or Dask.

One small interface, :class:`Executor`, with three implementations:

* :class:`SerialExecutor` (``--workers 1``): every task in this process, one after the other;
* :class:`PoolExecutor` (``--workers N``, the default with N = the cores this process may use,
  ``os.sched_getaffinity``): a :class:`concurrent.futures.ProcessPoolExecutor` of spawned
  processes, each limited to one BLAS thread (threadpoolctl) so N workers do not oversubscribe;
* :class:`DaskExecutor` (``--scheduler ADDRESS`` or ``RIG_SCHEDULER``): the tasks go to an
  existing ``dask.distributed`` cluster (optional extra ``rig[distributed]``); Dask retries a task
  whose worker died.

:meth:`Executor.run` takes a lazy iterable of items and a module-level function, keeps only a
bounded number of tasks in flight (so an archive of any size is never held in memory) and yields
``(item, result, error)`` as tasks complete, in completion order. A task that raises yields its
exception as ``error``; the others go on. No scheduler, queue or RPC of our own: the pool and
Dask do the work.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Generic, TypeVar

from rig.core.errors import InputError

__all__ = ["DaskExecutor", "Executor", "PoolExecutor", "SerialExecutor", "WorkerDied",
           "default_workers", "limit_blas_threads", "make_executor", "pool_workers"]

T = TypeVar("T")
R = TypeVar("R")

#: environment variable naming a dask scheduler (as ``--scheduler``)
SCHEDULER_ENV = "RIG_SCHEDULER"
#: BLAS/OpenMP threads per worker process
BLAS_THREADS = 1
_BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_limits: Any = None  # the threadpoolctl limiter of this process (kept alive)


def default_workers() -> int:
    """The number of cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def limit_blas_threads(threads: int = BLAS_THREADS) -> None:
    """Limit BLAS/OpenMP thread pools of this process to ``threads`` (once per process)."""
    global _limits
    if _limits is not None:
        return
    for k in _BLAS_ENV:  # for libraries loaded later
        os.environ[k] = str(threads)
    from threadpoolctl import threadpool_limits

    _limits = threadpool_limits(limits=threads)


class WorkerDied(RuntimeError):
    """A task's worker process died every time the task was tried."""


class Executor(Generic[T, R]):
    """Runs ``fn(item)`` for a stream of items; see the module docstring."""

    name = "executor"
    #: whether a task runs where this process's files are (the same file system)
    local_files = True

    def __init__(self, workers: int) -> None:
        self.workers = max(1, workers)

    def run(self, fn: Callable[[T], R], items: Iterable[T],
            ) -> Iterator[tuple[T, R | None, BaseException | None]]:
        """Yield ``(item, result, None)`` or ``(item, None, error)`` as tasks complete."""
        raise NotImplementedError

    def sees(self, paths: Iterable[str]) -> bool:
        """Whether every worker reads ``paths`` (absolute) as this process does."""
        return True

    def close(self) -> None:
        """Release the workers."""

    def __enter__(self) -> Executor[T, R]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> str:
        """One line for the user."""
        return f"{self.name}, {self.workers} worker(s)"


class SerialExecutor(Executor[T, R]):
    """Every task here, in order (``--workers 1``)."""

    name = "serial"

    def __init__(self) -> None:
        super().__init__(1)

    def run(self, fn: Callable[[T], R], items: Iterable[T],
            ) -> Iterator[tuple[T, R | None, BaseException | None]]:
        """Run each item in turn, with as many BLAS threads as a pool worker has.

        The same thread count gives the same floating-point reductions: the results are
        identical to a pool's. The limit is lifted when the run ends.
        """
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=BLAS_THREADS):
            for item in items:
                try:
                    res = fn(item)
                except Exception as err:
                    yield item, None, err
                    continue
                yield item, res, None


#: how often a worker process checks that the process that started it is still alive [s]
PARENT_POLL_S = 0.5


def _watch_parent(parent: int) -> None:
    """End this worker when its parent is gone (killed: no shutdown ever reaches the pool)."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(3)


def _init_worker(threads: int, setup: Callable[[], None] | None, parent: int) -> None:
    # a parent ended by SIGKILL or an unhandled SIGTERM leaves its workers waiting on the task
    # queue for ever (seen: idle for 45 minutes after a benchmark was killed). ``parent`` is
    # the pid that started the pool, not os.getppid() here: the parent may already be gone
    # while this worker was still importing
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True,
                     name="rig-parent-watch").start()
    limit_blas_threads(threads)
    if setup is not None:
        setup()


def _nothing() -> None:
    pass


class PoolExecutor(Executor[T, R]):
    """A local pool of spawned processes (``--workers N``).

    A worker process that dies (killed, out of memory) breaks the pool: the pool is restarted
    and the tasks that were in flight are tried again, up to ``retries`` times each.
    """

    name = "process pool"

    def __init__(self, workers: int | None = None, retries: int = 2,
                 setup: Callable[[], None] | None = None) -> None:
        """A pool of ``workers`` processes; ``setup()`` (module-level) runs in each as it starts."""
        super().__init__(workers or default_workers())
        self.retries = retries
        self._setup = setup
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        import multiprocessing

        return ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker,
                                   initargs=(BLAS_THREADS, self._setup, os.getpid()))

    def run(self, fn: Callable[[T], R], items: Iterable[T],
            ) -> Iterator[tuple[T, R | None, BaseException | None]]:
        """Keep ``2 x workers`` tasks in flight; yield them as they complete."""
        window = 2 * self.workers
        it = iter(items)
        pending: dict[Future[R], tuple[T, int]] = {}
        retry: list[tuple[T, int]] = []
        exhausted = False
        self._pool = self._pool or self._new_pool()
        while True:
            while len(pending) < window and (retry or not exhausted):
                if retry:
                    item, tries = retry.pop(0)
                else:
                    try:
                        item, tries = next(it), 0
                    except StopIteration:
                        exhausted = True
                        break
                try:
                    pending[self._pool.submit(fn, item)] = (item, tries)
                except BrokenProcessPool:
                    retry.append((item, tries))
                    break
            if not pending:
                if retry:  # the pool broke while submitting
                    self._restart()
                    continue
                return
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                item, tries = pending.pop(fut)
                err = fut.exception()
                if isinstance(err, BrokenProcessPool):
                    broken = True
                    if tries < self.retries:
                        retry.append((item, tries + 1))
                    else:
                        yield item, None, WorkerDied(
                            f"the worker process died ({tries + 1} tries)")
                elif err is not None:
                    yield item, None, err
                else:
                    yield item, fut.result(), None
            if broken:
                for item, tries in list(pending.values()):  # all of them fail too
                    retry.append((item, tries + 1 if tries < self.retries else tries))
                pending.clear()
                self._restart()

    def start(self) -> None:
        """Start the worker processes now (they run ``setup`` while the caller goes on)."""
        self._pool = self._pool or self._new_pool()
        for _ in range(self.workers):  # a pool of spawned processes starts them on demand
            self._pool.submit(_nothing)

    def _restart(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool = self._new_pool()

    def close(self, abort: bool = False) -> None:
        """Shut the pool down (waits for its processes to exit).

        ``abort``: the caller stops on an error, and nothing the workers do is wanted: they
        are terminated first rather than left to finish (a worker still importing at start
        would hold the error's exit for seconds).
        """
        if self._pool is not None:
            if abort:
                # ProcessPoolExecutor has no public way to stop its workers before 3.14
                for proc in list(getattr(self._pool, "_processes", {}).values()):
                    proc.terminate()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _limited_call(fn: Callable[[Any], Any], item: Any) -> Any:
    limit_blas_threads()  # on a dask worker: once per process
    return fn(item)


def _stat(path: str) -> tuple[bool, int]:
    try:
        st = os.stat(path)
    except OSError:
        return False, -1
    return True, (st.st_size if os.path.isfile(path) else 0)


class DaskExecutor(Executor[T, R]):
    """Tasks on an existing ``dask.distributed`` cluster (``--scheduler ADDRESS``)."""

    name = "dask"

    def __init__(self, address: str, connect_timeout_s: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise InputError("--scheduler: dask.distributed is not installed "
                             "(pip install 'rig[distributed]')") from None
        try:
            self._client = Client(address, timeout=connect_timeout_s)
        except (OSError, TimeoutError, ValueError) as err:
            raise InputError(f"--scheduler {address}: cannot connect to a dask scheduler "
                             f"({err})") from None
        self.address = address
        threads = sum(w.get("nthreads", 1)
                      for w in self._client.scheduler_info()["workers"].values())
        super().__init__(threads or 1)

    def sees(self, paths: Iterable[str]) -> bool:
        """Ask every worker whether it finds these paths, with the same sizes."""
        want = {p: _stat(p) for p in paths}
        try:
            seen = self._client.run(lambda: {p: _stat(p) for p in want})
        except Exception:  # a worker that cannot answer cannot read our files either
            return False
        return bool(seen) and all(s == want for s in seen.values())

    def run(self, fn: Callable[[T], R], items: Iterable[T],
            ) -> Iterator[tuple[T, R | None, BaseException | None]]:
        """Keep ``2 x threads`` tasks on the cluster; yield them as they complete."""
        from distributed import as_completed

        window = max(4, 2 * self.workers)
        it = iter(items)
        pending: dict[Any, T] = {}

        def submit() -> Any:
            for item in it:
                fut = self._client.submit(_limited_call, fn, item, pure=False)
                pending[fut] = item
                return fut
            return None

        first = [f for f in (submit() for _ in range(window)) if f is not None]
        if not first:
            return
        ac = as_completed(first)
        for fut in ac:
            item = pending.pop(fut)
            try:
                res = fut.result()
            except Exception as err:
                yield item, None, err
            else:
                yield item, res, None
            fut.release()
            nxt = submit()
            if nxt is not None:
                ac.add(nxt)

    def close(self) -> None:
        """Disconnect from the cluster (the cluster keeps running)."""
        self._client.close()

    def describe(self) -> str:
        """One line for the user."""
        return f"dask scheduler {self.address}, {self.workers} worker thread(s)"


#: with the default number of workers, fewer tests than this run in this process: starting a
#: pool (spawned interpreters loading the compiled kernels) costs more than it saves
MIN_POOL_TESTS = 8


def pool_workers(workers: int | None, tests: int | None = None,
                 min_tests: int = MIN_POOL_TESTS) -> int:
    """The local processes for ``--workers``, checked.

    None: the cores this process may use, or 1 for fewer than ``min_tests`` tests.
    """
    if workers is not None and workers < 1:
        raise InputError(f"--workers: expected a positive number of workers, got {workers}")
    n = workers or default_workers()
    if workers is None and tests is not None:
        n = min(n, max(1, tests)) if tests >= min_tests else 1
    return n


def make_executor(workers: int | None = None, scheduler: str | None = None,
                  tests: int | None = None) -> Executor[Any, Any]:
    """The executor for ``--workers`` / ``--scheduler`` (``RIG_SCHEDULER`` when neither given).

    ``tests`` is the number of tasks to come: with the default ``workers`` a handful of tests
    (fewer than :data:`MIN_POOL_TESTS`) runs serially; ``--workers N`` always gets its pool.
    """
    n = pool_workers(workers, tests)  # checks --workers
    # an explicit --workers means this machine, whatever RIG_SCHEDULER says
    address = scheduler or (os.environ.get(SCHEDULER_ENV) if workers is None else None) or None
    if address:
        return DaskExecutor(address)
    if n == 1:
        return SerialExecutor()
    return PoolExecutor(n)
