"""Scale-out for batch work: the same ordered map in-process, on local processes, or on a Dask cluster.

``parallel_map(fn, items, workers=N, scheduler=ADDRESS)`` returns ``[fn(item) for item in items]``
whatever runs it: ``scheduler`` (a dask.distributed address such as ``tcp://host:8786``) sends the
items to that cluster, ``workers`` > 1 to a local process pool, otherwise they run in this process.
``forked_map`` does the same on forks of this process, for work that needs its imports.
Results come back in item order, and since each item is computed by the same code on the same
inputs, the results do not depend on the number of workers. ``chunked`` cuts a sequence into
contiguous pieces so callers can hand each worker a batch. ``fn`` and the items must be picklable
(module-level functions, ``functools.partial`` of them, or picklable callables).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any, TypeVar

from surge_sil.core.errors import SurgeSilError

T = TypeVar("T")
R = TypeVar("R")

#: Seconds to wait for a Dask scheduler to answer before giving up.
CONNECT_TIMEOUT_S = 10.0
#: Local workers allowed per CPU this process may run on: each is a process that computes (a spawned one
#: imports numpy and scipy first), so beyond a few per CPU more only cost memory and start-up.
WORKERS_PER_CPU = 4


class ParallelError(SurgeSilError):
    """Bad worker count, unreachable scheduler or a missing Dask install."""


def chunked(items: Sequence[T], parts: int) -> list[Sequence[T]]:
    """Split ``items`` into at most ``parts`` contiguous, nearly equal, non-empty slices, in order."""
    if parts < 1:
        raise ParallelError(f"cannot split into {parts} parts")
    parts = min(parts, len(items)) or 1
    size, extra = divmod(len(items), parts)
    bounds = [0]
    for index in range(parts):
        bounds.append(bounds[-1] + size + (1 if index < extra else 0))
    return [items[bounds[i] : bounds[i + 1]] for i in range(parts) if bounds[i + 1] > bounds[i]]


class ParallelMap:
    """A reusable ordered map over one pool or cluster connection (context manager).

    Keep one open across many calls (e.g. one per optimiser generation) to pay the start-up once.
    """

    def __init__(
        self, workers: int = 1, scheduler: str | None = None, *, timeout: float = CONNECT_TIMEOUT_S
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ParallelError(f"workers must be a whole number >= 1, got {workers!r}")
        cpus = len(os.sched_getaffinity(0))
        if workers > WORKERS_PER_CPU * cpus:
            raise ParallelError(
                f"workers must be <= {WORKERS_PER_CPU * cpus} here ({WORKERS_PER_CPU} per CPU, {cpus} CPUs "
                f"usable), got {workers}: each is a process that computes, more only cost memory; for more, "
                "use --scheduler (a Dask cluster)"
            )
        self.workers = workers
        self.scheduler = scheduler
        self.timeout = timeout
        self._pool: ProcessPoolExecutor | None = None
        self._client: Any = None

    @property
    def parallelism(self) -> int:
        """How many items run at once: cluster threads, local workers, or 1."""
        if self._client is not None:
            return max(1, sum(self._client.nthreads().values()))
        return self.workers

    def __enter__(self) -> ParallelMap:
        if self.scheduler:
            self._client = connect_scheduler(self.scheduler, self.timeout)
        elif self.workers > 1:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn")
            )
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Shut the local pool down or disconnect from the cluster (the cluster itself keeps running)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> list[R]:
        """``[fn(item) for item in items]``, computed wherever this map runs, in item order."""
        items = list(items)
        if self._client is not None:
            futures = self._client.map(fn, items, pure=False)
            return list(self._client.gather(futures))
        if self._pool is not None and len(items) > 1:
            try:
                return _pool_map(self._pool, fn, items)
            except KeyboardInterrupt:
                self._pool = None  # shut down by _pool_map: broken now
                raise
        return [fn(item) for item in items]


def _pool_map(pool: ProcessPoolExecutor, fn: Callable[[T], R], items: list[T]) -> list[R]:
    """``fn`` over ``items`` on ``pool``, in order; Ctrl-C ends its workers at once and shuts it down."""
    with _sigint_blocked():  # workers started by the submits inherit the mask: Ctrl-C is ours
        futures = [pool.submit(fn, item) for item in items]
    try:
        return [future.result() for future in futures]
    except KeyboardInterrupt:  # end now, not after the items in work (the workers print nothing)
        for worker in multiprocessing.active_children():
            worker.terminate()
        pool.shutdown(wait=False)  # broken now: every pending future fails, none is cancelled
        raise


def forked_map(fn: Callable[[T], R], items: Iterable[T], workers: int) -> list[R]:
    """``[fn(item) for item in items]`` on up to ``workers`` forks of this process, in item order.

    For work that needs what this process has imported (a report's figures need matplotlib): a fork starts
    with it, a spawned worker would import it anew. Runs here for one worker or item, and while any other
    thread runs (a fork copies only the calling thread, and any lock another thread held).
    """
    items = list(items)
    workers = min(workers, len(items))
    if workers <= 1 or threading.active_count() > 1:
        return [fn(item) for item in items]
    # with a fork context the first submit forks every worker (after a shutdown, the exit's is a no-op)
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork")) as pool:
        return _pool_map(pool, fn, items)


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """Hold SIGINT pending in this thread (delivered on exit); processes started meanwhile never see it."""
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def connect_scheduler(address: str, timeout: float = CONNECT_TIMEOUT_S) -> Any:
    """A dask.distributed Client of ``address``; ParallelError if Dask or the scheduler is missing."""
    try:
        from distributed import Client
        from distributed.comm import parse_address, parse_host_port
    except ImportError:
        raise ParallelError(
            "--scheduler needs Dask: pip install 'surge_sil[dask]' (dask, distributed)"
        ) from None
    try:  # before a Client exists: one that fails to parse it hangs 20 s in __del__, then a traceback
        scheme, location = parse_address(address)
        port = parse_host_port(location)[1] if scheme in ("tcp", "tls") else 1
        if not 0 < port < 65536:
            raise ValueError(f"port {port} is out of 1-65535")
    except ValueError as error:
        raise ParallelError(
            f"--scheduler {address!r} is not a Dask scheduler address ({error}); e.g. tcp://host:8786"
        ) from None
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise ParallelError(f"cannot reach the Dask scheduler at {address}: {error}") from None


def parallel_map(
    fn: Callable[[T], R], items: Iterable[T], *, workers: int = 1, scheduler: str | None = None
) -> list[R]:
    """One-shot ordered map: the Dask cluster at ``scheduler``, else ``workers`` processes, else here."""
    with ParallelMap(workers, scheduler) as mapper:
        return mapper.map(fn, items)
