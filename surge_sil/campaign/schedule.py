"""Where the runs execute: N at once on this machine, or on a Dask distributed cluster.

Locally, a pool of ``jobs`` threads each drives one run at a time on its own warm worker process
(runner.Workers; the graph itself is child processes, so threads are enough). On Dask, each task runs the
same ``execute`` on a worker, with a worker process of its own in a domain claimed on that machine (cold:
its imports and fork server are not kept from task to task), into a scratch directory, and returns the
run's result together with its bag and logs as bytes: the client writes them into --out exactly where a
local run would have. Shipping the bag (0.1-2 MB per run) instead of a path means the cluster needs no
shared file system, resuming and the report see one --out whatever ran the runs, and the metrics come
from the same bag either way.
"""

from __future__ import annotations

import signal
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from pathlib import Path

from surge_sil.campaign.domains import DomainRange, parse_domains
from surge_sil.campaign.model import RunJob, RunResult
from surge_sil.campaign.runner import ActiveRuns, Workers, execute
from surge_sil.campaign.store import run_dir

__all__ = ["RunsInterruptedError", "run_local", "run_on_dask"]

OnResult = Callable[[RunResult], None]


class RunsInterruptedError(Exception):
    """The campaign was interrupted (Ctrl-C); ``results`` holds every run that ended, interrupted ones too."""

    def __init__(self, results: list[RunResult]) -> None:
        super().__init__("interrupted")
        self.results = results


def run_local(
    jobs: Sequence[RunJob], out: Path, *, parallel: int, domains: DomainRange, on_result: OnResult
) -> list[RunResult]:
    """Run ``jobs``, ``parallel`` at a time, here; Ctrl-C interrupts every running attempt and raises."""
    active = ActiveRuns()
    results: list[RunResult] = []
    with (
        Workers(domains, active) as workers,
        ThreadPoolExecutor(max_workers=max(1, parallel), thread_name_prefix="surge-sil-run") as pool,
    ):
        pending: set[Future[RunResult]] = {
            pool.submit(execute, job, job.key.bag(out), run_dir(out, job.key), workers) for job in jobs
        }
        try:
            while pending:
                done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                for future in done:
                    results.append(future.result())
                    on_result(results[-1])
        except KeyboardInterrupt:
            active.interrupt()
            _ignore_further_interrupts()
            for future in pending:
                results.append(future.result())
                on_result(results[-1])
            raise RunsInterruptedError(results) from None
    return results


def _ignore_further_interrupts() -> None:
    """A second Ctrl-C while the runs finalise their bags must not cut that short."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def remote_execute(job: RunJob, domains: str) -> tuple[RunResult, dict[str, bytes]]:
    """A Dask task: run the cell on this worker and return its result with the bag and logs as bytes."""
    with tempfile.TemporaryDirectory(prefix="surge_sil_campaign_") as scratch:
        bag, logs = Path(scratch) / "bag", Path(scratch) / "run"
        with Workers(parse_domains(domains), ActiveRuns()) as workers:
            result = execute(job, bag, logs, workers)
        files = {f"bag/{p.relative_to(bag)}": p.read_bytes() for p in bag.rglob("*") if p.is_file()}
        files |= {f"run/{p.relative_to(logs)}": p.read_bytes() for p in logs.rglob("*") if p.is_file()}
    return result, files


def _unpack(out: Path, job: RunJob, files: dict[str, bytes]) -> None:
    roots = {"bag": job.key.bag(out), "run": run_dir(out, job.key)}
    for name, data in files.items():
        root, _, relative = name.partition("/")
        path = roots[root] / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


def run_on_dask(
    jobs: Sequence[RunJob], out: Path, *, scheduler: str, domains: DomainRange, on_result: OnResult
) -> list[RunResult]:
    """Run ``jobs`` on the cluster at ``scheduler``; Ctrl-C cancels what is unfinished and raises."""
    from surge_sil.parallel import connect_scheduler

    client = connect_scheduler(scheduler)  # refuses a missing Dask install with a one-line reason
    try:
        from distributed import as_completed
    except ImportError:  # pragma: no cover - connect_scheduler imported it already
        client.close()
        raise
    results: list[RunResult] = []
    token = uuid.uuid4().hex[:8]
    try:
        by_key = {
            client.submit(
                remote_execute, job, str(domains), pure=False, key=f"surge-sil-{job.key.name}-{token}"
            ): job
            for job in jobs
        }
        try:
            for future in as_completed(by_key, loop=client.loop):
                result, files = future.result()
                _unpack(out, by_key[future], files)
                results.append(result)
                on_result(result)
        except KeyboardInterrupt:
            client.cancel(list(by_key))
            finished = {r.key for r in results}
            for job in by_key.values():
                if job.key not in finished:
                    results.append(RunResult(job.key, "interrupted", fingerprint=job.fingerprint))
            time.sleep(0.1)
            raise RunsInterruptedError(results) from None
    finally:
        client.close()
    return results
